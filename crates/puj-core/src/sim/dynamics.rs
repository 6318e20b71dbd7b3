//! Dynamics: a discrete Cosserat rod in the style of PyElastica (Gazzola et al. 2018), written
//! variationally so that internal forces are exact gradients of a discrete elastic energy.
//!
//! * `N = n·E` elements; nodes `x_0..x_N` (node 0 clamped at the origin) with lumped masses
//!   (`ρ A l̂` shared between the two end nodes of each element, plus the tip mass at node N);
//! * element `j` carries a director frame `Q_j` (lab → body; `R_j = Q_jᵀ` has the directors as
//!   columns), body angular velocity `ω_j` and rotational inertia `ρ I l̂`;
//! * shear/stretch strain `σ_j = Q_j (x_{j+1} − x_j) / l̂_j − e3 − σ0_j`, energy
//!   `½ l̂ σᵀ S σ`;
//! * bending/twist at the Voronoi point between elements `k−1` and `k` (and a "ghost" point
//!   between the clamped base frame and element 0, of length `l̂_0 / 2`): the Cayley coordinates
//!   `Φ_k = cay⁻¹(Q_{k−1} Q_kᵀ)` (`2 tan(θ/2)` times the axis; no trigonometry), energy
//!   `½ (Φ − Φ0)ᵀ (B / D̂) (Φ − Φ0)`, where `Φ0 = cay⁻¹(exp(D̂ κ0))` makes the rest shape of an
//!   actuated segment the exact discrete arc;
//! * actuation enters as rest strains: `κ0 = B⁻¹ m_act`, `σ0 = S⁻¹ F_act e3` (per segment;
//!   Voronoi points on a segment boundary take the length-weighted mean).
//!
//! Time integration: position Verlet (half drift, kick, half drift) with the Cayley map for
//! rotations, the explicit gyroscopic term `ω × Jω`, and mass-proportional damping applied
//! exactly as a decay `exp(−c h)` per substep, `c = 2 ζ ω1` (`ζ` = `sim.damping_ratio`, `ω1` the
//! first bending frequency of [`RodModel::first_bending_frequency_rad_s`]); every mode then
//! decays at the rate `ζ ω1`, the first mode with damping ratio exactly `ζ`. `ζ = 0` is
//! conservative (bounded energy error, no drift). The substep is bounded by a CFL-type estimate
//! over the axial, shear, rotational and tip-spring frequencies.

use nalgebra::{Matrix3, Vector3};

use super::Loads;
use super::rod::RodModel;
use super::statics::StaticSolution;
use crate::error::{Error, Result};
use crate::so3::{self, Pose};

/// Fraction of the stability bound `2 / ω_max` used as the substep.
const CFL_SAFETY: f64 = 0.6;
/// Most substeps a single `advance` may take (guards against hangs on absurd `dt`).
const MAX_SUBSTEPS: usize = 50_000_000;

/// The Cayley map `cay(w) = I + 4/(4 + |w|²) (ŵ + ŵ²/2)`: an exact rotation, `exp(w)` to 2nd order.
#[inline]
fn cayley(w: &Vector3<f64>) -> Matrix3<f64> {
    let k = so3::hat(w);
    let a = 4.0 / (4.0 + w.norm_squared());
    Matrix3::identity() + (k + k * k * 0.5) * a
}

/// Inverse Cayley map of a rotation: `2 vee(R − Rᵀ) / (1 + tr R)`.
#[inline]
fn cayley_inv(r: &Matrix3<f64>) -> Vector3<f64> {
    let d = (1.0 + r.trace()).max(1e-9);
    Vector3::new(
        r[(2, 1)] - r[(1, 2)],
        r[(0, 2)] - r[(2, 0)],
        r[(1, 0)] - r[(0, 1)],
    ) * (2.0 / d)
}

/// The discrete rod: constants derived from the model and the current actuation and loads, the
/// state, and scratch buffers (nothing is allocated after construction).
#[derive(Debug, Clone)]
pub struct DynamicRod {
    elements_per_segment: usize,
    rest_len: Vec<f64>,
    voronoi_len: Vec<f64>,
    mass: Vec<f64>,
    inertia: Vec<Vector3<f64>>,
    shear: Vector3<f64>,
    bend: Vector3<f64>,
    sigma0: Vec<Vector3<f64>>,
    phi0: Vec<Vector3<f64>>,
    kappa0_tip: Vector3<f64>,
    kappa0_seg: Vec<Vector3<f64>>,
    gravity: Vector3<f64>,
    tip_force: Vector3<f64>,
    tip_moment: Vector3<f64>,
    spring: Option<(Vector3<f64>, f64)>,
    damping: f64,
    dt_max: f64,
    x: Vec<Vector3<f64>>,
    v: Vec<Vector3<f64>>,
    q: Vec<Matrix3<f64>>,
    w: Vec<Vector3<f64>>,
    time: f64,
    steps_since_orthonormalize: usize,
    f: Vec<Vector3<f64>>,
    tau: Vec<Vector3<f64>>,
}

impl DynamicRod {
    /// A straight rod at rest with the given actuation and loads.
    pub fn new(model: &RodModel, pressures: &[[f64; 4]], loads: &Loads) -> Self {
        let e = model.elements_per_segment;
        let ne = model.n_segments() * e;
        let sec = &model.section;
        let rest_len: Vec<f64> = model
            .lengths
            .iter()
            .flat_map(|l| std::iter::repeat_n(l / e as f64, e))
            .collect();
        let mut voronoi_len = vec![0.0; ne];
        voronoi_len[0] = rest_len[0] / 2.0;
        for k in 1..ne {
            voronoi_len[k] = (rest_len[k - 1] + rest_len[k]) / 2.0;
        }
        let mut rod = Self {
            elements_per_segment: e,
            inertia: rest_len
                .iter()
                .map(|l| sec.rotational_density_kg_m * *l)
                .collect(),
            mass: vec![0.0; ne + 1],
            rest_len,
            voronoi_len,
            shear: sec.shear_extension_stiffness_n,
            bend: sec.bending_torsion_stiffness_nm2,
            sigma0: vec![Vector3::zeros(); ne],
            phi0: vec![Vector3::zeros(); ne],
            kappa0_tip: Vector3::zeros(),
            kappa0_seg: vec![Vector3::zeros(); model.n_segments()],
            gravity: Vector3::zeros(),
            tip_force: Vector3::zeros(),
            tip_moment: Vector3::zeros(),
            spring: None,
            damping: 2.0 * model.damping_ratio * model.first_bending_frequency_rad_s(),
            dt_max: 0.0,
            x: vec![Vector3::zeros(); ne + 1],
            v: vec![Vector3::zeros(); ne + 1],
            q: vec![Matrix3::identity(); ne],
            w: vec![Vector3::zeros(); ne],
            time: 0.0,
            steps_since_orthonormalize: 0,
            f: vec![Vector3::zeros(); ne + 1],
            tau: vec![Vector3::zeros(); ne],
        };
        rod.set_actuation(model, pressures);
        rod.set_loads(model, loads);
        rod.reset_straight();
        rod
    }

    fn n_elements(&self) -> usize {
        self.rest_len.len()
    }

    /// Recomputes the rest strains from pressures `(n, 4)` (Pa, already validated).
    pub fn set_actuation(&mut self, model: &RodModel, pressures: &[[f64; 4]]) {
        let e = self.elements_per_segment;
        let ne = self.n_elements();
        let mut prev_kappa = Vector3::zeros();
        for (i, p) in pressures.iter().enumerate() {
            let (f_act, m_act) = model.actuation(p);
            let sigma = Vector3::new(0.0, 0.0, f_act / self.shear.z);
            let kappa = m_act.component_div(&self.bend);
            self.kappa0_seg[i] = kappa;
            for j in i * e..(i + 1) * e {
                self.sigma0[j] = sigma;
                let k0 = if j == 0 {
                    kappa
                } else if j == i * e {
                    let (la, lb) = (self.rest_len[j - 1], self.rest_len[j]);
                    (prev_kappa * la + kappa * lb) / (la + lb)
                } else {
                    kappa
                };
                let w = k0 * self.voronoi_len[j];
                let th = w.norm();
                self.phi0[j] = if th < 1e-8 {
                    w
                } else {
                    w * (2.0 * (th.min(3.0) / 2.0).tan() / th)
                };
            }
            prev_kappa = kappa;
        }
        self.kappa0_tip = prev_kappa;
        debug_assert_eq!(ne, pressures.len() * e);
    }

    /// Applies loads (already validated): masses, gravity, tip force/moment/spring, stable step.
    pub fn set_loads(&mut self, model: &RodModel, loads: &Loads) {
        let ne = self.n_elements();
        let rho_a = model.section.linear_density_kg_m;
        self.mass.iter_mut().for_each(|m| *m = 0.0);
        for j in 0..ne {
            let half = 0.5 * rho_a * self.rest_len[j];
            self.mass[j] += half;
            self.mass[j + 1] += half;
        }
        self.mass[ne] += loads.tip_mass_kg;
        self.gravity = loads.gravity_m_s2;
        self.tip_force = loads.tip_force_n;
        self.tip_moment = loads.tip_moment_nm;
        self.spring = loads
            .tip_spring
            .map(|s| (s.anchor_m, s.stiffness_n_m))
            .filter(|s| s.1 > 0.0);
        // Stable step: 2 / ω_max, ω_max² bounded by the sum of the highest axial, shear,
        // rotational and tip-spring frequencies².
        let l = self.rest_len.iter().cloned().fold(f64::INFINITY, f64::min);
        let s = &self.shear;
        let b = &self.bend;
        let ri = &model.section.rotational_density_kg_m;
        let w_ax2 = 4.0 * s.z / (rho_a * l * l);
        let w_sh2 = 4.0 * s.x.max(s.y) / (rho_a * l * l);
        let w_rot2 = [
            (4.0 * b.x / l + l * s.y) / (ri.x * l),
            (4.0 * b.y / l + l * s.x) / (ri.y * l),
            4.0 * b.z / (ri.z * l * l),
        ]
        .into_iter()
        .fold(0.0, f64::max);
        let w_spring2 = self.spring.map_or(0.0, |(_, k)| k / self.mass[ne]);
        let w_max = (w_ax2.max(w_sh2).max(w_rot2) + w_spring2).sqrt();
        self.dt_max = CFL_SAFETY * 2.0 / w_max;
    }

    /// Straight along +z at rest; time 0.
    pub fn reset_straight(&mut self) {
        let mut s = 0.0;
        self.x[0] = Vector3::zeros();
        for j in 0..self.n_elements() {
            s += self.rest_len[j];
            self.x[j + 1] = Vector3::new(0.0, 0.0, s);
        }
        self.v.iter_mut().for_each(|v| *v = Vector3::zeros());
        self.q.iter_mut().for_each(|q| *q = Matrix3::identity());
        self.w.iter_mut().for_each(|w| *w = Vector3::zeros());
        self.time = 0.0;
    }

    /// The shape of a static solution (of the same model) at rest; time 0.
    pub fn reset_to_static(&mut self, model: &RodModel, s: &StaticSolution) {
        let k = model.static_steps_per_element;
        for j in 0..=self.n_elements() {
            self.x[j] = s.centerline[j * k];
        }
        for j in 0..self.n_elements() {
            let r = if k % 2 == 0 {
                s.rotations[j * k + k / 2]
            } else {
                let (a, b) = (s.rotations[j * k], s.rotations[(j + 1) * k]);
                a * so3::exp(&(so3::log(&a.tr_mul(&b)) * 0.5))
            };
            self.q[j] = r.transpose();
        }
        self.v.iter_mut().for_each(|v| *v = Vector3::zeros());
        self.w.iter_mut().for_each(|w| *w = Vector3::zeros());
        self.time = 0.0;
    }

    /// Simulated time (s).
    pub fn time(&self) -> f64 {
        self.time
    }

    /// The substep bound (s).
    pub fn stable_time_step(&self) -> f64 {
        self.dt_max
    }

    /// Node positions (m), `N + 1`.
    pub fn positions(&self) -> &[Vector3<f64>] {
        &self.x
    }

    /// Node velocities (m/s), `N + 1`.
    pub fn velocities(&self) -> &[Vector3<f64>] {
        &self.v
    }

    /// Element frames `R_j` (body → base; columns are the directors).
    pub fn element_rotation(&self, j: usize) -> Option<Matrix3<f64>> {
        self.q.get(j).map(|q| q.transpose())
    }

    /// Shear strain and Cayley curvature coordinates of element/Voronoi `j`.
    #[inline]
    fn strains(&self, j: usize) -> (Vector3<f64>, Vector3<f64>, Vector3<f64>) {
        let a = self.q[j] * (self.x[j + 1] - self.x[j]) / self.rest_len[j];
        let sig = a - Vector3::z() - self.sigma0[j];
        let rel = if j == 0 {
            self.q[0].transpose()
        } else {
            self.q[j - 1] * self.q[j].transpose()
        };
        (a, sig, cayley_inv(&rel))
    }

    /// Forces on nodes and body torques on elements at the current state, into scratch.
    fn compute_forces(&mut self) {
        let ne = self.n_elements();
        for i in 0..=ne {
            self.f[i] = self.gravity * self.mass[i];
        }
        self.f[ne] += self.tip_force;
        if let Some((anchor, k)) = self.spring {
            self.f[ne] -= (self.x[ne] - anchor) * k;
        }
        self.tau.iter_mut().for_each(|t| *t = Vector3::zeros());
        self.tau[ne - 1] += self.q[ne - 1] * self.tip_moment;
        for j in 0..ne {
            let (a, sig, phi) = self.strains(j);
            let nb = self.shear.component_mul(&sig);
            let nl = self.q[j].tr_mul(&nb);
            self.f[j] += nl;
            self.f[j + 1] -= nl;
            self.tau[j] += a.cross(&nb) * self.rest_len[j];
            let mb = self.bend.component_mul(&(phi - self.phi0[j])) / self.voronoi_len[j];
            let c = phi.cross(&mb) * 0.5;
            let d = phi * (0.25 * phi.dot(&mb));
            self.tau[j] -= mb - c + d;
            if j > 0 {
                self.tau[j - 1] += mb + c + d;
            }
        }
    }

    /// One position-Verlet substep of length `h`.
    fn substep(&mut self, h: f64) {
        let ne = self.n_elements();
        let half = 0.5 * h;
        for i in 1..=ne {
            self.x[i] += self.v[i] * half;
        }
        for j in 0..ne {
            self.q[j] = cayley(&(-self.w[j] * half)) * self.q[j];
        }
        self.compute_forces();
        let decay = (-self.damping * h).exp();
        for i in 1..=ne {
            self.v[i] = (self.v[i] + self.f[i] * (h / self.mass[i])) * decay;
            self.x[i] += self.v[i] * half;
        }
        for j in 0..ne {
            let jw = self.inertia[j].component_mul(&self.w[j]);
            let dw = (self.tau[j] - self.w[j].cross(&jw)).component_div(&self.inertia[j]);
            self.w[j] = (self.w[j] + dw * h) * decay;
            self.q[j] = cayley(&(-self.w[j] * half)) * self.q[j];
        }
        self.steps_since_orthonormalize += 1;
        if self.steps_since_orthonormalize >= 64 {
            self.steps_since_orthonormalize = 0;
            for q in self.q.iter_mut() {
                *q = *q * (Matrix3::identity() * 3.0 - q.tr_mul(q)) * 0.5;
            }
        }
    }

    /// Advances by `dt` (s) in `ceil(dt / dt_max)` equal substeps.
    pub fn advance(&mut self, dt: f64) -> Result<()> {
        if !(dt.is_finite() && dt > 0.0) {
            return Err(Error::OutOfRange {
                argument: "dt",
                index: String::new(),
                value: dt,
                min: f64::MIN_POSITIVE,
                max: self.dt_max * MAX_SUBSTEPS as f64,
            });
        }
        let n = (dt / self.dt_max).ceil();
        if n > MAX_SUBSTEPS as f64 {
            return Err(Error::OutOfRange {
                argument: "dt",
                index: String::new(),
                value: dt,
                min: f64::MIN_POSITIVE,
                max: self.dt_max * MAX_SUBSTEPS as f64,
            });
        }
        let n = (n as usize).max(1);
        let h = dt / n as f64;
        for _ in 0..n {
            self.substep(h);
        }
        self.time += dt;
        let tip = self.x[self.n_elements()];
        if !(tip.iter().all(|v| v.is_finite()) && tip.norm() < 1e6) {
            return Err(Error::NonFinite {
                argument: "sim state (diverged)",
                index: "[tip]".into(),
                value: tip.norm(),
            });
        }
        Ok(())
    }

    /// Mechanical energy (J), see [`super::SoftArmSim::energy`].
    pub fn energy(&self, loads: &Loads) -> f64 {
        let ne = self.n_elements();
        let mut e = 0.0;
        for i in 1..=ne {
            e += 0.5 * self.mass[i] * self.v[i].norm_squared();
            e -= self.mass[i] * self.gravity.dot(&self.x[i]);
        }
        e -= loads.tip_force_n.dot(&self.x[ne]);
        if let Some((anchor, k)) = self.spring {
            e += 0.5 * k * (self.x[ne] - anchor).norm_squared();
        }
        for j in 0..ne {
            e += 0.5 * self.w[j].dot(&self.inertia[j].component_mul(&self.w[j]));
            let (_, sig, phi) = self.strains(j);
            e += 0.5 * self.rest_len[j] * sig.dot(&self.shear.component_mul(&sig));
            let d = phi - self.phi0[j];
            e += 0.5 * d.dot(&self.bend.component_mul(&d)) / self.voronoi_len[j];
        }
        e
    }

    /// Rest curvature (1/m) of the segment holding element `j` (the value inside the segment).
    fn segment_kappa0(&self, j: usize) -> Vector3<f64> {
        self.kappa0_seg[j / self.elements_per_segment]
    }

    /// Segment-end frames `(n + 1)` into `out` (length checked by the caller).
    pub fn frames_into(&self, model: &RodModel, loads: &Loads, out: &mut [Pose]) {
        let e = self.elements_per_segment;
        let ne = self.n_elements();
        out[0] = Pose::identity();
        for i in 1..model.n_segments() {
            // The curvature jumps at a segment boundary: extrapolate each neighbour by half an
            // element with its own side's curvature (continuous moment, own rest curvature),
            // then take the midpoint of the two (nearly equal) estimates.
            let k = i * e;
            let (a, b) = (self.q[k - 1].transpose(), self.q[k].transpose());
            let phi = cayley_inv(&(self.q[k - 1] * self.q[k].transpose()));
            let m_over_b = (phi - self.phi0[k]) / self.voronoi_len[k];
            let ka = m_over_b + self.segment_kappa0(k - 1);
            let kb = m_over_b + self.segment_kappa0(k);
            let ra = a * so3::exp(&(ka * (0.5 * self.rest_len[k - 1])));
            let rb = b * so3::exp(&(kb * (-0.5 * self.rest_len[k])));
            let r = ra * so3::exp(&(so3::log(&ra.tr_mul(&rb)) * 0.5));
            out[i] = so3::pose(r, self.x[k]);
        }
        let r_last = self.q[ne - 1].transpose();
        let m_body = self.q[ne - 1] * loads.tip_moment_nm;
        let kappa_tip = m_body.component_div(&self.bend) + self.kappa0_tip;
        let r_tip = r_last * so3::exp(&(kappa_tip * (0.5 * self.rest_len[ne - 1])));
        out[model.n_segments()] = so3::pose(r_tip, self.x[ne]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;

    /// Internal forces and torques are the exact negative gradient of the elastic energy.
    #[test]
    fn forces_are_energy_gradients() {
        let mut c = Config::with_segments(2, Default::default()).unwrap();
        c.sim.elements_per_segment = 3;
        let model = RodModel::from_config(&c).unwrap();
        let p = [[1.0e5, 0.0, 5.0e4, 2.0e4], [0.0, 2.0e5, 0.0, 1.0e5]];
        let mut loads = Loads::unloaded(Vector3::zeros());
        loads.tip_force_n = Vector3::new(0.0, 0.0, 0.0);
        let mut rod = DynamicRod::new(&model, &p, &loads);
        // A generic deformed state.
        for j in 0..rod.n_elements() {
            let t = j as f64;
            rod.q[j] =
                so3::exp(&Vector3::new(0.1 * t.sin(), 0.07 * t, -0.05 * t.cos())).transpose();
        }
        for i in 1..=rod.n_elements() {
            let t = i as f64;
            rod.x[i] += Vector3::new(0.01 * t, -0.004 * t * t, 0.002 * t.sin());
        }
        rod.compute_forces();
        let h = 1e-6;
        for i in 1..=rod.n_elements() {
            for a in 0..3 {
                let mut r = rod.clone();
                r.x[i][a] += h;
                let ep = r.energy(&loads);
                r.x[i][a] -= 2.0 * h;
                let em = r.energy(&loads);
                let g = -(ep - em) / (2.0 * h);
                assert!(
                    (g - rod.f[i][a]).abs() < 1e-4 * (1.0 + g.abs()),
                    "node {i} {a}: {g} vs {}",
                    rod.f[i][a]
                );
            }
        }
        for j in 0..rod.n_elements() {
            for a in 0..3 {
                let mut dw = Vector3::zeros();
                dw[a] = h;
                let mut r = rod.clone();
                r.q[j] = so3::exp(&(-dw)) * rod.q[j];
                let ep = r.energy(&loads);
                r.q[j] = so3::exp(&dw) * rod.q[j];
                let em = r.energy(&loads);
                let g = -(ep - em) / (2.0 * h);
                assert!(
                    (g - rod.tau[j][a]).abs() < 1e-4 * (1.0 + g.abs()),
                    "element {j} {a}: {g} vs {}",
                    rod.tau[j][a]
                );
            }
        }
    }
}
