//! Sphere `x² + y² + z² = r²`, `s(u,v) = (r cos u cos v, r sin u cos v, r sin v)`.

use nalgebra::{Point3, Vector3};

use crate::geometry::surface::{Derivatives, Domain, Surface};
use crate::geometry::surfaces::ellipsoid::Ellipsoid;

/// Sphere of radius `radius` about the origin.
#[derive(Clone, Debug)]
pub struct Sphere {
    /// Radius, mm.
    pub radius: f64,
}

impl Sphere {
    fn as_ellipsoid(&self) -> Ellipsoid {
        Ellipsoid { a: self.radius, b: self.radius, c: self.radius }
    }
}

impl Surface for Sphere {
    fn family(&self) -> &'static str {
        "sphere"
    }
    fn implicit(&self, p: &Point3<f64>) -> f64 {
        p.coords.norm_squared() - self.radius * self.radius
    }
    fn gradient(&self, p: &Point3<f64>) -> Vector3<f64> {
        2.0 * p.coords
    }
    fn derivatives(&self, u: f64, v: f64) -> Derivatives {
        self.as_ellipsoid().derivatives(u, v)
    }
    fn default_domain(&self) -> Domain {
        self.as_ellipsoid().default_domain()
    }
}
