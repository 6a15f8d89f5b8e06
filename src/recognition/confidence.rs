//! How far to trust an answer (ours; METHOD §7): the floor a right registration should reach,
//! the open-set rule ("unknown"), and a confidence that is the probability of the answer under
//! a documented model of registration error.
//!
//! **Floor.** A right model should fit the touch to its noise: [`noise_floor_mm`] from the
//! touch's own scatter. A model cannot fit better than it is made: a mesh deviates from the
//! smooth object by its chord error (`k ℓ² / 8` for edges of length `ℓ` on a surface of
//! curvature `k`), and any registration stops at a numerical resolution. The floor of model
//! `m` on a touch is `floor_m = max(noise floor, precision_m)` ([`model_precision_mm`]), so it
//! never collapses to 0 on a noise-free touch.
//!
//! **Fit ratio.** `z_m = error_m / floor_m`: near 1 for the touched model at its true placement.
//!
//! **Model of the ratios.** For the touched model, the search either finds the true placement
//! (probability `1 − search_miss`), and then `ln z` is normal with mean `right_log_mean` and
//! deviation `right_log_sd` (one-sided: a fit better than typical is no evidence against the
//! model), or it misses, and then `z` looks like a wrong model's. For every other model, `ln z`
//! is normal with mean `wrong_log_mean` and deviation `wrong_log_sd`. The touched object is
//! outside the database with prior `prior_unknown`, otherwise each model is equally likely.
//! Bayes then gives, with `Λ(z) = (1 − miss) N_right(ln z) / N_wrong(ln z) + miss`,
//! `P(m) = π Λ(z_m) / (π_u + Σ_k π Λ(z_k))` and `P(unknown) = π_u / (…)`: two models that fit
//! equally well share the probability, so ties lower it.
//!
//! **Unknown.** When even the best model's ratio is above `unknown_ratio`, nothing fits the
//! touch within its noise and the answer is unknown. The parameters are fitted by
//! `tactus experiment calibrate` on simulated touches, never on the benchmark that reports them
//! (EXPERIMENTS.md, "Confidence").

use serde::{Deserialize, Serialize};

use super::model::{Model, ModelGeometry};

/// The open-set threshold and the error model behind the confidence (see the module docs). The
/// defaults were fitted by `tactus experiment calibrate` (EXPERIMENTS.md, "Confidence").
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ConfidenceParams {
    /// Answer unknown when the best model's fit ratio exceeds this (`0` = always name a model).
    pub unknown_ratio: f64,
    /// Prior probability that the touched object is not in the database.
    pub prior_unknown: f64,
    /// Touched model, true placement found: mean of `ln z`.
    pub right_log_mean: f64,
    /// Its standard deviation.
    pub right_log_sd: f64,
    /// Probability that the touched model's search misses the true placement.
    pub search_miss: f64,
    /// Any other model: mean of `ln z`.
    pub wrong_log_mean: f64,
    /// Its standard deviation.
    pub wrong_log_sd: f64,
    /// Numerical resolution of a registration, as a fraction of the model's size (the lower
    /// bound of the floor beside a mesh's chord error).
    pub relative_precision: f64,
}

impl Default for ConfidenceParams {
    /// Fitted by `tactus experiment calibrate --models ../shared/meshes --touches 4 --noise
    /// 0.1,0.2,0.3 --seed 2012` (EXPERIMENTS.md, "Confidence"): our own simulated touches,
    /// never the benchmark's.
    fn default() -> Self {
        ConfidenceParams {
            unknown_ratio: 1.3,
            prior_unknown: 0.1,
            right_log_mean: -0.241,
            right_log_sd: 0.333,
            search_miss: 1e-4,
            wrong_log_mean: 1.401,
            wrong_log_sd: 0.414,
            relative_precision: 2e-5,
        }
    }
}

impl ConfidenceParams {
    /// Never answer unknown (the method names the best-fitting model whatever its error).
    pub fn always_name() -> ConfidenceParams {
        ConfidenceParams { unknown_ratio: 0.0, ..ConfidenceParams::default() }
    }

    /// The likelihood ratio `Λ(z)` of "this is the touched model" against "this is another
    /// model", for a fit ratio `z > 0` (see the module docs).
    pub fn likelihood_ratio(&self, z: f64) -> f64 {
        if z.is_nan() || z <= 0.0 || !z.is_finite() {
            return self.search_miss.clamp(0.0, 1.0);
        }
        // One-sided: a fit better than typical counts as typical.
        let x_right = z.ln().max(self.right_log_mean);
        let x_wrong = z.ln();
        let (sr, sw) = (self.right_log_sd.max(1e-6), self.wrong_log_sd.max(1e-6));
        let log_right = -0.5 * ((x_right - self.right_log_mean) / sr).powi(2) - sr.ln();
        let log_wrong = -0.5 * ((x_wrong - self.wrong_log_mean) / sw).powi(2) - sw.ln();
        let miss = self.search_miss.clamp(0.0, 1.0);
        (1.0 - miss) * (log_right - log_wrong).min(700.0).exp() + miss
    }

    /// The posterior of each model from its fit ratio (`None`: not registered, probability 0),
    /// and of "not in the database"; they sum to 1.
    pub fn posterior(&self, ratios: &[Option<f64>]) -> (Vec<f64>, f64) {
        let n = ratios.len().max(1) as f64;
        let prior_u = self.prior_unknown.clamp(0.0, 1.0);
        let prior_m = (1.0 - prior_u) / n;
        let weights: Vec<f64> = ratios.iter().map(|z| z.map_or(0.0, |z| prior_m * self.likelihood_ratio(z))).collect();
        let total = prior_u + weights.iter().sum::<f64>();
        if total.is_nan() || total <= 0.0 || !total.is_finite() {
            // Only possible with prior_unknown = 0 and no registration: nothing to believe in.
            return (vec![0.0; ratios.len()], 1.0);
        }
        (weights.iter().map(|w| w / total).collect(), prior_u / total)
    }
}

/// The best error a registration onto `model` can reach on a noise-free touch, mm: on a mesh
/// the median chord error `k_max ℓ² / 8` over its table (`ℓ` the mean edge length, `k_max` the
/// larger principal curvature magnitude), at least `relative_precision × size`.
pub fn model_precision_mm(model: &Model, params: &ConfidenceParams) -> f64 {
    let resolution = params.relative_precision.max(0.0) * model.size_mm();
    match &model.geometry {
        ModelGeometry::ClosedForm(_) => resolution,
        // The median is the table's, computed once per model (`LookupTable::median_chord_error`).
        ModelGeometry::Mesh(mesh) => model.table.median_chord_error(mesh.mean_edge_length()).map_or(resolution, |m| m.max(resolution)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn likelihood_ratio_falls_with_the_fit_ratio() {
        let p = ConfidenceParams::default();
        let at_floor = p.likelihood_ratio(1.0);
        assert!(at_floor > 5.0, "a fit at the noise floor is strong evidence: {at_floor}");
        assert!(p.likelihood_ratio(0.5) >= at_floor, "one-sided: a better fit is no evidence against");
        assert!(p.likelihood_ratio(1.5) < at_floor && p.likelihood_ratio(3.0) < p.likelihood_ratio(1.5));
        assert!(p.likelihood_ratio(10.0) < 1.0, "a fit ten times the floor is evidence against");
        assert!((p.likelihood_ratio(f64::INFINITY) - p.search_miss).abs() < 1e-12);
    }

    #[test]
    fn posterior_sums_to_one_and_ties_share() {
        let p = ConfidenceParams::default();
        let (alone, u1) = p.posterior(&[Some(1.0), Some(4.0), None]);
        assert!((alone.iter().sum::<f64>() + u1 - 1.0).abs() < 1e-12);
        assert_eq!(alone[2], 0.0);
        assert!(alone[0] > 0.9, "{alone:?}");
        let (tied, u2) = p.posterior(&[Some(1.0), Some(1.0), None]);
        assert!((tied[0] - tied[1]).abs() < 1e-12 && tied[0] < 0.5 && tied[0] > 0.45, "{tied:?}");
        assert!((tied.iter().sum::<f64>() + u2 - 1.0).abs() < 1e-12);
        let (none, u3) = p.posterior(&[Some(6.0), Some(8.0)]);
        // At most π_u / (π_u + (1 − π_u) miss): the touched model's search may have missed.
        assert!(u3 > 0.7 && none[0] < 0.15, "nothing fits: {none:?} {u3}");
        let (empty, u4) = p.posterior(&[None, None]);
        assert_eq!((empty, u4), (vec![0.0, 0.0], 1.0));
    }
}
