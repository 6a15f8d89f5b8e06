//! `tactus assets generate`: regenerate the bundled mesh models bit for bit; `tactus assets
//! vary`: a larger database of anisotropically scaled copies of given meshes (the scaling
//! benchmarks' databases).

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
    /// Write a database of `--count` meshes: the given ones as they are, then copies of them in
    /// turn, each scaled along x, y and z by its own random factors in `1 ± --spread`, named
    /// `STEM-vNNNN.obj` (the scaling benchmarks' databases: the models differ, and a touch of
    /// an original is answered among its own deformed copies).
    Vary {
        /// Meshes (files or folders).
        #[arg(long, num_args = 1.., required = true)]
        from: Vec<PathBuf>,
        /// Meshes in the database written, the originals included.
        #[arg(long)]
        count: usize,
        /// Largest relative change of each axis.
        #[arg(long, default_value_t = 0.25)]
        spread: f64,
        /// Seed of the scale factors.
        #[arg(long, default_value_t = 2012)]
        seed: u64,
        /// Output folder (created; existing files of the same names are replaced).
        #[arg(long)]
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
        AssetsCommand::Vary { from, count, spread, seed, out } => vary(&from, count, spread, seed, &out),
    }
}

/// `tactus assets vary`.
fn vary(from: &[PathBuf], count: usize, spread: f64, seed: u64, out: &std::path::Path) -> anyhow::Result<()> {
    use rand::{Rng, SeedableRng};
    anyhow::ensure!(spread.is_finite() && (0.0..0.9).contains(&spread), "--spread must be in [0, 0.9), got {spread}");
    let files = crate::recognition::model::model_files(from)?;
    let meshes: Vec<PathBuf> = files.into_iter().filter(|f| !f.extension().is_some_and(|e| e.eq_ignore_ascii_case("toml"))).collect();
    anyhow::ensure!(!meshes.is_empty(), "no mesh files among {from:?}");
    anyhow::ensure!(count >= meshes.len(), "--count {count} is fewer than the {} meshes given", meshes.len());
    anyhow::ensure!(count <= 100_000, "--count {count} is more than 100000");
    std::fs::create_dir_all(out).map_err(|e| anyhow::anyhow!("{}: cannot create the folder: {e}", out.display()))?;
    let mut stems = std::collections::HashSet::new();
    let mut loaded = Vec::new();
    for f in &meshes {
        let stem = f.file_stem().and_then(|s| s.to_str()).unwrap_or("mesh").to_string();
        anyhow::ensure!(stems.insert(stem.clone()), "two meshes are both named `{stem}`: rename one");
        let (mesh, _) = crate::geometry::mesh::Mesh::load(f)?;
        let path = out.join(format!("{stem}.obj"));
        mesh.write_obj(&path)?;
        loaded.push((stem, mesh));
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    for i in 0..count - loaded.len() {
        let (stem, mesh) = &loaded[i % loaded.len()];
        let s: [f64; 3] = std::array::from_fn(|_| 1.0 + rng.random_range(-spread..=spread));
        let vertices: Vec<nalgebra::Point3<f64>> =
            mesh.vertices().iter().map(|p| nalgebra::Point3::new(p.x * s[0], p.y * s[1], p.z * s[2])).collect();
        let (scaled, _) = crate::geometry::mesh::Mesh::from_triangles(vertices, mesh.triangles().to_vec())?;
        let path = out.join(format!("{stem}-v{:04}.obj", i + 1));
        scaled.write_obj(&path)?;
        println!("{}: {stem} scaled by ({:.3}, {:.3}, {:.3})", path.display(), s[0], s[1], s[2]);
    }
    println!("{count} meshes in {}", out.display());
    Ok(())
}
