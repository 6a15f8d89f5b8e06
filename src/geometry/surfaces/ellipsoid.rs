//! Ellipsoid `x²/a² + y²/b² + z²/c² = 1`, `s(u,v) = (a cos u cos v, b sin u cos v, c sin v)`.

use nalgebra::{Point3, Vector3};
use std::f64::consts::{FRAC_PI_2, TAU};

use crate::geometry::surface::{Derivatives, Domain, Surface};

/// Ellipsoid with semi-axes `a`, `b`, `c` along x, y, z.
#[derive(Clone, Debug)]
pub struct Ellipsoid {
    /// Semi-axis along x.
    pub a: f64,
    /// Semi-axis along y.
    pub b: f64,
    /// Semi-axis along z.
    pub c: f64,
}

impl Surface for Ellipsoid {
    fn family(&self) -> &'static str {
        "ellipsoid"
    }
    fn implicit(&self, p: &Point3<f64>) -> f64 {
        (p.x / self.a).powi(2) + (p.y / self.b).powi(2) + (p.z / self.c).powi(2) - 1.0
    }
    fn gradient(&self, p: &Point3<f64>) -> Vector3<f64> {
        Vector3::new(2.0 * p.x / (self.a * self.a), 2.0 * p.y / (self.b * self.b), 2.0 * p.z / (self.c * self.c))
    }
    fn derivatives(&self, u: f64, v: f64) -> Derivatives {
        let (su, cu) = u.sin_cos();
        let (sv, cv) = v.sin_cos();
        let (a, b, c) = (self.a, self.b, self.c);
        Derivatives {
            point: Point3::new(a * cu * cv, b * su * cv, c * sv),
            su: Vector3::new(-a * su * cv, b * cu * cv, 0.0),
            sv: Vector3::new(-a * cu * sv, -b * su * sv, c * cv),
            suu: Vector3::new(-a * cu * cv, -b * su * cv, 0.0),
            suv: Vector3::new(a * su * sv, -b * cu * sv, 0.0),
            svv: Vector3::new(-a * cu * cv, -b * su * cv, -c * sv),
        }
    }
    fn default_domain(&self) -> Domain {
        Domain { u: (0.0, TAU), v: (-FRAC_PI_2 * 0.95, FRAC_PI_2 * 0.95), u_periodic: true, v_periodic: false }
    }
    fn symmetries(&self) -> Vec<nalgebra::Matrix3<f64>> {
        crate::geometry::surface::half_turns()
    }
}
