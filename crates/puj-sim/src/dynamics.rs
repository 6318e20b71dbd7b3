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
//! rotations, the gyroscopic term `ω × Jω` as an exact precession of `(ωx, ωy)` for a symmetric
//! section (explicit otherwise), and mass-proportional damping applied
//! exactly as a decay `exp(−c h)` per substep, `c = 2 ζ ω1` (`ζ` = `sim.damping_ratio`, `ω1` the
//! first bending frequency of [`RodModel::first_bending_frequency_rad_s`]); every mode then
//! decays at the rate `ζ ω1`, the first mode with damping ratio exactly `ζ`. `ζ = 0` is
//! conservative (bounded energy error, no drift). The substep is `CFL_SAFETY · 2 / ω_max` with
//! `ω_max` a per-element estimate over the axial, shear, rotational (bending + shear, with the
//! rotational inertia) and tip-spring frequencies; it is within 3 % of the exact largest
//! eigenfrequency of the linearised rod over the paper arm's extreme states (tested), long runs
//! stay bounded up to a safety of 0.95 and diverge at 0.99, so 0.9 keeps `h·ω_max ≤ 1.86 < 2`.
//!
//! Segment-end frames are material frames of the current shape: element frames carried to the
//! node by the discrete curvature of the rod itself (never the rest curvature), see
//! [`DynamicRod::frames_into`].

use nalgebra::{Matrix3, Vector3};

use super::Loads;
use super::rod::RodModel;
use super::statics::StaticSolution;
use puj_core::error::{Error, Result};
use puj_core::so3::{self, Pose};

/// Fraction of the stability bound `2 / ω_max` used as the substep (module docs: measured
/// limit 0.95–0.99 with the estimate up to 2 % low; 0.9 leaves ≥ 7 % on the exact frequency).
const CFL_SAFETY: f64 = 0.9;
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
    gravity: Vector3<f64>,
    tip_force: Vector3<f64>,
    tip_moment: Vector3<f64>,
    spring: Option<(Vector3<f64>, f64)>,
    damping: f64,
    safety: f64,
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
            gravity: Vector3::zeros(),
            tip_force: Vector3::zeros(),
            tip_moment: Vector3::zeros(),
            spring: None,
            damping: 2.0 * model.damping_ratio * model.first_bending_frequency_rad_s(),
            safety: CFL_SAFETY,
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
        self.dt_max = self.safety * 2.0 / w_max;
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
            let jj = self.inertia[j];
            let mut w = self.w[j] + self.tau[j].component_div(&jj) * h;
            if jj.x == jj.y {
                // Symmetric section: the gyroscopic term `−ω × Jω` only precesses (ωx, ωy)
                // about the axis at Ω = (J3 − J1) ω3 / J1; rotate exactly (an explicit
                // update would amplify by √(1 + (hΩ)²) per substep).
                let (sn, cs) = ((jj.z - jj.x) / jj.x * w.z * h).sin_cos();
                w = Vector3::new(cs * w.x - sn * w.y, sn * w.x + cs * w.y, w.z);
            } else {
                let jw = jj.component_mul(&w);
                w -= w.cross(&jw).component_div(&jj) * h;
            }
            self.w[j] = w * decay;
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
        let n = (dt / self.dt_max).ceil();
        // `!(… > 0)` also catches NaN; the cap keeps one call from running unbounded.
        if !(dt.is_finite() && dt > 0.0 && n <= MAX_SUBSTEPS as f64) {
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

    /// Discrete curvature (1/m, body frame) at the interior Voronoi point `j` (`1 ≤ j < N`):
    /// `log(R_{j−1}ᵀ R_j) / D̂_j`, the rod's actual shape (exact on a discrete arc).
    #[inline]
    fn discrete_curvature(&self, j: usize) -> Vector3<f64> {
        so3::log(&(self.q[j - 1] * self.q[j].transpose())) / self.voronoi_len[j]
    }

    /// Mean curvature (body frame) over the half element of element `j` next to node `j + 1`
    /// (`forward`) or node `j` (backward), extrapolated linearly from the two nearest interior
    /// Voronoi points on the same side and in the same segment (constant if only one exists,
    /// zero if none). Depends on the current shape only, never on rest strains.
    fn half_element_curvature(&self, j: usize, forward: bool) -> Vector3<f64> {
        let e = self.elements_per_segment;
        let first = (j / e) * e; // first element of the segment
        let last = first + e - 1;
        let l = self.rest_len[j];
        // Voronoi points strictly inside the segment: first + 1 ..= last.
        let (near, far) = if forward {
            (j, j.checked_sub(1))
        } else {
            (j + 1, Some(j + 2))
        };
        let inside = |v: usize| v > first && v <= last;
        if !inside(near) {
            return Vector3::zeros();
        }
        let k_near = self.discrete_curvature(near);
        match far.filter(|&v| inside(v)) {
            None => k_near,
            Some(f) => {
                // κ linear in s through the two Voronoi points (spacing = the element between
                // them); averaged over the half element = κ at its midpoint, 3l/4 from `near`.
                let spacing = self.rest_len[if forward { f } else { near }];
                let k_far = self.discrete_curvature(f);
                k_near + (k_near - k_far) * (0.75 * l / spacing)
            }
        }
    }

    /// Segment-end frames `(n + 1)` into `out` (length checked by the caller): material frames
    /// of the current shape (positions and orientations only, so they are continuous in time
    /// and unaffected by a change of pressures or loads until the rod moves).
    ///
    /// Node frames at a segment boundary (and the tip) are not stored: each neighbouring
    /// element's frame is carried by half an element with the discrete curvature of its own
    /// side (`half_element_curvature`; the curvature jumps at a boundary, so neither side may
    /// look across it), and the two (nearly equal) estimates are averaged on SO(3).
    pub fn frames_into(&self, n_segments: usize, out: &mut [Pose]) {
        let e = self.elements_per_segment;
        let ne = self.n_elements();
        out[0] = Pose::identity();
        for i in 1..n_segments {
            let k = i * e;
            let (a, b) = (self.q[k - 1].transpose(), self.q[k].transpose());
            let ka = self.half_element_curvature(k - 1, true);
            let kb = self.half_element_curvature(k, false);
            let ra = a * so3::exp(&(ka * (0.5 * self.rest_len[k - 1])));
            let rb = b * so3::exp(&(kb * (-0.5 * self.rest_len[k])));
            let r = ra * so3::exp(&(so3::log(&ra.tr_mul(&rb)) * 0.5));
            out[i] = so3::pose(r, self.x[k]);
        }
        let kt = self.half_element_curvature(ne - 1, true);
        let r_tip = self.q[ne - 1].transpose() * so3::exp(&(kt * (0.5 * self.rest_len[ne - 1])));
        out[n_segments] = so3::pose(r_tip, self.x[ne]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use puj_core::config::Config;

    /// The largest eigenfrequency (rad/s) of the rod linearised at its current state: the dense
    /// mass-scaled stiffness `M^{-1/2} K M^{-1/2}` from central differences of the forces
    /// (node translations and body-frame element rotations), symmetrised.
    pub(super) fn exact_max_frequency(rod: &DynamicRod) -> f64 {
        let ne = rod.n_elements();
        let n = 6 * ne;
        let scale = |d: usize| -> f64 {
            if d < 3 * ne {
                rod.mass[d / 3 + 1].sqrt()
            } else {
                let j = (d - 3 * ne) / 3;
                rod.inertia[j][(d - 3 * ne) % 3].sqrt()
            }
        };
        let perturbed = |d: usize, eps: f64| -> Vec<f64> {
            let mut r = rod.clone();
            let h = eps / scale(d);
            if d < 3 * ne {
                r.x[d / 3 + 1][d % 3] += h;
            } else {
                let j = (d - 3 * ne) / 3;
                let mut w = Vector3::zeros();
                w[(d - 3 * ne) % 3] = h;
                r.q[j] = so3::exp(&(-w)) * r.q[j];
            }
            r.compute_forces();
            (0..n)
                .map(|c| {
                    let g = if c < 3 * ne {
                        r.f[c / 3 + 1][c % 3]
                    } else {
                        let j = (c - 3 * ne) / 3;
                        r.tau[j][(c - 3 * ne) % 3]
                    };
                    g / scale(c)
                })
                .collect()
        };
        let mut k = nalgebra::DMatrix::<f64>::zeros(n, n);
        let eps = 1e-7;
        for d in 0..n {
            let (p, m) = (perturbed(d, eps), perturbed(d, -eps));
            for c in 0..n {
                k[(c, d)] = -(p[c] - m[c]) / (2.0 * eps);
            }
        }
        let k = (&k + k.transpose()) * 0.5;
        let ev = k.symmetric_eigenvalues();
        ev.iter().cloned().fold(0.0, f64::max).sqrt()
    }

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

    /// The substep bound's frequency estimate is within 3 % of the exact largest
    /// eigenfrequency of the linearised rod (dense eigenvalues) over the paper arm's extreme
    /// states (straight, all chambers at max: 50 % rest stretch, a full single-pair bend with a
    /// tip mass, all at the minimum). This is what the margin of `CFL_SAFETY` is measured against.
    #[test]
    fn stable_step_estimate_matches_exact_highest_frequency() {
        let c = Config::with_segments(4, Default::default()).unwrap();
        let model = RodModel::from_config(&c).unwrap();
        let mut loads = Loads::unloaded(Vector3::new(0.0, 0.0, 9.81));
        for (p, tm) in [
            ([0.0; 4], 0.0),
            ([2.5e5; 4], 0.0),
            ([2.5e5, 0.0, 2.5e5, 0.0], 0.5),
            ([-1e5; 4], 0.5),
        ] {
            loads.tip_mass_kg = tm;
            let pr = vec![p; 4];
            let mut sim = super::super::SoftArmSim::from_config(&c).unwrap();
            let s = sim.solve_static(&pr, &loads).unwrap();
            let mut rod = DynamicRod::new(&model, &pr, &loads);
            rod.reset_to_static(&model, &s);
            let exact = exact_max_frequency(&rod);
            let est = CFL_SAFETY * 2.0 / rod.dt_max;
            let ratio = exact / est;
            assert!(
                (0.97..1.03).contains(&ratio),
                "{p:?}: exact {exact} vs estimate {est}"
            );
            // The substep keeps h·ω_max below 2 with ≥ 5 % to spare.
            assert!(
                rod.dt_max * exact < 1.9,
                "{p:?}: h ω = {}",
                rod.dt_max * exact
            );
        }
    }
}

/// Long-run stability at the automatic substep (`docs/math.md`, "The simulator"; `sim.damping_ratio` 0 and
/// 0.05): the paper arm under gravity with a 0.5 kg tip mass, released from a perturbed static
/// bend, then driven through pressure ramps (a control loop's 1 kBd updates, 0.25 s ramps
/// between bend sets incl. single chambers at max and the minimum, 0.5 s holds). Returns the
/// worst element stretch, element angular speed and whether every state stayed finite.
#[cfg(test)]
pub(super) fn long_run(
    zeta: f64,
    drive: bool,
    safety: f64,
    substeps: usize,
) -> (bool, f64, f64, f64) {
    use puj_core::config::Config;
    let mut c = Config::with_segments(4, Default::default()).unwrap();
    c.sim.damping_ratio = zeta;
    let model = RodModel::from_config(&c).unwrap();
    let mut loads = Loads::unloaded(Vector3::new(0.0, 0.0, 9.81));
    loads.tip_mass_kg = 0.5;
    let sets: [[[f64; 4]; 4]; 4] = [
        [
            [2.5e5, 0.0, 2.5e5, 0.0],
            [0.0, 2.0e5, 0.0, 2.0e5],
            [1.0e5, 0.0, 0.0, 0.5e5],
            [0.0; 4],
        ],
        [
            [0.0, 2.5e5, 0.0, 0.0],
            [2.5e5; 4],
            [-1.0e5; 4],
            [2.0e5, 0.0, 0.0, 2.5e5],
        ],
        [
            [-1.0e5, 0.0, 0.0, 1.0e5],
            [0.0; 4],
            [0.0, 0.0, 2.5e5, 2.5e5],
            [2.5e5, 0.0, 2.5e5, 0.0],
        ],
        [
            [0.0; 4],
            [1.0e5, 1.0e5, 0.0, 0.0],
            [0.0, 2.5e5, 0.0, 2.5e5],
            [-1.0e5, 2.5e5, 0.0, 0.0],
        ],
    ];
    let mut sim = super::SoftArmSim::from_config(&c).unwrap();
    let s = sim.solve_static(&sets[0], &loads).unwrap();
    assert!(s.converged);
    let mut rod = DynamicRod::new(&model, &sets[0], &loads);
    rod.reset_to_static(&model, &s);
    rod.safety = safety;
    rod.set_loads(&model, &loads);
    for i in 1..rod.x.len() {
        let t = i as f64;
        rod.v[i] = Vector3::new(
            0.05 * t.sin(),
            0.03 * (2.0 * t).cos(),
            0.02 * (1.3 * t).cos(),
        );
    }
    let h = rod.dt_max;
    let tick = 1e-3;
    let per_tick = (tick / h).floor().max(1.0) as usize;
    let (mut stretch, mut spin, mut e_max) = (0.0f64, 0.0f64, 0.0f64);
    let e0 = rod.energy(&loads);
    let mut done = 0;
    let mut pr = sets[0];
    while done < substeps {
        // 0.75 s per set: 0.25 s ramp from the previous set, 0.5 s hold.
        let t = rod.time;
        let k = (t / 0.75) as usize;
        let (a, b) = (sets[k % 4], sets[(k + 1) % 4]);
        let f = if drive {
            ((t - 0.75 * k as f64) / 0.25).min(1.0)
        } else {
            0.0
        };
        let (a, b) = if drive { (a, b) } else { (sets[0], sets[0]) };
        for i in 0..4 {
            for j in 0..4 {
                pr[i][j] = a[i][j] + (b[i][j] - a[i][j]) * f;
            }
        }
        rod.set_actuation(&model, &pr);
        for _ in 0..per_tick {
            rod.substep(h);
        }
        rod.time += h * per_tick as f64;
        done += per_tick;
        for j in 0..rod.n_elements() {
            stretch = stretch.max((rod.x[j + 1] - rod.x[j]).norm() / rod.rest_len[j]);
            spin = spin.max(rod.w[j].norm());
        }
        let e = rod.energy(&loads);
        e_max = e_max.max(if drive {
            e.abs()
        } else {
            (e - e0).abs() / e0.abs()
        });
        if !(e.is_finite() && stretch < 3.0) {
            return (false, stretch, spin, e_max);
        }
    }
    (true, stretch, spin, e_max)
}

#[cfg(test)]
mod long_runs {
    fn check(zeta: f64, substeps: usize) {
        let (ok, stretch, spin, e) = super::long_run(zeta, zeta > 0.0, super::CFL_SAFETY, substeps);
        assert!(
            ok,
            "zeta {zeta}: diverged (stretch {stretch}, spin {spin}, energy {e})"
        );
        assert!(
            stretch < 1.6 && spin < 100.0,
            "zeta {zeta}: stretch {stretch}, spin {spin}"
        );
        if zeta == 0.0 {
            // Undriven, undamped: the relative energy error stays bounded (no drift).
            assert!(e < 1e-4, "relative energy error {e:e}");
        }
    }

    #[test]
    fn long_run_is_stable_short() {
        check(0.0, 30_000);
        check(0.05, 30_000);
    }

    /// 10⁶ substeps each (seconds in release): `cargo test --release -- --ignored long_run`.
    #[test]
    #[ignore]
    fn long_run_is_stable_million_substeps() {
        check(0.0, 1_000_000);
        check(0.05, 1_000_000);
    }
}
