//! Several touches on one still object: scoring touch sequences (the public `sets/` and our
//! own simulated ones), random against proposed touches, and the stop rule
//! (`tactus bench --sets`, `tactus experiment multitouch`).

use std::fmt::Write as _;
use std::path::Path;
use std::time::Instant;

use anyhow::Context;
use nalgebra::{Matrix3, Point3, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Deserialize;

use super::median_p90;
use crate::calibration::{Record, Reliability};
use crate::recognition::ConfidenceParams;
use crate::recognition::joint::JointRecognition;
use crate::recognition::propose::{ProposeParams, propose};
use crate::recognition::{JointParams, Model, Progress, Recognition, RecognizeParams, extend, simulate_on_model};
use crate::touch::Touch;
use crate::touch::simulate::{ContactSpec, SimulateParams, random_rotation};

/// The truth of a set of touches on one still object (`truth.json` of `sets/NAME_ss/`):
/// `data = R · model + t` for every touch.
#[derive(Clone, Debug, Deserialize)]
pub struct SetTruth {
    /// The touched model.
    pub model: String,
    /// Rotation model → data, row-major.
    pub rotation: [[f64; 3]; 3],
    /// Translation model → data.
    pub translation: [f64; 3],
    /// Each touch's true contact, model frame.
    pub contacts_model: Vec<[f64; 3]>,
}

/// Reads a set folder: its touches `t0.json`, `t1.json`, … in order, and `truth.json`.
pub fn read_set(dir: &Path) -> anyhow::Result<(Vec<Touch>, SetTruth)> {
    let truth_path = dir.join("truth.json");
    let text = crate::io::read_text_capped(&truth_path, crate::io::MAX_TRUTH_FILE_BYTES, "truth file")
        .with_context(|| format!("{}: cannot read", truth_path.display()))?;
    let truth: SetTruth =
        serde_json::from_str(&text).map_err(|e| anyhow::anyhow!("{}: not a set truth file: {e}", truth_path.display()))?;
    let bad = |m: String| anyhow::anyhow!("{}: {m}", truth_path.display());
    crate::touch::format::check_pose(&truth.rotation, &truth.translation, &truth.contacts_model).map_err(bad)?;
    let mut touches = Vec::new();
    for k in 0.. {
        let p = dir.join(format!("t{k}.json"));
        if !p.exists() {
            break;
        }
        touches.push(Touch::read(&p)?);
    }
    anyhow::ensure!(!touches.is_empty(), "{}: no touch files t0.json, t1.json, …", dir.display());
    // A touch file past a missing one would be left out without a word.
    let listed = std::fs::read_dir(dir).with_context(|| format!("{}: cannot list the folder", dir.display()))?;
    let stray = listed.flatten().filter_map(|e| {
        let name = e.file_name().to_string_lossy().into_owned();
        let k: usize = name.strip_prefix('t')?.strip_suffix(".json")?.parse().ok()?;
        (k >= touches.len()).then_some(name)
    });
    if let Some(name) = stray.min() {
        anyhow::bail!("{}: {name} follows no t{}.json (the touches are t0.json, t1.json, … with no gap)", dir.display(), touches.len());
    }
    anyhow::ensure!(
        truth.contacts_model.len() == touches.len(),
        "{}: {} touches but {} true contacts (one per touch)",
        truth_path.display(),
        touches.len(),
        truth.contacts_model.len()
    );
    Ok((touches, truth))
}

/// What the recognition said after the first `k` touches of a sequence.
#[derive(Clone, Debug, serde::Serialize, Deserialize)]
pub struct PrefixOutcome {
    /// The answer (`None`: unknown).
    pub recognized: Option<String>,
    /// Its confidence.
    pub confidence: f64,
    /// Whether the answer is right (the true model, or unknown for an object left out).
    pub right: bool,
    /// The stop rule's verdict.
    pub decided: bool,
    /// The largest distance between a true contact and the same touch's contact under the true
    /// model's best placement, mm (`None`: the true model has no placement or was left out).
    pub contact_error_mm: Option<f64>,
    /// Seconds to this answer from the sequence's start.
    pub seconds: f64,
    /// Every model's fit ratio, best first (to re-decide under other confidence parameters).
    pub ratios: Vec<(String, Option<f64>)>,
    /// Whether the named model's location is determined.
    pub location_determined: Option<bool>,
}

impl PrefixOutcome {
    /// Right model named, and every contact so far within 1 mm of the truth.
    pub fn located(&self) -> bool {
        self.right && self.recognized.is_some() && self.contact_error_mm.is_some_and(|e| e <= 1.0)
    }
}

/// One sequence, scored after every prefix.
#[derive(Clone, Debug, serde::Serialize, Deserialize)]
pub struct SequenceOutcome {
    /// A name for it.
    pub name: String,
    /// The touched model.
    pub model: String,
    /// After 1, 2, … touches.
    pub prefixes: Vec<PrefixOutcome>,
    /// Seconds of the first touch's single recognition alone.
    pub first_touch_seconds: f64,
}

impl SequenceOutcome {
    /// How many touches the stop rule needed (the sequence's length if it never decided).
    pub fn touches_needed(&self) -> usize {
        self.prefixes.iter().position(|p| p.decided).map_or(self.prefixes.len(), |i| i + 1)
    }

    /// The answer the stop rule stopped on, if it stopped.
    pub fn stopped(&self) -> Option<&PrefixOutcome> {
        self.prefixes.iter().find(|p| p.decided)
    }
}

/// Scores one prefix: `truth_contacts` are the true model-frame contacts of the touches so far.
pub fn score_prefix(
    j: &JointRecognition,
    truth_model: &str,
    left_out: bool,
    truth_contacts: &[Point3<f64>],
    seconds: f64,
) -> PrefixOutcome {
    let right = if left_out { j.recognized.is_none() } else { j.recognized.as_deref() == Some(truth_model) };
    let contact_error_mm = j
        .model(truth_model)
        .and_then(|m| m.best())
        .map(|b| b.contacts_model.iter().zip(truth_contacts).map(|(a, t)| (a - t).norm()).fold(0.0, f64::max));
    PrefixOutcome {
        recognized: j.recognized.clone(),
        confidence: j.confidence,
        right,
        decided: j.decided,
        contact_error_mm,
        seconds,
        ratios: j.models.iter().map(|m| (m.name.clone(), m.fit_ratio())).collect(),
        location_determined: j.location_determined(),
    }
}

/// Recognizes a given sequence touch by touch and scores every prefix.
#[allow(clippy::too_many_arguments)]
pub fn run_sequence(
    name: &str,
    db: &[&Model],
    touches: &[Touch],
    truth_model: &str,
    truth_contacts: &[Point3<f64>],
    params: &RecognizeParams,
    joint: &JointParams,
) -> anyhow::Result<SequenceOutcome> {
    let left_out = !db.iter().any(|m| m.name == truth_model);
    let start = Instant::now();
    let progress = Progress::default();
    let mut singles: Vec<Recognition> = Vec::new();
    let mut prefixes = Vec::new();
    let mut first_touch_seconds = 0.0;
    for k in 0..touches.len() {
        let j = extend(db, &touches[..=k], &mut singles, params, joint, &progress).with_context(|| format!("{name}: touch {}", k + 1))?;
        if k == 0 {
            first_touch_seconds = singles[0].seconds;
        }
        prefixes.push(score_prefix(&j, truth_model, left_out, &truth_contacts[..=k], start.elapsed().as_secs_f64()));
    }
    Ok(SequenceOutcome { name: name.to_string(), model: truth_model.to_string(), prefixes, first_touch_seconds })
}

/// A still object: a model and one rigid motion model → sensor.
#[derive(Clone, Copy, Debug)]
pub struct Pose {
    /// Rotation model → sensor.
    pub rotation: Matrix3<f64>,
    /// Translation model → sensor.
    pub translation: Vector3<f64>,
}

impl Pose {
    /// A uniformly random pose (translation uniform in ±100 mm per axis).
    pub fn random(rng: &mut ChaCha8Rng) -> Pose {
        use rand::Rng;
        let rotation = random_rotation(rng);
        let translation =
            Vector3::new(rng.random_range(-100.0..=100.0), rng.random_range(-100.0..=100.0), rng.random_range(-100.0..=100.0));
        Pose { rotation, translation }
    }

    /// A sensor-frame point in the model frame.
    pub fn to_model(&self, p: &Point3<f64>) -> Point3<f64> {
        Point3::from(self.rotation.transpose() * (p.coords - self.translation))
    }
}

/// Simulates one touch on `model` near `near` (model frame; random when `None`), seen from
/// the sensor at `pose`. Returns the touch and its true contact, model frame.
pub fn touch_at(
    model: &Model,
    near: Option<Point3<f64>>,
    pose: &Pose,
    sim: &SimulateParams,
    seed: u64,
) -> anyhow::Result<(Touch, Point3<f64>)> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let spec = near.map_or(ContactSpec::Random, ContactSpec::Near);
    let still = SimulateParams { rigid_motion: false, ..*sim };
    let (touch, truth) = simulate_on_model(model, spec, &still, seed, &mut rng).map_err(|e| anyhow::anyhow!("{}: {e}", model.name))?;
    Ok((touch.transformed(&pose.rotation, &pose.translation), truth.contact()))
}

/// Random or proposed touches.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Strategy {
    /// Every touch at a random surface point.
    Random,
    /// The first touch random, each next one where `tactus propose` says.
    Proposed,
}

/// Simulates a sequence of `n` touches on `model` at one random pose, random or proposed, and
/// scores every prefix against `db`. A proposal that cannot be simulated (its sections run
/// off the mesh) falls back to a random touch.
#[allow(clippy::too_many_arguments)]
pub fn simulate_sequence(
    model: &Model,
    db: &[&Model],
    n: usize,
    strategy: Strategy,
    sim: &SimulateParams,
    params: &RecognizeParams,
    joint: &JointParams,
    seed: u64,
) -> anyhow::Result<SequenceOutcome> {
    let pose = Pose::random(&mut ChaCha8Rng::seed_from_u64(seed));
    let touch_seed = |k: usize| seed.wrapping_mul(31).wrapping_add(k as u64 + 1);
    let name = format!("{}#{seed}", model.name);
    continue_sequence(&name, model, db, &pose, None, n, strategy, sim, params, joint, &touch_seed)
}

/// A sequence that starts with a given touch (`first`, true contact `first_contact`) on
/// `model` at `pose` and goes on, `n` touches in all, where `tactus propose` says, each
/// proposed touch simulated on the object as it really lies (the public sets' first touch and
/// their truth, say). A proposal that cannot be simulated falls back to a random touch.
#[allow(clippy::too_many_arguments)]
pub fn proposed_from(
    name: &str,
    model: &Model,
    db: &[&Model],
    first: &Touch,
    first_contact: Point3<f64>,
    pose: &Pose,
    n: usize,
    sim: &SimulateParams,
    params: &RecognizeParams,
    joint: &JointParams,
    seed: u64,
) -> anyhow::Result<SequenceOutcome> {
    let touch_seed = |k: usize| seed.wrapping_mul(31).wrapping_add(k as u64);
    continue_sequence(name, model, db, pose, Some((first.clone(), first_contact)), n, Strategy::Proposed, sim, params, joint, &touch_seed)
}

/// The sequence of `n` touches on `model` at `pose`, from `first` (when given) on: each touch
/// simulated (touch `k` with seed `touch_seed(k)`) at random or where the proposal after the
/// touches so far says, recognized by [`extend`], every prefix scored.
#[allow(clippy::too_many_arguments)]
fn continue_sequence(
    name: &str,
    model: &Model,
    db: &[&Model],
    pose: &Pose,
    first: Option<(Touch, Point3<f64>)>,
    n: usize,
    strategy: Strategy,
    sim: &SimulateParams,
    params: &RecognizeParams,
    joint: &JointParams,
    touch_seed: &dyn Fn(usize) -> u64,
) -> anyhow::Result<SequenceOutcome> {
    let start = Instant::now();
    let progress = Progress::default();
    let left_out = !db.iter().any(|m| m.name == model.name);
    let (mut touches, mut contacts, mut singles, mut prefixes) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let mut first = first;
    let mut next: Option<Point3<f64>> = None;
    for k in 0..n {
        let (touch, contact) = match first.take() {
            Some(given) => given,
            None => match touch_at(model, next, pose, sim, touch_seed(k)) {
                Ok(x) => x,
                Err(_) if next.is_some() => touch_at(model, None, pose, sim, touch_seed(k))?,
                Err(e) => return Err(e),
            },
        };
        touches.push(touch);
        contacts.push(contact);
        let j = extend(db, &touches, &mut singles, params, joint, &progress).with_context(|| format!("{name}: touch {}", k + 1))?;
        prefixes.push(score_prefix(&j, &model.name, left_out, &contacts, start.elapsed().as_secs_f64()));
        next = None;
        if strategy == Strategy::Proposed && k + 1 < n {
            let p = propose(db, &j, &params.confidence, joint, &ProposeParams::default());
            // Where the proposal's sensor-frame point is on the object really touched.
            next = p.next.map(|t| pose.to_model(&t.point));
        }
    }
    let first_touch_seconds = singles.first().map_or(0.0, |r| r.seconds);
    Ok(SequenceOutcome { name: name.to_string(), model: model.name.clone(), prefixes, first_touch_seconds })
}

/// The summary table of scored sequences, one row per number of touches.
pub fn sequences_markdown(outcomes: &[SequenceOutcome]) -> String {
    let n = outcomes.iter().map(|o| o.prefixes.len()).max().unwrap_or(0);
    let total = outcomes.len();
    let mut out = String::from(
        "| touches | named right | right model, every contact within 1 mm | contact error median / p90, mm | decided | decided and wrong | s per sequence, median |\n|---:|---:|---:|---:|---:|---:|---:|\n",
    );
    for k in 0..n {
        let at: Vec<&PrefixOutcome> = outcomes.iter().filter_map(|o| o.prefixes.get(k)).collect();
        let right = at.iter().filter(|p| p.right).count();
        let located = at.iter().filter(|p| p.located()).count();
        let errors: Vec<f64> = at.iter().filter_map(|p| p.contact_error_mm).collect();
        let decided = at.iter().filter(|p| p.decided).count();
        let wrong = at.iter().filter(|p| p.decided && !p.right).count();
        let secs: Vec<f64> = at.iter().map(|p| p.seconds).collect();
        let (m, p90) = median_p90(&errors).unwrap_or((f64::NAN, f64::NAN));
        let _ = writeln!(
            out,
            "| {} | {right}/{total} ({:.1}%) | {located}/{total} ({:.1}%) | {m:.2} / {p90:.2} | {decided} | {wrong} | {:.2} |",
            k + 1,
            100.0 * right as f64 / total.max(1) as f64,
            100.0 * located as f64 / total.max(1) as f64,
            median_p90(&secs).map_or(f64::NAN, |x| x.0)
        );
    }
    let stopped: Vec<usize> = outcomes.iter().map(SequenceOutcome::touches_needed).collect();
    let stopped_wrong = outcomes.iter().filter(|o| o.stopped().is_some_and(|p| !p.right)).count();
    let never = outcomes.iter().filter(|o| o.stopped().is_none()).count();
    let first: Vec<f64> = outcomes.iter().map(|o| o.first_touch_seconds).collect();
    let _ = writeln!(
        out,
        "\nStop rule: {:.2} touches on average (a sequence that never decided counts all {n}); decided after 1 / 2 / 3: {} / {} / {}; never decided: {never}; stopped on a wrong answer: {stopped_wrong}. One touch alone: {:.2} s median.",
        stopped.iter().sum::<usize>() as f64 / total.max(1) as f64,
        stopped.iter().zip(outcomes).filter(|(s, o)| **s == 1 && o.stopped().is_some()).count(),
        stopped.iter().zip(outcomes).filter(|(s, o)| **s == 2 && o.stopped().is_some()).count(),
        stopped.iter().zip(outcomes).filter(|(s, o)| **s == 3 && o.stopped().is_some()).count(),
        median_p90(&first).map_or(f64::NAN, |x| x.0)
    );
    out
}

/// What `tactus experiment multitouch` runs per database.
#[derive(Clone, Debug)]
pub struct StudyPlan {
    /// Touches per sequence.
    pub touches: usize,
    /// Sequences per model, noise level and strategy (random, proposed).
    pub sequences: usize,
    /// Random sequences per model and noise level also recognized without their model.
    pub open_set: usize,
    /// Noise half-widths, mm.
    pub noise: Vec<f64>,
    /// Seed.
    pub seed: u64,
}

/// One simulated sequence of the study.
#[derive(Clone, Debug, serde::Serialize, Deserialize)]
pub struct StudyRecord {
    /// The database's label.
    pub database: String,
    /// Noise half-width, mm.
    pub noise_mm: f64,
    /// `random`, `proposed`, or `left_out` (random touches, the model left out).
    pub strategy: String,
    /// Fit half or check half (alternating over models, noise levels and sequences).
    pub fit: bool,
    /// What happened.
    pub outcome: SequenceOutcome,
}

impl StudyRecord {
    /// Reads one kept by `--data`.
    pub fn from_json(v: &serde_json::Value) -> Result<StudyRecord, serde_json::Error> {
        serde_json::from_value(v.clone())
    }
}

/// Runs the study on one database; `on_line` sees one line per finished sequence.
pub fn run_study(
    label: &str,
    db: &[Model],
    params: &RecognizeParams,
    joint: &JointParams,
    plan: &StudyPlan,
    on_line: &mut dyn FnMut(&str),
) -> anyhow::Result<Vec<StudyRecord>> {
    let sampling = super::mesh_sampling();
    let mut out = Vec::new();
    for (i, model) in db.iter().enumerate() {
        let all: Vec<&Model> = db.iter().collect();
        let others: Vec<&Model> = db.iter().filter(|m| m.name != model.name).collect();
        for (j, &noise) in plan.noise.iter().enumerate() {
            let sim = SimulateParams { noise_mm: noise, ..sampling };
            for k in 0..plan.sequences.max(plan.open_set) {
                let seed = plan.seed.wrapping_mul(1_000_003).wrapping_add((i * 10_000 + j * 100 + k) as u64);
                let mut runs: Vec<(&str, &[&Model], Strategy)> = Vec::new();
                if k < plan.sequences {
                    runs.push(("random", &all, Strategy::Random));
                    runs.push(("proposed", &all, Strategy::Proposed));
                }
                if k < plan.open_set && !others.is_empty() {
                    runs.push(("left_out", &others, Strategy::Random));
                }
                for (strategy, database, how) in runs {
                    let outcome = simulate_sequence(model, database, plan.touches, how, &sim, params, joint, seed)?;
                    let line: Vec<String> = outcome
                        .prefixes
                        .iter()
                        .map(|p| {
                            format!(
                                "{} {:.3}{}{}",
                                p.recognized.as_deref().unwrap_or("unknown"),
                                p.confidence,
                                if p.right { "" } else { " WRONG" },
                                p.contact_error_mm.map_or(String::new(), |e| format!(" {e:.2} mm"))
                            )
                        })
                        .collect();
                    on_line(&format!("{label} {} ±{noise} {strategy}: {}", model.name, line.join(" | ")));
                    // Halves alternate over models, noise levels and sequences alike.
                    let fit = (i + j + k) % 2 == 0;
                    out.push(StudyRecord { database: label.to_string(), noise_mm: noise, strategy: strategy.to_string(), fit, outcome });
                }
            }
        }
    }
    Ok(out)
}

/// The calibration records of the joint answers (prefixes of two touches or more) of the
/// random and left-out sequences.
pub fn joint_records<'a>(records: impl IntoIterator<Item = &'a StudyRecord>) -> Vec<Record> {
    let mut out = Vec::new();
    for r in records {
        if r.strategy == "proposed" {
            continue;
        }
        for p in r.outcome.prefixes.iter().skip(1) {
            out.push(Record {
                database: r.database.clone(),
                truth: r.outcome.model.clone(),
                in_database: r.strategy != "left_out",
                noise_mm: r.noise_mm,
                ratios: p.ratios.clone(),
                localization_mm: p.contact_error_mm,
                seconds: p.seconds,
                fit: r.fit,
            });
        }
    }
    out
}

/// Re-decides a prefix under confidence parameters (the single-touch ones for the first
/// touch, the joint ones after): the answer's confidence, whether it is right, whether the
/// stop rule decides.
pub fn redecide(
    p: &PrefixOutcome,
    k: usize,
    truth: &str,
    in_database: bool,
    single: &ConfidenceParams,
    joint: &ConfidenceParams,
    decide: f64,
) -> (f64, bool, bool) {
    let rec = Record {
        database: String::new(),
        truth: truth.to_string(),
        in_database,
        noise_mm: 0.0,
        ratios: p.ratios.clone(),
        localization_mm: None,
        seconds: 0.0,
        fit: false,
    };
    let (named, conf, right) = rec.decide(if k == 0 { single } else { joint });
    let settled = match named {
        Some(_) => p.location_determined == Some(true),
        None => k >= 1,
    };
    (conf, right, conf >= decide && settled)
}

/// The study's tables: per database, noise and strategy, the rates after each touch and the
/// stop rule, under `joint` (the fitted parameters).
pub fn study_markdown(records: &[StudyRecord], single: &ConfidenceParams, joint: &ConfidenceParams, decide: f64) -> String {
    let mut out = String::new();
    let mut keys: Vec<(String, String)> = Vec::new();
    for r in records {
        let key = (r.database.clone(), format!("{}", r.noise_mm));
        if !keys.contains(&key) {
            keys.push(key);
        }
    }
    for (db, noise) in &keys {
        let _ = writeln!(out, "### {db}, noise ±{noise} mm\n");
        out += "| strategy | touches | sequences | right | right model, every contact within 1 mm | contact error p90, mm | decided | decided and wrong |\n|---|---:|---:|---:|---:|---:|---:|---:|\n";
        for strategy in ["random", "proposed", "left_out"] {
            let rs: Vec<&StudyRecord> =
                records.iter().filter(|r| &r.database == db && format!("{}", r.noise_mm) == *noise && r.strategy == strategy).collect();
            if rs.is_empty() {
                continue;
            }
            let n = rs.iter().map(|r| r.outcome.prefixes.len()).max().unwrap_or(0);
            for k in 0..n {
                let (mut right, mut located, mut decided, mut wrong) = (0, 0, 0, 0);
                let mut errors = Vec::new();
                for r in &rs {
                    let Some(p) = r.outcome.prefixes.get(k) else { continue };
                    let (_, ok, dec) = redecide(p, k, &r.outcome.model, strategy != "left_out", single, joint, decide);
                    right += usize::from(ok);
                    located += usize::from(ok && strategy != "left_out" && p.contact_error_mm.is_some_and(|e| e <= 1.0));
                    decided += usize::from(dec);
                    wrong += usize::from(dec && !ok);
                    errors.extend(p.contact_error_mm);
                }
                let total = rs.len();
                let p90 = median_p90(&errors).map_or("–".to_string(), |x| format!("{:.2}", x.1));
                let loc = if strategy == "left_out" { "–".to_string() } else { format!("{located}/{total}") };
                let _ = writeln!(out, "| {strategy} | {} | {total} | {right}/{total} | {loc} | {p90} | {decided} | {wrong} |", k + 1);
            }
        }
        // The stop rule along each sequence.
        for strategy in ["random", "proposed"] {
            let rs: Vec<&StudyRecord> =
                records.iter().filter(|r| &r.database == db && format!("{}", r.noise_mm) == *noise && r.strategy == strategy).collect();
            if rs.is_empty() {
                continue;
            }
            let (mut used, mut stopped_wrong, mut never) = (0usize, 0usize, 0usize);
            for r in &rs {
                let stop =
                    r.outcome.prefixes.iter().enumerate().find(|(k, p)| redecide(p, *k, &r.outcome.model, true, single, joint, decide).2);
                match stop {
                    Some((k, p)) => {
                        used += k + 1;
                        stopped_wrong += usize::from(!redecide(p, k, &r.outcome.model, true, single, joint, decide).1);
                    }
                    None => {
                        used += r.outcome.prefixes.len();
                        never += 1;
                    }
                }
            }
            let _ = writeln!(
                out,
                "\n{strategy}: the stop rule used {:.2} touches on average (never decided: {never} of {}, counted as all), stopped on a wrong answer {stopped_wrong} times.",
                used as f64 / rs.len().max(1) as f64,
                rs.len()
            );
        }
        out += "\n";
    }
    out
}

/// The reliability of the joint answers of `records` under `joint`.
pub fn joint_reliability(records: &[&Record], joint: &ConfidenceParams) -> Reliability {
    let answers: Vec<(f64, bool)> = records
        .iter()
        .map(|r| {
            let (_, c, ok) = r.decide(joint);
            (c, ok)
        })
        .collect();
    Reliability::of(&answers)
}
