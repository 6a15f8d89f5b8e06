//! `tactus recognize`: rank a database's models for each touch, as a table or JSON lines.

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;
use serde_json::json;

use super::params::ParamArgs;
use crate::recognition::joint::JointRecognition;
use crate::recognition::recognize::pose_rows;
use crate::recognition::{JointParams, Model, ModelStatus, Progress, Recognition, RecognizeParams, TableParams, recognize_with};
use crate::touch::Touch;

/// Arguments of `tactus recognize`.
#[derive(Args, Debug)]
pub struct RecognizeArgs {
    /// Model files or folders of them (default: the bundled meshes).
    #[arg(long, num_args = 1..)]
    pub models: Vec<PathBuf>,
    /// Touch files (`tactus.touch.v1`).
    #[arg(long, num_args = 1.., required = true)]
    pub touch: Vec<PathBuf>,
    /// Print one JSON object per touch, one per line (with `--same-object`: one per prefix of
    /// the sequence).
    #[arg(long)]
    pub json: bool,
    /// The touches were taken in this order on one object that did not move, in one sensor
    /// frame: each model must explain all of them under one pose. Reports the answer after
    /// touch 1, after touches 1–2, and so on, with the stop rule's verdict.
    #[arg(long)]
    pub same_object: bool,
    /// Write a Rerun recording of every stage to this file.
    #[arg(long)]
    pub rrd: Option<PathBuf>,
    /// Stream the recording live to a running Rerun viewer (default address if none given).
    #[arg(long, num_args = 0..=1, default_missing_value = "")]
    pub connect: Option<String>,
    /// Recognition parameters.
    #[command(flatten)]
    pub params: ParamArgs,
}

/// Loads the models named on the command line (or the default database), reporting warnings.
pub fn load_database(paths: &[PathBuf], table: &TableParams, quiet: bool) -> anyhow::Result<Vec<Model>> {
    let paths = if paths.is_empty() { super::default_models() } else { paths.to_vec() };
    let models = crate::recognition::model::load_models(&paths, table, &|_| {})?;
    if !quiet {
        for m in &models {
            for w in &m.warnings {
                eprintln!("warning: {w}");
            }
        }
    }
    Ok(models)
}

/// The JSON line of a recognition.
pub fn recognition_json(touch: &str, r: &Recognition) -> serde_json::Value {
    let models: Vec<serde_json::Value> = r
        .models
        .iter()
        .map(|m| {
            let best = m.best();
            let (rot, tr) = best.map(|b| pose_rows(&b.model_from_data)).unzip();
            json!({
                "name": m.name,
                "status": match m.status { ModelStatus::Ok => "ok", ModelStatus::NoCandidates => "no_candidates", ModelStatus::Cancelled => "cancelled" },
                "error": best.map(|b| b.error),
                "candidates": m.candidates.len(),
                "over_budget": m.over_budget,
                "contact": best.map(|b| [b.contact_model.x, b.contact_model.y, b.contact_model.z]),
                "rotation": rot,
                "translation": tr,
                "lookup_secs": m.lookup_secs,
                "screening_secs": m.screening_secs,
                "search_secs": m.search_secs,
                "evaluations": m.evaluations(),
                "widened": m.widened,
                "scanned": m.scanned,
                "floor_mm": m.floor_mm,
                "fit_ratio": m.fit_ratio(),
                "confidence": m.confidence,
            })
        })
        .collect();
    json!({
        "touch": touch,
        "recognized": r.recognized,
        "unknown": r.unknown,
        "confidence": r.confidence,
        "p_unknown": r.p_unknown,
        "models": models,
        "k1": r.estimates.first().map(|e| e.k1),
        "k2": r.estimates.first().map(|e| e.k2),
        "seconds": r.seconds,
        "noise_floor_mm": r.noise_floor_mm,
        "floor_mm": r.floor_mm(),
        "fit_ratio": r.fit_ratio(),
        "widened": r.widened,
        "scanned": r.scanned,
        "budget_lifted": r.budget_lifted,
        "lift_budget": r.lift_budget,
        "lift_unchanged": r.lift_unchanged,
        "averaged": r.averaged,
        "tied_with": r.tied_with(),
        "location_spread_mm": r.location_spread_mm(),
        "location_determined": r.location_determined(),
    })
}

/// The readable ranking table of a recognition.
pub fn recognition_table(touch: &str, r: &Recognition) -> String {
    let mut out = String::new();
    let e = &r.estimates[0];
    out += &format!(
        "{touch}: {} in {:.3} s  (k1 = {:.5}, k2 = {:.5} mm⁻¹, σ = {:.5})\n",
        r.recognized.as_ref().map_or_else(|| "unknown".to_string(), |n| format!("recognized {n} (confidence {:.3})", r.confidence)),
        r.seconds,
        e.k1,
        e.k2,
        e.curvature_sigma
    );
    out += "  rank  model                     error mm  × floor  P(model)   candidates  contact (model frame, mm)          search s\n";
    for (i, m) in r.models.iter().enumerate() {
        let (err, contact) = match m.best() {
            Some(b) => {
                (format!("{:9.4}", b.error), format!("[{:9.3}, {:9.3}, {:9.3}]", b.contact_model.x, b.contact_model.y, b.contact_model.z))
            }
            None => (
                format!(
                    "{:>9}",
                    if m.left_out_by_budget() {
                        "budget"
                    } else if m.status == ModelStatus::NoCandidates {
                        "NC"
                    } else {
                        "-"
                    }
                ),
                String::from("-"),
            ),
        };
        let ratio = m.fit_ratio().map_or_else(|| format!("{:>7}", "-"), |z| format!("{z:7.2}"));
        out += &format!(
            "  {:>4}  {:<24} {err}  {ratio}  {:8.3}  {:>11}  {:<34} {:8.3}\n",
            i + 1,
            m.name,
            m.confidence,
            m.candidates_text(),
            contact,
            m.search_secs
        );
    }
    for line in r.verdict() {
        out += &format!("  {line}\n");
    }
    out
}

/// The JSON line of a joint recognition of the touches `files` (a prefix of the sequence).
pub fn joint_json(files: &[String], j: &JointRecognition) -> serde_json::Value {
    let status = |s: ModelStatus| match s {
        ModelStatus::Ok => "ok",
        ModelStatus::NoCandidates => "no_placement",
        ModelStatus::Cancelled => "cancelled",
    };
    let models: Vec<serde_json::Value> = j
        .models
        .iter()
        .map(|m| {
            let best = m.best();
            let (rot, tr) = best.map(|b| pose_rows(&b.model_from_data)).unzip();
            json!({
                "name": m.name,
                "status": status(m.status),
                "error": best.map(|b| b.error),
                "floor_mm": m.floor_mm,
                "fit_ratio": m.fit_ratio(),
                "confidence": m.confidence,
                "rotation": rot,
                "translation": tr,
                "contacts": best.map(|b| b.contacts_model.iter().map(|c| [c.x, c.y, c.z]).collect::<Vec<_>>()),
                "touch_errors": best.map(|b| b.touch_errors.clone()),
                "placements": m.placements.len(),
                "hypotheses": m.hypotheses,
                "consistent_pairs": m.consistent_pairs,
                "evaluations": m.evaluations,
                "seconds": m.seconds,
            })
        })
        .collect();
    json!({
        "touches": files,
        "recognized": j.recognized,
        "unknown": j.unknown,
        "confidence": j.confidence,
        "p_unknown": j.p_unknown,
        "decided": j.decided,
        "tied_with": j.tied_with(),
        "location_determined": j.location_determined(),
        "location_spread_mm": j.location_spread_mm(),
        "fit_ratio": j.fit_ratio(),
        "floor_mm": j.floor_mm(),
        "single_answers": j.single_answers,
        "seconds": j.seconds,
        "models": models,
    })
}

/// The readable table of a joint recognition.
pub fn joint_table(files: &[String], j: &JointRecognition) -> String {
    let mut out = format!(
        "after {} ({}):\n",
        if files.len() == 1 { "1 touch".to_string() } else { format!("{} touches", files.len()) },
        files.join(", ")
    );
    out += "  rank  model                     error mm  × floor  P(model)  contacts (model frame, mm)\n";
    for (i, m) in j.models.iter().enumerate() {
        let (err, contacts) = match m.best() {
            Some(b) => (
                format!("{:9.4}", b.error),
                b.contacts_model.iter().map(|c| format!("[{:.1}, {:.1}, {:.1}]", c.x, c.y, c.z)).collect::<Vec<_>>().join(" "),
            ),
            None => (format!("{:>9}", "-"), "-".to_string()),
        };
        let ratio = m.fit_ratio().map_or_else(|| format!("{:>7}", "-"), |z| format!("{z:7.2}"));
        out += &format!("  {:>4}  {:<24} {err}  {ratio}  {:8.3}  {contacts}\n", i + 1, m.name, m.confidence);
    }
    for line in j.verdict() {
        out += &format!("  {line}\n");
    }
    out
}

/// Writes one line to standard output; `false` once the pipe is closed (`| head`).
fn print_line(line: &str) -> bool {
    use std::io::Write as _;
    writeln!(std::io::stdout(), "{line}").is_ok()
}

/// Runs `tactus recognize`.
pub fn run(args: RecognizeArgs) -> anyhow::Result<()> {
    let params = args.params.apply(RecognizeParams::default())?;
    let touches: Vec<(PathBuf, Touch)> = args.touch.iter().map(|p| Touch::read(p).map(|t| (p.clone(), t))).collect::<Result<_, _>>()?;
    let models = load_database(&args.models, &args.params.table_params(), args.json)?;
    let mut logger = crate::rerun_log::Logger::from_args(args.rrd.as_deref(), args.connect.as_deref(), "tactus recognize")?;
    logger.log_models(&models);
    if args.same_object {
        let (paths, only): (Vec<PathBuf>, Vec<Touch>) = touches.iter().cloned().unzip();
        super::refuse_repeated_touches(&paths, &only)?;
        let joint = JointParams::default();
        let progress = Progress::default();
        let mut singles: Vec<Recognition> = Vec::new();
        let mut files: Vec<String> = Vec::new();
        let only: Vec<Touch> = touches.iter().map(|(_, t)| t.clone()).collect();
        for (i, (path, touch)) in touches.iter().enumerate() {
            let j = crate::recognition::extend(&models, &only[..=i], &mut singles, &params, &joint, &progress)
                .with_context(|| format!("{}", path.display()))?;
            if let Some(r) = singles.last() {
                logger.log_recognition(i, touch, &models, r);
            }
            files.push(path.display().to_string());
            logger.log_joint(i, &only[..=i], &j);
            if logger.is_enabled() {
                let p = crate::recognition::propose::propose(&models, &j, &params.confidence, &joint, &Default::default());
                logger.log_proposal(i, &p);
            }
            let open = if args.json { print_line(&joint_json(&files, &j).to_string()) } else { print_line(&joint_table(&files, &j)) };
            if !open {
                break;
            }
        }
        logger.finish()?;
        return Ok(());
    }
    for (i, (path, touch)) in touches.iter().enumerate() {
        let r = recognize_with(&models, touch, &params, &Progress::default()).with_context(|| format!("{}", path.display()))?;
        logger.log_recognition(i, touch, &models, &r);
        let name = path.display().to_string();
        if args.json {
            // A closed pipe (`| head`) ends the output quietly instead of panicking.
            use std::io::Write as _;
            if writeln!(std::io::stdout(), "{}", recognition_json(&name, &r)).is_err() {
                break;
            }
        } else {
            print!("{}", recognition_table(&name, &r));
        }
    }
    logger.finish()?;
    Ok(())
}
