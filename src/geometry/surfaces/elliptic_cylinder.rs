//! Elliptic cylinder `x²/a² + y²/b² = 1` along z, `s(u,v) = (a cos u, b sin u, v)`; with
//! `a = b` the circular cylinder.

use nalgebra::{Point3, Vector3};
use std::f64::consts::TAU;

use crate::geometry::surface::{Derivatives, Domain, Surface};

/// Elliptic (or, with `a == b`, circular) cylinder about the z axis.
#[derive(Clone, Debug)]
pub struct EllipticCylinder {
    /// Semi-axis along x, mm.
    pub a: f64,
    /// Semi-axis along y, mm.
    pub b: f64,
    /// Half the height of the modelled piece, mm (the parameter `v` runs over `[-h, h]`).
    pub half_height: f64,
    /// `"cylinder"` or `"elliptic_cylinder"`, as read from the model file.
    pub family_name: &'static str,
}

impl Surface for EllipticCylinder {
    fn family(&self) -> &'static str {
        self.family_name
    }
    fn implicit(&self, p: &Point3<f64>) -> f64 {
        (p.x / self.a).powi(2) + (p.y / self.b).powi(2) - 1.0
    }
    fn gradient(&self, p: &Point3<f64>) -> Vector3<f64> {
        Vector3::new(2.0 * p.x / (self.a * self.a), 2.0 * p.y / (self.b * self.b), 0.0)
    }
    fn derivatives(&self, u: f64, v: f64) -> Derivatives {
        let (su, cu) = u.sin_cos();
        Derivatives {
            point: Point3::new(self.a * cu, self.b * su, v),
            su: Vector3::new(-self.a * su, self.b * cu, 0.0),
            sv: Vector3::new(0.0, 0.0, 1.0),
            suu: Vector3::new(-self.a * cu, -self.b * su, 0.0),
            suv: Vector3::zeros(),
            svv: Vector3::zeros(),
        }
    }
    fn default_domain(&self) -> Domain {
        Domain { u: (0.0, TAU), v: (-self.half_height, self.half_height), u_periodic: true, v_periodic: false }
    }
}
