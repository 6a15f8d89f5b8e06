//! `tactus assets generate`: regenerate the bundled mesh models bit for bit.

use std::path::PathBuf;

use clap::{Args, Subcommand};

/// Arguments of `tactus assets`.
#[derive(Args, Debug)]
pub struct AssetsArgs {
    /// What to do.
    #[command(subcommand)]
    pub command: AssetsCommand,
}

/// Subcommands of `tactus assets`.
#[derive(Subcommand, Debug)]
pub enum AssetsCommand {
    /// Write every bundled mesh as OBJ.
    Generate {
        /// Output folder.
        #[arg(long, default_value = "assets/meshes")]
        out: PathBuf,
    },
}

/// Runs `tactus assets ...`.
pub fn run(args: AssetsArgs) -> anyhow::Result<()> {
    match args.command {
        AssetsCommand::Generate { out } => {
            for m in crate::bundled_assets::bundled_models() {
                let path = out.join(format!("{}.obj", m.name));
                crate::bundled_assets::write_obj(&m, &path).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
                println!("{}: {} vertices, {} faces", path.display(), m.vertices.len(), m.triangles.len());
            }
            Ok(())
        }
    }
}
