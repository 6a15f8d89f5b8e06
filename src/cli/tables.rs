//! `tactus tables`: build (and cache) the lookup tables of a database, with a progress bar.

use std::path::PathBuf;

use clap::Args;

use crate::recognition::TableParams;
use crate::recognition::model::{load_models, model_files};

/// Arguments of `tactus tables`.
#[derive(Args, Debug)]
pub struct TablesArgs {
    /// Model files or folders (default: the bundled meshes).
    #[arg(long, num_args = 1..)]
    pub models: Vec<PathBuf>,
}

/// Runs `tactus tables`.
pub fn run(args: TablesArgs) -> anyhow::Result<()> {
    let paths = if args.models.is_empty() { super::default_models() } else { args.models };
    let n = model_files(&paths)?.len();
    let bar = indicatif::ProgressBar::new(n as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} {msg}").unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let models = load_models(&paths, &TableParams::default(), &|m| {
        bar.set_message(m.name.clone());
        bar.inc(1);
    })?;
    bar.finish_and_clear();
    println!("{:<24} {:>6} {:>9} {:>8}  {:<6}  mesh", "model", "kind", "entries", "secs", "source");
    for m in &models {
        for w in &m.warnings {
            eprintln!("warning: {w}");
        }
        println!(
            "{:<24} {:>6} {:>9} {:>8.3}  {:<6}  {}",
            m.name,
            if m.kind() == "mesh" { "mesh" } else { "closed" },
            m.table.entries.len(),
            m.table_secs,
            if m.table_from_cache { "cache" } else { "built" },
            match (m.kind(), m.mesh_from_cache) {
                ("mesh", true) => "stored",
                ("mesh", false) => "parsed",
                _ => "-",
            }
        );
    }
    println!("cache folder: {}", crate::recognition::cache::cache_dir().display());
    Ok(())
}
