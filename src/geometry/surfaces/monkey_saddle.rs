//! Monkey saddle `z = x³ − 3xy²`, `s(u,v) = (u, v, u³ − 3uv²)`.

use nalgebra::{Point3, Vector3};

use crate::geometry::surface::{Derivatives, Domain, Surface};

/// The monkey saddle (no parameters).
#[derive(Clone, Debug)]
pub struct MonkeySaddle;

impl Surface for MonkeySaddle {
    fn family(&self) -> &'static str {
        "monkey_saddle"
    }
    fn implicit(&self, p: &Point3<f64>) -> f64 {
        p.x.powi(3) - 3.0 * p.x * p.y * p.y - p.z
    }
    fn gradient(&self, p: &Point3<f64>) -> Vector3<f64> {
        Vector3::new(3.0 * p.x * p.x - 3.0 * p.y * p.y, -6.0 * p.x * p.y, -1.0)
    }
    fn derivatives(&self, u: f64, v: f64) -> Derivatives {
        Derivatives {
            point: Point3::new(u, v, u.powi(3) - 3.0 * u * v * v),
            su: Vector3::new(1.0, 0.0, 3.0 * u * u - 3.0 * v * v),
            sv: Vector3::new(0.0, 1.0, -6.0 * u * v),
            suu: Vector3::new(0.0, 0.0, 6.0 * u),
            suv: Vector3::new(0.0, 0.0, -6.0 * v),
            svv: Vector3::new(0.0, 0.0, -6.0 * u),
        }
    }
    fn default_domain(&self) -> Domain {
        Domain { u: (-1.0, 1.0), v: (-1.0, 1.0), u_periodic: false, v_periodic: false }
    }
    fn symmetries(&self) -> Vec<nalgebra::Matrix3<f64>> {
        // D3: three turns about z, each also composed with the half-turn about y
        // ((x, y, z) → (−x, y, −z) maps z = x³ − 3xy² onto itself).
        let flip = nalgebra::Matrix3::from_diagonal(&nalgebra::Vector3::new(-1.0, 1.0, -1.0));
        let turns = crate::geometry::surface::z_rotations(3);
        turns.iter().copied().chain(turns.iter().map(|r| r * flip)).collect()
    }
}
