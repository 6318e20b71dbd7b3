//! Stage 4 of a tick: `Δq = J†(u dt)` by a weighted, damped least squares (the orientation rows
//! scaled by `controller.orientation_weight`, m/rad), with the pressure-polytope faces inside the
//! solve (`limits.rs`: a segment the step would carry across a face is put onto it and the task
//! re-solved on the rest), in the actuation's effort metric (`effort_scale`: PUJ's idle
//! `d1 − d2` projected out, columns weighed by the pressure they take), and, when
//! `controller.effort_relaxation` > 0, the actuation the task leaves free relaxed toward zero
//! in the exact null space of the task rows (`docs/math.md`, Controller step 4).

use nalgebra::{Matrix3, Matrix6xX, Vector3, Vector6};

use super::limits::{self, Face, MAX_COLUMNS};
use super::model::ControlKinematics;
use super::task::TaskError;
use super::{ControllerState, Scratch, TaskSpaceController};
use crate::actuation::{Actuation, Coupling};
use crate::error::{Result, check_finite};

/// `y = (R Rᵀ)⁻¹ w` of one segment's rate columns `R` (3 × len), none where
/// `|det R Rᵀ| ≤ 10⁻¹²`: what [`TaskSpaceController::relax_step`] solves. By the symmetric
/// adjugate (whose first row also gives the determinant) and one division.
#[inline]
fn rate_gram_solve(
    rates: &[Vector3<f64>; MAX_COLUMNS],
    len: usize,
    w: Vector3<f64>,
) -> Option<Vector3<f64>> {
    // The six distinct entries of R Rᵀ.
    let [mut a, mut b, mut c, mut d, mut e, mut f] = [0.0; 6];
    for r in &rates[..len] {
        (a, b, c) = (a + r[0] * r[0], b + r[0] * r[1], c + r[0] * r[2]);
        (d, e, f) = (d + r[1] * r[1], e + r[1] * r[2], f + r[2] * r[2]);
    }
    let (ca, cb, cc) = (d * f - e * e, c * e - b * f, b * e - c * d);
    let det = a * ca + b * cb + c * cc;
    // NaN fails the test too.
    if det.abs() > 1e-12 {
        let (cd, ce, cf) = (a * f - c * c, b * c - a * e, a * d - b * b);
        let adj = Matrix3::new(ca, cb, cc, cb, cd, ce, cc, ce, cf);
        Some(adj * w * (1.0 / det))
    } else {
        None
    }
}

impl TaskSpaceController {
    /// Writes `Δq` into `scratch.dq` for the task command `u` (base frame, m/s and rad/s) of the
    /// error `err`, at the estimate in `scratch`; returns the damping λ of the last solve.
    #[inline]
    pub(super) fn solve<M: ControlKinematics>(
        &self,
        model: &M,
        state: &ControllerState,
        scratch: &mut Scratch,
        err: &TaskError,
        u: &Vector6<f64>,
        dt: f64,
    ) -> Result<f64> {
        let c = &self.config;
        let (orientation, active) = (err.orientation, err.active);
        let w = self.orientation_scale;
        let mut uw = u * dt;
        // Each segment's rate columns at the predicted configuration, once per tick: the
        // effort scale, the relaxation, the faces and the command all use them.
        // The same for the coupling of each segment's bending pressures at its present torque.
        model.rate_columns(&scratch.predicted, &mut scratch.trig, &mut scratch.rates);
        for (c, t) in scratch.coupling.iter_mut().zip(&state.torques) {
            *c = self.coupling(*t);
        }
        self.effort_scale(model, &scratch.coupling, &scratch.rates, &mut scratch.scale);
        // Inactive rows are ignored by the solve, so only active orientation rows are scaled.
        weigh(
            model,
            &scratch.scale,
            &scratch.data.jacobian,
            orientation,
            w,
            &mut scratch.weighted,
        );
        if orientation {
            for r in 3..6 {
                uw[r] *= w;
            }
        }
        // Effort relaxation: r scales every segment's actuation by
        // exp(−effort_relaxation dt); its part in the exact null space of the task rows is
        // added to the step, so the task sees none of it whatever the damping.
        let relaxing = c.effort_relaxation > 0.0;
        if relaxing {
            let a = -(-c.effort_relaxation * dt).exp_m1();
            for i in 0..self.n {
                let r =
                    self.relax_step(model, i, a, state, &scratch.coupling[i], &scratch.rates[i]);
                let (start, len) = model.segment_columns(i);
                scratch.relax[start..start + len].copy_from_slice(&r[..len]);
            }
            check_finite("effort relaxation", &scratch.relax)?;
            for (r, s) in scratch.relax.iter_mut().zip(&scratch.scale) {
                *r /= s;
            }
        }
        for l in &mut scratch.limits {
            l.clear();
        }
        let mut lambda = self
            .dls
            .solve(&scratch.weighted, &active, &uw, &mut scratch.dq)?;
        if relaxing {
            add_relaxation(scratch, &active);
        }
        unscale(&scratch.scale, &mut scratch.dq);
        check_finite("Δq", &scratch.dq)?;

        // ---- pressure limits inside the solve (limits.rs) -------------------------------
        // A segment the step would carry across a face of its admissible polytope is sent
        // exactly onto the face, and the solve is repeated over the directions tangent to it,
        // so the other joints take over; each pass adds at least one face, at most two per
        // segment.
        // Each pass leaves every segment's `τ + K Δq` of the final `Δq` in `scratch.wanted`,
        // for the command.
        let bounds = self.actuation.limits();
        for pass in 0..=2 * self.n {
            for i in 0..self.n {
                scratch.step_rates[i] = step_rates(model, i, &scratch.rates[i], &scratch.dq);
            }
            for i in 0..self.n {
                scratch.wanted[i] = self.wanted_torque(
                    i,
                    state,
                    &scratch.coupling[i],
                    &scratch.step_rates,
                    scratch.load_kg,
                );
            }
            if pass == 2 * self.n {
                break;
            }
            let mut added = false;
            for i in 0..self.n {
                let want = self.actuation.components_from_torque(scratch.wanted[i]);
                if !want.iter().all(|v| v.is_finite()) {
                    continue; // reported below as a non-finite τ
                }
                for face in limits::crossed(want, bounds).into_iter().flatten() {
                    if scratch.limits[i].has(face) {
                        continue;
                    }
                    let now = self.actuation.components_from_torque(state.torques[i]);
                    let mut g =
                        self.face_gradient(model, i, face, &scratch.coupling[i], &scratch.rates[i]);
                    let (start, len) = (scratch.limits[i].start, scratch.limits[i].len);
                    for (gc, s) in g.iter_mut().zip(&scratch.scale[start..start + len]) {
                        *gc *= s; // in the solve's (effort-scaled) coordinates
                    }
                    added |= scratch.limits[i].add(face, &g[..len], -face.excess(now, bounds));
                }
            }
            if !added {
                break;
            }
            weigh(
                model,
                &scratch.scale,
                &scratch.data.jacobian,
                orientation,
                w,
                &mut scratch.weighted,
            );
            let mut rhs = uw;
            for l in scratch.limits.iter().filter(|l| l.is_active()) {
                l.apply(&mut scratch.weighted, &mut rhs);
            }
            lambda = self
                .dls
                .solve(&scratch.weighted, &active, &rhs, &mut scratch.dq)?;
            if relaxing {
                add_relaxation(scratch, &active);
            }
            for l in scratch.limits.iter().filter(|l| l.is_active()) {
                l.expand(&mut scratch.dq);
            }
            unscale(&scratch.scale, &mut scratch.dq);
            check_finite("Δq", &scratch.dq)?;
        }
        Ok(lambda)
    }

    /// The column scale of the solve, `s_j = w_bend / w_j`: `w_j` is the actuation effort of a
    /// unit step of column j (the norm of the pressure components `(p_y, p_x, p_z)` it takes,
    /// Pa per unit of `q`), and `w_bend` that of a unit bend, so the least-squares norm of the
    /// solve is the pressure a step costs, counted in radians of bend. Without it a millimetre of
    /// elongation would cost as much as a milliradian of bend, though it takes ≈ 24× the
    /// pressure on the paper arm; the step would lean on the stiff axial direction and the arm
    /// drift into costlier shapes. A column that costs nearly nothing (the PCC bend direction
    /// of a straight segment, whose Jacobian column vanishes with it) is capped at 10³.
    #[inline]
    pub(super) fn effort_scale<M: ControlKinematics>(
        &self,
        model: &M,
        coupling: &[Coupling],
        rates: &[[Vector3<f64>; MAX_COLUMNS]],
        scale: &mut [f64],
    ) {
        let bend = self.bend_effort;
        for (i, segment_rates) in rates.iter().enumerate().take(self.n) {
            let (start, len) = model.segment_columns(i);
            let [k1, k2, kd] = self.stiffness[i];
            // The solve moves a column only along its part off the idle direction u
            // (`weigh`), `e_j − u u_j`, of length √(1 − u_j²), whose rates are those of e_j
            // (no actuation moves u): its effort per unit length is w_j / √(1 − u_j²).
            let idle = model.idle_direction(i).unwrap_or_default();
            let slopes = coupling[i].slopes;
            for (c, r) in segment_rates.iter().enumerate().take(len) {
                let dc = self.component_rate(slopes, [k1 * r[0], k2 * r[1], kd * r[2]]);
                let length = (1.0 - idle[c] * idle[c]).sqrt();
                let w = (dc[0] * dc[0] + dc[1] * dc[1] + dc[2] * dc[2]).sqrt() / length;
                scale[start + c] = bend / w.max(1e-3 * bend);
            }
        }
    }

    /// `∂(normal · Δc)/∂Δq_j` of segment i over its columns: how each column moves the
    /// segment's components across `face` (Pa per unit of `q`).
    #[inline]
    fn face_gradient<M: ControlKinematics>(
        &self,
        model: &M,
        i: usize,
        face: Face,
        coupling: &Coupling,
        rates: &[Vector3<f64>; MAX_COLUMNS],
    ) -> [f64; MAX_COLUMNS] {
        let (_, len) = model.segment_columns(i);
        let [k1, k2, kd] = self.stiffness[i];
        let n = face.normal();
        let slopes = coupling.slopes;
        let mut g = [0.0; MAX_COLUMNS];
        for (gc, r) in g.iter_mut().zip(rates).take(len) {
            let dc = self.component_rate(slopes, [k1 * r[0], k2 * r[1], kd * r[2]]);
            *gc = n[0] * dc[0] + n[1] * dc[1] + n[2] * dc[2];
        }
        g
    }

    /// The change of the pressure components `(p_y, p_x, p_z)` (Pa) for the physical change `d`
    /// of a segment's generalized forces at its eq. (7) torque `torque`, to first order.
    #[inline]
    fn component_rate(&self, slopes: [f64; 2], d: [f64; 3]) -> [f64; 3] {
        self.actuation
            .components_from_torque(Actuation::physical_rate_with(slopes, d))
    }

    /// The coupling of a segment's bending pressures at its eq. (7) `torque`
    /// ([`Actuation::coupling`]; none without `controller.axial_coupling`).
    #[inline]
    fn coupling(&self, torque: [f64; 3]) -> Coupling {
        if self.config.axial_coupling {
            self.actuation.coupling(torque)
        } else {
            Coupling::default()
        }
    }

    /// The minimum-norm step of segment i's columns that scales its actuation
    /// `(τ_y, τ_x, F_z)` by `1 − a` (`K·rates(Δq) = −a (τ_y, τ_x, F_z)`), over its columns;
    /// zero where the rates cannot realise it (the PCC model's straight segment, whose
    /// bending plane is undefined).
    fn relax_step<M: ControlKinematics>(
        &self,
        model: &M,
        i: usize,
        a: f64,
        state: &ControllerState,
        coupling: &Coupling,
        rates: &[Vector3<f64>; MAX_COLUMNS],
    ) -> [f64; MAX_COLUMNS] {
        let (_, len) = model.segment_columns(i);
        let [k1, k2, kd] = self.stiffness[i];
        // Scaling eq. (7)'s τ by 1 − a scales every pressure, so the physical forces too
        // (the axial force of the bending pressures is homogeneous in them).
        let t = state.torques[i];
        let f = t[2] + coupling.force;
        let want = Vector3::new(-a * t[0] / k1, -a * t[1] / k2, -a * f / kd);
        let mut out = [0.0; MAX_COLUMNS];
        if let Some(y) = rate_gram_solve(rates, len, want) {
            for (o, rc) in out.iter_mut().zip(&rates[..len]) {
                *o = rc.dot(&y);
            }
        }
        out
    }
}

/// Segment i's rates `(Δθ1, Δθ2, ΔL)` of the step `dq`, from its rate columns.
#[inline]
fn step_rates<M: ControlKinematics>(
    model: &M,
    i: usize,
    rates: &[Vector3<f64>; MAX_COLUMNS],
    dq: &[f64],
) -> Vector3<f64> {
    let (start, len) = model.segment_columns(i);
    let mut r = Vector3::zeros();
    for (c, col) in rates.iter().enumerate().take(len) {
        r += col * dq[start + c];
    }
    r
}

/// `dq ← scale ∘ dq`: the solve's coordinates back to `q`'s.
fn unscale(scale: &[f64], dq: &mut [f64]) {
    for (d, s) in dq.iter_mut().zip(scale) {
        *d *= s;
    }
}

/// `out` = the Jacobian `j` over the directions the actuation can move, with its orientation
/// rows scaled by `w` (when `orientation`). A segment's idle direction `u` (PUJ: `d1 − d2`,
/// which no pressure changes) is projected out of its columns, `J_seg ← J_seg (I − u uᵀ)`, so
/// the solve never asks for a motion the command would drop.
fn weigh<M: ControlKinematics>(
    model: &M,
    scale: &[f64],
    j: &Matrix6xX<f64>,
    orientation: bool,
    w: f64,
    out: &mut Matrix6xX<f64>,
) {
    // Segment by segment over the contiguous column storage, the same products in the same
    // order as row by row; the idle direction's zero entries add and remove nothing.
    out.copy_from(j);
    let data = out.as_mut_slice();
    for i in 0..model.n_segments() {
        let (start, len) = model.segment_columns(i);
        let seg = &mut data[6 * start..6 * (start + len)];
        if orientation {
            for col in seg.chunks_exact_mut(6) {
                for v in &mut col[3..] {
                    *v *= w;
                }
            }
        }
        if let Some(u) = model.idle_direction(i) {
            let mut d = [0.0f64; 6];
            for (col, &uc) in seg.chunks_exact(6).zip(&u) {
                if uc != 0.0 {
                    for (dr, v) in d.iter_mut().zip(col) {
                        *dr += v * uc;
                    }
                }
            }
            for (col, &uc) in seg.chunks_exact_mut(6).zip(&u) {
                if uc != 0.0 {
                    for (v, dr) in col.iter_mut().zip(d) {
                        *v -= dr * uc;
                    }
                }
            }
        }
        for (col, s) in seg.chunks_exact_mut(6).zip(&scale[start..start + len]) {
            for v in col {
                *v *= s;
            }
        }
    }
}

/// `Δq += (I − J⁺J) r` with the solve's (weighted, reduced) Jacobian. A segment on a face is
/// held there: its part of `r` is zero and its columns are left out of the projection, so the
/// relaxation moves only the free segments, in the null space of the task over them. (Letting
/// a limited segment slide along its faces to make room made the loop chatter at targets that
/// need a chamber on a limit: ≈ 1 mm steady error where the unrelaxed loop reaches 0.04 mm.)
/// Zeroing those columns of `weighted` is safe: every pass rebuilds it. No allocation.
fn add_relaxation(scratch: &mut Scratch, active: &[bool; 6]) {
    scratch.projected.copy_from_slice(&scratch.relax);
    for l in scratch.limits.iter().filter(|l| l.is_active()) {
        scratch.projected[l.start..l.start + l.len].fill(0.0);
        for c in l.start..l.start + l.len {
            scratch.weighted.column_mut(c).fill(0.0);
        }
    }
    #[cfg(test)]
    if super::fused_tests::REFERENCE.with(|r| r.get()) {
        super::fused_tests::reference_relax_in_null_space(
            &scratch.weighted,
            active,
            &mut scratch.projected,
        );
    } else {
        relax_in_null_space(&scratch.weighted, active, &mut scratch.projected);
    }
    #[cfg(not(test))]
    relax_in_null_space(&scratch.weighted, active, &mut scratch.projected);
    for (d, r) in scratch.dq.iter_mut().zip(&scratch.projected) {
        *d += r;
    }
}

/// A Cholesky pivot of `J Jᵀ` at most this fraction of its trace marks a rank-deficient task
/// (σ_min/σ_max ≲ 10⁻⁵) in the relaxation's projection.
pub(super) const RANK_TOLERANCE: f64 = 1e-10;

/// `r ← (I − Jᵀ(J Jᵀ)⁻¹J) r` over the active rows of `j`: the part of `r` that moves no
/// active task row. Where `J Jᵀ` is not positive definite (a rank-deficient task: a Cholesky
/// pivot at most [`RANK_TOLERANCE`] of its trace), `r` is set to zero: no relaxation that tick. Fixed size over the contiguous column storage (the controller's
/// two masks get their rows as constants); no allocation.
pub(super) fn relax_in_null_space(j: &Matrix6xX<f64>, active: &[bool; 6], r: &mut [f64]) {
    const POSITION: [bool; 6] = [true, true, true, false, false, false];
    let data = j.as_slice();
    match *active {
        POSITION => project_out::<3>(data, [0, 1, 2], r),
        [true, true, true, true, true, true] => project_out::<6>(data, [0, 1, 2, 3, 4, 5], r),
        _ => {
            let mut rows = [0; 6];
            let mut m = 0;
            for a in (0..6).filter(|&a| active[a]) {
                rows[m] = a;
                m += 1;
            }
            match m {
                0 => {}
                1 => project_out::<1>(data, [rows[0]], r),
                2 => project_out::<2>(data, [rows[0], rows[1]], r),
                3 => project_out::<3>(data, [rows[0], rows[1], rows[2]], r),
                4 => project_out::<4>(data, [rows[0], rows[1], rows[2], rows[3]], r),
                5 => project_out::<5>(data, [rows[0], rows[1], rows[2], rows[3], rows[4]], r),
                _ => project_out::<6>(data, [0, 1, 2, 3, 4, 5], r),
            }
        }
    }
}

/// [`relax_in_null_space`] on the `M` rows `rows` of the column-major 6×m `data`: the Gram
/// matrix `G = J Jᵀ` and `J r` in one pass over the columns, `G = L Lᵀ`, `y = G⁻¹ J r`,
/// `r −= Jᵀ y`. The same operations in the same order as nalgebra's `row · row`, Cholesky and
/// its solve on the padded 6×6 (the former code), so the same values bit for bit.
#[inline(always)]
// Index loops on purpose: they spell out the factorization.
#[allow(clippy::needless_range_loop)]
fn project_out<const M: usize>(data: &[f64], rows: [usize; M], r: &mut [f64]) {
    let mut g = [[0.0f64; M]; M];
    let mut jr = [0.0f64; M];
    for (col, rc) in data.chunks_exact(6).zip(r.iter()) {
        let v: [f64; M] = std::array::from_fn(|a| col[rows[a]]);
        for a in 0..M {
            jr[a] += v[a] * rc;
            for b in a..M {
                g[a][b] += v[a] * v[b];
            }
        }
    }
    // A pivot at rounding level against the trace is a rank-deficient task (a pivot decided by
    // the sign of rounding noise gave a different relaxation for each order of the sums).
    let floor = RANK_TOLERANCE * (0..M).map(|a| g[a][a]).sum::<f64>();
    let mut l = [[0.0f64; M]; M];
    for c in 0..M {
        let mut d = g[c][c];
        for k in 0..c {
            d -= l[c][k] * l[c][k];
        }
        // As the square of the factor's diagonal: the decision the reference test takes.
        let d = d.sqrt();
        if d.is_nan() || d * d <= floor {
            r.fill(0.0);
            return;
        }
        l[c][c] = d;
        for rr in c + 1..M {
            let mut s = g[c][rr];
            for k in 0..c {
                s -= l[rr][k] * l[c][k];
            }
            l[rr][c] = s / d;
        }
    }
    let mut y = jr;
    for i in 0..M {
        let mut s = y[i];
        for k in 0..i {
            s -= l[i][k] * y[k];
        }
        y[i] = s / l[i][i];
    }
    for i in (0..M).rev() {
        let mut dot = 0.0;
        for k in i + 1..M {
            dot += l[k][i] * y[k];
        }
        y[i] = (y[i] - dot) / l[i][i];
    }
    for (col, rc) in data.chunks_exact(6).zip(r.iter_mut()) {
        let mut s = 0.0;
        for a in 0..M {
            s += col[rows[a]] * y[a];
        }
        *rc -= s;
    }
}
