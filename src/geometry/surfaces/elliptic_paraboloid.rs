//! Elliptic paraboloid `z = x²/a² + y²/b²`, `s(u,v) = (u, v, u²/a² + v²/b²)`.

use nalgebra::{Point3, Vector3};

use crate::geometry::surface::{Derivatives, Domain, Surface};

/// Elliptic paraboloid opening along +z; the solid `f < 0` is above it, so the outward normal
/// points down and the surface is convex seen from below.
#[derive(Clone, Debug)]
pub struct EllipticParaboloid {
    /// Scale along x.
    pub a: f64,
    /// Scale along y.
    pub b: f64,
}

impl Surface for EllipticParaboloid {
    fn family(&self) -> &'static str {
        "elliptic_paraboloid"
    }
    fn implicit(&self, p: &Point3<f64>) -> f64 {
        (p.x / self.a).powi(2) + (p.y / self.b).powi(2) - p.z
    }
    fn gradient(&self, p: &Point3<f64>) -> Vector3<f64> {
        Vector3::new(2.0 * p.x / (self.a * self.a), 2.0 * p.y / (self.b * self.b), -1.0)
    }
    fn derivatives(&self, u: f64, v: f64) -> Derivatives {
        let (ia, ib) = (1.0 / (self.a * self.a), 1.0 / (self.b * self.b));
        Derivatives {
            point: Point3::new(u, v, u * u * ia + v * v * ib),
            su: Vector3::new(1.0, 0.0, 2.0 * u * ia),
            sv: Vector3::new(0.0, 1.0, 2.0 * v * ib),
            suu: Vector3::new(0.0, 0.0, 2.0 * ia),
            suv: Vector3::zeros(),
            svv: Vector3::new(0.0, 0.0, 2.0 * ib),
        }
    }
    fn default_domain(&self) -> Domain {
        Domain { u: (-2.0, 2.0), v: (-2.0, 2.0), u_periodic: false, v_periodic: false }
    }
    fn symmetries(&self) -> Vec<nalgebra::Matrix3<f64>> {
        crate::geometry::surface::z_rotations(2)
    }
}
