//! `tactus curvature`: a mesh's curvature at its table vertices (or every vertex) as CSV.

use std::fmt::Write as _;
use std::path::PathBuf;

use clap::Args;

use crate::geometry::mesh::Mesh;
use crate::geometry::mesh_curvature::{curvature_at_vertex, sample_table_vertices};
use crate::recognition::TableParams;

/// Arguments of `tactus curvature`.
#[derive(Args, Debug)]
pub struct CurvatureArgs {
    /// The mesh (`.obj`).
    #[arg(long)]
    pub mesh: PathBuf,
    /// Every vertex instead of the method's sampled table vertices.
    #[arg(long)]
    pub all: bool,
    /// The CSV to write: `vertex,k1,k2,nx,ny,nz` per row.
    #[arg(long)]
    pub out: PathBuf,
}

/// Runs `tactus curvature`.
pub fn run(args: CurvatureArgs) -> anyhow::Result<()> {
    crate::io::refuse_overwriting_input(&args.out, &[&args.mesh])?;
    crate::io::check_size(&args.mesh, crate::io::MAX_MESH_FILE_BYTES, "mesh file")
        .map_err(|e| anyhow::anyhow!("{}: {e}", args.mesh.display()))?;
    let (mesh, warnings) = Mesh::load(&args.mesh)?;
    for w in warnings {
        eprintln!("warning: {w}");
    }
    let params = TableParams::default();
    let vertices: Vec<u32> =
        if args.all { (0..mesh.vertices().len() as u32).collect() } else { sample_table_vertices(&mesh, &params.sampling) };
    use rayon::prelude::*;
    let rows: Vec<Option<String>> = vertices
        .par_iter()
        .map(|&v| {
            curvature_at_vertex(&mesh, v, &params.curvature)
                .map(|c| format!("{v},{:.8},{:.8},{:.6},{:.6},{:.6}\n", c.k1, c.k2, c.normal.x, c.normal.y, c.normal.z))
        })
        .collect();
    let mut text = String::from("vertex,k1,k2,nx,ny,nz\n");
    let mut skipped = 0;
    for r in rows {
        match r {
            Some(r) => text.push_str(&r),
            None => skipped += 1,
        }
    }
    crate::io::write_atomic(&args.out, text.as_bytes()).map_err(|e| anyhow::anyhow!("{}: {e}", args.out.display()))?;
    let mut msg = format!("{}: {} vertices", args.out.display(), vertices.len() - skipped);
    if skipped > 0 {
        let _ = write!(msg, " ({skipped} skipped: too few neighbours for a fit)");
    }
    println!("{msg}");
    Ok(())
}
