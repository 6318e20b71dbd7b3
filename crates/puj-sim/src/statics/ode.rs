//! The rod's ODE along the arc length and its integrator: the fixed-step Munthe-Kaas RK4
//! Lie-group method on SE(3) × ℝ⁶ whose steps fall on the segment boundaries (the shooting of
//! [`super`] integrates with it).

use nalgebra::{Matrix3, Vector3};
use puj_core::so3;

/// Per-segment coefficients of the ODE for one solve.
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct SegCoeffs {
    pub(super) length: f64,
    pub(super) steps: usize,
    pub(super) inv_se: Vector3<f64>,
    pub(super) inv_bt: Vector3<f64>,
    pub(super) f_act: f64,
    pub(super) m_act: Vector3<f64>,
    pub(super) dist_force: Vector3<f64>,
}

/// A point of the shooting trajectory: the frame `(R, p)` ∈ SE(3) and the wrench `(n, m)`.
#[derive(Debug, Clone, Copy)]
pub(super) struct Y {
    pub(super) p: Vector3<f64>,
    pub(super) r: Matrix3<f64>,
    pub(super) n: Vector3<f64>,
    pub(super) m: Vector3<f64>,
}

/// An element of se(3) (body twist: angular `w`, linear `v`) together with a tangent of the
/// wrench `(n, m)`: the right-hand side of one stage, or a combination of stages.
#[derive(Debug, Clone, Copy)]
pub(super) struct D {
    pub(super) w: Vector3<f64>,
    pub(super) v: Vector3<f64>,
    pub(super) n: Vector3<f64>,
    pub(super) m: Vector3<f64>,
}

impl D {
    #[inline(always)]
    pub(super) fn scale(&self, h: f64) -> D {
        D {
            w: self.w * h,
            v: self.v * h,
            n: self.n * h,
            m: self.m * h,
        }
    }

    /// `self + h · d`.
    #[inline(always)]
    fn axpy(&self, h: f64, d: &D) -> D {
        D {
            w: self.w + d.w * h,
            v: self.v + d.v * h,
            n: self.n + d.n * h,
            m: self.m + d.m * h,
        }
    }
}

/// `(sin θ/θ, (1 − cos θ)/θ², (θ − sin θ)/θ³)` from `θ²`: their Taylor series in `θ²` (no
/// square root or trigonometry, accurate to an ulp or so) while `θ² < 1/4` — every step of a
/// shot of a rod of practical curvature — else [`so3::rodrigues_coefficients`].
#[inline(always)]
fn rodrigues_coefficients_sq(t: f64) -> (f64, f64, f64) {
    if t < 0.25 {
        // Σ (−t)^k / (2k+1)!, Σ (−t)^k / (2k+2)!, Σ (−t)^k / (2k+3)!, k = 0..=7: the first
        // omitted term is below 0.25⁸/17! ≈ 4e-20.
        const C: [[f64; 8]; 3] = {
            let mut f = [1.0; 18];
            let mut i = 1;
            while i < 18 {
                f[i] = f[i - 1] * i as f64;
                i += 1;
            }
            let mut c = [[0.0; 8]; 3];
            let mut o = 0;
            while o < 3 {
                let mut k = 0;
                while k < 8 {
                    let sign = if k % 2 == 0 { 1.0 } else { -1.0 };
                    c[o][k] = sign / f[2 * k + o + 1];
                    k += 1;
                }
                o += 1;
            }
            c
        };
        let series = |c: &[f64; 8]| c.iter().rev().fold(0.0, |acc, &ck| acc * t + ck);
        (series(&C[0]), series(&C[1]), series(&C[2]))
    } else {
        so3::rodrigues_coefficients(t.sqrt())
    }
}

impl Y {
    /// `y · exp(d)`: the frame moved by the SE(3) exponential of the body twist `(d.w, d.v)`
    /// (`R exp(ŵ)`, `p + R J_l(w) v`, as `so3::exp` and `so3::left_jacobian`), the wrench
    /// translated by `(d.n, d.m)`.
    #[inline(always)]
    pub(super) fn exp_right(&self, d: &D) -> Y {
        let (a, b, c) = rodrigues_coefficients_sq(d.w.norm_squared());
        let wv = d.w.cross(&d.v);
        let t = d.v + wv * b + d.w.cross(&wv) * c;
        Y {
            p: self.p + self.r * t,
            r: self.r * rotation(&d.w, a, b),
            n: self.n + d.n,
            m: self.m + d.m,
        }
    }

    /// The point of a Runge–Kutta stage, `y · exp(d)` without the position (the right-hand
    /// side does not depend on it).
    #[inline(always)]
    fn stage(&self, d: &D) -> Y {
        let (a, b, _) = rodrigues_coefficients_sq(d.w.norm_squared());
        Y {
            p: self.p,
            r: self.r * rotation(&d.w, a, b),
            n: self.n + d.n,
            m: self.m + d.m,
        }
    }
}

/// `exp(ŵ) = I + a ŵ + b ŵ²` with `ŵ² = w wᵀ − |w|² I`.
#[inline(always)]
fn rotation(w: &Vector3<f64>, a: f64, b: f64) -> Matrix3<f64> {
    let (aw, bw) = (w * a, w * b);
    let d = 1.0 - b * w.norm_squared();
    Matrix3::new(
        d + bw.x * w.x,
        bw.x * w.y - aw.z,
        bw.x * w.z + aw.y,
        bw.y * w.x + aw.z,
        d + bw.y * w.y,
        bw.y * w.z - aw.x,
        bw.z * w.x - aw.y,
        bw.z * w.y + aw.x,
        d + bw.z * w.z,
    )
}

/// The right-hand side at `y`: body strains `(u, v)` (`R' = R û`, `p' = R v`) and
/// `n' = −ρ A g`, `m' = −p' × n`.
#[inline(always)]
pub(super) fn deriv(y: &Y, c: &SegCoeffs) -> D {
    let nb = y.r.tr_mul(&y.n);
    let mb = y.r.tr_mul(&y.m);
    let v = Vector3::new(
        nb.x * c.inv_se.x,
        nb.y * c.inv_se.y,
        1.0 + (nb.z + c.f_act) * c.inv_se.z,
    );
    let u = (mb + c.m_act).component_mul(&c.inv_bt);
    let dp = y.r * v;
    D {
        w: u,
        v,
        n: -c.dist_force,
        m: -dp.cross(&y.n),
    }
}

/// `dexp⁻¹_{−U}(F) ≈ F + [U, F]/2 + [U, [U, F]]/12` on the twist (right trivialisation: the
/// derivative of `Ω` in `y(s) = y₀·exp(Ω(s))`), truncated where a 4th-order method allows; the
/// wrench part (a vector space) passes unchanged.
#[inline(always)]
fn dexpinv(u: &D, f: &D) -> D {
    let w1 = u.w.cross(&f.w);
    let v1 = u.w.cross(&f.v) - f.w.cross(&u.v);
    let w2 = u.w.cross(&w1);
    let v2 = u.w.cross(&v1) - w1.cross(&u.v);
    D {
        w: f.w + w1 * 0.5 + w2 * (1.0 / 12.0),
        v: f.v + v1 * 0.5 + v2 * (1.0 / 12.0),
        n: f.n,
        m: f.m,
    }
}

/// One step of length `h` of the Runge–Kutta–Munthe-Kaas method of order 4 on SE(3) × ℝ⁶
/// (Munthe-Kaas 1999; Iserles et al., Acta Numerica 2000, §8): classical RK4 applied to the
/// local exponential coordinates `Ω` of `y(s) = yₙ·exp(Ω(s))`, `Ω' = dexp⁻¹_{−Ω}(f(y))`,
///
/// ```text
/// k1 = h f(yₙ),  k_i = dexp⁻¹_{−U_i}(h f(yₙ·exp(U_i))),  U_2 = k1/2, U_3 = k2/2, U_4 = k3,
/// yₙ₊₁ = yₙ·exp((k1 + 2k2 + 2k3 + k4)/6).
/// ```
///
/// Fourth order; the frame stays on SE(3) (no re-orthonormalisation); and a constant strain
/// (all stage twists equal, every bracket zero) is integrated exactly: the step is then the
/// exact SE(3) exponential, a circular or helical arc, at any step count. (Of the 4th-order
/// Lie-group schemes tried — this one, the bracket-reduced MK4 of Iserles et al. and the
/// commutator-free CF4 of Celledoni et al. — this had the smallest error on the Bisshopp–
/// Drucker cantilever and the end-moment helix.)
#[inline(always)]
pub(super) fn rkmk4_step(y: &Y, h: f64, c: &SegCoeffs) -> Y {
    let k1 = deriv(y, c).scale(h);
    let u2 = k1.scale(0.5);
    let k2 = dexpinv(&u2, &deriv(&y.stage(&u2), c).scale(h));
    let u3 = k2.scale(0.5);
    let k3 = dexpinv(&u3, &deriv(&y.stage(&u3), c).scale(h));
    let k4 = dexpinv(&k3, &deriv(&y.stage(&k3), c).scale(h));
    let theta = k1
        .axpy(2.0, &k2)
        .axpy(2.0, &k3)
        .axpy(1.0, &k4)
        .scale(1.0 / 6.0);
    y.exp_right(&theta)
}

/// Where a shot stores its trajectory (every integration step boundary).
pub(super) struct Store<'a> {
    pub positions: &'a mut [Vector3<f64>],
    pub rotations: &'a mut [Matrix3<f64>],
}

/// Integrates from the base with `(n0, m0)`; returns the tip state (may be non-finite).
pub(super) fn integrate(
    segs: &[SegCoeffs],
    n0: Vector3<f64>,
    m0: Vector3<f64>,
    mut store: Option<Store>,
) -> Y {
    let mut y = Y {
        p: Vector3::zeros(),
        r: Matrix3::identity(),
        n: n0,
        m: m0,
    };
    let mut k = 0;
    if let Some(s) = store.as_mut() {
        s.positions[0] = y.p;
        s.rotations[0] = y.r;
    }
    for c in segs {
        let h = c.length / c.steps as f64;
        for _ in 0..c.steps {
            y = rkmk4_step(&y, h, c);
            k += 1;
            if let Some(s) = store.as_mut() {
                s.positions[k] = y.p;
                s.rotations[k] = y.r;
            }
        }
    }
    y
}
