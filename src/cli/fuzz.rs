//! `tactus fuzz`: runs the mutational fuzzer of one reader (or all) for a number of inputs and
//! reports inputs per second and every panic; crashing inputs are saved to the corpus folder,
//! where the integration tests replay them.

use std::path::PathBuf;

use clap::Args;

use crate::fuzz::{Target, fuzz};

/// Arguments of `tactus fuzz`.
#[derive(Args, Debug)]
pub struct FuzzArgs {
    /// The reader: touch, csv, obj, model, session, cache, mesh-cache, or `all`.
    #[arg(long)]
    pub target: String,
    /// How many mutated inputs (per target).
    #[arg(long, default_value_t = 100_000)]
    pub inputs: u64,
    /// The seed of the mutations.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// The corpus folder: extra starting inputs from `DIR/NAME/`, crashes saved there.
    #[arg(long, default_value = "tests/fuzz_corpus")]
    pub corpus: PathBuf,
    /// Do not save crashing inputs.
    #[arg(long)]
    pub no_save: bool,
    /// Write the built-in seed inputs to `DIR/NAME/seed-K` and stop (to start a corpus).
    #[arg(long)]
    pub dump_seeds: Option<PathBuf>,
}

/// Runs `tactus fuzz`; fails (exit 2) when any input panicked.
pub fn run(args: FuzzArgs) -> anyhow::Result<()> {
    let targets = if args.target == "all" { Target::ALL.to_vec() } else { vec![Target::from_name(&args.target)?] };
    if let Some(dir) = &args.dump_seeds {
        for t in &targets {
            for (k, seed) in t.seeds()?.iter().enumerate() {
                let path = dir.join(t.name()).join(format!("seed-{k}"));
                crate::io::write_atomic(&path, seed).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
                println!("{}", path.display());
            }
        }
        return Ok(());
    }
    let mut crashed = 0;
    for t in targets {
        let progress = |done: u64, r: &crate::fuzz::FuzzReport| {
            if done.is_multiple_of(1 << 20) {
                eprintln!("{}: {done} inputs, {:.0}/s, {} panics", t.name(), done as f64 / r.seconds.max(1e-9), r.panics.len());
            }
        };
        let r = fuzz(t, args.inputs, args.seed, Some(&args.corpus), !args.no_save, &progress)?;
        println!(
            "{}: {} inputs in {:.1} s ({:.0} inputs/s), {} accepted, {} refused, {} panics",
            t.name(),
            r.inputs,
            r.seconds,
            r.inputs as f64 / r.seconds.max(1e-9),
            r.accepted,
            r.refused,
            r.panics.len()
        );
        for ((hash, message), path) in r.panics.iter().zip(r.saved.iter().map(Some).chain(std::iter::repeat(None))) {
            println!("  panic {hash}: {message}{}", path.map(|p| format!(" (saved to {})", p.display())).unwrap_or_default());
        }
        crashed += r.panics.len();
    }
    anyhow::ensure!(crashed == 0, "{crashed} inputs panicked");
    Ok(())
}
