//! `tactus touch import`: a touch from three `x,y,z` text files, as robot logs come.

use std::path::PathBuf;

use clap::{Args, Subcommand};

use crate::touch::Touch;

/// Arguments of `tactus touch`.
#[derive(Args, Debug)]
pub struct TouchArgs {
    /// What to do.
    #[command(subcommand)]
    pub command: TouchCommand,
}

/// Subcommands of `tactus touch`.
#[derive(Subcommand, Debug)]
pub enum TouchCommand {
    /// Build a touch file from three CSV files of `x,y,z` rows (one per curve, in order).
    Import {
        /// The three curve files.
        #[arg(num_args = 3, required = true)]
        curves: Vec<PathBuf>,
        /// The touch file to write.
        #[arg(long)]
        out: PathBuf,
    },
}

/// Runs `tactus touch ...`.
pub fn run(args: TouchArgs) -> anyhow::Result<()> {
    match args.command {
        TouchCommand::Import { curves, out } => {
            let paths: [PathBuf; 3] = [curves[0].clone(), curves[1].clone(), curves[2].clone()];
            crate::io::refuse_overwriting_input(&out, &[&paths[0], &paths[1], &paths[2]])?;
            let touch = Touch::from_csv(&paths)?;
            touch.write(&out)?;
            println!("{}: {} points in 3 curves", out.display(), touch.n_points());
            Ok(())
        }
    }
}
