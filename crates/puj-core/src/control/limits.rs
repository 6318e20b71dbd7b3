//! Pressure limits inside the solve (`docs/math.md`, "Controller", step 4).
//!
//! A segment's admissible components `c = (p_y, p_x, p_z)` (eq. 6 with every chamber in
//! `[p_min, p_max]`) form a polytope: the lowest chamber is `p_z ≥ p_min` and the highest is
//! `p_z + |p_y| + |p_x| ≤ p_max`. A step `Δq` moves them to `c + Δc` with
//! `Δc = components(K · rates(Δq))`, linear in `Δq`. When the unconstrained solve would carry a
//! segment across a face, the face becomes an equality: the step goes exactly to it along its
//! normal, and the task is solved again over the directions tangent to it (and over every other
//! joint), so the rest of the arm takes over what the clamp would have lost. Faces a step moves
//! away from never bind, so a segment on a limit can still slide along it or leave it.

use nalgebra::{Matrix6xX, Vector6};

/// Largest number of columns a segment has in `q` (PUJ: `d1, θ1, θ2, d2`).
pub const MAX_COLUMNS: usize = 4;

/// Faces closer than this fraction of the pressure span count as reached (Pa / Pa).
pub const FACE_TOLERANCE: f64 = 1e-9;

/// One face of a segment's polytope.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Face {
    /// `p_z ≥ p_min`.
    Lowest,
    /// `s_y p_y + s_x p_x + p_z ≤ p_max` with the signs of the bending components.
    Highest { sy: i8, sx: i8 },
}

impl Face {
    /// The face's outward normal in component space.
    pub(super) fn normal(self) -> [f64; 3] {
        match self {
            Face::Lowest => [0.0, 0.0, -1.0],
            Face::Highest { sy, sx } => [f64::from(sy), f64::from(sx), 1.0],
        }
    }

    /// `normal · c − bound`: positive outside.
    pub(super) fn excess(self, c: [f64; 3], (lo, hi): (f64, f64)) -> f64 {
        let n = self.normal();
        let dot = n[0] * c[0] + n[1] * c[1] + n[2] * c[2];
        match self {
            Face::Lowest => dot + lo,
            Face::Highest { .. } => dot - hi,
        }
    }
}

/// The faces a segment's wanted components `c` lie beyond.
pub(super) fn crossed(c: [f64; 3], limits: (f64, f64)) -> [Option<Face>; 2] {
    let tol = FACE_TOLERANCE * (limits.1 - limits.0);
    let sign = |v: f64| if v < 0.0 { -1 } else { 1 };
    let high = Face::Highest {
        sy: sign(c[0]),
        sx: sign(c[1]),
    };
    let low = Face::Lowest;
    [
        (high.excess(c, limits) > tol).then_some(high),
        (low.excess(c, limits) > tol).then_some(low),
    ]
}

/// The active faces of one segment as constraints on its columns of `Δq`, and the resulting
/// split of its step into a fixed part (onto the faces) and an orthonormal free basis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct SegmentLimits {
    /// First column of the segment in `q` and the number of its columns.
    pub start: usize,
    pub len: usize,
    /// A unit direction of the segment's columns that no pressure moves (PUJ: `d1 − d2`, the
    /// split of one elongation between two joints), kept out of the free basis.
    idle: Option<[f64; MAX_COLUMNS]>,
    /// Active faces (in order of activation), at most two.
    pub faces: [Option<Face>; 2],
    /// Unit normals of the active faces in the segment's columns of `Δq`, and the step along
    /// each (m or rad in `Δq` units) that reaches its face.
    normals: [[f64; MAX_COLUMNS]; 2],
    offsets: [f64; 2],
    /// The minimum-norm step onto every active face (segment columns).
    pub fixed: [f64; MAX_COLUMNS],
    /// Orthonormal basis of the directions tangent to every active face; `free` of them.
    pub basis: [[f64; MAX_COLUMNS]; MAX_COLUMNS],
    pub free: usize,
}

impl SegmentLimits {
    pub(super) fn new(start: usize, len: usize, idle: Option<[f64; MAX_COLUMNS]>) -> Self {
        let free = len - usize::from(idle.is_some());
        Self {
            start,
            len,
            idle,
            faces: [None; 2],
            normals: [[0.0; MAX_COLUMNS]; 2],
            offsets: [0.0; 2],
            fixed: [0.0; MAX_COLUMNS],
            basis: [[0.0; MAX_COLUMNS]; MAX_COLUMNS],
            free,
        }
    }

    /// No active face. The normals, offsets, fixed step and basis are read only while a face
    /// is active, and adding one rewrites them, so only the faces and the free count are reset.
    pub(super) fn clear(&mut self) {
        self.faces = [None; 2];
        self.free = self.len - usize::from(self.idle.is_some());
    }

    pub(super) fn is_active(&self) -> bool {
        self.faces[0].is_some()
    }

    fn count(&self) -> usize {
        self.faces.iter().filter(|f| f.is_some()).count()
    }

    pub(super) fn has(&self, face: Face) -> bool {
        self.faces.contains(&Some(face))
    }

    /// Adds `face` with its normal in `Δq` (`gradient`: `∂(normal · Δc)/∂Δq_j` over the
    /// segment's columns) and the room left to it (`room = −excess(c_now) ≥ 0`, Pa). Returns
    /// whether it was added (a third face, a face parallel to one already active, or one
    /// no column can move are not).
    pub(super) fn add(&mut self, face: Face, gradient: &[f64], room: f64) -> bool {
        let k = self.count();
        if k == 2 || self.has(face) {
            return false;
        }
        let norm = gradient.iter().map(|g| g * g).sum::<f64>().sqrt();
        if !(norm.is_finite() && norm > 0.0) {
            return false;
        }
        let mut n = [0.0; MAX_COLUMNS];
        for (v, g) in n.iter_mut().zip(gradient) {
            *v = g / norm;
        }
        if k == 1 {
            let dot: f64 = n.iter().zip(&self.normals[0]).map(|(a, b)| a * b).sum();
            if 1.0 - dot * dot < 1e-9 {
                return false;
            }
        }
        self.faces[k] = Some(face);
        self.normals[k] = n;
        self.offsets[k] = room.max(0.0) / norm;
        self.factor();
        true
    }

    /// `fixed` = the minimum-norm step meeting every active face; `basis` = its complement.
    fn factor(&mut self) {
        let k = self.count();
        let len = self.len;
        let dot = |a: &[f64; MAX_COLUMNS], b: &[f64; MAX_COLUMNS]| -> f64 {
            a[..len].iter().zip(&b[..len]).map(|(x, y)| x * y).sum()
        };
        // Minimum-norm solution of N Δ = o with the unit rows N: Δ = Nᵀ (N Nᵀ)⁻¹ o.
        let mut alpha = [0.0; 2];
        if k == 1 {
            alpha[0] = self.offsets[0];
        } else {
            let g = dot(&self.normals[0], &self.normals[1]);
            let det = 1.0 - g * g;
            alpha[0] = (self.offsets[0] - g * self.offsets[1]) / det;
            alpha[1] = (self.offsets[1] - g * self.offsets[0]) / det;
        }
        self.fixed = [0.0; MAX_COLUMNS];
        for (a, n) in alpha.iter().zip(&self.normals).take(k) {
            for (f, nj) in self.fixed.iter_mut().zip(n).take(len) {
                *f += a * nj;
            }
        }
        // Gram–Schmidt: the normals and the idle direction first, then the unit vectors; what
        // is left of the unit vectors is the free basis.
        let fixed_dirs = k + usize::from(self.idle.is_some());
        let mut ortho = [[0.0; MAX_COLUMNS]; MAX_COLUMNS + 3];
        let mut m = 0;
        let mut free = 0;
        for c in 0..(fixed_dirs + len) {
            let mut v = [0.0; MAX_COLUMNS];
            if c < k {
                v = self.normals[c];
            } else if c < fixed_dirs {
                v = self.idle.unwrap_or_default();
            } else {
                v[c - fixed_dirs] = 1.0;
            }
            for u in &ortho[..m] {
                let d = dot(&v, u);
                for j in 0..len {
                    v[j] -= d * u[j];
                }
            }
            let norm = dot(&v, &v).sqrt();
            if norm > 1e-6 {
                for x in &mut v[..len] {
                    *x /= norm;
                }
                ortho[m] = v;
                m += 1;
                if c >= fixed_dirs && free < len - fixed_dirs {
                    self.basis[free] = v;
                    free += 1;
                }
            }
        }
        self.free = free;
    }

    /// Moves the fixed part to the right-hand side (`rhs −= J_seg · fixed`) and replaces the
    /// segment's columns of the (weighted) Jacobian `j` by `J_seg · basis`, zeros after the
    /// free ones.
    pub(super) fn apply(&self, j: &mut Matrix6xX<f64>, rhs: &mut Vector6<f64>) {
        let mut cols = [Vector6::zeros(); MAX_COLUMNS];
        for (c, col) in cols.iter_mut().enumerate().take(self.len) {
            *col = j.column(self.start + c).into_owned();
            *rhs -= *col * self.fixed[c];
        }
        for b in 0..self.len {
            let mut col = Vector6::zeros();
            if b < self.free {
                for (c, jc) in cols.iter().enumerate().take(self.len) {
                    col += jc * self.basis[b][c];
                }
            }
            j.column_mut(self.start + b).copy_from(&col);
        }
    }

    /// The segment's `Δq` from the solve's coordinates in its slots: `fixed + basis · z`.
    pub(super) fn expand(&self, dq: &mut [f64]) {
        let mut z = [0.0; MAX_COLUMNS];
        z[..self.len].copy_from_slice(&dq[self.start..self.start + self.len]);
        for c in 0..self.len {
            let mut v = self.fixed[c];
            for (b, zb) in z.iter().enumerate().take(self.free) {
                v += self.basis[b][c] * zb;
            }
            dq[self.start + c] = v;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::runner;
    use proptest::prelude::*;

    fn dot(a: &[f64], b: &[f64]) -> f64 {
        a.iter().zip(b).map(|(x, y)| x * y).sum()
    }

    /// `fixed` meets every active face exactly (`g · fixed = room`), the free basis is
    /// orthonormal, orthogonal to every normal and to `fixed`, and has `len − faces` vectors.
    #[test]
    fn split_meets_faces_and_spans_their_tangent() {
        let g = || proptest::array::uniform4(-1e6f64..1e6);
        let mut r = runner(2000, 11);
        r.run(
            &(
                3usize..=4,
                g(),
                g(),
                0.0f64..1e5,
                0.0f64..1e5,
                any::<bool>(),
            ),
            |(len, g1, g2, r1, r2, two)| {
                let mut s = SegmentLimits::new(2, len, None);
                prop_assume!(s.add(Face::Lowest, &g1[..len], r1));
                let both = two && s.add(Face::Highest { sy: 1, sx: -1 }, &g2[..len], r2);
                let k = if both { 2 } else { 1 };
                prop_assert_eq!(s.free, len - k);
                let scale = 1.0 + dot(&s.fixed, &s.fixed).sqrt();
                for (g, room) in [(&g1, r1), (&g2, r2)].into_iter().take(k) {
                    let got = dot(&g[..len], &s.fixed[..len]);
                    prop_assert!((got - room).abs() <= 1e-6 * (1.0 + room), "{got} vs {room}");
                    let gn = dot(&g[..len], &g[..len]).sqrt();
                    for b in &s.basis[..s.free] {
                        prop_assert!((dot(&g[..len], &b[..len]) / gn).abs() < 1e-9);
                    }
                }
                for (a, u) in s.basis[..s.free].iter().enumerate() {
                    prop_assert!(dot(&u[..len], &s.fixed[..len]).abs() < 1e-9 * scale);
                    for (b, v) in s.basis[..s.free].iter().enumerate() {
                        let want = if a == b { 1.0 } else { 0.0 };
                        prop_assert!((dot(&u[..len], &v[..len]) - want).abs() < 1e-9);
                    }
                }
                Ok(())
            },
        )
        .unwrap();
    }

    /// The idle direction stays out of the free basis, and the basis is orthogonal to it.
    #[test]
    fn idle_direction_is_never_free() {
        let h = std::f64::consts::FRAC_1_SQRT_2;
        let idle = [h, 0.0, 0.0, -h];
        let mut s = SegmentLimits::new(0, 4, Some(idle));
        assert_eq!(s.free, 3);
        assert!(s.add(Face::Lowest, &[-1.0, 0.0, 0.0, -1.0], 2.0));
        assert_eq!(s.free, 2);
        for b in &s.basis[..2] {
            assert!(dot(b, &idle).abs() < 1e-12 && dot(b, &[1.0, 0.0, 0.0, 1.0]).abs() < 1e-12);
        }
        // The fixed step is the elongation alone: Δd1 = Δd2 = −1.
        for (got, want) in s.fixed.iter().zip([-1.0, 0.0, 0.0, -1.0]) {
            assert!((got - want).abs() < 1e-12, "{:?}", s.fixed);
        }
    }

    #[test]
    fn faces_crossed() {
        let lim = (0.0, 2.5e5);
        assert_eq!(crossed([1e5, -1e5, 0.0], lim), [None, None]);
        assert_eq!(
            crossed([2e5, -1e5, 0.0], lim),
            [Some(Face::Highest { sy: 1, sx: -1 }), None]
        );
        assert_eq!(crossed([0.0, 0.0, -1.0], lim), [None, Some(Face::Lowest)]);
        assert_eq!(
            crossed([-2e5, 1e5, -1.0], lim),
            [Some(Face::Highest { sy: -1, sx: 1 }), Some(Face::Lowest)]
        );
        // On a face, within the tolerance, is not beyond it.
        assert_eq!(crossed([1.5e5, 1e5, 0.0], lim), [None, None]);
    }

    #[test]
    fn parallel_and_third_faces_are_refused() {
        let mut s = SegmentLimits::new(0, 4, None);
        assert!(s.add(Face::Lowest, &[1.0, 0.0, 0.0, 1.0], 0.0));
        assert!(!s.add(Face::Highest { sy: 1, sx: 1 }, &[2.0, 0.0, 0.0, 2.0], 1.0));
        assert!(s.add(Face::Highest { sy: 1, sx: 1 }, &[1.0, 1.0, 0.0, 1.0], 1.0));
        assert!(!s.add(Face::Highest { sy: -1, sx: 1 }, &[1.0, -1.0, 1.0, 1.0], 1.0));
        assert!(!SegmentLimits::new(0, 3, None).add(Face::Lowest, &[0.0; 3], 1.0));
    }
}
