//! Whether a registration's residuals look like the sensor's noise (ours).
//!
//! A registration's error says how far the data points lie from the model on average; the
//! touch's noise floor ([`super::recognize::noise_floor_mm`]) says how far they should. Both are
//! estimated from the same few dozen points, so a right fit's ratio of the two spreads by about
//! a tenth, and a wrong model can fit as close. What tells them apart is the shape of the
//! residuals along each curve: the sensor's noise is independent from sample to sample, while
//! a wrong surface leaves a misfit that changes slowly along the curve (a bulge, a tilt, a
//! curvature too high). The statistic is the one of Durbin and Watson (1950), pooled over the
//! three curves and scaled so that independent noise gives 1:
//!
//! `W = (Σ (r_{i+1} − r_i)² / 2 Σ (n_c − 1)) / (Σ r_i² / n)`,
//!
//! `r_i` the signed distances (along the model's outward normal) of one curve's points in arc
//! order, `n_c` a curve's points, `n` all of them. A smooth misfit adds to the denominator and
//! hardly to the numerator, so it pulls `W` below 1; a right fit stays near 1 within about
//! `2/√n` (±0.25 for 63 points).

use nalgebra::{Isometry3, Point3};

use super::model::Model;
use crate::touch::ContactEstimate;

/// The smallest number of points per curve that enter the statistic: fewer say nothing about
/// how the residuals change along it.
pub const MIN_CURVE_POINTS: usize = 5;

/// The residuals' whiteness `W` of the registration `model_from_data` of the touch behind
/// `estimate` onto `model` (see the module's documentation): about 1 when the residuals are
/// independent noise, below it when a smooth misfit dominates them. `None` when no curve has
/// [`MIN_CURVE_POINTS`], a point has no closest point on the model, or every residual is zero.
/// Costs one closest-point query per data point.
pub fn residual_whiteness(model: &Model, estimate: &ContactEstimate, model_from_data: &Isometry3<f64>) -> Option<f64> {
    let residuals = signed_residuals(model, estimate, model_from_data)?;
    whiteness(&residuals)
}

/// The signed distance of every data point of `estimate` under `model_from_data` to `model`,
/// grouped by curve and each curve in arc order.
fn signed_residuals(model: &Model, estimate: &ContactEstimate, model_from_data: &Isometry3<f64>) -> Option<Vec<Vec<f64>>> {
    let r = estimate.data_from_local();
    let mut curves: Vec<Vec<(f64, f64)>> = vec![Vec::new(); 3];
    for ((q, &c), &arc) in estimate.local_points.iter().zip(&estimate.point_curve).zip(&estimate.point_arc) {
        let data = estimate.contact + r * nalgebra::Vector3::new(q[0], q[1], q[2]);
        let p: Point3<f64> = model_from_data * data;
        let (closest, normal) = model.closest_point(&p)?;
        let d = (p - closest).dot(&normal);
        if !d.is_finite() {
            return None;
        }
        curves.get_mut(usize::from(c))?.push((arc, d));
    }
    Some(
        curves
            .into_iter()
            .map(|mut c| {
                c.sort_by(|a, b| a.0.total_cmp(&b.0));
                c.into_iter().map(|(_, d)| d).collect()
            })
            .collect(),
    )
}

/// `W` of residuals grouped by curve, each in arc order; curves of fewer than
/// [`MIN_CURVE_POINTS`] are left out.
pub fn whiteness(curves: &[Vec<f64>]) -> Option<f64> {
    let (mut diff, mut pairs, mut sq, mut n) = (0.0, 0usize, 0.0, 0usize);
    for c in curves.iter().filter(|c| c.len() >= MIN_CURVE_POINTS) {
        diff += c.windows(2).map(|w| (w[1] - w[0]).powi(2)).sum::<f64>();
        pairs += c.len() - 1;
        sq += c.iter().map(|r| r * r).sum::<f64>();
        n += c.len();
    }
    (n > 0 && sq > 0.0).then(|| (diff / (2.0 * pairs as f64)) / (sq / n as f64))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A deterministic stand-in for independent noise (a linear congruential generator).
    fn noise(seed: u64, n: usize) -> Vec<f64> {
        let mut s = seed;
        (0..n)
            .map(|_| {
                s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                ((s >> 11) as f64 / (1u64 << 53) as f64) - 0.5
            })
            .collect()
    }

    #[test]
    fn independent_noise_is_near_one_and_a_smooth_misfit_pulls_it_down() {
        // 3 curves of 21 points, uniform noise of half-width 0.1 mm.
        let white: Vec<Vec<f64>> = (0..3).map(|c| noise(c + 7, 21).iter().map(|x| 0.2 * x).collect()).collect();
        let w = whiteness(&white).unwrap();
        assert!((0.6..1.4).contains(&w), "{w}");
        // The same noise plus a bow along each curve as large as the noise's RMS.
        let bowed: Vec<Vec<f64>> = white
            .iter()
            .map(|c| c.iter().enumerate().map(|(i, x)| x + 0.06 * (((i as f64 - 10.0) / 10.0).powi(2) * 3.0 - 1.0)).collect())
            .collect();
        let b = whiteness(&bowed).unwrap();
        assert!(b < 0.7 * w, "{b} against {w}");
        // A pure misfit without noise: far below.
        let smooth: Vec<Vec<f64>> = (0..3).map(|_| (0..21).map(|i| (i as f64 / 20.0 * 3.0).sin()).collect()).collect();
        assert!(whiteness(&smooth).unwrap() < 0.05);
        // Alternating signs, the most rapid change: every difference twice the residual, so 2.
        let alternating: Vec<Vec<f64>> = (0..3).map(|_| (0..21).map(|i| if i % 2 == 0 { 0.1 } else { -0.1 }).collect()).collect();
        let a = whiteness(&alternating).unwrap();
        assert!((a - 2.0).abs() < 1e-12, "{a}");
    }

    #[test]
    fn short_curves_are_left_out_and_nothing_to_measure_is_none() {
        assert_eq!(whiteness(&[vec![0.1, -0.1, 0.1, -0.1]]), None);
        assert_eq!(whiteness(&[vec![0.0; 10]]), None);
        let with_short = whiteness(&[vec![0.1, -0.1, 0.1, -0.1, 0.1], vec![5.0, 5.0]]).unwrap();
        assert!((with_short - whiteness(&[vec![0.1, -0.1, 0.1, -0.1, 0.1]]).unwrap()).abs() < 1e-15);
    }
}
