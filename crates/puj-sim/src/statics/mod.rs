//! Static equilibrium of the Cosserat rod by shooting.
//!
//! State along the reference arc length `s` (base frame): position `p`, material frame `R`
//! (columns = directors), internal force `n` and internal moment `m` (the load the distal part
//! exerts on the proximal part). With body strains `v = e3 + K_se⁻¹(Rᵀn + F_act e3)` and
//! `u = K_bt⁻¹(Rᵀm + m_act)`:
//!
//! ```text
//! p' = R v,   R' = R û,   n' = −ρ A g,   m' = −p' × n
//! ```
//!
//! with `p(0) = 0`, `R(0) = I` and, at the tip, `n(L) = F_tip + m_tip g − k (p(L) − anchor)`,
//! `m(L) = M_tip`. The unknowns `(n(0), m(0))` are found by Newton's method on the tip residual
//! (finite-difference Jacobian, backtracking line search, step cap), integrating with the
//! fixed-step Munthe-Kaas RK4 Lie-group method on SE(3) × ℝ⁶ whose steps fall on the segment
//! boundaries: the frame advances as `(R, p) ← (R, p)·exp(Θ)` with the SE(3) exponential, so
//! `R` stays a rotation without re-orthonormalisation and a constant-strain stretch (an
//! actuated, unloaded segment: an exact arc; an end-moment helix) is integrated exactly, to
//! round-off, at any step count, while varying strain is integrated to 4th order. A failed
//! solve from the warm/cold guess falls back to continuation in the loads and actuation from
//! the straight unloaded rod. Every loop is bounded.

use nalgebra::{Matrix3, Matrix6, Vector3, Vector6};

use super::rod::RodModel;
use super::{Loads, TipSpring};
use puj_core::so3::{self, Pose};

mod ode;
use ode::{SegCoeffs, Store, Y, deriv, integrate};

/// Tip loads of one (possibly continuation-scaled) problem.
#[derive(Debug, Clone, Copy)]
struct TipLoads {
    force: Vector3<f64>,
    moment: Vector3<f64>,
    spring: Option<TipSpring>,
}

/// Scales: unknowns and residuals are `(n L / S, m / S)` with `S = EI / L`.
#[derive(Debug, Clone, Copy)]
struct Scales {
    force: f64,
    moment: f64,
}

impl Scales {
    fn unscale(&self, x: &Vector6<f64>) -> (Vector3<f64>, Vector3<f64>) {
        (
            Vector3::new(x[0], x[1], x[2]) * self.force,
            Vector3::new(x[3], x[4], x[5]) * self.moment,
        )
    }
    fn scale(&self, n: &Vector3<f64>, m: &Vector3<f64>) -> Vector6<f64> {
        let (a, b) = (n / self.force, m / self.moment);
        Vector6::new(a.x, a.y, a.z, b.x, b.y, b.z)
    }
}

fn residual(
    segs: &[SegCoeffs],
    tip: &TipLoads,
    sc: &Scales,
    x: &Vector6<f64>,
) -> Option<Vector6<f64>> {
    let (n0, m0) = sc.unscale(x);
    let y = integrate(segs, n0, m0, None);
    let mut f = tip.force;
    if let Some(s) = tip.spring {
        f -= (y.p - s.anchor_m) * s.stiffness_n_m;
    }
    let r = sc.scale(&(y.n - f), &(y.m - tip.moment));
    r.iter().all(|v| v.is_finite()).then_some(r)
}

/// Newton with a finite-difference Jacobian, a step cap and backtracking, accelerated by
/// Broyden updates: after an accepted step the Jacobian gets the rank-one secant update and is
/// reused while each quasi-Newton step at least halves the residual (one shot per iteration
/// instead of seven); otherwise it is recomputed by finite differences. `jac` carries the
/// Jacobian in and out (the warm start of the next solve). Returns `(converged, |r|∞)`; `x`
/// holds the best iterate.
#[allow(clippy::too_many_arguments)]
fn newton(
    segs: &[SegCoeffs],
    tip: &TipLoads,
    sc: &Scales,
    x: &mut Vector6<f64>,
    jac: &mut Option<Matrix6<f64>>,
    max_iter: usize,
    tol: f64,
    iterations: &mut usize,
) -> (bool, f64) {
    const MAX_STEP: f64 = 1.0;
    let Some(mut r) = residual(segs, tip, sc, x) else {
        return (false, f64::INFINITY);
    };
    let mut norm = r.amax();
    for _ in 0..max_iter {
        if norm <= tol {
            return (true, norm);
        }
        *iterations += 1;
        let (j, fresh) = match *jac {
            Some(j) => (j, false),
            None => {
                let mut j = Matrix6::zeros();
                for i in 0..6 {
                    let h = 1e-7 * x[i].abs().max(1.0);
                    let mut xp = *x;
                    xp[i] += h;
                    let Some(rp) = residual(segs, tip, sc, &xp) else {
                        return (false, norm);
                    };
                    j.set_column(i, &((rp - r) / h));
                }
                (j, true)
            }
        };
        let dx = match j.lu().solve(&(-r)) {
            Some(d) if d.iter().all(|v| v.is_finite()) => d,
            _ if !fresh => {
                *jac = None;
                continue;
            }
            _ => {
                // Singular Jacobian: a damped least-squares step.
                let jt = j.transpose();
                let a = jt * j + Matrix6::identity() * 1e-8 * (jt * j).trace().max(1e-30);
                match a.cholesky() {
                    Some(ch) => ch.solve(&(-(jt * r))),
                    None => return (false, norm),
                }
            }
        };
        let cap = dx.amax();
        let mut alpha = if cap > MAX_STEP { MAX_STEP / cap } else { 1.0 };
        let mut accepted = None;
        // A reused (quasi-Newton) Jacobian gets one try, which must halve the residual.
        for _ in 0..if fresh { 12 } else { 1 } {
            let xt = *x + dx * alpha;
            if let Some(rt) = residual(segs, tip, sc, &xt) {
                let nt = rt.amax();
                let enough = if fresh {
                    nt < (1.0 - 1e-4 * alpha) * norm
                } else {
                    nt < 0.5 * norm
                };
                if enough || nt <= tol {
                    accepted = Some((xt, rt, nt));
                    break;
                }
            }
            alpha *= 0.5;
        }
        match accepted {
            Some((xt, rt, nt)) => {
                let s = xt - *x;
                let ss = s.norm_squared();
                *jac = if ss > 0.0 {
                    Some(j + (rt - r - j * s) * (s.transpose() / ss))
                } else {
                    Some(j)
                };
                *x = xt;
                r = rt;
                norm = nt;
            }
            None if fresh => {
                *jac = Some(j);
                return (norm <= tol, norm);
            }
            None => *jac = None,
        }
    }
    (norm <= tol, norm)
}

/// The result of a static solve, "as a mocap system sees it" plus diagnostics.
#[derive(Debug, Clone, PartialEq)]
pub struct StaticSolution {
    /// `T_0^0 … T_0^n`: the base (identity) and the frame at the tip of every segment.
    pub frames: Vec<Pose>,
    /// Centreline points (m, base frame) at every integration step, `m = n·E·k + 1`.
    pub centerline: Vec<Vector3<f64>>,
    /// Material frame at every centreline point.
    pub rotations: Vec<Matrix3<f64>>,
    /// Reference arc length of every centreline point (m).
    pub arc_length: Vec<f64>,
    /// Whether the scaled tip residual met `sim.static_tolerance`.
    pub converged: bool,
    /// Final scaled tip residual (∞-norm; forces in `EI/L²`, moments in `EI/L`).
    pub residual: f64,
    /// Newton iterations used (all stages).
    pub iterations: usize,
    /// Internal force and moment at the base (N, N·m, base frame): the load on the mount.
    pub base_force_n: Vector3<f64>,
    pub base_moment_nm: Vector3<f64>,
    /// The pressures (Pa, `(n, 4)`) and loads this state was solved for.
    pub pressures: Vec<[f64; 4]>,
    pub loads: Loads,
}

impl StaticSolution {
    /// An empty solution sized for `model` (the straight rod at rest, not yet solved).
    pub fn new(model: &RodModel) -> Self {
        let steps_per_segment = model.elements_per_segment * model.static_steps_per_element;
        let m = model.n_segments() * steps_per_segment + 1;
        let mut arc_length = Vec::with_capacity(m);
        let mut centerline = Vec::with_capacity(m);
        let mut frames = vec![Pose::identity()];
        arc_length.push(0.0);
        centerline.push(Vector3::zeros());
        let mut s0 = 0.0;
        for l in &model.lengths {
            for k in 1..=steps_per_segment {
                let s = s0 + l * k as f64 / steps_per_segment as f64;
                arc_length.push(s);
                centerline.push(Vector3::new(0.0, 0.0, s));
            }
            s0 += l;
            frames.push(so3::pose(Matrix3::identity(), Vector3::new(0.0, 0.0, s0)));
        }
        Self {
            frames,
            centerline,
            rotations: vec![Matrix3::identity(); m],
            arc_length,
            converged: true,
            residual: 0.0,
            iterations: 0,
            base_force_n: Vector3::zeros(),
            base_moment_nm: Vector3::zeros(),
            pressures: vec![[0.0; 4]; model.n_segments()],
            loads: Loads::unloaded(model.gravity_m_s2),
        }
    }
}

/// Scratch of the static solver: ODE coefficients and the warm start.
#[derive(Debug, Clone)]
pub(crate) struct StaticWorkspace {
    segs: Vec<SegCoeffs>,
    warm: Option<Vector6<f64>>,
    /// The (Broyden-updated) Jacobian of the last converged solve, reused by a warm start.
    jac: Option<Matrix6<f64>>,
}

impl StaticWorkspace {
    pub fn new(model: &RodModel) -> Self {
        Self {
            segs: vec![SegCoeffs::default(); model.n_segments()],
            warm: None,
            jac: None,
        }
    }

    /// Forgets the warm start (the next solve is cold).
    pub fn clear_warm_start(&mut self) {
        self.warm = None;
        self.jac = None;
    }
}

fn build(
    model: &RodModel,
    pressures: &[[f64; 4]],
    loads: &Loads,
    lambda: f64,
    segs: &mut [SegCoeffs],
) -> TipLoads {
    let sec = &model.section;
    let steps = model.elements_per_segment * model.static_steps_per_element;
    for ((c, l), p) in segs.iter_mut().zip(&model.lengths).zip(pressures) {
        let (f_act, m_act) = model.actuation(p);
        *c = SegCoeffs {
            length: *l,
            steps,
            inv_se: sec.shear_extension_stiffness_n.map(|k| 1.0 / k),
            inv_bt: sec.bending_torsion_stiffness_nm2.map(|k| 1.0 / k),
            f_act: f_act * lambda,
            m_act: m_act * lambda,
            dist_force: loads.gravity_m_s2 * (sec.linear_density_kg_m * lambda),
        };
    }
    TipLoads {
        force: (loads.tip_force_n + loads.gravity_m_s2 * loads.tip_mass_kg) * lambda,
        moment: loads.tip_moment_nm * lambda,
        spring: loads.tip_spring.map(|s| TipSpring {
            anchor_m: s.anchor_m,
            stiffness_n_m: s.stiffness_n_m * lambda,
        }),
    }
}

/// A cold guess: the base wrench that balances the loads on the unloaded, actuated shape.
fn cold_guess(segs: &mut [SegCoeffs], tip: &TipLoads, sc: &Scales) -> Vector6<f64> {
    let mut n0 = tip.force;
    let mut m0 = tip.moment;
    let mut y = Y {
        p: Vector3::zeros(),
        r: Matrix3::identity(),
        n: Vector3::zeros(),
        m: Vector3::zeros(),
    };
    for c in segs.iter() {
        // Unloaded (n = m = 0): constant strain, every step is an exact SE(3) exponential.
        let unloaded = SegCoeffs {
            dist_force: Vector3::zeros(),
            ..*c
        };
        let h = c.length / c.steps as f64;
        let step = deriv(&y, &unloaded).scale(h);
        for _ in 0..c.steps {
            let p_a = y.p;
            y = y.exp_right(&step);
            let f = c.dist_force * h;
            n0 += f;
            m0 += ((p_a + y.p) * 0.5).cross(&f);
        }
    }
    let mut f_tip = tip.force;
    if let Some(s) = tip.spring {
        f_tip -= (y.p - s.anchor_m) * s.stiffness_n_m;
        n0 += f_tip - tip.force;
    }
    m0 += y.p.cross(&f_tip);
    let x = sc.scale(&n0, &m0);
    if x.iter().all(|v| v.is_finite()) {
        x
    } else {
        Vector6::zeros()
    }
}

/// Solves the static problem (inputs already validated) into `out`.
pub(crate) fn solve(
    model: &RodModel,
    ws: &mut StaticWorkspace,
    pressures: &[[f64; 4]],
    loads: &Loads,
    out: &mut StaticSolution,
) {
    let l = model.total_length();
    let s = model.section.bending_stiffness_nm2() / l;
    let sc = Scales {
        force: s / l,
        moment: s,
    };
    let tol = model.static_tolerance;
    let max_iter = model.static_max_iterations;
    let mut iterations = 0;
    let tip = build(model, pressures, loads, 1.0, &mut ws.segs);
    let mut x = match ws.warm {
        Some(w) => w,
        None => cold_guess(&mut ws.segs, &tip, &sc),
    };
    // A warm start also reuses the last Jacobian (quasi-Newton steps, refreshed when they stall).
    let mut jac = if ws.warm.is_some() { ws.jac } else { None };
    let (mut ok, mut norm) = newton(
        &ws.segs,
        &tip,
        &sc,
        &mut x,
        &mut jac,
        max_iter,
        tol,
        &mut iterations,
    );
    if !ok && ws.warm.is_some() {
        // The warm start may be far off (loads changed a lot): retry cold.
        let mut xc = cold_guess(&mut ws.segs, &tip, &sc);
        let mut jc = None;
        let (okc, nc) = newton(
            &ws.segs,
            &tip,
            &sc,
            &mut xc,
            &mut jc,
            max_iter,
            tol,
            &mut iterations,
        );
        if okc || nc < norm {
            (ok, norm, x, jac) = (okc, nc, xc, jc);
        }
    }
    if !ok {
        // Continuation from the straight, unloaded rod (an exact solution at λ = 0).
        let mut lambda: f64 = 0.0;
        let mut dl: f64 = 0.25;
        let mut xl = Vector6::zeros();
        let mut jl = None;
        let mut stages = 0;
        while lambda < 1.0 && dl >= 1.0 / 1024.0 && stages < 200 {
            stages += 1;
            let lt = (lambda + dl).min(1.0);
            let tip_t = build(model, pressures, loads, lt, &mut ws.segs);
            let mut xt = xl;
            let mut jt = jl;
            let (okt, _) = newton(
                &ws.segs,
                &tip_t,
                &sc,
                &mut xt,
                &mut jt,
                max_iter,
                tol,
                &mut iterations,
            );
            if okt {
                lambda = lt;
                xl = xt;
                jl = jt;
                dl = (dl * 1.5).min(0.5);
            } else {
                dl *= 0.5;
            }
        }
        let tip1 = build(model, pressures, loads, 1.0, &mut ws.segs);
        if lambda >= 1.0 {
            let (okc, nc) = newton(
                &ws.segs,
                &tip1,
                &sc,
                &mut xl,
                &mut jl,
                max_iter,
                tol,
                &mut iterations,
            );
            if okc || nc < norm {
                (ok, norm, x, jac) = (okc, nc, xl, jl);
            }
        }
    }
    // Final shot from the accepted unknowns, storing the trajectory.
    let (n0, m0) = sc.unscale(&x);
    let end = integrate(
        &ws.segs,
        n0,
        m0,
        Some(Store {
            positions: &mut out.centerline,
            rotations: &mut out.rotations,
        }),
    );
    let finite = end.p.iter().chain(end.r.iter()).all(|v| v.is_finite());
    let k = model.elements_per_segment * model.static_steps_per_element;
    out.frames[0] = Pose::identity();
    for i in 1..=model.n_segments() {
        out.frames[i] = so3::pose(out.rotations[i * k], out.centerline[i * k]);
    }
    out.converged = ok && finite;
    out.residual = if finite { norm } else { f64::INFINITY };
    out.iterations = iterations;
    out.base_force_n = n0;
    out.base_moment_nm = m0;
    out.pressures.clear();
    out.pressures.extend_from_slice(pressures);
    out.loads = *loads;
    (ws.warm, ws.jac) = if out.converged {
        (Some(x), jac)
    } else {
        (None, None)
    };
}
