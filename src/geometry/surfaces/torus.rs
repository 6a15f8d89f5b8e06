//! Torus `(√(x²+y²) − R)² + z² = r²` about z,
//! `s(u,v) = ((R + r cos v) cos u, (R + r cos v) sin u, r sin v)`.

use nalgebra::{Point3, Vector3};
use std::f64::consts::TAU;

use crate::geometry::surface::{Derivatives, Domain, Surface};

/// Ring torus with major radius `major` and tube radius `minor` (`minor < major`).
#[derive(Clone, Debug)]
pub struct Torus {
    /// Distance from the axis to the tube's centre line, mm.
    pub major: f64,
    /// Tube radius, mm.
    pub minor: f64,
}

impl Surface for Torus {
    fn family(&self) -> &'static str {
        "torus"
    }
    fn implicit(&self, p: &Point3<f64>) -> f64 {
        let rho = (p.x * p.x + p.y * p.y).sqrt();
        (rho - self.major).powi(2) + p.z * p.z - self.minor * self.minor
    }
    fn gradient(&self, p: &Point3<f64>) -> Vector3<f64> {
        let rho = (p.x * p.x + p.y * p.y).sqrt().max(1e-300);
        let k = 2.0 * (rho - self.major) / rho;
        Vector3::new(k * p.x, k * p.y, 2.0 * p.z)
    }
    fn derivatives(&self, u: f64, v: f64) -> Derivatives {
        let (su, cu) = u.sin_cos();
        let (sv, cv) = v.sin_cos();
        let (big, r) = (self.major, self.minor);
        let w = big + r * cv;
        Derivatives {
            point: Point3::new(w * cu, w * su, r * sv),
            su: Vector3::new(-w * su, w * cu, 0.0),
            sv: Vector3::new(-r * sv * cu, -r * sv * su, r * cv),
            suu: Vector3::new(-w * cu, -w * su, 0.0),
            suv: Vector3::new(r * sv * su, -r * sv * cu, 0.0),
            svv: Vector3::new(-r * cv * cu, -r * cv * su, -r * sv),
        }
    }
    fn default_domain(&self) -> Domain {
        Domain { u: (0.0, TAU), v: (0.0, TAU), u_periodic: true, v_periodic: true }
    }
}
