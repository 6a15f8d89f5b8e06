//! `tactus experiment`: the method's studies, written to EXPERIMENTS.md.

use std::path::PathBuf;

use clap::{Args, Subcommand};

use super::params::ParamArgs;
use crate::recognition::model::load_models;
use crate::recognition::{RecognizeParams, TableParams};

/// Arguments of `tactus experiment`.
#[derive(Args, Debug)]
pub struct ExperimentArgs {
    /// Which study.
    #[command(subcommand)]
    pub study: Study,
}

/// The studies.
#[derive(Subcommand, Debug)]
pub enum Study {
    /// The closed-form simulation study (method §V) and the real algebraic objects.
    ClosedForm {
        /// Markdown file to update.
        #[arg(long, default_value = "EXPERIMENTS.md")]
        out: PathBuf,
        /// Seed.
        #[arg(long, default_value_t = 2012)]
        seed: u64,
        /// Write a Rerun recording of every recognition.
        #[arg(long)]
        rrd: Option<PathBuf>,
        /// Recognition parameters.
        #[command(flatten)]
        params: ParamArgs,
    },
    /// The mesh study (method §VI) on a folder of meshes (default: the bundled ones).
    Mesh {
        /// Models (default: the bundled meshes).
        #[arg(long, num_args = 1..)]
        models: Vec<PathBuf>,
        /// Random touches per model for the recognition rate.
        #[arg(long, default_value_t = 20)]
        touches: usize,
        /// Repeat the one-touch matrix with this many more seeds (its diagonal only).
        #[arg(long, default_value_t = 4)]
        matrix_repeats: usize,
        /// Markdown file to update.
        #[arg(long, default_value = "EXPERIMENTS.md")]
        out: PathBuf,
        /// Seed.
        #[arg(long, default_value_t = 2012)]
        seed: u64,
        /// Write a Rerun recording of the one-touch-per-model matrix.
        #[arg(long)]
        rrd: Option<PathBuf>,
        /// Recognition parameters.
        #[command(flatten)]
        params: ParamArgs,
    },
}

/// The recognition parameters of the closed-form study: the library defaults, with the curve
/// fit over all 61 samples as a quartic (measured in EXPERIMENTS.md: the method's 13-sample
/// parabola is too noisy at ±0.001 on these unit-size surfaces).
pub fn closed_form_params() -> RecognizeParams {
    let mut p = RecognizeParams::default();
    p.estimate.half_window = 0;
    p.estimate.degree = 4;
    p
}

/// Runs `tactus experiment ...`.
pub fn run(args: ExperimentArgs) -> anyhow::Result<()> {
    match args.study {
        Study::ClosedForm { out, seed, rrd, params } => {
            let params = params.apply(closed_form_params())?;
            let dir = super::assets_dir().join("models");
            let names = |ns: &[&str]| ns.iter().map(|n| dir.join(format!("{n}.toml"))).collect::<Vec<_>>();
            let sim = load_models(
                &names(&["ellipsoid", "elliptic_paraboloid", "monkey_saddle", "crossed_trough"]),
                &TableParams::default(),
                &|_| {},
            )?;
            let real = load_models(
                &names(&["cylinder_d50", "cylinder_d94", "elliptic_cylinder", "sphere_r33"]),
                &TableParams::default(),
                &|_| {},
            )?;
            let study = crate::experiment::closed_form_study(&sim, &real, &params, seed)?;
            if let Some(path) = rrd {
                let mut logger = crate::rerun_log::Logger::from_args(Some(&path), None, "tactus experiment closed-form")?;
                logger.log_models(&sim);
                logger.finish()?;
            }
            let title = "Closed-form study (method §V)";
            let body = format!("Command: `tactus experiment closed-form --seed {seed}`\n\n{}", study.markdown);
            crate::experiment::replace_section(&out, "closed-form", title, &body).map_err(|e| anyhow::anyhow!("{}: {e}", out.display()))?;
            print!("{}", study.markdown);
            println!("\nwritten to {}", out.display());
            Ok(())
        }
        Study::Mesh { models, touches, matrix_repeats, out, seed, rrd, params } => {
            let params = params.apply(RecognizeParams::default())?;
            anyhow::ensure!((1..=10_000).contains(&touches), "--touches must be from 1 to 10000, got {touches}");
            anyhow::ensure!(matrix_repeats <= 1000, "--matrix-repeats must be at most 1000, got {matrix_repeats}");
            let paths = if models.is_empty() { super::default_models() } else { models };
            let db = load_models(&paths, &TableParams::default(), &|m| {
                eprintln!("loaded {} ({} table entries)", m.name, m.table.entries.len())
            })?;
            let (md, trials) = crate::experiment::mesh_study(&db, &params, touches, seed, matrix_repeats)?;
            if let Some(path) = rrd {
                let mut logger = crate::rerun_log::Logger::from_args(Some(&path), None, "tactus experiment mesh")?;
                logger.log_models(&db);
                for (i, t) in trials.iter().enumerate() {
                    logger.log_recognition(i, &t.touch, &db, &t.recognition);
                }
                logger.finish()?;
            }
            let body =
                format!("Command: `tactus experiment mesh --touches {touches} --matrix-repeats {matrix_repeats} --seed {seed}`\n\n{md}");
            crate::experiment::replace_section(&out, "mesh", "Mesh study (method §VI)", &body)
                .map_err(|e| anyhow::anyhow!("{}: {e}", out.display()))?;
            print!("{md}");
            println!("\nwritten to {}", out.display());
            Ok(())
        }
    }
}
