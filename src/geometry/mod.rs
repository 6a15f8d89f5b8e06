//! Geometry: closed-form surfaces, triangle meshes, their curvature and their plane sections.
//!
//! Everything here is in the model's own frame and in millimetres (the unitless surfaces of the
//! method's simulation study are read as millimetres too). Curvature signs follow one rule,
//! stated once: **convex is positive** with respect to the outward normal, so a sphere of radius
//! `r` has `k1 = k2 = 1/r`, and `k1 >= k2` always.

pub mod face_bvh;
pub mod indices;
pub mod mesh;
pub mod mesh_curvature;
pub mod mesh_io;
pub mod near_grid;
pub mod positions;
pub mod section;
pub mod surface;
pub mod surfaces;
pub mod tessellate;

/// The largest coordinate a touch or a mesh may have, mm (a kilometre): objects are a few
/// centimetres in a robot's workspace, and a value beyond this is a unit or file error whose
/// squares and sums would overflow the fits (a touch's) or make every face degenerate (a
/// mesh's).
pub const MAX_COORDINATE_MM: f64 = 1e6;

use nalgebra::{Matrix2, Vector3};
use serde::{Deserialize, Serialize};

/// Principal curvatures and directions at a surface point (convex positive w.r.t. `normal`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Curvature {
    /// Larger principal curvature, mm⁻¹.
    pub k1: f64,
    /// Smaller principal curvature, mm⁻¹ (`k2 <= k1`).
    pub k2: f64,
    /// Unit principal direction of `k1`, tangent to the surface.
    pub dir1: Vector3<f64>,
    /// Unit principal direction of `k2`, `dir1 × dir2 = normal`.
    pub dir2: Vector3<f64>,
    /// Unit outward normal.
    pub normal: Vector3<f64>,
}

impl Curvature {
    /// Mean curvature `(k1 + k2) / 2`.
    pub fn mean(&self) -> f64 {
        0.5 * (self.k1 + self.k2)
    }

    /// Gaussian curvature `k1 k2`.
    pub fn gaussian(&self) -> f64 {
        self.k1 * self.k2
    }
}

/// Principal curvatures of a symmetric 2×2 second-form matrix `[[l, m], [m, n]]` given in an
/// orthonormal tangent frame, with the convex-positive sign already applied by the caller.
/// Returns `(k1, k2, psi)` where `psi` is the angle of the `k1` direction from the first axis.
pub fn principal_from_form(l: f64, m: f64, n: f64) -> (f64, f64, f64) {
    let half_sum = 0.5 * (l + n);
    let half_diff = 0.5 * (l - n);
    let root = (half_diff * half_diff + m * m).sqrt();
    let psi = 0.5 * (2.0 * m).atan2(l - n);
    (half_sum + root, half_sum - root, psi)
}

/// Principal curvatures from a general (not necessarily orthonormal) pair of fundamental forms:
/// the eigenvalues of `I⁻¹ II` (method §V). Returns `None` when `I` is singular.
pub fn shape_operator_eigen(first: Matrix2<f64>, second: Matrix2<f64>) -> Option<[(f64, [f64; 2]); 2]> {
    let inv = first.try_inverse()?;
    let w = inv * second;
    // Eigenvalues of a 2×2 real matrix that is self-adjoint w.r.t. I: always real.
    let tr = w.trace();
    let det = w.determinant();
    let disc = (0.25 * tr * tr - det).max(0.0).sqrt();
    let l1 = 0.5 * tr + disc;
    let l2 = 0.5 * tr - disc;
    let vec_for = |l: f64| -> [f64; 2] {
        let (a, b, c, d) = (w[(0, 0)] - l, w[(0, 1)], w[(1, 0)], w[(1, 1)] - l);
        // Pick the better-conditioned row of (W - l I) v = 0.
        if a.abs() + b.abs() >= c.abs() + d.abs() {
            if a.abs() + b.abs() < 1e-300 { [1.0, 0.0] } else { [-b, a] }
        } else if c.abs() + d.abs() < 1e-300 {
            [1.0, 0.0]
        } else {
            [-d, c]
        }
    };
    Some([(l1, vec_for(l1)), (l2, vec_for(l2))])
}

/// Any unit vector perpendicular to `n` (a deterministic choice).
pub fn any_perpendicular(n: &Vector3<f64>) -> Vector3<f64> {
    let helper = if n.x.abs() < 0.6 { Vector3::x() } else { Vector3::y() };
    let t = helper - n * n.dot(&helper);
    t.try_normalize(1e-12).unwrap_or_else(Vector3::z)
}
