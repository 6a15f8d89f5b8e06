//! `tactus cache`: the model cache's folder, and the removal of what no load reads again.

use std::collections::HashSet;
use std::ffi::OsString;
use std::path::PathBuf;

use anyhow::Context;
use clap::{Args, Subcommand};

use crate::geometry::mesh_io::MeshFormat;
use crate::geometry::surfaces::read_model_file;
use crate::io::human_bytes;
use crate::recognition::TableParams;
use crate::recognition::cache::{cache_dir, prune};
use crate::recognition::model::model_files;

/// Arguments of `tactus cache`.
#[derive(Args, Debug)]
pub struct CacheArgs {
    /// What to do with the cache.
    #[command(subcommand)]
    pub command: CacheCommand,
}

/// The subcommands of `tactus cache`.
#[derive(Subcommand, Debug)]
pub enum CacheCommand {
    /// Remove the files no load will read again: stamps of files gone or changed, damaged
    /// stamps, files of formats this build does not read, temporary files of unfinished writes;
    /// with `--keep`, also every table, stored mesh and stamp those databases do not use.
    Prune(PruneArgs),
}

/// Arguments of `tactus cache prune`.
#[derive(Args, Debug)]
pub struct PruneArgs {
    /// The model files or folders still in use: every table, stored mesh and stamp that none
    /// of them uses is removed too (their tables under our and the method's parameters are
    /// kept). Without it, only what no load can read again is removed.
    #[arg(long, num_args = 1..)]
    pub keep: Vec<PathBuf>,
    /// List what would be removed, and remove nothing.
    #[arg(long)]
    pub dry_run: bool,
    /// Print the report as JSON.
    #[arg(long)]
    pub json: bool,
}

/// Runs `tactus cache`.
pub fn run(args: CacheArgs) -> anyhow::Result<()> {
    match args.command {
        CacheCommand::Prune(a) => run_prune(a),
    }
}

fn run_prune(args: PruneArgs) -> anyhow::Result<()> {
    let dir = cache_dir();
    // Every kept file is known before anything is removed: a database that does not load
    // stops the prune with nothing removed.
    let keep: Option<HashSet<OsString>> = if args.keep.is_empty() {
        None
    } else {
        use rayon::prelude::*;
        let files = model_files(&args.keep)?;
        let params = [TableParams::default(), TableParams::method()];
        let used: Vec<Vec<PathBuf>> = files
            .par_iter()
            .map(|f| {
                if MeshFormat::from_path(f).is_none() {
                    // A closed form uses no cache file, but one that does not load is still a
                    // database that does not load.
                    read_model_file(f).context("a kept model does not load, so nothing was removed")?;
                    return Ok(Vec::new());
                }
                prune::files_in_use(&dir, f, &params).context("the files a kept model uses are not known, so nothing was removed")
            })
            .collect::<anyhow::Result<_>>()?;
        Some(used.iter().flatten().filter_map(|p| p.file_name().map(OsString::from)).collect())
    };
    let report =
        prune::prune(&dir, keep.as_ref(), args.dry_run).with_context(|| format!("{}: cannot list the cache folder", dir.display()))?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        println!("cache folder: {}", dir.display());
        let removed = if args.dry_run { "would remove" } else { "removed" };
        for f in &report.removed {
            println!("{removed:<12}  {:<9} {:>10}  {}: {}", f.kind, human_bytes(f.bytes), file_name(&f.path), f.reason);
        }
        for f in &report.left_alone {
            println!("{:<12}  {:<9} {:>10}  {}: {}", "left alone", f.kind, human_bytes(f.bytes), file_name(&f.path), f.reason);
        }
        let files = |n: usize| if n == 1 { "1 file".to_string() } else { format!("{n} files") };
        println!(
            "{removed} {} ({}); kept {} ({}); left alone {}",
            files(report.removed.len()),
            human_bytes(report.removed_bytes()),
            files(report.kept),
            human_bytes(report.kept_bytes),
            report.left_alone.len()
        );
    }
    if let Some((path, e)) = report.failed.first() {
        anyhow::bail!("{}: could not remove it: {e} ({} files could not be removed)", path.display(), report.failed.len());
    }
    Ok(())
}

fn file_name(p: &std::path::Path) -> String {
    p.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default()
}
