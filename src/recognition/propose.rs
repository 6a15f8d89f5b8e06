//! The next best touch (ours): where a further touch would best separate the hypotheses that
//! remain after the touches so far.
//!
//! **Hypotheses.** Every refined joint placement of every model ([`JointRecognition`]),
//! weighted by the posterior of its fit ratio ([`ConfidenceParams::posterior`] over all the
//! placements, the same error model as the answer's confidence); at most
//! [`ProposeParams::hypotheses`] of them, lighter ones than [`ProposeParams::min_weight`]
//! dropped.
//!
//! **Candidate touches.** Surface points of the leading hypothesis (its model's table
//! vertices, under its pose, in the sensor frame), reachable from the side already touched:
//! the outward normal there within [`ProposeParams::max_angle_deg`] of the mean outward
//! normal of the touches so far, and farther than [`ProposeParams::min_distance_mm`] from
//! every contact so far.
//!
//! **What a touch there would measure, under each hypothesis.** Probing the point `x` along
//! its normal, hypothesis `h` (model `M_h`, pose `P_h`) predicts the surface at signed offset
//! `s_h` from `x` along the normal (`P_h x` against `M_h`'s closest point, capped at
//! [`ProposeParams::cap_mm`]) with normal `ν_h` there. The measurement is modelled as Gaussian
//! around the prediction, `σ` mm in offset ([`ProposeParams::sigma_mm`]) and `σ_n` in the
//! normal ([`ProposeParams::sigma_normal`]).
//!
//! **Criterion.** The expected information gain of the touch about which hypothesis holds,
//! the mutual information between hypothesis and measurement. For a mixture of Gaussians of
//! equal covariance it has the lower bound `I ≥ −Σ_h w_h log₂ Σ_k w_k exp(−D_hk)` with the
//! Bhattacharyya distance `D_hk = ((s_h − s_k)/σ)² / 8 + (|ν_h − ν_k|/σ_n)² / 8` (Kolchinsky &
//! Tracey 2017), which is 0 where all hypotheses agree and the entropy of the weights where
//! every pair is told apart. The proposal is the candidate with the largest bound (ties to the
//! one farthest from the touches so far). When the stop rule has decided, or one hypothesis
//! carries [`JointParams::decide`] of the weight, nothing is proposed.

use std::borrow::Borrow;

use nalgebra::{Isometry3, Point3, Vector3};
use serde::{Deserialize, Serialize};

use super::confidence::ConfidenceParams;
use super::joint::{JointParams, JointRecognition};
use super::model::Model;

/// How the next touch is chosen (see the module docs).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ProposeParams {
    /// Most candidate points on the leading hypothesis.
    pub candidates: usize,
    /// Most hypotheses weighed.
    pub hypotheses: usize,
    /// Hypotheses lighter than this are dropped.
    pub min_weight: f64,
    /// Reachable: the outward normal within this of the touches' mean outward normal, degrees.
    pub max_angle_deg: f64,
    /// A candidate closer than this to a contact so far is not proposed, mm.
    pub min_distance_mm: f64,
    /// Measurement uncertainty of the surface offset, mm.
    pub sigma_mm: f64,
    /// Measurement uncertainty of the normal (chord length of unit vectors, ≈ radians).
    pub sigma_normal: f64,
    /// Predicted offsets are capped at this, mm (beyond, the touch lands elsewhere anyway).
    pub cap_mm: f64,
}

impl Default for ProposeParams {
    fn default() -> Self {
        ProposeParams {
            candidates: 1500,
            hypotheses: 24,
            min_weight: 1e-3,
            max_angle_deg: 80.0,
            min_distance_mm: 10.0,
            sigma_mm: 1.0,
            sigma_normal: 0.1,
            cap_mm: 20.0,
        }
    }
}

/// One weighed hypothesis: a model and a pose.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Hypothesis {
    /// The model.
    pub model: String,
    /// Its pose, data → model.
    pub model_from_data: Isometry3<f64>,
    /// Its weight (they sum to 1).
    pub weight: f64,
}

/// Where to touch next.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct NextTouch {
    /// The point, sensor frame.
    pub point: Point3<f64>,
    /// The outward surface normal there (the probe approaches along its opposite), sensor
    /// frame.
    pub normal: Vector3<f64>,
    /// The same point on the leading model.
    pub point_model: Point3<f64>,
    /// Its outward normal on the leading model.
    pub normal_model: Vector3<f64>,
    /// The models whose hypotheses a touch there tells apart from the leading one (the leading
    /// model itself when its other placements are told apart).
    pub separates: Vec<String>,
    /// The expected information gain, bits (lower bound; at most `entropy_bits`).
    pub expected_gain_bits: f64,
}

/// The answer of `tactus propose`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Proposal {
    /// The leading hypothesis's model.
    pub leading: String,
    /// The hypotheses weighed, heaviest first.
    pub hypotheses: Vec<Hypothesis>,
    /// Their entropy, bits.
    pub entropy_bits: f64,
    /// Whether nothing more is needed (the stop rule, or one hypothesis with nearly all weight).
    pub decided: bool,
    /// Where to touch next; `None` when decided or when no reachable point was found.
    pub next: Option<NextTouch>,
    /// Why nothing is proposed.
    pub reason: Option<String>,
}

impl Proposal {
    /// One paragraph in words.
    pub fn summary(&self) -> String {
        match (&self.next, &self.reason) {
            (Some(n), _) => format!(
                "touch next at [{:.1}, {:.1}, {:.1}] mm (sensor frame), approaching against the normal [{:.3}, {:.3}, {:.3}]: it separates {} from the leading placement of {} (expected gain {:.2} of {:.2} bits over {} hypotheses)",
                n.point.x,
                n.point.y,
                n.point.z,
                n.normal.x,
                n.normal.y,
                n.normal.z,
                separated(&n.separates, &self.leading),
                self.leading,
                n.expected_gain_bits,
                self.entropy_bits,
                self.hypotheses.len()
            ),
            (None, Some(why)) => format!("no touch proposed: {why}"),
            (None, None) => "no touch proposed".to_string(),
        }
    }
}

/// The hypotheses a touch tells apart from the leading one, in words.
fn separated(separates: &[String], leading: &str) -> String {
    let mut parts: Vec<String> = separates.iter().filter(|s| *s != leading).cloned().collect();
    if separates.iter().any(|s| s == leading) {
        parts.push(format!("the other placements of {leading}"));
    }
    if parts.is_empty() { "nothing".to_string() } else { parts.join(", ") }
}

/// Proposes the next touch after the joint recognition `j` (see the module docs).
pub fn propose<M: Borrow<Model> + Sync>(
    models: &[M],
    j: &JointRecognition,
    confidence: &ConfidenceParams,
    joint: &JointParams,
    params: &ProposeParams,
) -> Proposal {
    // Every placement of every model, weighed by the posterior of its fit ratio.
    let mut all: Vec<(String, Isometry3<f64>, f64)> = Vec::new();
    for m in &j.models {
        let Some(floor) = m.floor_mm else { continue };
        for p in &m.placements {
            all.push((m.name.clone(), p.model_from_data, p.error / floor.max(1e-300)));
        }
    }
    let ratios: Vec<Option<f64>> = all.iter().map(|h| Some(h.2)).collect();
    let (w, _) = confidence.posterior(&ratios);
    let total: f64 = w.iter().sum();
    let mut hyps: Vec<Hypothesis> = all
        .into_iter()
        .zip(&w)
        .map(|((model, pose, _), w)| Hypothesis { model, model_from_data: pose, weight: if total > 0.0 { w / total } else { 0.0 } })
        .collect();
    hyps.sort_by(|a, b| b.weight.total_cmp(&a.weight));
    hyps.retain(|h| h.weight >= params.min_weight);
    hyps.truncate(params.hypotheses.max(1));
    let kept: f64 = hyps.iter().map(|h| h.weight).sum();
    for h in &mut hyps {
        h.weight /= kept.max(1e-300);
    }
    let entropy_bits = -hyps.iter().filter(|h| h.weight > 0.0).map(|h| h.weight * h.weight.log2()).sum::<f64>();
    let leading = hyps.first().map(|h| h.model.clone()).unwrap_or_default();
    let mut out = Proposal { leading: leading.clone(), hypotheses: hyps.clone(), entropy_bits, decided: false, next: None, reason: None };
    if hyps.is_empty() {
        out.reason = Some("no model has a placement for the touches so far".to_string());
        return out;
    }
    if j.decided || hyps[0].weight >= joint.decide {
        out.decided = true;
        out.reason = Some(format!(
            "decided: {} at one placement carries {:.3} of the weight{}",
            leading,
            hyps[0].weight,
            if j.decided { ", and the stop rule is met" } else { "" }
        ));
        return out;
    }
    let find = |name: &str| models.iter().map(Borrow::borrow).find(|m: &&Model| m.name == name);
    let Some(lead_model) = find(&leading) else {
        out.reason = Some(format!("the leading model {leading} is not in the database given"));
        return out;
    };
    let lead_pose = hyps[0].model_from_data;
    let sensor_from_lead = lead_pose.inverse();
    // The touches so far: contacts and mean outward normal, sensor frame.
    let contacts: Vec<Point3<f64>> = j.best().map(|b| b.contacts_model.iter().map(|c| sensor_from_lead * c).collect()).unwrap_or_default();
    let mut mean_normal = Vector3::zeros();
    for c in j.best().map(|b| b.contacts_model.clone()).unwrap_or_default() {
        if let Some((_, n)) = lead_model.closest_point(&c) {
            mean_normal += sensor_from_lead.rotation * n;
        }
    }
    let mean_normal = mean_normal.try_normalize(1e-9);
    let cos_max = params.max_angle_deg.to_radians().cos();
    let entries = &lead_model.table.entries;
    let step = (entries.len() / params.candidates.max(1)).max(1);
    let hyp_models: Vec<Option<&Model>> = hyps.iter().map(|h| find(&h.model)).collect();
    let (s2, n2) = (params.sigma_mm.max(1e-6).powi(2), params.sigma_normal.max(1e-6).powi(2));
    let mut best: Option<(f64, f64, NextTouch)> = None;
    for e in entries.iter().step_by(step) {
        let Some(frame) = lead_model.frame_at(e.site) else { continue };
        let (pm, nm) = (frame.point, frame.normal);
        let x = sensor_from_lead * pm;
        let nx = sensor_from_lead.rotation * nm;
        if let Some(mn) = mean_normal
            && nx.dot(&mn) < cos_max
        {
            continue;
        }
        let nearest = contacts.iter().map(|c| (c - x).norm()).fold(f64::INFINITY, f64::min);
        if nearest < params.min_distance_mm {
            continue;
        }
        // Each hypothesis's predicted offset and normal at x.
        let predictions: Vec<(f64, Vector3<f64>)> = hyps
            .iter()
            .zip(&hyp_models)
            .map(|(h, m)| {
                let Some(m) = m else { return (params.cap_mm, nx) };
                let y = h.model_from_data * x;
                match m.closest_point(&y) {
                    Some((c, n)) => ((n.dot(&(y - c))).clamp(-params.cap_mm, params.cap_mm), h.model_from_data.rotation.inverse() * n),
                    None => (params.cap_mm, nx),
                }
            })
            .collect();
        let bhattacharyya =
            |a: &(f64, Vector3<f64>), b: &(f64, Vector3<f64>)| ((a.0 - b.0).powi(2) / s2 + (a.1 - b.1).norm_squared() / n2) / 8.0;
        let mut gain = 0.0;
        for (h, ph) in hyps.iter().zip(&predictions) {
            let inner: f64 = hyps.iter().zip(&predictions).map(|(k, pk)| k.weight * (-bhattacharyya(ph, pk)).exp()).sum();
            gain -= h.weight * inner.max(1e-300).log2();
        }
        let gain = gain.clamp(0.0, entropy_bits);
        let better = match &best {
            None => true,
            Some((g, d, _)) => gain > *g + 1e-9 || ((gain - *g).abs() <= 1e-9 && nearest > *d),
        };
        if better {
            let mut separates: Vec<String> = Vec::new();
            for (h, ph) in hyps.iter().zip(&predictions).skip(1) {
                if bhattacharyya(&predictions[0], ph) * 8.0 > 4.0 && !separates.contains(&h.model) {
                    separates.push(h.model.clone());
                }
            }
            best = Some((
                gain,
                nearest,
                NextTouch { point: x, normal: nx, point_model: pm, normal_model: nm, separates, expected_gain_bits: gain },
            ));
        }
    }
    match best {
        Some((_, _, n)) => out.next = Some(n),
        None => out.reason = Some("no reachable surface point of the leading hypothesis away from the touches so far".to_string()),
    }
    out
}
