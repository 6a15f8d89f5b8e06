//! `tactus estimate`: the contact geometry of a touch (method §2).

use std::path::PathBuf;

use clap::Args;
use serde_json::json;

use crate::touch::{EstimateParams, Touch, estimate_coarsened};

/// Arguments of `tactus estimate`.
#[derive(Args, Debug)]
pub struct EstimateArgs {
    /// The touch file.
    #[arg(long)]
    pub touch: PathBuf,
    /// Samples on each side of the contact in each fit (0 = all).
    #[arg(long)]
    pub half_window: Option<usize>,
    /// Degree of the per-curve polynomial.
    #[arg(long)]
    pub degree: Option<usize>,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

/// Runs `tactus estimate`.
pub fn run(args: EstimateArgs) -> anyhow::Result<()> {
    let touch = Touch::read(&args.touch)?;
    let mut params = EstimateParams::default();
    if let Some(h) = args.half_window {
        params.half_window = h;
    }
    if let Some(d) = args.degree {
        anyhow::ensure!((2..=6).contains(&d), "--degree must be from 2 to 6, got {d}");
        params.degree = d;
    }
    // Averaged down here, as the estimate would, to say by how much.
    let (coarse, averaged) = params.coarsened(&touch);
    let e = estimate_coarsened(&coarse, &params).map_err(|err| anyhow::anyhow!("{}: {err}", args.touch.display()))?;
    let v = |x: &nalgebra::Vector3<f64>| [x.x, x.y, x.z];
    if args.json {
        let out = json!({
            "touch": args.touch.display().to_string(),
            "contact": [e.contact.x, e.contact.y, e.contact.z],
            "normal": v(&e.normal), "dir1": v(&e.dir1), "dir2": v(&e.dir2),
            "k1": e.k1, "k2": e.k2, "curvature_sigma": e.curvature_sigma,
            "normal_curvatures": e.fits.iter().map(|f| f.normal_curvature).collect::<Vec<_>>(),
            "residual_rms": e.fits.iter().map(|f| f.residual_rms).collect::<Vec<_>>(),
            "averaged": averaged,
        });
        println!("{out}");
    } else {
        println!("{}", args.touch.display());
        if averaged > 1 {
            println!(
                "  averaged  {averaged} samples to a point: curves of up to {} samples (more than {}) fitted as at most {}",
                touch.curves.iter().map(Vec::len).max().unwrap_or(0),
                params.max_points_per_curve,
                params.coarse_points_per_curve
            );
        }
        println!("  contact   [{:.4}, {:.4}, {:.4}] mm", e.contact.x, e.contact.y, e.contact.z);
        println!("  normal    [{:.5}, {:.5}, {:.5}]", e.normal.x, e.normal.y, e.normal.z);
        println!("  k1, k2    {:.6}, {:.6} mm⁻¹  (σ ≈ {:.6}; convex positive)", e.k1, e.k2, e.curvature_sigma);
        println!("  dir1      [{:.5}, {:.5}, {:.5}]", e.dir1.x, e.dir1.y, e.dir1.z);
        for (j, f) in e.fits.iter().enumerate() {
            println!("  curve {j}   κn = {:.6} mm⁻¹, fit residual {:.4} mm", f.normal_curvature, f.residual_rms);
        }
    }
    Ok(())
}
