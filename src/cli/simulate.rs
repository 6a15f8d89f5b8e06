//! `tactus simulate`: simulated touches on a model, each written with its truth file.

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::recognition::simulate_on_model;
use crate::recognition::{Model, TableParams};
use crate::touch::simulate::{ContactSpec, SimulateParams};

/// Most touches one run writes.
pub const MAX_COUNT: usize = 100_000;

/// Arguments of `tactus simulate`.
#[derive(Args, Debug)]
pub struct SimulateArgs {
    /// The model (`.toml` closed form or `.obj` mesh).
    #[arg(long)]
    pub model: PathBuf,
    /// Contact at random surface points (the default when no --uv/--near is given).
    #[arg(long)]
    pub random: bool,
    /// Closed forms: the contact's parameters `u,v`.
    #[arg(long, value_parser = parse_pair)]
    pub uv: Option<(f64, f64)>,
    /// Meshes: contact at the surface point nearest `x,y,z` (model frame).
    #[arg(long, value_parser = parse_triple)]
    pub near: Option<[f64; 3]>,
    /// How many touches.
    #[arg(long, default_value_t = 1)]
    pub count: usize,
    /// Points per curve (odd).
    #[arg(long, default_value_t = 21)]
    pub points: usize,
    /// Arc-length spacing, mm.
    #[arg(long, default_value_t = 1.2)]
    pub spacing: f64,
    /// Uniform noise half-width per coordinate, mm.
    #[arg(long, default_value_t = 0.1)]
    pub noise: f64,
    /// Angle between the section planes, degrees.
    #[arg(long, default_value_t = 60.0)]
    pub angle: f64,
    /// Random seed (touch k uses seed + k, wrapping past `u64::MAX`).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Keep the touch in the model frame (no random rigid motion).
    #[arg(long)]
    pub no_motion: bool,
    /// Output folder (touches `NAME_kk.json` with `NAME_kk.truth.json` beside them), or a
    /// `.json` file when --count is 1.
    #[arg(long)]
    pub out: PathBuf,
}

fn parse_pair(s: &str) -> Result<(f64, f64), String> {
    let v: Vec<f64> = s.split(',').map(|x| x.trim().parse::<f64>().map_err(|e| format!("`{x}`: {e}"))).collect::<Result<_, _>>()?;
    match v[..] {
        [a, b] if a.is_finite() && b.is_finite() => Ok((a, b)),
        _ => Err(format!("expected two finite numbers u,v, got `{s}`")),
    }
}

fn parse_triple(s: &str) -> Result<[f64; 3], String> {
    let v: Vec<f64> = s.split(',').map(|x| x.trim().parse::<f64>().map_err(|e| format!("`{x}`: {e}"))).collect::<Result<_, _>>()?;
    match v[..] {
        [a, b, c] if a.is_finite() && b.is_finite() && c.is_finite() => Ok([a, b, c]),
        _ => Err(format!("expected three finite numbers x,y,z, got `{s}`")),
    }
}

/// Runs `tactus simulate`.
pub fn run(args: SimulateArgs) -> anyhow::Result<()> {
    let params = SimulateParams {
        n_points: args.points,
        spacing_mm: args.spacing,
        plane_angle_deg: args.angle,
        noise_mm: args.noise,
        rigid_motion: !args.no_motion,
        translation_mm: 100.0,
    };
    params.validate()?;
    anyhow::ensure!((1..=MAX_COUNT).contains(&args.count), "--count must be from 1 to {MAX_COUNT}, got {}", args.count);
    crate::io::refuse_overwriting_input(&args.out, &[&args.model])?;
    // A model is a closed form by its extension ([`Model::load`]): say a contact of the wrong kind
    // before loading it.
    let closed = args.model.extension().and_then(|e| e.to_str()).is_some_and(|e| e.eq_ignore_ascii_case("toml"));
    anyhow::ensure!(
        !(closed && args.near.is_some() && args.uv.is_none()),
        "{}: --near is for meshes; give a closed form's contact by its parameters with --uv u,v",
        args.model.display()
    );
    anyhow::ensure!(
        !(!closed && args.uv.is_some() && args.near.is_none()),
        "{}: --uv is for closed forms; give a mesh's contact with --near x,y,z",
        args.model.display()
    );
    let model = Model::load(&args.model, &TableParams::default())?;
    let contact = match (args.uv, args.near) {
        (Some((u, v)), None) => ContactSpec::Uv(u, v),
        (None, Some(p)) => ContactSpec::Near(p.into()),
        (None, None) => ContactSpec::Random,
        (Some(_), Some(_)) => anyhow::bail!("give --uv or --near, not both"),
    };
    let single_file = args.out.extension().is_some_and(|e| e == "json");
    anyhow::ensure!(!single_file || args.count == 1, "{}: a single .json output takes --count 1", args.out.display());
    for k in 0..args.count {
        let seed = args.seed.wrapping_add(k as u64);
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let (touch, truth) = simulate_on_model(&model, contact, &params, seed, &mut rng)
            .with_context(|| format!("{}: simulating touch {k}", args.model.display()))?;
        let path = if single_file { args.out.clone() } else { args.out.join(format!("{}_{k:02}.json", model.name)) };
        touch.write(&path)?;
        let truth_path = crate::touch::Truth::path_for(&path).remove(0);
        truth.write(&truth_path)?;
        println!("{}", path.display());
    }
    Ok(())
}
