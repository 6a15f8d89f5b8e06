//! Crossed trough `z = x²y²`, `s(u,v) = (u, v, u²v²)`.

use nalgebra::{Point3, Vector3};

use crate::geometry::surface::{Derivatives, Domain, Surface};

/// The crossed trough (no parameters).
#[derive(Clone, Debug)]
pub struct CrossedTrough;

impl Surface for CrossedTrough {
    fn family(&self) -> &'static str {
        "crossed_trough"
    }
    fn implicit(&self, p: &Point3<f64>) -> f64 {
        p.x * p.x * p.y * p.y - p.z
    }
    fn gradient(&self, p: &Point3<f64>) -> Vector3<f64> {
        Vector3::new(2.0 * p.x * p.y * p.y, 2.0 * p.x * p.x * p.y, -1.0)
    }
    fn derivatives(&self, u: f64, v: f64) -> Derivatives {
        Derivatives {
            point: Point3::new(u, v, u * u * v * v),
            su: Vector3::new(1.0, 0.0, 2.0 * u * v * v),
            sv: Vector3::new(0.0, 1.0, 2.0 * u * u * v),
            suu: Vector3::new(0.0, 0.0, 2.0 * v * v),
            suv: Vector3::new(0.0, 0.0, 4.0 * u * v),
            svv: Vector3::new(0.0, 0.0, 2.0 * u * u),
        }
    }
    fn default_domain(&self) -> Domain {
        Domain { u: (-1.0, 1.0), v: (-1.0, 1.0), u_periodic: false, v_periodic: false }
    }
    fn symmetries(&self) -> Vec<nalgebra::Matrix3<f64>> {
        crate::geometry::surface::z_rotations(4)
    }
}
