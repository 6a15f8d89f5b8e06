//! Joint recognition of several touches on one object that did not move (ours; the method's
//! authors name "keep touching until the object is known" as the way out of ambiguous
//! touches, METHOD §7).
//!
//! The touches are in one sensor frame, so a model explains them only with **one** rigid pose
//! `data → model`. Each touch is first recognized on its own ([`recognize_with`]); its
//! hypotheses per model are the placements that single recognition found: the full searches'
//! registrations and the screened placements that fit nearly as well as the best one. Two
//! touches' hypotheses are combined where they are geometrically consistent — the distance
//! between the two contacts and the angles between the normals and the line joining the
//! contacts (a point-pair feature) are the same in the sensor frame and on the model, within
//! [`JointParams::pair_distance_mm`] and [`JointParams::pair_angle_deg`] — and each consistent
//! pair gives a pose from its two oriented points. Every pose (the single-touch placements
//! and the pairs') is checked against the other touches' contacts (one distance query each),
//! scored on a subset of every touch's points, and the best few are refined by rigid
//! point-to-plane ICP on all the points of all the touches. The best refined pose is the
//! model's joint placement; its mean distance over every point is the model's joint error.
//!
//! The answer follows the single-touch rules ([`ConfidenceParams`]): the joint error over the
//! mean of the touches' floors is the fit ratio; "unknown" when even the best is above the
//! open-set threshold, and then, when each touch alone was fitted, the reason says that no
//! single pose explains them (the object moved, or two objects were touched). The stop rule:
//! [`JointRecognition::decided`] when the answer's confidence (or that of "unknown") reaches
//! [`JointParams::decide`], and the named model's location is determined (or, for "unknown",
//! at least two touches agree: one touch's search can miss).

use std::borrow::Borrow;
use std::sync::atomic::Ordering;
use std::time::Instant;

use nalgebra::{Isometry3, Matrix3, Point3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use super::confidence::ConfidenceParams;
use super::model::{Model, ModelGeometry};
use super::recognize::{
    INDISTINGUISHABLE_FRACTION, LOCATION_DETERMINED_MM, ModelStatus, Progress, Recognition, RecognizeParams, best_first,
    exact_mean_distance, recognize_with, tied_with_first,
};
use super::search::{pose_error_points, refine_pose_points};
use super::superposition::ClosedFormDistance;
use crate::geometry::surfaces::ClosedFormSpec;
use crate::touch::{EstimateError, Touch};
use crate::trace::Site;

/// How several touches are combined (see the module docs).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct JointParams {
    /// Most screened placements per touch and model taken as hypotheses (besides the full
    /// searches), best screened first, among those within `hypothesis_ratio` of the best.
    /// After a last-resort scan only the first `WidenParams::scan_prefilter` (800) screened
    /// scores in order are exact (the others may be ∞: [`crate::recognition::recognize::screen`]);
    /// the rescored ones among them are scores over every point, which can rank after uncut
    /// subset scores, so a value up to `scan_prefilter − scan_rescore` (736) sees what an
    /// exhaustive screening would give.
    pub per_touch: usize,
    /// A screened placement is a hypothesis when its score is at most this multiple of the
    /// touch's best on that model (or within two floors of it).
    pub hypothesis_ratio: f64,
    /// Two placements are consistent when the distance between their contacts on the model
    /// and in the sensor frame differ by at most this, mm (the lookup's thinning and the
    /// screening's short refinement leave a placement a few mm off on flat ground).
    pub pair_distance_mm: f64,
    /// … and each of the three angles of the point-pair feature by at most this, degrees.
    pub pair_angle_deg: f64,
    /// Most consistent pairs per pair of touches turned into poses (the most consistent first).
    pub pairs: usize,
    /// Every `stride`-th point of every touch enters the score of a pose.
    pub stride: usize,
    /// The best-scored poses refined on every point.
    pub refine_keep: usize,
    /// Iterations of that refinement.
    pub refine_iterations: usize,
    /// The stop rule's threshold on the answer's confidence.
    pub decide: f64,
    /// The error model and open-set threshold of answers from two touches or more (one touch
    /// keeps the single-touch ones): fitted by `tactus experiment multitouch` on simulated
    /// sequences (EXPERIMENTS.md, "Several touches").
    pub confidence: ConfidenceParams,
}

impl Default for JointParams {
    fn default() -> Self {
        JointParams {
            per_touch: 120,
            hypothesis_ratio: 3.0,
            pair_distance_mm: 4.0,
            pair_angle_deg: 15.0,
            pairs: 300,
            stride: 3,
            refine_keep: 8,
            refine_iterations: 30,
            decide: 0.99,
            confidence: JOINT_CONFIDENCE,
        }
    }
}

/// The joint answers' error model, fitted by `tactus experiment multitouch --from
/// docs/calibration/multitouch_shared_meshes.jsonl docs/calibration/multitouch_bundled_meshes.jsonl`
/// on our own simulated sequences (EXPERIMENTS.md, "Several touches"), never on the public sets.
/// Against the single-touch model: wrong models fit several touches under one pose far worse
/// (`wrong_log_mean` 1.91 against 1.40), and the joint search misses more often (`search_miss`
/// 0.04: a noisy bowl and teddy bear of the simulated sequences), so an "unknown" is never
/// 99% sure.
pub const JOINT_CONFIDENCE: ConfidenceParams = ConfidenceParams {
    unknown_ratio: 1.7,
    prior_unknown: 0.1,
    right_log_mean: -0.5,
    right_log_sd: 0.2735,
    search_miss: 0.0385,
    wrong_log_mean: 1.9052,
    wrong_log_sd: 0.3486,
    relative_precision: 2e-5,
};

/// One pose of a model explaining every touch so far.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct JointPlacement {
    /// The pose, data (sensor) → model.
    pub model_from_data: Isometry3<f64>,
    /// Mean distance of every point of every touch to the model under the pose, mm.
    pub error: f64,
    /// Each touch's own mean distance under the pose, mm.
    pub touch_errors: Vec<f64>,
    /// Each touch's contact under the pose, model frame.
    pub contacts_model: Vec<Point3<f64>>,
}

/// A model's joint result.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct JointModelResult {
    /// The model's name.
    pub name: String,
    /// `Ok`, or `NoCandidates` when no pose was found, `Cancelled`.
    pub status: ModelStatus,
    /// Refined placements, best first, at least a millimetre or a few degrees apart.
    pub placements: Vec<JointPlacement>,
    /// Poses scored (single-touch placements and consistent pairs).
    pub hypotheses: usize,
    /// Consistent pairs of single-touch placements found.
    pub consistent_pairs: usize,
    /// Distance queries spent combining (the single-touch recognitions' are apart).
    pub evaluations: u64,
    /// The mean of the touches' floors for this model, mm.
    pub floor_mm: Option<f64>,
    /// How far a contact can move along the least constrained rigid motion of the best
    /// placement before the fit worsens by the tie margin, mm (linearized, see
    /// [`slack_mm`]): large where the touches leave a motion free (three touches on a surface
    /// of revolution turn about its axis), at most the model's size (no two placements on it put
    /// a contact farther apart). For a single touch, its recognition's
    /// ([`crate::recognition::ModelResult::slack_mm`]: the winner's, `None` for the others).
    #[serde(default)]
    pub slack_mm: Option<f64>,
    /// Probability that this model is the touched object.
    pub confidence: f64,
    /// Seconds spent combining on this model.
    pub seconds: f64,
}

impl JointModelResult {
    /// The best placement.
    pub fn best(&self) -> Option<&JointPlacement> {
        self.placements.first()
    }

    /// Its error, mm.
    pub fn error(&self) -> Option<f64> {
        self.best().map(|p| p.error)
    }

    /// The error over the floor.
    pub fn fit_ratio(&self) -> Option<f64> {
        Some(self.error()? / self.floor_mm?.max(1e-300))
    }

    /// The largest distance, mm, between the best placement's contact of any touch and the
    /// same touch's contact under another placement whose error is within `tolerance_mm`, or
    /// along the best placement's least constrained motion ([`JointModelResult::slack_mm`]).
    pub fn location_spread_mm(&self, tolerance_mm: f64) -> Option<f64> {
        let best = self.best()?;
        let apart = self
            .placements
            .iter()
            .filter(|p| p.error <= best.error + tolerance_mm)
            .flat_map(|p| p.contacts_model.iter().zip(&best.contacts_model).map(|(a, b)| (a - b).norm()))
            .fold(0.0, f64::max);
        Some(apart.max(self.slack_mm.unwrap_or(0.0)))
    }
}

/// The recognition of a sequence of touches on one still object, after the first `touches`.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct JointRecognition {
    /// How many touches it combines.
    pub touches: usize,
    /// Per model, best first.
    pub models: Vec<JointModelResult>,
    /// The named model, `None` when unknown.
    pub recognized: Option<String>,
    /// Why none is named.
    pub unknown: Option<String>,
    /// Probability that the answer is right.
    pub confidence: f64,
    /// Probability that the object is none of the models.
    pub p_unknown: f64,
    /// The stop rule's verdict: the answer (or "unknown") is confident enough to act on, and
    /// a named model's location is determined.
    pub decided: bool,
    /// What each touch alone was recognized as (`None`: unknown).
    pub single_answers: Vec<Option<String>>,
    /// Seconds spent combining (the single-touch recognitions' are apart).
    pub seconds: f64,
}

impl JointRecognition {
    /// The result for a model by name.
    pub fn model(&self, name: &str) -> Option<&JointModelResult> {
        self.models.iter().find(|m| m.name == name)
    }

    /// The winner's best placement.
    pub fn best(&self) -> Option<&JointPlacement> {
        self.models.first()?.best()
    }

    /// The winner's fit ratio.
    pub fn fit_ratio(&self) -> Option<f64> {
        self.models.first()?.fit_ratio()
    }

    /// The winner's floor, mm.
    pub fn floor_mm(&self) -> Option<f64> {
        self.models.first()?.floor_mm
    }

    /// Errors closer than this to the best cannot be told apart, mm.
    pub fn indistinguishable_mm(&self) -> Option<f64> {
        let scale = self.floor_mm().or_else(|| self.models.first()?.error())?;
        Some(INDISTINGUISHABLE_FRACTION * scale)
    }

    /// The other models that fit every touch as well as the winner.
    pub fn tied_with(&self) -> Vec<&str> {
        tied_with_first(self.models.iter().map(|m| (m.name.as_str(), m.error())), self.indistinguishable_mm())
    }

    /// How far apart equally good placements of the winner put the contacts, mm.
    pub fn location_spread_mm(&self) -> Option<f64> {
        self.models.first()?.location_spread_mm(self.indistinguishable_mm()?)
    }

    /// Whether the winner's placement is determined ([`LOCATION_DETERMINED_MM`]).
    pub fn location_determined(&self) -> Option<bool> {
        Some(self.location_spread_mm()? <= LOCATION_DETERMINED_MM)
    }

    /// What the answer means, one sentence per line (command line, workbench, Rerun).
    pub fn verdict(&self) -> Vec<String> {
        let mut out = Vec::new();
        let n = self.touches;
        let of = if n == 1 { "1 touch".to_string() } else { format!("{n} touches under one pose") };
        match (&self.recognized, &self.unknown) {
            (Some(name), _) => out.push(format!("answer after {of}: {name}, confidence {:.3}", self.confidence)),
            (None, Some(why)) => out.push(format!("answer after {of}: unknown, {why} (confidence {:.3})", self.confidence)),
            (None, None) => {}
        }
        out.push(if self.decided {
            "decided: confident enough to act on".to_string()
        } else {
            "not decided: touch again (tactus propose says where)".to_string()
        });
        if let (Some(floor), Some(ratio)) = (self.floor_mm(), self.fit_ratio()) {
            out.push(format!(
                "fit: error {ratio:.2} × the noise floor {floor:.4} mm{}",
                self.models.first().map_or(String::new(), |m| format!(" ({})", m.name))
            ));
        }
        let tied = self.tied_with();
        if !tied.is_empty() {
            out.push(format!("tied: {} fit{} as well within the noise", tied.join(", "), if n == 1 { "" } else { " every touch" }));
        }
        match (self.location_determined(), self.location_spread_mm()) {
            (Some(false), Some(spread)) => out.push(format!("location: not determined, equally good placements {spread:.1} mm apart")),
            (Some(true), _) => out.push("location: no equally good placement found elsewhere".to_string()),
            _ => {}
        }
        out
    }

    /// The joint recognition of one touch: its single recognition, restated.
    pub fn from_single(r: &Recognition, touch: &Touch, params: &JointParams) -> JointRecognition {
        let c = r.estimates.first().map(|e| e.contact).unwrap_or_else(|| touch.contact_point());
        let models = r
            .models
            .iter()
            .map(|m| {
                let mut placements: Vec<JointPlacement> = m
                    .searches
                    .iter()
                    .map(|s| &s.registration)
                    .filter(|g| g.error.is_finite())
                    .map(|g| JointPlacement {
                        model_from_data: g.model_from_data,
                        error: g.error,
                        touch_errors: vec![g.error],
                        contacts_model: vec![g.model_from_data * c],
                    })
                    .collect();
                placements.sort_by(|a, b| a.error.total_cmp(&b.error));
                JointModelResult {
                    name: m.name.clone(),
                    status: m.status,
                    placements,
                    hypotheses: m.searches.len(),
                    consistent_pairs: 0,
                    evaluations: m.evaluations(),
                    floor_mm: m.floor_mm,
                    slack_mm: m.slack_mm,
                    confidence: m.confidence,
                    seconds: m.lookup_secs + m.screening_secs + m.search_secs,
                }
            })
            .collect();
        let mut j = JointRecognition {
            touches: 1,
            models,
            recognized: r.recognized.clone(),
            unknown: r.unknown.clone(),
            confidence: r.confidence,
            p_unknown: r.p_unknown,
            decided: false,
            single_answers: vec![r.recognized.clone()],
            seconds: 0.0,
        };
        j.decided = j.stop_rule(params);
        j
    }

    fn stop_rule(&self, params: &JointParams) -> bool {
        let cancelled = self.models.iter().any(|m| m.status == ModelStatus::Cancelled);
        // "Unknown" needs a second touch to agree: a single touch's search can miss (the
        // crease touches of the scan), and its unknown would then be final and wrong.
        let settled = match self.recognized {
            Some(_) => self.location_determined() == Some(true),
            None => self.touches >= 2,
        };
        !cancelled && self.confidence >= params.decide && settled
    }

    /// Ranks, states the probabilities and decides (see the module docs).
    fn assess(&mut self, confidence: &ConfidenceParams, params: &JointParams) {
        self.models.sort_by(|a, b| best_first((a.error(), &a.name), (b.error(), &b.name)));
        let cancelled = self.models.iter().any(|m| m.status == ModelStatus::Cancelled);
        let ratios: Vec<Option<f64>> = self.models.iter().map(|m| if cancelled { None } else { m.fit_ratio() }).collect();
        let (posterior, p_unknown) = confidence.posterior(&ratios);
        for (m, p) in self.models.iter_mut().zip(&posterior) {
            m.confidence = *p;
        }
        self.p_unknown = p_unknown;
        let n = self.touches;
        let best = self.models.first().filter(|m| m.status == ModelStatus::Ok && m.error().is_some());
        let (recognized, unknown) = match best {
            _ if cancelled => (None, Some("cancelled before every model was combined".to_string())),
            None if n > 1 && self.single_answers.iter().all(Option::is_some) => (
                None,
                Some(format!(
                    "no single pose of any model explains all {n} touches, though each alone fits a model ({}): no pose puts every contact on a model's surface; the object moved between touches, or they were taken on different objects",
                    self.single_answers.iter().flatten().cloned().collect::<Vec<_>>().join(", ")
                )),
            ),
            None => (None, Some(format!("no model has a placement for each of the {n} touches"))),
            Some(m) => match m.fit_ratio() {
                Some(z) if confidence.unknown_ratio > 0.0 && z > confidence.unknown_ratio => {
                    let limit = confidence.unknown_ratio;
                    let why = if self.single_answers.iter().all(Option::is_some) {
                        format!(
                            "no single pose of any model explains all {n} touches, though each alone fits a model ({}): the best, {}, is at {z:.2} × its floor (the limit is {limit:.2}); the object moved between touches, or they were taken on different objects",
                            self.single_answers.iter().flatten().cloned().collect::<Vec<_>>().join(", "),
                            m.name
                        )
                    } else {
                        let lost: Vec<String> = self
                            .single_answers
                            .iter()
                            .enumerate()
                            .filter(|(_, a)| a.is_none())
                            .map(|(i, _)| format!("touch {}", i + 1))
                            .collect();
                        format!(
                            "no model fits the touches within their noise ({} alone fit{} none): the best, {}, is at {z:.2} × its floor (the limit is {limit:.2})",
                            lost.join(", "),
                            if lost.len() == 1 { "s" } else { "" },
                            m.name
                        )
                    };
                    (None, Some(why))
                }
                _ => (Some(m.name.clone()), None),
            },
        };
        self.confidence = if recognized.is_some() { posterior.first().copied().unwrap_or(0.0) } else { p_unknown };
        self.recognized = recognized;
        self.unknown = unknown;
        self.decided = self.stop_rule(params);
    }
}

/// Recognizes every touch on its own and then every prefix of the sequence jointly: element
/// `k` of the result combines touches `0..=k` (element 0 is the first touch's single
/// recognition). The single recognitions come back beside them. Touches after the first are
/// recognized as [`extend`] does.
pub fn recognize_sequence<M: Borrow<Model> + Sync>(
    models: &[M],
    touches: &[Touch],
    params: &RecognizeParams,
    joint: &JointParams,
    progress: &Progress,
) -> Result<(Vec<Recognition>, Vec<JointRecognition>), (usize, EstimateError)> {
    let mut singles = Vec::new();
    let mut prefixes = Vec::new();
    for k in 0..touches.len() {
        prefixes.push(extend(models, &touches[..=k], &mut singles, params, joint, progress).map_err(|e| (k, e))?);
    }
    Ok((singles, prefixes))
}

/// Adds the last of `touches` to a sequence whose earlier touches are recognized in `singles`:
/// recognizes it (pushing its recognition onto `singles`) and returns the joint answer of all
/// of them. The first touch gets the full single recognition. A later touch is first
/// recognized without the last-resort scan of every table (seconds per touch); only when the
/// joint answer then names no model within its noise is the touch recognized again with the
/// scan and the touches combined again: the other touches' placements already constrain the
/// pose, which the scan would otherwise search for at the cost of ten single touches.
pub fn extend<M: Borrow<Model> + Sync>(
    models: &[M],
    touches: &[Touch],
    singles: &mut Vec<Recognition>,
    params: &RecognizeParams,
    joint: &JointParams,
    progress: &Progress,
) -> Result<JointRecognition, EstimateError> {
    let k = touches.len().saturating_sub(1);
    singles.truncate(k);
    let Some(last) = touches.last() else {
        return Ok(combine(models, touches, singles, params, joint, progress));
    };
    if k > 0 && params.widen.scan_ratio > 0.0 {
        let mut quick = *params;
        quick.widen.scan_ratio = 0.0;
        singles.push(recognize_with(models, last, &quick, progress)?);
        let j = combine(models, touches, singles, params, joint, progress);
        if j.recognized.is_some() || progress.cancel.load(Ordering::Relaxed) {
            return Ok(j);
        }
        singles.pop();
    }
    singles.push(recognize_with(models, last, params, progress)?);
    Ok(combine(models, touches, singles, params, joint, progress))
}

/// The joint recognition of `touches`, each already recognized alone (`singles`, same order).
pub fn combine<M: Borrow<Model> + Sync>(
    models: &[M],
    touches: &[Touch],
    singles: &[Recognition],
    params: &RecognizeParams,
    joint: &JointParams,
    progress: &Progress,
) -> JointRecognition {
    use rayon::prelude::*;
    let start = Instant::now();
    if touches.len() == 1 && singles.len() == 1 {
        return JointRecognition::from_single(&singles[0], &touches[0], joint);
    }
    // The points each single recognition was registered and given its floor on: a densely
    // sampled touch averaged down ([`Touch::coarsened`]).
    let data: Vec<Vec<Point3<f64>>> =
        touches.iter().map(|t| params.estimate.coarsened(t).0.curves.iter().flatten().copied().collect()).collect();
    let results: Vec<JointModelResult> =
        models.par_iter().map(|m| combine_model(m.borrow(), &data, singles, params, joint, progress)).collect();
    let mut j = JointRecognition {
        touches: touches.len(),
        models: results,
        recognized: None,
        unknown: None,
        confidence: 0.0,
        p_unknown: 0.0,
        decided: false,
        single_answers: singles.iter().map(|r| r.recognized.clone()).collect(),
        seconds: 0.0,
    };
    j.assess(&joint.confidence, joint);
    // Touches that all lie within a few of the finest floor fit anything together too
    // ([`crate::recognition::recognize::MIN_SPAN_FLOORS`], as for one touch).
    let all: Vec<&Point3<f64>> = data.iter().flatten().collect();
    let centre = all.iter().fold(Vector3::zeros(), |a, p| a + p.coords) / all.len().max(1) as f64;
    let span = all.iter().map(|p| (p.coords - centre).norm()).fold(0.0, f64::max);
    let finest = j.models.iter().filter(|m| m.error().is_some()).filter_map(|m| m.floor_mm).fold(f64::INFINITY, f64::min);
    let min_span = crate::recognition::recognize::MIN_SPAN_FLOORS;
    if j.recognized.is_some() && finest.is_finite() && joint.confidence.unknown_ratio > 0.0 && span < min_span * finest {
        j.recognized = None;
        j.unknown = Some(format!(
            "the touches span {span:.3e} mm, less than {min_span} times the finest of their floors ({finest:.4} mm): too small to tell the models apart"
        ));
        j.confidence = j.p_unknown;
        j.decided = j.stop_rule(joint);
    }
    j.seconds = start.elapsed().as_secs_f64();
    j
}

/// A single-touch placement as an oriented point pair: sensor contact and normal, their
/// images on the model.
struct Hypothesis {
    pose: Isometry3<f64>,
    contact: Point3<f64>,
    normal: Vector3<f64>,
    on_model: Point3<f64>,
    normal_model: Vector3<f64>,
    score: f64,
}

/// The hypotheses of one touch on one model (see [`JointParams::per_touch`]).
fn hypotheses(model: &Model, r: &Recognition, joint: &JointParams) -> Vec<Hypothesis> {
    let Some(m) = r.model(&model.name) else { return Vec::new() };
    let make = |pose: Isometry3<f64>, side: u8, score: f64| {
        let e = r.estimates.get(side as usize).or(r.estimates.first())?;
        Some(Hypothesis {
            pose,
            contact: e.contact,
            normal: e.normal,
            on_model: pose * e.contact,
            normal_model: pose.rotation * e.normal,
            score,
        })
    };
    let mut out: Vec<Hypothesis> = m
        .searches
        .iter()
        .filter(|s| s.registration.error.is_finite())
        .filter_map(|s| make(s.registration.model_from_data, s.candidate.side, s.registration.error))
        .collect();
    if !m.screened_poses.is_empty() {
        let best = m.screening.iter().copied().filter(|s| s.is_finite()).fold(f64::INFINITY, f64::min);
        let floor = m.floor_mm.unwrap_or(0.0);
        let limit = (joint.hypothesis_ratio * best).max(best + 2.0 * floor);
        let mut order: Vec<usize> = (0..m.screening.len()).filter(|&i| m.screening[i] <= limit).collect();
        order.sort_by(|&a, &b| m.screening[a].total_cmp(&m.screening[b]).then(a.cmp(&b)));
        order.truncate(joint.per_touch);
        for i in order {
            if let (Some(pose), Some(c)) = (m.screened_poses.get(i), m.candidates.get(i)) {
                out.extend(make(pose, c.side, m.screening[i]));
            }
        }
    }
    out
}

/// The angle between two vectors, radians (0 for a zero vector).
fn angle(a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    let (na, nb) = (a.norm(), b.norm());
    if na < 1e-12 || nb < 1e-12 {
        return 0.0;
    }
    (a.dot(b) / (na * nb)).clamp(-1.0, 1.0).acos()
}

/// How inconsistent two placements are (see [`JointParams`]): `None` beyond the tolerances,
/// else the sum of each mismatch over its tolerance.
fn pair_residual(h: &Hypothesis, g: &Hypothesis, joint: &JointParams) -> Option<f64> {
    let ds = g.contact - h.contact;
    let dm = g.on_model - h.on_model;
    let dd = (ds.norm() - dm.norm()).abs() / joint.pair_distance_mm.max(1e-9);
    if dd > 1.0 {
        return None;
    }
    let tol = joint.pair_angle_deg.to_radians().max(1e-9);
    let mut r = dd;
    let mut add = |x: f64, y: f64| {
        let d = (x - y).abs() / tol;
        r += d;
        d <= 1.0
    };
    let ok = add(angle(&h.normal, &g.normal), angle(&h.normal_model, &g.normal_model))
        && add(angle(&h.normal, &ds), angle(&h.normal_model, &dm))
        && add(angle(&g.normal, &ds), angle(&g.normal_model, &dm));
    ok.then_some(r)
}

/// The rigid motion taking `src` onto `dst` in the least-squares sense (Kabsch).
pub fn rigid_fit(src: &[Point3<f64>], dst: &[Point3<f64>]) -> Option<Isometry3<f64>> {
    if src.len() != dst.len() || src.len() < 3 {
        return None;
    }
    let n = src.len() as f64;
    let cs = src.iter().fold(Vector3::zeros(), |a, p| a + p.coords) / n;
    let cd = dst.iter().fold(Vector3::zeros(), |a, p| a + p.coords) / n;
    let mut h = Matrix3::zeros();
    for (s, d) in src.iter().zip(dst) {
        h += (s.coords - cs) * (d.coords - cd).transpose();
    }
    let svd = h.svd(true, true);
    let (u, vt) = (svd.u?, svd.v_t?);
    let mut v = vt.transpose();
    if (v * u.transpose()).determinant() < 0.0 {
        v.column_mut(2).neg_mut();
    }
    let r = v * u.transpose();
    let rot = UnitQuaternion::from_matrix(&r);
    let t = cd - rot * cs;
    let pose = Isometry3::from_parts(Translation3::from(t), rot);
    pose.translation.vector.iter().all(|x| x.is_finite()).then_some(pose)
}

/// The pose putting both oriented points of a consistent pair on the model.
fn pair_pose(h: &Hypothesis, g: &Hypothesis) -> Option<Isometry3<f64>> {
    // A lever of the pair's own length weighs the normals like the positions.
    let lever = (g.contact - h.contact).norm().clamp(5.0, 50.0);
    let src = [h.contact, g.contact, h.contact + h.normal * lever, g.contact + g.normal * lever];
    let dst = [h.on_model, g.on_model, h.on_model + h.normal_model * lever, g.on_model + g.normal_model * lever];
    rigid_fit(&src, &dst)
}

/// Whether two poses put the data in the same place: every contact within `mm` and the
/// rotations within `deg`.
fn same_pose(a: &Isometry3<f64>, b: &Isometry3<f64>, contacts: &[Point3<f64>], mm: f64, deg: f64) -> bool {
    a.rotation.angle_to(&b.rotation) < deg.to_radians() && contacts.iter().all(|c| (a * c - b * c).norm() < mm)
}

/// One model's joint placement of every touch.
fn combine_model(
    model: &Model,
    data: &[Vec<Point3<f64>>],
    singles: &[Recognition],
    params: &RecognizeParams,
    joint: &JointParams,
    progress: &Progress,
) -> JointModelResult {
    let t0 = Instant::now();
    let floors: Vec<f64> = singles.iter().filter_map(|r| r.model(&model.name)?.floor_mm).collect();
    let floor_mm = (!floors.is_empty()).then(|| floors.iter().sum::<f64>() / floors.len() as f64);
    let cancelled = || progress.cancel.load(Ordering::Relaxed);
    let mut result = JointModelResult {
        name: model.name.clone(),
        status: ModelStatus::NoCandidates,
        placements: Vec::new(),
        hypotheses: 0,
        consistent_pairs: 0,
        evaluations: 0,
        floor_mm,
        slack_mm: None,
        confidence: 0.0,
        seconds: 0.0,
    };
    if cancelled() || singles.iter().any(|r| r.model(&model.name).is_some_and(|m| m.status == ModelStatus::Cancelled)) {
        result.status = ModelStatus::Cancelled;
        return result;
    }
    let hyps: Vec<Vec<Hypothesis>> = singles.iter().map(|r| hypotheses(model, r, joint)).collect();
    let contacts: Vec<Point3<f64>> =
        singles.iter().zip(data).map(|(r, d)| r.estimates.first().map_or_else(|| d[d.len() / 2], |e| e.contact)).collect();
    let scale = floor_mm.unwrap_or(0.0).max(1e-3);
    // Every single-touch placement, then the poses of the most consistent pairs.
    let mut poses: Vec<Isometry3<f64>> = hyps.iter().flatten().map(|h| h.pose).collect();
    for i in 0..hyps.len() {
        for j in i + 1..hyps.len() {
            let mut pairs: Vec<(f64, usize, usize)> = Vec::new();
            for (a, h) in hyps[i].iter().enumerate() {
                for (b, g) in hyps[j].iter().enumerate() {
                    if let Some(r) = pair_residual(h, g, joint) {
                        // The more consistent and the better each fits its own touch, the sooner.
                        pairs.push((r + 0.5 * (h.score + g.score) / scale, a, b));
                    }
                }
            }
            result.consistent_pairs += pairs.len();
            pairs.sort_by(|x, y| x.0.total_cmp(&y.0).then(x.1.cmp(&y.1)).then(x.2.cmp(&y.2)));
            pairs.truncate(joint.pairs);
            poses.extend(pairs.iter().filter_map(|&(_, a, b)| pair_pose(&hyps[i][a], &hyps[j][b])));
        }
    }
    result.hypotheses = poses.len();
    let mut sp = params.search.superposer(model, &singles[0].estimates[0]);
    let subset: Vec<Point3<f64>> = data.iter().flat_map(|d| d.iter().step_by(joint.stride.max(1)).copied()).collect();
    let all: Vec<Point3<f64>> = data.iter().flatten().copied().collect();
    // Cheap consistency first: every touch's contact must land near the surface.
    let reach = joint.pair_distance_mm + 3.0 * floor_mm.unwrap_or(0.0);
    let mut scored: Vec<(f64, Isometry3<f64>)> = Vec::new();
    for pose in poses {
        if cancelled() {
            result.status = ModelStatus::Cancelled;
            break;
        }
        if contacts.iter().all(|c| sp.point_distance(&(pose * c)) <= reach) {
            scored.push((pose_error_points(&mut sp, &pose, &subset), pose));
        }
    }
    scored.sort_by(|a, b| a.0.total_cmp(&b.0));
    // The best distinct poses, half of them near the best one and half elsewhere (farther
    // than LOCATION_DETERMINED_MM at some contact): a symmetric object (a surface of
    // revolution) fits elsewhere as well, and only a refined alternative can say so.
    let mut starts: Vec<Isometry3<f64>> = Vec::new();
    let (mut near, mut far) = (0usize, 0usize);
    let quota = joint.refine_keep.div_ceil(2).max(1);
    for (_, pose) in &scored {
        if starts.len() >= joint.refine_keep {
            break;
        }
        if starts.iter().any(|s| same_pose(s, pose, &contacts, 1.0, 3.0)) {
            continue;
        }
        let is_near = starts.first().is_none_or(|b| contacts.iter().all(|c| (b * c - pose * c).norm() <= LOCATION_DETERMINED_MM));
        let slot = if is_near { &mut near } else { &mut far };
        if *slot < quota {
            *slot += 1;
            starts.push(*pose);
        }
    }
    // A closed form's placements are measured on its domain, as a single touch's registrations
    // are ([`crate::recognition::recognize::exact_error`]): the Taylor distance reaches the
    // implicit surface past the domain, where the refinement can carry a placement (a cylinder's
    // slides along the axis past an end). The best starts whose placement came out farther off
    // are refined again with the closest point on the domain ([`JOINT_REFINED_AGAIN`]).
    let verified = match &model.geometry {
        ModelGeometry::ClosedForm(spec)
            if params.search.verify_closed_forms && params.search.closed_form_distance == ClosedFormDistance::Taylor =>
        {
            Some(spec)
        }
        _ => None,
    };
    let mut exact_params = params.search;
    exact_params.closed_form_distance = ClosedFormDistance::ClosestPoint;
    let mut again = 0usize;
    // The Taylor refinements' poses of the placements kept, which a later start can repeat
    // after a placement was moved onto the domain.
    let mut taylor_poses: Vec<Isometry3<f64>> = Vec::new();
    for start in starts {
        if cancelled() {
            result.status = ModelStatus::Cancelled;
            break;
        }
        let (pose, taylor_error) = refine_pose_points(&mut sp, start, &all, joint.refine_iterations);
        let seen = |placements: &[JointPlacement], pose: &Isometry3<f64>| {
            placements.iter().any(|p| same_pose(&p.model_from_data, pose, &contacts, 1.0, 3.0))
        };
        if !taylor_error.is_finite()
            || seen(&result.placements, &pose)
            || taylor_poses.iter().any(|t| same_pose(t, &pose, &contacts, 1.0, 3.0))
        {
            continue;
        }
        // A closed form's touch errors are measured on its domain (`measure_on_domain`), not
        // by the Taylor distance first.
        let placed = |sp: &mut super::superposition::Superposer, pose: Isometry3<f64>, error: f64| JointPlacement {
            model_from_data: pose,
            error,
            touch_errors: if verified.is_some() {
                vec![f64::NAN; data.len()]
            } else {
                data.iter().map(|d| pose_error_points(sp, &pose, d)).collect()
            },
            contacts_model: contacts.iter().map(|c| pose * c).collect(),
        };
        let mut placement = placed(&mut sp, pose, taylor_error);
        // Farther off than the Taylor distance said (as for one touch's registrations).
        let rose = |e: f64| e > taylor_error * (1.0 + 1e-3) + 1e-6;
        if let Some(spec) = verified {
            measure_on_domain(spec, &model.name, &mut placement, data, singles, true);
            sp.evaluations += all.len() as u64;
            if rose(placement.error) && again < JOINT_REFINED_AGAIN && !cancelled() {
                // The Taylor fit slid along a motion that its implicit surface does not
                // constrain (a cylinder's axis): slid back along it onto the domain, then refined
                // with the closest point on the domain; from the start too if still farther off.
                again += 1;
                let taylor_pose = placement.model_from_data;
                let slid = slide_onto_domain(spec, &mut sp, &placement, &all, data, singles, model, &cancelled);
                for from in [slid.unwrap_or(taylor_pose), start] {
                    if cancelled() {
                        break;
                    }
                    let mut exact = exact_params.superposer(model, &singles[0].estimates[0]);
                    exact.on_domain = true;
                    let (pose, error) = refine_pose_points(&mut exact, from, &all, joint.refine_iterations);
                    sp.evaluations += exact.evaluations;
                    if !error.is_finite() {
                        continue;
                    }
                    let mut second = placed(&mut sp, pose, error);
                    measure_on_domain(spec, &model.name, &mut second, data, singles, true);
                    sp.evaluations += all.len() as u64;
                    if second.error < placement.error {
                        placement = second;
                    }
                    if !rose(placement.error) {
                        break;
                    }
                }
            }
        }
        if !placement.error.is_finite() || (placement.model_from_data != pose && seen(&result.placements, &placement.model_from_data)) {
            continue;
        }
        taylor_poses.push(pose);
        result.placements.push(placement);
    }
    result.placements.sort_by(|a, b| a.error.total_cmp(&b.error));
    if let (Some(best), Some(floor)) = (result.placements.first(), floor_mm) {
        result.slack_mm = Some(slack_mm(&mut sp, &best.model_from_data, &all, &best.contacts_model, INDISTINGUISHABLE_FRACTION * floor));
    }
    if result.status != ModelStatus::Cancelled && !result.placements.is_empty() {
        result.status = ModelStatus::Ok;
    }
    result.evaluations = sp.evaluations;
    result.seconds = t0.elapsed().as_secs_f64();
    result
}

/// Measures a closed form's joint placement `p` on the model's domain: each touch's mean
/// distance by the numerical closest point ([`exact_mean_distance`]) from the site nearest its
/// placed contact among that touch's own registrations on the model and a grid over the domain,
/// the domain widened by the touch's span radius; the placement's error is then their mean over
/// every point.
fn measure_on_domain(
    spec: &ClosedFormSpec,
    name: &str,
    p: &mut JointPlacement,
    data: &[Vec<Point3<f64>>],
    singles: &[Recognition],
    grid_starts: bool,
) {
    let (mut sum, mut count) = (0.0, 0usize);
    for (i, (points, single)) in data.iter().zip(singles).enumerate() {
        let Some(start) = p.contacts_model.get(i).and_then(|c| start_site(spec, name, c, single)) else { continue };
        let reach = single.estimates.first().map_or(0.0, |e| e.span_radius_mm());
        let error = exact_mean_distance(spec, points, &p.model_from_data, start, reach, grid_starts);
        if let Some(e) = p.touch_errors.get_mut(i) {
            *e = error;
        }
        sum += error * points.len() as f64;
        count += points.len();
    }
    if count > 0 {
        p.error = sum / count as f64;
    }
}

/// Where a closed form's closest-point search for a touch placed with its contact at
/// `contact` (model frame) starts: the site nearest it among the touch's own registrations on
/// the model (`single`) and a grid over the domain ([`crate::geometry::surface::domain_grid`]).
fn start_site(spec: &ClosedFormSpec, name: &str, contact: &Point3<f64>, single: &Recognition) -> Option<Site> {
    let grid = crate::geometry::surface::domain_grid(&spec.domain).map(|(u, v)| Site::Uv { u, v });
    let own = single.model(name).into_iter().flat_map(|m| m.searches.iter().map(|s| s.registration.site));
    let gap = |s: &Site| match *s {
        Site::Uv { u, v } => (spec.surface.point(u, v) - contact).norm(),
        Site::Vertex(_) => f64::INFINITY,
    };
    own.chain(grid).min_by(|a, b| gap(a).total_cmp(&gap(b)))
}

/// The pose of `p` moved along the motions that the implicit surface leaves free at it (the
/// eigenvectors of the point-to-plane normal matrix of near-zero eigenvalue, as in
/// [`slack_mm`]; on a cylinder, screws about its axis, the slide along it among them), each
/// followed as the exact screw motion of its twist, to where its error measured on the domain
/// ([`measure_on_domain`], every search from its touch's start site) is least, over twice the
/// model's size each way; `None` when no such motion lowers it, or once `cancelled`.
#[allow(clippy::too_many_arguments)]
fn slide_onto_domain(
    spec: &ClosedFormSpec,
    sp: &mut super::superposition::Superposer,
    p: &JointPlacement,
    all: &[Point3<f64>],
    data: &[Vec<Point3<f64>>],
    singles: &[Recognition],
    model: &Model,
    cancelled: &dyn Fn() -> bool,
) -> Option<Isometry3<f64>> {
    const STEPS: i32 = 40;
    let pose = p.model_from_data;
    let (jtj, centre, radius) = normal_matrix(sp, &pose, all);
    let eig = jtj.symmetric_eigen();
    let top = eig.eigenvalues.iter().copied().fold(0.0, f64::max);
    if top <= 0.0 {
        return None;
    }
    let reach = 2.0 * model.size_mm();
    // The baseline measured as the samples are.
    let mut trial = p.clone();
    measure_on_domain(spec, &model.name, &mut trial, data, singles, false);
    sp.evaluations += all.len() as u64;
    let mut best = (trial.error, None);
    for k in 0..6 {
        if eig.eigenvalues[k] > 1e-6 * top || cancelled() {
            continue;
        }
        let v = eig.eigenvectors.column(k);
        // The twist: a point x moves at ω × (x − centre) + t.
        let (w, t) = (Vector3::new(v[0], v[1], v[2]) / radius, Vector3::new(v[3], v[4], v[5]));
        let screw = |s: f64| {
            let ww = w.norm_squared();
            if ww < 1e-24 {
                return Isometry3::translation(t.x * s, t.y * s, t.z * s);
            }
            // About the axis through centre + ω × t / |ω|², advancing by t's part along ω.
            let origin = centre.coords + w.cross(&t) / ww;
            let along = w * (w.dot(&t) / ww);
            let rot = UnitQuaternion::from_scaled_axis(w * s);
            Isometry3::from_parts(Translation3::from(origin - rot * origin + along * s), rot)
        };
        for i in -STEPS..=STEPS {
            let step = screw(reach * f64::from(i) / f64::from(STEPS));
            trial.model_from_data = step * pose;
            for (c, q) in trial.contacts_model.iter_mut().zip(&p.contacts_model) {
                *c = step * q;
            }
            measure_on_domain(spec, &model.name, &mut trial, data, singles, false);
            sp.evaluations += all.len() as u64;
            if trial.error < best.0 {
                best = (trial.error, Some(trial.model_from_data));
            }
        }
    }
    best.1
}

/// Joint placements per closed form refined again with the closest point when measuring them
/// found them farther off than the Taylor distance said ([`combine_model`]): such a
/// refinement costs tens of Taylor ones.
const JOINT_REFINED_AGAIN: usize = 2;

/// The point-to-plane normal matrix `JᵀJ` of `data` placed by `pose` (one distance query per
/// point), with rotations about the placed points' centroid scaled by their RMS radius so that
/// both blocks are in mm; also that centroid and radius.
fn normal_matrix(
    sp: &mut super::superposition::Superposer,
    pose: &Isometry3<f64>,
    data: &[Point3<f64>],
) -> (nalgebra::Matrix6<f64>, Point3<f64>, f64) {
    let placed: Vec<Point3<f64>> = data.iter().map(|p| pose * p).collect();
    let n = placed.len().max(1) as f64;
    let centre = Point3::from(placed.iter().fold(Vector3::zeros(), |a, p| a + p.coords) / n);
    let radius = (placed.iter().map(|p| (p - centre).norm_squared()).sum::<f64>() / n).sqrt().max(1e-6);
    let mut jtj = nalgebra::Matrix6::zeros();
    for y in &placed {
        sp.evaluations += 1;
        let Some((_, normal)) = sp.model.closest_point(y) else { continue };
        let yc = (y - centre).cross(&normal) / radius;
        let j = nalgebra::Vector6::new(yc.x, yc.y, yc.z, normal.x, normal.y, normal.z);
        jtj += j * j.transpose();
    }
    (jtj, centre, radius)
}

/// Most slack reported, mm (a free motion: the surface of revolution turning on its axis).
pub const MAX_SLACK_MM: f64 = 1000.0;

/// How far the contacts (`contacts_model`, under `pose`) can move along the least constrained
/// rigid motion before the fit of `data` worsens by `margin_mm`, mm. From the point-to-plane
/// normal matrix `JᵀJ` at `pose` (rotations about the placed points' centroid scaled by their
/// radius, so both blocks are in mm; Gelfand et al. 2003): a motion of size `s` along the
/// unit eigenvector `v` of eigenvalue `λ` raises the mean squared residual by `s² λ / N`, and
/// the mean distance, about the floor `f`, by roughly `s² λ / (2 N f)`; that stays below the
/// tie margin `m = 0.15 f` while `s < f √(2 m / f · N / λ)`. The largest contact displacement
/// over the six eigenvectors, capped at [`MAX_SLACK_MM`] and at the model's size (no two
/// placements on it put a contact farther apart).
pub fn slack_mm(
    sp: &mut super::superposition::Superposer,
    pose: &Isometry3<f64>,
    data: &[Point3<f64>],
    contacts_model: &[Point3<f64>],
    margin_mm: f64,
) -> f64 {
    let (jtj, centre, radius) = normal_matrix(sp, pose, data);
    let n = data.len().max(1) as f64;
    let floor = margin_mm / INDISTINGUISHABLE_FRACTION;
    let eig = jtj.symmetric_eigen();
    let mut worst: f64 = 0.0;
    for k in 0..6 {
        let v = eig.eigenvectors.column(k);
        let (w, t) = (Vector3::new(v[0], v[1], v[2]) / radius, Vector3::new(v[3], v[4], v[5]));
        let reach = contacts_model.iter().map(|c| (w.cross(&(c - centre)) + t).norm()).fold(0.0, f64::max);
        if reach <= 0.0 {
            continue;
        }
        let lambda = eig.eigenvalues[k].max(0.0);
        let s = if lambda <= 1e-12 { f64::INFINITY } else { floor * (2.0 * margin_mm / floor.max(1e-300) * n / lambda).sqrt() };
        worst = worst.max(s * reach);
    }
    worst.min(MAX_SLACK_MM).min(sp.model.size_mm())
}
