//! The closed-form surface: an implicit equation `f(x) = 0` and a parametrization `s(u, v)` of the
//! same surface, with the differential geometry the method needs (method §V).
//!
//! The outward normal is `∇f / ‖∇f‖`, i.e. it points out of the solid `f < 0`; the parametric
//! normal `s_u × s_v` is flipped to agree with it.

use nalgebra::{Matrix2, Matrix3, Point3, Vector3};

use super::{Curvature, shape_operator_eigen};

/// A parametric point with its first and second partial derivatives.
#[derive(Clone, Copy, Debug)]
pub struct Derivatives {
    /// `s(u, v)`.
    pub point: Point3<f64>,
    /// `∂s/∂u`.
    pub su: Vector3<f64>,
    /// `∂s/∂v`.
    pub sv: Vector3<f64>,
    /// `∂²s/∂u²`.
    pub suu: Vector3<f64>,
    /// `∂²s/∂u∂v`.
    pub suv: Vector3<f64>,
    /// `∂²s/∂v²`.
    pub svv: Vector3<f64>,
}

/// A rectangle of the parameter plane, `u ∈ [u.0, u.1]`, `v ∈ [v.0, v.1]`.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Domain {
    /// Range of `u`.
    pub u: (f64, f64),
    /// Range of `v`.
    pub v: (f64, f64),
    /// Whether `u` wraps around (angles of revolution): then `u` is taken modulo the range.
    #[serde(default)]
    pub u_periodic: bool,
    /// Whether `v` wraps around.
    #[serde(default)]
    pub v_periodic: bool,
}

impl Domain {
    /// Brings `(u, v)` back into the domain: wraps periodic coordinates, clamps the others.
    pub fn normalize(&self, u: f64, v: f64) -> (f64, f64) {
        let fold = |x: f64, (lo, hi): (f64, f64), periodic: bool| {
            if periodic { lo + (x - lo).rem_euclid(hi - lo) } else { x.clamp(lo, hi) }
        };
        (fold(u, self.u, self.u_periodic), fold(v, self.v, self.v_periodic))
    }

    /// Whether `(u, v)` lies in the domain (periodic coordinates always do).
    pub fn contains(&self, u: f64, v: f64) -> bool {
        (self.u_periodic || (self.u.0..=self.u.1).contains(&u)) && (self.v_periodic || (self.v.0..=self.v.1).contains(&v))
    }

    /// Width of the domain along `u` and `v`.
    pub fn extent(&self) -> (f64, f64) {
        (self.u.1 - self.u.0, self.v.1 - self.v.0)
    }
}

/// One closed-form family: implicit `f`, its gradient, and a parametrization.
pub trait Surface: Send + Sync + std::fmt::Debug {
    /// The family's name as written in model files, e.g. `"ellipsoid"`.
    fn family(&self) -> &'static str;
    /// Implicit function, negative inside the solid.
    fn implicit(&self, p: &Point3<f64>) -> f64;
    /// Gradient of the implicit function.
    fn gradient(&self, p: &Point3<f64>) -> Vector3<f64>;
    /// Parametric point and its derivatives up to second order.
    fn derivatives(&self, u: f64, v: f64) -> Derivatives;
    /// The natural parameter domain of the family.
    fn default_domain(&self) -> Domain;

    /// The rotations that map the surface onto itself (its proper symmetry group, or the finite
    /// part of it), identity included: a touch cannot tell these placements apart, so
    /// localization is judged up to them.
    fn symmetries(&self) -> Vec<Matrix3<f64>> {
        vec![Matrix3::identity()]
    }

    /// Parametric point `s(u, v)`.
    fn point(&self, u: f64, v: f64) -> Point3<f64> {
        self.derivatives(u, v).point
    }

    /// Outward unit normal at a point on (or near) the surface, `∇f/‖∇f‖`.
    fn normal_at(&self, p: &Point3<f64>) -> Option<Vector3<f64>> {
        self.gradient(p).try_normalize(1e-300)
    }

    /// First-order (Taylor) distance to the surface, `|f(x)| / ‖∇f(x)‖` (method §V).
    fn taylor_distance(&self, p: &Point3<f64>) -> f64 {
        let g = self.gradient(p).norm();
        let f = self.implicit(p).abs();
        if g > 1e-300 { f / g } else { f }
    }
}

/// Outward unit normal at parameters `(u, v)`: `s_u × s_v`, oriented like `∇f`.
pub fn parametric_normal(surface: &dyn Surface, d: &Derivatives) -> Option<Vector3<f64>> {
    let n = d.su.cross(&d.sv).try_normalize(1e-300);
    let g = surface.gradient(&d.point).try_normalize(1e-300);
    match (n, g) {
        (Some(n), Some(g)) => Some(if n.dot(&g) < 0.0 { -n } else { n }),
        (None, g) => g,
        (n, None) => n,
    }
}

/// Principal curvatures and directions at `(u, v)` from the first and second fundamental forms:
/// the eigenvalues of `I⁻¹ II` (method §V), with the convex-positive sign.
pub fn curvature_at(surface: &dyn Surface, u: f64, v: f64) -> Option<Curvature> {
    let d = surface.derivatives(u, v);
    let n = parametric_normal(surface, &d)?;
    let first = Matrix2::new(d.su.dot(&d.su), d.su.dot(&d.sv), d.su.dot(&d.sv), d.sv.dot(&d.sv));
    // Convex positive: a sphere's s_uu points inward, against the outward normal.
    let second = -Matrix2::new(d.suu.dot(&n), d.suv.dot(&n), d.suv.dot(&n), d.svv.dot(&n));
    let [(k1, e1), (k2, _)] = shape_operator_eigen(first, second)?;
    let dir1 = (d.su * e1[0] + d.sv * e1[1]).try_normalize(1e-300)?;
    let dir1 = (dir1 - n * n.dot(&dir1)).try_normalize(1e-300)?;
    let dir2 = n.cross(&dir1);
    Some(Curvature { k1, k2, dir1, dir2, normal: n })
}

/// A point with an orthonormal frame `(point, t1, t2, n)`.
pub type PointFrame = (Point3<f64>, Vector3<f64>, Vector3<f64>, Vector3<f64>);

/// An orthonormal tangent frame `(t1, t2, n)` at `(u, v)`: `t1` along `s_u` (or `s_v` where
/// `s_u` vanishes), `n` outward, `t1 × t2 = n`.
pub fn tangent_frame(surface: &dyn Surface, u: f64, v: f64) -> Option<PointFrame> {
    let d = surface.derivatives(u, v);
    let n = parametric_normal(surface, &d)?;
    let pick = if d.su.norm() > 1e-9 * (1.0 + d.sv.norm()) { d.su } else { d.sv };
    let t1 = (pick - n * n.dot(&pick)).try_normalize(1e-300).unwrap_or_else(|| super::any_perpendicular(&n));
    let t2 = n.cross(&t1);
    Some((d.point, t1, t2, n))
}

/// A 9 × 9 grid of parameters over the domain, `u` major: where a closest-point search with no
/// nearby parameters known starts ([`closest_point_from_grid`]). A periodic parameter's ends
/// are one place, so its nine samples are spread over the period.
pub fn domain_grid(domain: &Domain) -> impl Iterator<Item = (f64, f64)> + Clone + '_ {
    const GRID: usize = 9;
    let at = |(lo, hi): (f64, f64), periodic: bool, i: usize| lo + (hi - lo) * i as f64 / (GRID - usize::from(!periodic)) as f64;
    (0..GRID * GRID).map(move |k| (at(domain.u, domain.u_periodic, k / GRID), at(domain.v, domain.v_periodic, k % GRID)))
}

/// [`closest_point`] started from the nearest point of [`domain_grid`] (for a point whose
/// nearby parameters are not known). Returns `(u, v, distance)`.
pub fn closest_point_from_grid(surface: &dyn Surface, domain: &Domain, p: &Point3<f64>) -> (f64, f64, f64) {
    let (mut u0, mut v0, mut best) = (domain.u.0, domain.v.0, f64::INFINITY);
    for (u, v) in domain_grid(domain) {
        let d = (surface.point(u, v) - p).norm_squared();
        if d < best {
            (u0, v0, best) = (u, v, d);
        }
    }
    closest_point(surface, domain, p, u0, v0)
}

/// Numerical closest point on the parametric surface to `p`, by damped Newton iterations on
/// `½‖s(u,v) − p‖²` from `(u0, v0)` (method §V, "a numerical closest-point search").
/// Returns `(u, v, distance)`.
pub fn closest_point(surface: &dyn Surface, domain: &Domain, p: &Point3<f64>, u0: f64, v0: f64) -> (f64, f64, f64) {
    let (mut u, mut v) = (u0, v0);
    let mut best = (surface.point(u, v) - p).norm();
    for _ in 0..30 {
        let d = surface.derivatives(u, v);
        let r = d.point - p;
        let g = nalgebra::Vector2::new(r.dot(&d.su), r.dot(&d.sv));
        let h = Matrix2::new(
            d.su.dot(&d.su) + r.dot(&d.suu),
            d.su.dot(&d.sv) + r.dot(&d.suv),
            d.su.dot(&d.sv) + r.dot(&d.suv),
            d.sv.dot(&d.sv) + r.dot(&d.svv),
        );
        // Fall back to Gauss-Newton when the full Hessian is not positive definite.
        let h = if h.determinant() > 0.0 && h[(0, 0)] > 0.0 {
            h
        } else {
            Matrix2::new(d.su.dot(&d.su), d.su.dot(&d.sv), d.su.dot(&d.sv), d.sv.dot(&d.sv))
        };
        let Some(step) = h.try_inverse().map(|hi| hi * g) else { break };
        let mut t = 1.0;
        let mut improved = false;
        for _ in 0..12 {
            let (un, vn) = domain.normalize(u - t * step.x, v - t * step.y);
            let dist = (surface.point(un, vn) - p).norm();
            if dist < best {
                best = dist;
                u = un;
                v = vn;
                improved = true;
                break;
            }
            t *= 0.5;
        }
        if !improved || step.norm() < 1e-12 {
            break;
        }
    }
    (u, v, best)
}

/// Rotations by `2πk/n` about z, `k = 0..n`.
pub fn z_rotations(n: usize) -> Vec<Matrix3<f64>> {
    (0..n)
        .map(|k| {
            let (s, c) = (std::f64::consts::TAU * k as f64 / n as f64).sin_cos();
            Matrix3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0)
        })
        .collect()
}

/// The identity and the half-turns about x, y and z (symmetries of an ellipsoid).
pub fn half_turns() -> Vec<Matrix3<f64>> {
    vec![
        Matrix3::identity(),
        Matrix3::from_diagonal(&Vector3::new(1.0, -1.0, -1.0)),
        Matrix3::from_diagonal(&Vector3::new(-1.0, 1.0, -1.0)),
        Matrix3::from_diagonal(&Vector3::new(-1.0, -1.0, 1.0)),
    ]
}
