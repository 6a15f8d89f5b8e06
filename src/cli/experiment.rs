//! `tactus experiment`: the method's studies, written to EXPERIMENTS.md.

use std::path::PathBuf;

use clap::{Args, Subcommand};

use super::params::ParamArgs;
use crate::recognition::model::load_models;
use crate::recognition::{ConfidenceParams, RecognizeParams, TableParams};

/// Arguments of `tactus experiment`.
#[derive(Args, Debug)]
pub struct ExperimentArgs {
    /// Which study.
    #[command(subcommand)]
    pub study: Study,
}

/// Which axes of the noise study also run the open set.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum OpenSetAxes {
    /// The noise axis.
    Noise,
    /// Every axis.
    All,
    /// None.
    None,
}

/// The studies.
#[derive(Subcommand, Debug)]
pub enum Study {
    /// Time, load time and memory against the database's size, from the summaries of
    /// `tactus bench --json` runs on databases of several sizes (such as those of `tactus
    /// assets vary`): a Markdown table on standard output and a figure.
    Scaling {
        /// Summaries written by `tactus bench --json`, one per database.
        #[arg(long, num_args = 1.., required = true)]
        from: Vec<PathBuf>,
        /// The figure (PNG).
        #[arg(long, default_value = "screenshots/scaling.png")]
        out: PathBuf,
    },
    /// Where each touch's true site ranks in the lookup across the database, by the
    /// curvature alone (the budget's order) and with a wider curvature added (issue 11): a
    /// Markdown table on standard output.
    Retrieval {
        /// Models (files or folders); only meshes are ranked.
        #[arg(long, num_args = 1.., required = true)]
        models: Vec<PathBuf>,
        /// Folder of touch files, each with its truth (`NAME.truth.json` beside it or in
        /// `../truth/`).
        #[arg(long)]
        touches: PathBuf,
        /// The wider curvature's radius, mm.
        #[arg(long, default_value_t = 12.0)]
        radius: f64,
        /// Weights of the wider curvature (`0`: the lookup's own order).
        #[arg(long, value_delimiter = ',', default_values_t = vec![0.0, 0.5, 1.0, 2.0])]
        weights: Vec<f64>,
        /// An entry this close to the true contact (mm), on the touched side, is the true site.
        #[arg(long, default_value_t = 3.0)]
        within: f64,
        /// Also rank by height rings at these radii, mm (the surface's height above the
        /// tangent plane around each entry, against the touch's): off when not given.
        #[arg(long, value_delimiter = ',')]
        rings: Vec<f64>,
        /// Weights μ (mm²) of the curvature distance added to the ring error.
        #[arg(long, value_delimiter = ',', default_values_t = vec![3.0, 10.0])]
        ring_mu: Vec<f64>,
        /// The chosen ring score is also timed and ranked over the table's entries thinned to
        /// one per cube of this side, mm (`0` = every entry).
        #[arg(long, default_value_t = 2.5)]
        ring_thinning: f64,
        /// Also find the true site's position among the candidates of other first-pass lookups,
        /// each `SCALE:CAP`: the box's `σ` scale (the default's is 3; a smaller one narrows it)
        /// and the cap per side (250), as a retrieval that ranks a wider box by rings would read
        /// them.
        #[arg(long, value_delimiter = ',')]
        ring_lookups: Vec<String>,
    },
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
    /// Fits the confidence and the open-set threshold on simulated touches: each touch is
    /// recognized against its database and against the database without its model.
    Calibrate {
        /// Databases: each path (a folder, or a model file) is a database of its own
        /// (default: the bundled meshes).
        #[arg(long, num_args = 1..)]
        models: Vec<PathBuf>,
        /// Touches per model and noise level (even ones fit, odd ones check).
        #[arg(long, default_value_t = 6)]
        touches: usize,
        /// Noise half-widths, mm.
        #[arg(long, value_delimiter = ',', default_values_t = vec![0.05, 0.1, 0.2, 0.3])]
        noise: Vec<f64>,
        /// Keep the raw records (JSON lines) here.
        #[arg(long)]
        data: Option<PathBuf>,
        /// Refit from records written by earlier `--data` runs instead of simulating.
        #[arg(long, num_args = 1..)]
        from: Vec<PathBuf>,
        /// Only score these records (from `tactus bench --records`) under the fitted
        /// parameters; nothing is written.
        #[arg(long)]
        check: Option<PathBuf>,
        /// Markdown file to update.
        #[arg(long, default_value = "EXPERIMENTS.md")]
        out: PathBuf,
        /// Seed.
        #[arg(long, default_value_t = 2012)]
        seed: u64,
        /// Recognition parameters.
        #[command(flatten)]
        params: ParamArgs,
    },
    /// Several touches on one still object: joint recognition after 1, 2, 3 random or proposed
    /// touches, the stop rule, and the joint answers' calibration.
    Multitouch(MultitouchArgs),
    /// How top-1, localization and unknown answers degrade with noise, points per curve,
    /// spacing and plane angle (one axis at a time, the others at the mesh sampling).
    Noise {
        /// Databases: each path (a folder, or a model file) is a database of its own
        /// (default: the bundled meshes).
        #[arg(long, num_args = 1..)]
        models: Vec<PathBuf>,
        /// Touches per model and condition.
        #[arg(long, default_value_t = 1)]
        touches: usize,
        /// Noise half-widths, mm.
        #[arg(long, value_delimiter = ',', default_values_t = vec![0.0, 0.05, 0.1, 0.2, 0.3, 0.4, 0.5])]
        noise: Vec<f64>,
        /// Points per curve (odd).
        #[arg(long, value_delimiter = ',', default_values_t = vec![7.0, 11.0, 21.0, 31.0, 41.0])]
        points: Vec<f64>,
        /// Arc-length spacings, mm.
        #[arg(long, value_delimiter = ',', default_values_t = vec![0.6, 0.9, 1.2, 1.8, 2.4])]
        spacing: Vec<f64>,
        /// Plane angles, degrees.
        #[arg(long, value_delimiter = ',', default_values_t = vec![20.0, 30.0, 45.0, 60.0])]
        angle: Vec<f64>,
        /// Which axes also recognize each touch with its model left out: `noise` (default),
        /// `all`, or `none`.
        #[arg(long, value_enum, default_value_t = OpenSetAxes::Noise)]
        open_set: OpenSetAxes,
        /// Markdown file to update.
        #[arg(long, default_value = "EXPERIMENTS.md")]
        out: PathBuf,
        /// Folder for the figures (`noise_<database>.png`).
        #[arg(long, default_value = "screenshots")]
        plots: PathBuf,
        /// Keep the per-condition results (JSON) here.
        #[arg(long)]
        data: Option<PathBuf>,
        /// Seed.
        #[arg(long, default_value_t = 2012)]
        seed: u64,
        /// Recognition parameters.
        #[command(flatten)]
        params: ParamArgs,
    },
}

/// Arguments of `tactus experiment multitouch`.
#[derive(Args, Debug)]
pub struct MultitouchArgs {
    /// Databases: each path (a folder, or a model file) is a database of its own (default: the
    /// bundled meshes).
    #[arg(long, num_args = 1..)]
    pub models: Vec<PathBuf>,
    /// Touches per sequence.
    #[arg(long, default_value_t = 3)]
    pub touches: usize,
    /// Sequences per model, noise level and strategy (random and proposed touches).
    #[arg(long, default_value_t = 2)]
    pub sequences: usize,
    /// Random sequences per model and noise level also recognized without their model.
    #[arg(long, default_value_t = 1)]
    pub open_set: usize,
    /// Noise half-widths, mm.
    #[arg(long, value_delimiter = ',', default_values_t = vec![0.1, 0.3])]
    pub noise: Vec<f64>,
    /// Keep every sequence (JSON lines) here; `DATA.partial` holds them as they come.
    #[arg(long)]
    pub data: Option<PathBuf>,
    /// Refit and rewrite from sequences kept by earlier `--data` runs instead of simulating.
    #[arg(long, num_args = 1..)]
    pub from: Vec<PathBuf>,
    /// Markdown file to update.
    #[arg(long, default_value = "EXPERIMENTS.md")]
    pub out: PathBuf,
    /// Seed.
    #[arg(long, default_value_t = 2012)]
    pub seed: u64,
    /// Recognition parameters.
    #[command(flatten)]
    pub params: ParamArgs,
}

/// Runs `tactus experiment multitouch`.
fn run_multitouch(a: MultitouchArgs) -> anyhow::Result<()> {
    use crate::experiment::multitouch::{StudyPlan, StudyRecord, joint_records, joint_reliability, run_study, study_markdown};
    let params = a.params.apply(RecognizeParams::default())?;
    anyhow::ensure!((1..=10).contains(&a.touches), "--touches must be from 1 to 10, got {}", a.touches);
    anyhow::ensure!(a.sequences <= 1000 && a.open_set <= 1000, "--sequences and --open-set must be at most 1000");
    anyhow::ensure!(a.noise.iter().all(|n| n.is_finite() && (0.0..=5.0).contains(n)), "--noise must be in [0, 5] mm, got {:?}", a.noise);
    let joint = crate::recognition::JointParams::default();
    let mut records: Vec<StudyRecord> = Vec::new();
    let mut lines: Vec<serde_json::Value> = Vec::new();
    if a.from.is_empty() {
        let plan = StudyPlan { touches: a.touches, sequences: a.sequences, open_set: a.open_set, noise: a.noise.clone(), seed: a.seed };
        let paths = if a.models.is_empty() { vec![super::assets_dir().join("meshes")] } else { a.models.clone() };
        let partial = a.data.as_ref().map(|p| p.with_extension("partial"));
        for db_path in &paths {
            let db = load_models(std::slice::from_ref(db_path), &TableParams::default(), &|_| {})?;
            anyhow::ensure!(db.len() >= 2, "{}: a database for this study needs at least two models", db_path.display());
            let label = database_label(db_path, a.models.is_empty());
            let mine = run_study(&label, &db, &params, &joint, &plan, &mut |line| eprintln!("{line}"))?;
            if let Some(p) = &partial {
                use std::io::Write as _;
                let mut f =
                    std::fs::OpenOptions::new().create(true).append(true).open(p).map_err(|e| anyhow::anyhow!("{}: {e}", p.display()))?;
                for r in &mine {
                    writeln!(f, "{}", serde_json::to_string(r)?).map_err(|e| anyhow::anyhow!("{}: {e}", p.display()))?;
                }
            }
            records.extend(mine);
        }
        if let (Some(path), Some(p)) = (&a.data, &partial) {
            let text: String = records.iter().map(|r| serde_json::to_string(r).unwrap_or_default() + "\n").collect();
            crate::io::write_atomic(path, text.as_bytes()).map_err(|e| anyhow::anyhow!("{}: cannot write: {e}", path.display()))?;
            let _ = std::fs::remove_file(p);
        }
    } else {
        for path in &a.from {
            let text = std::fs::read_to_string(path).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
            for (i, line) in text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty()) {
                let v: serde_json::Value = serde_json::from_str(line).map_err(|e| anyhow::anyhow!("{}:{}: {e}", path.display(), i + 1))?;
                lines.push(v);
            }
        }
        for (i, v) in lines.iter().enumerate() {
            records.push(StudyRecord::from_json(v).map_err(|e| anyhow::anyhow!("record {}: {e}", i + 1))?);
        }
    }
    // The joint error model, fitted on the fit half of the random and left-out sequences.
    let cal = joint_records(&records);
    let fit_half: Vec<&crate::calibration::Record> = cal.iter().filter(|r| r.fit).collect();
    let check_half: Vec<&crate::calibration::Record> = cal.iter().filter(|r| !r.fit).collect();
    anyhow::ensure!(!fit_half.is_empty(), "no joint answers to fit (sequences of at least two touches are needed)");
    let start = ConfidenceParams::default();
    let mut fitted = crate::calibration::fit(&fit_half, &start);
    let (threshold, _) = crate::calibration::choose_unknown_ratio(&fit_half, &fitted);
    fitted.unknown_ratio = threshold;
    let single = ConfidenceParams::default();
    let rel_check = joint_reliability(&check_half, &fitted);
    let rel_named: Vec<&crate::calibration::Record> = check_half.iter().copied().filter(|r| r.decide(&fitted).0.is_some()).collect();
    let rel_named = joint_reliability(&rel_named, &fitted);
    let dbs = if a.models.is_empty() {
        String::new()
    } else {
        format!(" --models {}", a.models.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(" "))
    };
    let mut body = if a.from.is_empty() {
        format!(
            "Command: `tactus experiment multitouch{dbs} --touches {} --sequences {} --open-set {} --noise {} --seed {}`\n\n",
            a.touches,
            a.sequences,
            a.open_set,
            a.noise.iter().map(|x| x.to_string()).collect::<Vec<_>>().join(","),
            a.seed
        )
    } else {
        format!(
            "Command: `tactus experiment multitouch --from {}` (sequences kept by earlier `--data` runs; {} sequences)\n\n",
            a.from.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(" "),
            records.len()
        )
    };
    body += "Our own sequences (tactus's simulator, 21 points at 1.2 mm, one random pose per sequence): random touches, touches where `tactus propose` says (the first one random), and random touches recognized without their model (`left_out`: the right answer is unknown). A contact error is the largest over the touches so far, on the true model's best joint placement. Every answer is re-decided under the fitted joint parameters below (they are `JointParams::default().confidence`); the first touch keeps the single-touch ones.\n\n";
    body += "Joint error model (two touches or more), fitted on one half of the sequences (alternating over models, noise levels and sequences), checked on the other:\n\n| parameter | single touch | joint |\n|---|---:|---:|\n";
    for (name, x, y) in [
        ("unknown_ratio", single.unknown_ratio, fitted.unknown_ratio),
        ("right_log_mean", single.right_log_mean, fitted.right_log_mean),
        ("right_log_sd", single.right_log_sd, fitted.right_log_sd),
        ("search_miss", single.search_miss, fitted.search_miss),
        ("wrong_log_mean", single.wrong_log_mean, fitted.wrong_log_mean),
        ("wrong_log_sd", single.wrong_log_sd, fitted.wrong_log_sd),
    ] {
        body += &format!("| {name} | {x:.4} | {y:.4} |\n");
    }
    body += &format!(
        "\nReliability of the check half's joint answers ({} answers, in-database and left-out; an unknown answer is right when the model was left out):\n\n{}\nExpected calibration error: **{:.3}**; of the named answers alone ({}): **{:.3}**.\n\n",
        rel_check.count,
        rel_check.markdown(),
        rel_check.ece,
        rel_named.count,
        rel_named.ece
    );
    body += &study_markdown(&records, &single, &fitted, joint.decide);
    crate::experiment::replace_section(&a.out, "multitouch", "Several touches: joint recognition, the stop rule, proposed touches", &body)
        .map_err(|e| anyhow::anyhow!("{}: {e}", a.out.display()))?;
    print!("{body}");
    println!("\nwritten to {}", a.out.display());
    Ok(())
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

/// One database's point of `tactus experiment scaling`, from its `tactus bench --json` summary
/// (`file` names it in errors): the summary's figures, and from its entry per touch the mean and
/// the medians of the touches answered without and with the last-resort scan.
pub fn scaling_point(v: &serde_json::Value, file: &std::path::Path) -> anyhow::Result<crate::experiment::plot::ScalingPoint> {
    let num = |key: &str| {
        v.get(key)
            .and_then(serde_json::Value::as_f64)
            .ok_or_else(|| anyhow::anyhow!("{}: no number `{key}` (a `tactus bench --json` summary?)", file.display()))
    };
    let touches = v
        .get("per_touch")
        .and_then(serde_json::Value::as_array)
        .ok_or_else(|| anyhow::anyhow!("{}: no `per_touch` list (a `tactus bench --json` summary?)", file.display()))?;
    let (mut first, mut scanned) = (Vec::new(), Vec::new());
    for (i, t) in touches.iter().enumerate() {
        let secs = t.get("seconds").and_then(serde_json::Value::as_f64).filter(|s| s.is_finite() && *s >= 0.0);
        let scan = t.get("scanned").and_then(serde_json::Value::as_bool);
        let (Some(secs), Some(scan)) = (secs, scan) else {
            anyhow::bail!("{}: per_touch[{i}]: needs `seconds` (a number, not negative) and `scanned` (true or false)", file.display());
        };
        if scan { scanned.push(secs) } else { first.push(secs) }
    }
    anyhow::ensure!(!touches.is_empty(), "{}: `per_touch` is empty: no touch to time", file.display());
    let n = (first.len() + scanned.len()) as f64;
    let mean_s = (first.iter().sum::<f64>() + scanned.iter().sum::<f64>()) / n;
    // The same median as `tactus bench`'s own (the upper middle of an even count).
    let median = |xs: Vec<f64>| (xs.len(), crate::experiment::median_p90(&xs).map(|q| q.0));
    Ok(crate::experiment::plot::ScalingPoint {
        models: num("models")?,
        median_s: num("seconds_per_touch_median")?,
        p90_s: num("seconds_per_touch_p90")?,
        mean_s,
        first_pass: median(first),
        scanned: median(scanned),
        load_s: num("load_seconds")?,
        peak_mb: num("peak_resident_mb")?,
        top1: num("top1")?,
        touches: num("touches")?,
    })
}

/// `tactus experiment retrieval`.
fn run_retrieval(
    models: &[PathBuf],
    touches: &std::path::Path,
    radius: f64,
    weights: Vec<f64>,
    within: f64,
    ring: &RingStudy<'_>,
) -> anyhow::Result<()> {
    let RingStudy { radii: rings, mu: ring_mu, thinning: ring_thinning, lookups: ring_lookups } = *ring;
    use crate::experiment::retrieval::{
        RetrievalParams, budget_positions, detrended_seeded_scores, markdown, model_rings, positions_markdown, positions_table,
        rank_in_scores, rank_true_site, rank_true_site_rings, ring_scores, rings_markdown, summary_cells, thinned_entries, wide_curvatures,
    };
    anyhow::ensure!(radius.is_finite() && (1.0..=100.0).contains(&radius), "--radius must be from 1 to 100 mm, got {radius}");
    anyhow::ensure!(within.is_finite() && within > 0.0 && within <= 100.0, "--within must be above 0 and at most 100 mm, got {within}");
    anyhow::ensure!(
        !weights.is_empty() && weights.iter().all(|w| w.is_finite() && (0.0..=100.0).contains(w)),
        "--weights must be numbers from 0 to 100, got {weights:?}"
    );
    anyhow::ensure!(
        rings.iter().all(|r| r.is_finite() && (1.0..=crate::recognition::rings::MAX_RING_RADIUS_MM).contains(r)),
        "--rings must be radii from 1 to 30 mm, got {rings:?}"
    );
    anyhow::ensure!(
        ring_mu.iter().all(|w| w.is_finite() && (0.0..=1000.0).contains(w)),
        "--ring-mu must be numbers from 0 to 1000, got {ring_mu:?}"
    );
    anyhow::ensure!(
        ring_thinning.is_finite() && (0.0..=100.0).contains(&ring_thinning),
        "--ring-thinning must be from 0 to 100 mm, got {ring_thinning}"
    );
    let wider: Vec<(f64, usize, RecognizeParams)> = ring_lookups
        .iter()
        .map(|l| {
            let parsed = l.split_once(':').and_then(|(a, b)| Some((a.trim().parse::<f64>().ok()?, b.trim().parse::<usize>().ok()?)));
            let Some((scale, cap)) = parsed.filter(|&(s, c)| s.is_finite() && (0.0..=100.0).contains(&s) && (1..=100_000).contains(&c))
            else {
                anyhow::bail!("--ring-lookups: `{l}` is not SCALE:CAP with a σ scale from 0 to 100 and a cap from 1 to 100000");
            };
            let mut p = RecognizeParams::default();
            p.lookup.sigma_scale = scale;
            p.screen.candidates = cap;
            Ok((scale, cap, p))
        })
        .collect::<anyhow::Result<_>>()?;
    anyhow::ensure!(wider.is_empty() || !rings.is_empty(), "--ring-lookups needs --rings");
    let files = super::bench::touch_files(touches)?;
    let db = super::recognize::load_database(models, &TableParams::default(), true)?;
    anyhow::ensure!(
        db.iter().any(|m| matches!(m.geometry, crate::recognition::ModelGeometry::Mesh(_))),
        "{}: no mesh among the models (the study ranks mesh tables; closed forms are not screened)",
        models.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", ")
    );
    let params = RetrievalParams { radius_mm: radius, weights, within_mm: within };
    let estimate = RecognizeParams::default().estimate;
    let wide: Vec<_> = db.iter().map(|m| wide_curvatures(m, radius)).collect();
    let t0 = std::time::Instant::now();
    let ring_tables: Vec<Vec<i16>> = if rings.is_empty() { Vec::new() } else { db.iter().map(|m| model_rings(m, rings)).collect() };
    if !rings.is_empty() {
        eprintln!("rings of {} entries in {:.1} s", db.iter().map(|m| m.table.entries.len()).sum::<usize>(), t0.elapsed().as_secs_f64());
    }
    let mut ring_rows: Vec<(String, Vec<Option<usize>>)> = Vec::new();
    let scores = ring_scores(ring_mu);
    let mut position_rows = Vec::new();
    let mut wider_rows: Vec<Vec<crate::experiment::retrieval::PositionRow>> = vec![Vec::new(); wider.len()];
    let (mut ring_secs, mut lone_secs, mut lone_pairs, mut thin_secs) = (0.0, 0.0, 0usize, 0.0);
    let kept: Vec<Vec<bool>> = db.iter().map(|m| thinned_entries(m, ring_thinning)).collect();
    let mut thin_ranks: Vec<Option<usize>> = Vec::new();
    let mut rows = Vec::with_capacity(files.len());
    for f in &files {
        let touch = crate::touch::Touch::read(f)?;
        let (truth_path, truth) = super::bench::truth_of(f)?;
        super::bench::refuse_absent_model(&truth_path, &truth.model, &db, false)?;
        let (coarse, _) = estimate.coarsened(&touch);
        let est = crate::touch::estimate_coarsened(&coarse, &estimate).map_err(|e| anyhow::anyhow!("{}: {e}", f.display()))?;
        let name = f.file_stem().map_or_else(String::new, |s| s.to_string_lossy().into_owned());
        if !rings.is_empty() {
            let t = std::time::Instant::now();
            ring_rows.push((name.clone(), rank_true_site_rings(&db, &ring_tables, rings, &est, &truth, within, &scores)));
            let (p, n) = budget_positions(&db, &ring_tables, rings, &est, &truth, within, &RecognizeParams::default());
            position_rows.push((name.clone(), p, n));
            ring_secs += t.elapsed().as_secs_f64();
            for (rows, (_, _, p)) in wider_rows.iter_mut().zip(&wider) {
                let (pos, n) = budget_positions(&db, &ring_tables, rings, &est, &truth, within, p);
                rows.push((name.clone(), pos, n));
            }
            let t = std::time::Instant::now();
            let lone = detrended_seeded_scores(&db, &ring_tables, rings, &est, 3.0, None);
            lone_secs += t.elapsed().as_secs_f64();
            lone_pairs += lone.iter().map(Vec::len).sum::<usize>();
            let t = std::time::Instant::now();
            let thin = detrended_seeded_scores(&db, &ring_tables, rings, &est, 3.0, Some(&kept));
            thin_secs += t.elapsed().as_secs_f64();
            thin_ranks.push(rank_in_scores(&db, &thin, &est, &truth, within));
        }
        rows.push(rank_true_site(&name, &db, &wide, &est, &truth, &params));
    }
    print!("{}", markdown(&rows, &params));
    if !rings.is_empty() {
        print!("{}", rings_markdown(&rows, &ring_rows, rings, &scores, params.weights[0]));
        print!("{}", positions_markdown(&position_rows));
        for (rows, (scale, cap, _)) in wider_rows.iter().zip(&wider) {
            println!("\nWith the lookup's box at {scale} σ and {cap} candidates per side:");
            print!("{}", positions_table(rows, false));
        }
        let per_touch = |x: f64| x / files.len().max(1) as f64;
        eprintln!("rings scored in {:.3} s per touch (every entry, every way)", per_touch(ring_secs));
        eprintln!(
            "detrended, seeded turns + 3 × Δk alone: {:.1} ms per touch over {:.0} (entry, side) pairs",
            1e3 * per_touch(lone_secs),
            per_touch(lone_pairs as f64)
        );
        let kept_n: usize = kept.iter().map(|k| k.iter().filter(|&&x| x).count()).sum();
        eprintln!(
            "the same over the entries thinned to {ring_thinning} mm ({kept_n} of {}): {:.1} ms per touch",
            kept.iter().map(Vec::len).sum::<usize>(),
            1e3 * per_touch(thin_secs)
        );
        println!("\nDetrended, seeded turns + 3 × Δk over the entries thinned to {ring_thinning} mm ({kept_n} entries):\n");
        println!("| ranked by | touches | median rank | geometric mean of rank + 1 | within 500 | within 2,000 | within 5,000 |");
        println!("|---|---:|---:|---:|---:|---:|---:|");
        println!("| thinned, seeded, + 3 × Δk | {} |", summary_cells(thin_ranks.iter().flatten().copied().collect()));
    }
    Ok(())
}

/// The height-ring part of `tactus experiment retrieval`: the radii (none: off), the curvature
/// weights added to the ring error, and the thinning the chosen score is also timed over.
#[derive(Clone, Copy)]
struct RingStudy<'a> {
    radii: &'a [f64],
    mu: &'a [f64],
    thinning: f64,
    lookups: &'a [String],
}

/// `tactus experiment scaling`.
fn run_scaling(from: &[PathBuf], out: &std::path::Path) -> anyhow::Result<()> {
    let mut points = Vec::new();
    for f in from {
        let text = crate::io::read_capped(f, crate::io::MAX_SESSION_FILE_BYTES, "bench summary")
            .map_err(|e| anyhow::anyhow!("{}: cannot read: {e}", f.display()))?;
        let v: serde_json::Value = serde_json::from_slice(&text).map_err(|e| anyhow::anyhow!("{}: not JSON: {e}", f.display()))?;
        points.push(scaling_point(&v, f)?);
    }
    points.sort_by(|a, b| a.models.total_cmp(&b.models));
    let opt = |x: Option<f64>| x.map_or("–".to_string(), |x| format!("{x:.3}"));
    println!(
        "| models | touches | top-1 | s per touch, mean / median / p90 | without the scan: touches, median s | with the last-resort scan: touches, median s | load, s | peak resident memory, MB |"
    );
    println!("|---:|---:|---:|---:|---:|---:|---:|---:|");
    for p in &points {
        println!(
            "| {:.0} | {:.0} | {:.1}% | {:.3} / {:.3} / {:.3} | {}, {} | {}, {} | {:.1} | {:.0} |",
            p.models,
            p.touches,
            100.0 * p.top1,
            p.mean_s,
            p.median_s,
            p.p90_s,
            p.first_pass.0,
            opt(p.first_pass.1),
            p.scanned.0,
            opt(p.scanned.1),
            p.load_s,
            p.peak_mb
        );
    }
    let png = crate::experiment::plot::scaling_png("Time and memory against the database's size", &points)?;
    crate::io::write_atomic(out, &png).map_err(|e| anyhow::anyhow!("{}: cannot write: {e}", out.display()))?;
    println!("\nfigure: {}", out.display());
    Ok(())
}

/// Runs `tactus experiment ...`.
pub fn run(args: ExperimentArgs) -> anyhow::Result<()> {
    match args.study {
        Study::Multitouch(a) => run_multitouch(a),
        Study::Scaling { from, out } => run_scaling(&from, &out),
        Study::Retrieval { models, touches, radius, weights, within, rings, ring_mu, ring_thinning, ring_lookups } => run_retrieval(
            &models,
            &touches,
            radius,
            weights,
            within,
            &RingStudy { radii: &rings, mu: &ring_mu, thinning: ring_thinning, lookups: &ring_lookups },
        ),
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
        Study::Calibrate { models, touches, noise, data, from, check, out, seed, params } => {
            calibrate(models, touches, noise, data, from, check, out, seed, params)
        }
        Study::Noise { models, touches, noise, points, spacing, angle, open_set, out, plots, data, seed, params } => {
            use crate::experiment::noise::{Axis, Plan};
            let rparams = params.apply(RecognizeParams::default())?;
            let plan = Plan {
                base: crate::experiment::mesh_sampling(),
                axes: vec![(Axis::Noise, noise), (Axis::Points, points), (Axis::Spacing, spacing), (Axis::Angle, angle)],
                per_model: touches,
                open_set: match open_set {
                    OpenSetAxes::Noise => vec![Axis::Noise],
                    OpenSetAxes::All => Axis::ALL.to_vec(),
                    OpenSetAxes::None => Vec::new(),
                },
                seed,
            };
            plan.validate()?;
            let paths = if models.is_empty() { vec![super::assets_dir().join("meshes")] } else { models.clone() };
            let mut cells = Vec::new();
            let mut figures = Vec::new();
            for db_path in &paths {
                let db = load_models(std::slice::from_ref(db_path), &TableParams::default(), &|_| {})?;
                anyhow::ensure!(db.len() >= 2, "{}: a database for this study needs at least two models", db_path.display());
                let label = database_label(db_path, models.is_empty());
                let mut n = 0usize;
                let mine = crate::experiment::noise::run(&label, &db, &rparams, &plan, &mut |line| {
                    n += 1;
                    eprintln!("[{n}] {line}");
                })?;
                let png = crate::experiment::noise::plot(
                    &mine,
                    &label,
                    &format!("Degradation on {label} ({} models, {touches} touch(es) per model and condition)", db.len()),
                )?;
                let file = plots.join(format!("noise_{}.png", file_stem_of(&label)));
                crate::io::write_atomic(&file, &png).map_err(|e| anyhow::anyhow!("{}: cannot write: {e}", file.display()))?;
                figures.push(file);
                cells.extend(mine);
            }
            if let Some(path) = &data {
                let text = serde_json::to_string_pretty(&cells)?;
                crate::io::write_atomic(path, text.as_bytes()).map_err(|e| anyhow::anyhow!("{}: cannot write: {e}", path.display()))?;
            }
            let list = |v: &[f64]| v.iter().map(|x| x.to_string()).collect::<Vec<_>>().join(",");
            let (_, nv) = &plan.axes[0];
            let (_, pv) = &plan.axes[1];
            let (_, sv) = &plan.axes[2];
            let (_, av) = &plan.axes[3];
            let dbs = if models.is_empty() {
                String::new()
            } else {
                format!(" --models {}", models.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(" "))
            };
            let mut body = format!(
                "Command: `tactus experiment noise{dbs} --touches {touches} --noise {} --points {} --spacing {} --angle {}{} --seed {seed}`\n\n",
                list(nv),
                list(pv),
                list(sv),
                list(av),
                match open_set {
                    OpenSetAxes::Noise => "",
                    OpenSetAxes::All => " --open-set all",
                    OpenSetAxes::None => " --open-set none",
                }
            );
            body += &noise_study_preamble(&plan);
            body += &crate::experiment::noise::markdown(&cells);
            body += "Figures: ";
            body += &figures.iter().map(|f| format!("`{}`", f.display())).collect::<Vec<_>>().join(", ");
            body += "\n";
            crate::experiment::replace_section(&out, "noise", "Degradation: noise, points, spacing, plane angle", &body)
                .map_err(|e| anyhow::anyhow!("{}: {e}", out.display()))?;
            print!("{body}");
            println!("\nwritten to {}", out.display());
            Ok(())
        }
    }
}

/// A database's label in reports: `bundled` for the default, else the path as given.
fn database_label(path: &std::path::Path, bundled: bool) -> String {
    if bundled { "bundled meshes".to_string() } else { path.display().to_string() }
}

/// A label made safe as a file name: letters and digits, the rest `_`, trimmed.
fn file_stem_of(label: &str) -> String {
    let s: String = label.chars().map(|c| if c.is_ascii_alphanumeric() { c.to_ascii_lowercase() } else { '_' }).collect();
    let s = s.trim_matches('_').to_string();
    let mut out = String::new();
    for c in s.chars() {
        if !(c == '_' && out.ends_with('_')) {
            out.push(c);
        }
    }
    if out.is_empty() { "database".into() } else { out }
}

/// What the noise study's tables mean.
fn noise_study_preamble(plan: &crate::experiment::noise::Plan) -> String {
    let b = &plan.base;
    format!(
        "One axis varies at a time; the others stay at {} points per curve, {} mm spacing, {}° between planes and \
         ±{} mm uniform noise, with a random rigid motion. Touch k of each model has the same contact and pose in every \
         condition (paired seeds), so a row differs from its neighbours only by the sampling. *top-1*: the touched \
         model named; *unknown*: answered unknown although the model was in the database; *wrong (untied)*: another model named, \
         and of those the ones that do not name the touched model among their ties (confidently wrong); *localized*: named right \
         with the contact within {} mm of the truth (up to the model's symmetries); *left out: unknown*: the same \
         touch recognized without its model, answered unknown (as it should be). A touch whose sections leave the \
         surface is not simulated and is counted apart. On a surface of revolution or a cylinder (most of the \
         bundled objects) one touch cannot fix where it was made: such answers flag their location as not \
         determined, and the localized rate is low by nature there.\n\n",
        b.n_points,
        b.spacing_mm,
        b.plane_angle_deg,
        b.noise_mm,
        crate::experiment::noise::LOCALIZED_MM
    )
}

/// `tactus experiment calibrate`.
#[allow(clippy::too_many_arguments)]
fn calibrate(
    models: Vec<PathBuf>,
    touches: usize,
    noise: Vec<f64>,
    data: Option<PathBuf>,
    from: Vec<PathBuf>,
    check: Option<PathBuf>,
    out: PathBuf,
    seed: u64,
    params: ParamArgs,
) -> anyhow::Result<()> {
    use crate::calibration::{Record, choose_unknown_ratio, fit, report};
    let rparams = params.apply(RecognizeParams::default())?;
    for &n in &noise {
        anyhow::ensure!(n >= 0.0 && n.is_finite(), "--noise must be zero or positive, got {n}");
    }
    let read = |path: &PathBuf| -> anyhow::Result<Vec<Record>> {
        let text = std::fs::read_to_string(path).map_err(|e| anyhow::anyhow!("{}: cannot read: {e}", path.display()))?;
        text.lines()
            .enumerate()
            .filter(|(_, l)| !l.trim().is_empty())
            .map(|(i, l)| serde_json::from_str(l).map_err(|e| anyhow::anyhow!("{}: line {}: {e}", path.display(), i + 1)))
            .collect()
    };
    let records: Vec<Record> = if !from.is_empty() {
        let mut all = Vec::new();
        for p in &from {
            all.extend(read(p)?);
        }
        all
    } else {
        anyhow::ensure!(touches >= 2, "--touches must be at least 2 (one to fit, one to check), got {touches}");
        let paths = if models.is_empty() { vec![super::assets_dir().join("meshes")] } else { models.clone() };
        // Records also go, one line each as they come, to `DATA.partial`: a run stopped midway
        // keeps what it measured (usable with `--from`); a finished run removes it.
        let partial = data.as_ref().map(|p| {
            let mut name = p.as_os_str().to_owned();
            name.push(".partial");
            PathBuf::from(name)
        });
        let mut partial_file = match &partial {
            Some(p) => Some(std::fs::File::create(p).map_err(|e| anyhow::anyhow!("{}: cannot create: {e}", p.display()))?),
            None => None,
        };
        let mut all = Vec::new();
        for db_path in &paths {
            let db = load_models(std::slice::from_ref(db_path), &TableParams::default(), &|_| {})?;
            anyhow::ensure!(db.len() >= 2, "{}: a database for calibration needs at least two models", db_path.display());
            let label = db_path.display().to_string();
            let planned = db.len() * noise.len() * touches * 2;
            let mut done = 0usize;
            let recs =
                crate::calibration::collect(&label, &db, &rparams, &crate::experiment::mesh_sampling(), &noise, touches, seed, &mut |r| {
                    if let Some(f) = partial_file.as_mut() {
                        use std::io::Write as _;
                        let _ = writeln!(f, "{}", serde_json::to_string(r).unwrap_or_default());
                    }
                    done += 1;
                    eprintln!(
                        "[{done}/{planned}] {label}: {} ±{} {}: best {} ({:.2})",
                        r.truth,
                        r.noise_mm,
                        if r.in_database { "in" } else { "left out" },
                        r.ratios.first().map_or("-", |x| x.0.as_str()),
                        r.ratios.first().and_then(|x| x.1).unwrap_or(f64::NAN)
                    );
                })?;
            all.extend(recs);
        }
        if let Some(path) = &data {
            let mut text = String::new();
            for r in &all {
                text += &serde_json::to_string(r)?;
                text.push('\n');
            }
            crate::io::write_atomic(path, text.as_bytes()).map_err(|e| anyhow::anyhow!("{}: cannot write: {e}", path.display()))?;
        }
        drop(partial_file);
        if let Some(p) = &partial {
            let _ = std::fs::remove_file(p);
        }
        all
    };
    anyhow::ensure!(records.iter().any(|r| r.fit) && records.iter().any(|r| !r.fit), "calibration needs records in both halves");
    let fitset: Vec<&Record> = records.iter().filter(|r| r.fit).collect();
    let mut fitted = fit(&fitset, &rparams.confidence);
    let (threshold, curve) = choose_unknown_ratio(&fitset, &fitted);
    fitted.unknown_ratio = threshold;
    if let Some(path) = &check {
        let scored = read(path)?;
        print!("{}", crate::calibration::check_report(&scored, &fitted));
        println!("\nfitted: {fitted:?}");
        return Ok(());
    }
    let md = report(&records, &fitted, &curve);
    let dbs = if models.is_empty() {
        "assets/meshes".to_string()
    } else {
        models.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(" ")
    };
    let noise_list = noise.iter().map(|n| n.to_string()).collect::<Vec<_>>().join(",");
    let command = if from.is_empty() {
        format!("Command: `tactus experiment calibrate --models {dbs} --touches {touches} --noise {noise_list} --seed {seed}`")
    } else {
        let mut dbs: Vec<&str> = records.iter().map(|r| r.database.as_str()).collect();
        dbs.dedup();
        format!(
            "Command: `tactus experiment calibrate --from {}` (records of earlier `--data` runs on {})",
            from.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(" "),
            dbs.join(", ")
        )
    };
    let body = format!("{command}\n\n{md}");
    crate::experiment::replace_section(&out, "confidence", "Confidence and unknown answers (calibration)", &body)
        .map_err(|e| anyhow::anyhow!("{}: {e}", out.display()))?;
    print!("{md}");
    println!("\nfitted: {fitted:?}\nwritten to {}", out.display());
    Ok(())
}
