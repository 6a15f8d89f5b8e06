//! The command line: one file per subcommand; this file parses and dispatches.
//!
//! Every error is printed once, as one line naming the file, the place and the problem, and
//! exits with code 2 (bad input). Clap's own usage errors exit with 2 as well.

pub mod assets;
pub mod bench;
pub mod cache;
pub mod curvature;
pub mod estimate;
pub mod experiment;
pub mod fuzz;
pub mod gui;
pub mod params;
pub mod propose;
pub mod recognize;
pub mod screenshot;
pub mod simulate;
pub mod tables;
pub mod touch_import;

use std::ffi::OsString;
use std::path::PathBuf;

use clap::{Parser, Subcommand};

/// Recognize an object by touch: three data curves, principal curvatures, lookup tables and
/// local-search registration (Ibrayev & Jia, IEEE T-ASE 2012).
#[derive(Parser, Debug)]
#[command(name = "tactus", version, about, long_about = None)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands.
#[derive(Subcommand, Debug)]
pub enum Command {
    /// Simulate touches on a model (closed form or mesh) and write them with their truth.
    Simulate(simulate::SimulateArgs),
    /// Estimate the contact geometry (normal, principal curvatures) of a touch.
    Estimate(estimate::EstimateArgs),
    /// Recognize touches against a database of models.
    Recognize(recognize::RecognizeArgs),
    /// Propose where to touch next to tell the remaining hypotheses apart.
    Propose(propose::ProposeArgs),
    /// Reproduce the method's studies and write EXPERIMENTS.md.
    Experiment(experiment::ExperimentArgs),
    /// Build touch files from other formats.
    Touch(touch_import::TouchArgs),
    /// Write the curvature of a mesh's table vertices (or all) as CSV.
    Curvature(curvature::CurvatureArgs),
    /// Build (and cache) the lookup tables of a database.
    Tables(tables::TablesArgs),
    /// The model cache: remove what no load reads again (`cache prune`).
    Cache(cache::CacheArgs),
    /// Regenerate the bundled models.
    Assets(assets::AssetsArgs),
    /// Open the interactive workbench.
    Gui(gui::GuiArgs),
    /// Render the workbench headless to a PNG.
    Screenshot(screenshot::ScreenshotArgs),
    /// Benchmark recognition on a folder of touches with truth files; writes a Markdown table.
    Bench(bench::BenchArgs),
    /// Fuzz a file reader with mutated inputs (panics are bugs; crashes saved to the corpus).
    Fuzz(fuzz::FuzzArgs),
}

/// Parses `args` and runs; returns the process exit code.
pub fn main_with_args(args: impl IntoIterator<Item = OsString>) -> i32 {
    let cli = match Cli::try_parse_from(args) {
        Ok(cli) => cli,
        Err(e) => {
            let code = if e.use_stderr() { 2 } else { 0 };
            let _ = e.print();
            return code;
        }
    };
    match run(cli) {
        Ok(()) => 0,
        Err(e) => {
            eprintln!("error: {}", one_line(&e));
            2
        }
    }
}

/// The error and its causes on one line.
pub fn one_line(e: &anyhow::Error) -> String {
    let mut parts: Vec<String> = Vec::new();
    for cause in e.chain() {
        let s = cause.to_string();
        if !parts.iter().any(|p| p.contains(&s)) {
            parts.push(s);
        }
    }
    parts.join(": ").replace('\n', " ")
}

fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Simulate(a) => simulate::run(a),
        Command::Estimate(a) => estimate::run(a),
        Command::Recognize(a) => recognize::run(a),
        Command::Propose(a) => propose::run(a),
        Command::Experiment(a) => experiment::run(a),
        Command::Touch(a) => touch_import::run(a),
        Command::Curvature(a) => curvature::run(a),
        Command::Tables(a) => tables::run(a),
        Command::Cache(a) => cache::run(a),
        Command::Assets(a) => assets::run(a),
        Command::Gui(a) => gui::run(a),
        Command::Screenshot(a) => screenshot::run(a),
        Command::Bench(a) => bench::run(a),
        Command::Fuzz(a) => fuzz::run(a),
    }
}

/// Refuses touches of one object of which one repeats another's samples ([`Touch::repeats`]).
///
/// [`Touch::repeats`]: crate::touch::Touch::repeats
pub fn refuse_repeated_touches(paths: &[PathBuf], touches: &[crate::touch::Touch]) -> anyhow::Result<()> {
    for (j, t) in touches.iter().enumerate() {
        if let Some(i) = touches[..j].iter().position(|u| u.repeats(t)) {
            anyhow::bail!(
                "{}: touch {} repeats the samples of touch {} ({}): each of its samples lies within {} mm of one of that touch's; the touches of one object must be separate contacts",
                paths[j].display(),
                j + 1,
                i + 1,
                paths[i].display(),
                crate::touch::format::REPEATED_SAMPLE_MM
            );
        }
    }
    Ok(())
}

/// The bundled assets folder: `./assets` when run from the repository, else the one this
/// binary was built from.
pub fn assets_dir() -> PathBuf {
    let local = PathBuf::from("assets");
    if local.is_dir() { local } else { PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("assets") }
}

/// The default database: the bundled meshes.
pub fn default_models() -> Vec<PathBuf> {
    vec![assets_dir().join("meshes")]
}
