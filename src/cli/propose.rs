//! `tactus propose`: where to touch next, after touches on one still object.

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;
use serde_json::json;

use super::params::ParamArgs;
use super::recognize::load_database;
use crate::recognition::propose::{Proposal, ProposeParams, propose};
use crate::recognition::{JointParams, Progress, RecognizeParams, extend};
use crate::touch::Touch;

/// Arguments of `tactus propose`.
#[derive(Args, Debug)]
pub struct ProposeArgs {
    /// Model files or folders of them (default: the bundled meshes).
    #[arg(long, num_args = 1..)]
    pub models: Vec<PathBuf>,
    /// The touches so far, in order, on one object that did not move (one sensor frame).
    #[arg(long, num_args = 1.., required = true)]
    pub touch: Vec<PathBuf>,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
    /// Recognition parameters.
    #[command(flatten)]
    pub params: ParamArgs,
}

/// The JSON of a proposal.
pub fn proposal_json(files: &[String], p: &Proposal) -> serde_json::Value {
    let v = |x: &nalgebra::Vector3<f64>| [x.x, x.y, x.z];
    json!({
        "touches": files,
        "frame": "sensor",
        "decided": p.decided,
        "leading": p.leading,
        "point": p.next.as_ref().map(|n| [n.point.x, n.point.y, n.point.z]),
        "normal": p.next.as_ref().map(|n| v(&n.normal)),
        "point_model": p.next.as_ref().map(|n| [n.point_model.x, n.point_model.y, n.point_model.z]),
        "separates": p.next.as_ref().map(|n| n.separates.clone()).unwrap_or_default(),
        "expected_gain": p.next.as_ref().map(|n| n.expected_gain_bits),
        "entropy_bits": p.entropy_bits,
        "hypotheses": p.hypotheses.iter().map(|h| json!({"model": h.model, "weight": h.weight})).collect::<Vec<_>>(),
        "reason": p.reason,
    })
}

/// Runs `tactus propose`.
pub fn run(args: ProposeArgs) -> anyhow::Result<()> {
    let params = args.params.apply(RecognizeParams::default())?;
    let touches: Vec<Touch> = args.touch.iter().map(|p| Touch::read(p)).collect::<Result<_, _>>()?;
    super::refuse_repeated_touches(&args.touch, &touches)?;
    let models = load_database(&args.models, &args.params.table_params(), args.json)?;
    let progress = Progress::default();
    let joint = JointParams::default();
    let mut singles = Vec::new();
    let mut j = None;
    for (k, path) in args.touch.iter().enumerate() {
        j = Some(extend(&models, &touches[..=k], &mut singles, &params, &joint, &progress).with_context(|| format!("{}", path.display()))?);
    }
    let j = j.context("no touch given")?;
    let p = propose(&models, &j, &params.confidence, &joint, &ProposeParams::default());
    let files: Vec<String> = args.touch.iter().map(|p| p.display().to_string()).collect();
    if args.json {
        println!("{}", proposal_json(&files, &p));
    } else {
        for line in j.verdict() {
            println!("{line}");
        }
        println!("{}", p.summary());
    }
    Ok(())
}
