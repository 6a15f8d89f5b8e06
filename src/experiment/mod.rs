//! The method's studies, reproduced: the closed-form simulation study (method §V) and the mesh
//! study (method §VI). Each returns Markdown for EXPERIMENTS.md; everything is seeded.

pub mod multitouch;
pub mod noise;
pub mod plot;
pub mod retrieval;

use std::fmt::Write as _;
use std::path::Path;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::recognition::simulate_on_model;
use crate::recognition::{Model, ModelStatus, Progress, Recognition, RecognizeParams, recognize_with};
use crate::touch::simulate::{ContactSpec, SimulateParams};
use crate::touch::{Touch, Truth};

/// One simulated trial: which model was touched, the truth, and the recognition.
pub struct Trial {
    /// Touched model's name.
    pub truth: Truth,
    /// The touch.
    pub touch: Touch,
    /// The recognition against the database.
    pub recognition: Recognition,
}

impl Trial {
    /// Whether the right model won.
    pub fn correct(&self) -> bool {
        self.recognition.recognized.as_deref() == Some(self.truth.model.as_str())
    }

    /// Distance between the true contact and the contact estimated on the true model, mm,
    /// up to the model's symmetries (placements a touch cannot tell apart).
    pub fn localization_error(&self, model: &Model) -> Option<f64> {
        let m = self.recognition.model(&self.truth.model)?;
        Some(localization_error(model, &m.best()?.contact_model, &self.truth.contact()))
    }

    /// Whether every wrong model was rejected by the lookup alone.
    pub fn decided_by_lookup(&self) -> bool {
        self.correct()
            && self.recognition.models.iter().filter(|m| m.name != self.truth.model).all(|m| m.status == ModelStatus::NoCandidates)
    }
}

/// Simulates `count` touches on `model` and recognizes each against `database`.
pub fn run_trials(
    model: &Model,
    database: &[Model],
    sim: &SimulateParams,
    params: &RecognizeParams,
    count: usize,
    seed: u64,
) -> anyhow::Result<Vec<Trial>> {
    let mut out = Vec::with_capacity(count);
    for k in 0..count {
        let s = seed.wrapping_mul(1000).wrapping_add(k as u64);
        let mut rng = ChaCha8Rng::seed_from_u64(s);
        let (touch, truth) = simulate_on_model(model, ContactSpec::Random, sim, s, &mut rng)?;
        let recognition =
            recognize_with(database, &touch, params, &Progress::default()).map_err(|e| anyhow::anyhow!("{} trial {k}: {e}", model.name))?;
        out.push(Trial { truth, touch, recognition });
    }
    Ok(out)
}

/// Distance between an estimated and a true contact, up to the model's symmetry rotations.
pub fn localization_error(model: &Model, estimated: &nalgebra::Point3<f64>, truth: &nalgebra::Point3<f64>) -> f64 {
    let syms = match &model.geometry {
        crate::recognition::ModelGeometry::ClosedForm(spec) => spec.surface.symmetries(),
        crate::recognition::ModelGeometry::Mesh(_) => vec![nalgebra::Matrix3::identity()],
    };
    syms.iter().map(|r| (estimated - nalgebra::Point3::from(r * truth.coords)).norm()).fold(f64::INFINITY, f64::min)
}

/// Median and 90th percentile of a sample (`None` when empty).
pub fn median_p90(v: &[f64]) -> Option<(f64, f64)> {
    if v.is_empty() {
        return None;
    }
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let q = |f: f64| s[((s.len() - 1) as f64 * f).round() as usize];
    Some((q(0.5), q(0.9)))
}

/// The registration-error matrix: rows are models, columns touches (one per touched model).
pub fn error_matrix_markdown(models: &[Model], trials: &[Trial]) -> String {
    let mut out = String::from("| model \\ touched |");
    for t in trials {
        let _ = write!(out, " {} |", t.truth.model);
    }
    out += "\n|---|";
    out += &"---:|".repeat(trials.len());
    out += "\n";
    for m in models {
        let _ = write!(out, "| {} |", m.name);
        for t in trials {
            let r = t.recognition.model(&m.name);
            let cell = match r.and_then(|r| r.error()) {
                Some(e) => {
                    let col_min = t.recognition.models.iter().filter_map(|x| x.error()).fold(f64::INFINITY, f64::min);
                    if e <= col_min { format!("**{e:.4}**") } else { format!("{e:.4}") }
                }
                None => "NC".into(),
            };
            let _ = write!(out, " {cell} |");
        }
        out += "\n";
    }
    out += "| time per touch, s |";
    for t in trials {
        let _ = write!(out, " {:.2} |", t.recognition.seconds);
    }
    out += "\n";
    out
}

/// Whether, in every column, the touched model has the smallest error.
pub fn diagonal_minimum(trials: &[Trial]) -> bool {
    trials.iter().all(Trial::correct)
}

/// The closed-form study (method §V): localization and recognition on the four simulation
/// families, and the 4 × 4 matrix of the real objects.
pub struct ClosedFormStudy {
    /// Markdown report.
    pub markdown: String,
    /// Recognition successes of the 40 runs.
    pub recognized: usize,
    /// Runs.
    pub runs: usize,
    /// Mean localization error over the 40 localization runs.
    pub mean_localization: f64,
    /// Whether the real-object matrix has its minimum on the diagonal.
    pub real_diagonal: bool,
}

/// Sampling of the simulation study (method §1): 61 points, noise ±0.001 on unitless surfaces.
pub fn simulation_sampling() -> SimulateParams {
    SimulateParams { n_points: 61, spacing_mm: 0.02, plane_angle_deg: 60.0, noise_mm: 0.001, rigid_motion: true, translation_mm: 10.0 }
}

/// Sampling of the real algebraic objects (method §1): 41 points at 0.5 mm, ±0.1 mm.
pub fn real_object_sampling() -> SimulateParams {
    SimulateParams { n_points: 41, spacing_mm: 0.5, plane_angle_deg: 60.0, noise_mm: 0.1, rigid_motion: true, translation_mm: 100.0 }
}

/// Runs the closed-form study on models loaded from `assets` (`models/*.toml`).
pub fn closed_form_study(
    sim_models: &[Model],
    real_models: &[Model],
    params: &RecognizeParams,
    seed: u64,
) -> anyhow::Result<ClosedFormStudy> {
    let mut md = String::new();
    let sim = simulation_sampling();
    let _ = writeln!(
        md,
        "Sampling: {} points per curve at {} spacing, uniform noise ±{}, planes {}° apart, random rigid motion; seed {seed}. \
         Estimation: half-window {} ({}), degree {}. Lookup τ = {}, σ-scale {}, at most {} candidates per side.\n",
        sim.n_points,
        sim.spacing_mm,
        sim.noise_mm,
        sim.plane_angle_deg,
        params.estimate.half_window,
        if params.estimate.half_window == 0 { "all points" } else { "samples each side" },
        params.estimate.degree,
        params.lookup.tolerance,
        params.lookup.sigma_scale,
        params.lookup.max_candidates
    );
    md += "### Localization (10 runs per family, recognized against its own model)\n\n";
    md += "| family | min | max | mean | candidates (mean) | s per run |\n|---|---:|---:|---:|---:|---:|\n";
    let mut all_loc = Vec::new();
    for (i, m) in sim_models.iter().enumerate() {
        let trials = run_trials(m, std::slice::from_ref(m), &sim, params, 10, seed.wrapping_add(i as u64))?;
        let loc: Vec<f64> = trials.iter().map(|t| t.localization_error(m).unwrap_or(f64::INFINITY)).collect();
        let cands: f64 = trials.iter().map(|t| t.recognition.models[0].candidates.len() as f64).sum::<f64>() / trials.len() as f64;
        let secs: f64 = trials.iter().map(|t| t.recognition.seconds).sum::<f64>() / trials.len() as f64;
        let (mn, mx) = loc.iter().fold((f64::INFINITY, 0.0f64), |(a, b), &x| (a.min(x), b.max(x)));
        let mean = loc.iter().sum::<f64>() / loc.len() as f64;
        all_loc.extend(loc);
        let _ = writeln!(md, "| {} | {mn:.5} | {mx:.5} | {mean:.5} | {cands:.1} | {secs:.2} |", m.name);
    }
    let mean_localization = all_loc.iter().sum::<f64>() / all_loc.len().max(1) as f64;
    let _ = writeln!(md, "\nMean over all 40 runs: **{mean_localization:.5}** (curve spacing {}).\n", sim.spacing_mm);
    md += "### Recognition (10 runs per family against all four)\n\n";
    md += "| touched family | recognized | decided by the lookup alone | mean margin of the runner-up |\n|---|---:|---:|---:|\n";
    let mut recognized = 0;
    let mut runs = 0;
    let mut total_lookup = 0;
    let mut margins = Vec::new();
    for (i, m) in sim_models.iter().enumerate() {
        let trials = run_trials(m, sim_models, &sim, params, 10, seed.wrapping_add(100 + i as u64))?;
        let ok = trials.iter().filter(|t| t.correct()).count();
        let by_lookup = trials.iter().filter(|t| t.decided_by_lookup()).count();
        let ms: Vec<f64> = trials
            .iter()
            .filter(|t| t.correct() && !t.decided_by_lookup())
            .filter_map(|t| t.recognition.margin())
            .map(|r| 100.0 * (r - 1.0))
            .collect();
        let mean_margin = if ms.is_empty() { f64::NAN } else { ms.iter().sum::<f64>() / ms.len() as f64 };
        margins.extend(ms);
        recognized += ok;
        runs += trials.len();
        total_lookup += by_lookup;
        let _ = writeln!(
            md,
            "| {} | {ok}/10 | {by_lookup} | {} |",
            m.name,
            if mean_margin.is_nan() { "—".into() } else { format!("{mean_margin:.0}%") }
        );
    }
    let overall_margin = if margins.is_empty() { f64::NAN } else { margins.iter().sum::<f64>() / margins.len() as f64 };
    let _ = writeln!(
        md,
        "\n**{recognized}/{runs} recognized**, {total_lookup} by the lookup alone, {} after local search; the runner-up's error is on average {overall_margin:.0}% above the winner's (paper: 40/40, 12 + 28, 180%).\n",
        recognized - total_lookup
    );
    md += "### Real objects (simulated: 41 points at 0.5 mm, noise ±0.1 mm)\n\nRegistration error (mm) of each touch (columns) on each model (rows); bold is the column minimum.\n\n";
    let real = real_object_sampling();
    let mut real_trials = Vec::new();
    for (i, m) in real_models.iter().enumerate() {
        let mut t = run_trials(m, real_models, &real, params, 1, seed.wrapping_add(200 + i as u64))?;
        real_trials.append(&mut t);
    }
    md += &error_matrix_markdown(real_models, &real_trials);
    let real_diagonal = diagonal_minimum(&real_trials);
    let _ = writeln!(md, "\nMinimum on the diagonal of every column: **{}**.", if real_diagonal { "yes" } else { "no" });
    Ok(ClosedFormStudy { markdown: md, recognized, runs, mean_localization, real_diagonal })
}

/// Replaces (or appends) the section between `<!-- NAME:begin -->` and `<!-- NAME:end -->` of a
/// Markdown file, writing atomically.
pub fn replace_section(path: &Path, name: &str, title: &str, body: &str) -> std::io::Result<()> {
    let old = std::fs::read_to_string(path)
        .unwrap_or_else(|_| "# Experiments\n\nWritten by `tactus experiment`; every table is seeded and reproduces exactly.\n".into());
    let begin = format!("<!-- {name}:begin -->");
    let end = format!("<!-- {name}:end -->");
    let block = format!("{begin}\n## {title}\n\n{body}\n{end}");
    let new = match (old.find(&begin), old.find(&end)) {
        (Some(a), Some(b)) if b > a => format!("{}{}{}", &old[..a], block, &old[b + end.len()..]),
        _ => format!("{}\n{}\n", old.trim_end(), block),
    };
    crate::io::write_atomic(path, new.as_bytes())
}

/// One row of the mesh study's recognition table.
#[derive(Default)]
struct StudyRow {
    touches: usize,
    correct: usize,
    tied: usize,
    tied_wrong: usize,
    localization: Vec<f64>,
    flagged: usize,
    unflagged_localization: Vec<f64>,
    widened: usize,
    seconds: Vec<f64>,
}

impl StudyRow {
    fn of(model: &Model, trials: &[Trial]) -> StudyRow {
        let mut row = StudyRow { touches: trials.len(), ..StudyRow::default() };
        for t in trials {
            let r = &t.recognition;
            let tied = !r.tied_with().is_empty();
            row.tied += usize::from(tied);
            row.tied_wrong += usize::from(tied && !t.correct());
            row.widened += usize::from(r.widened);
            row.seconds.push(r.seconds);
            if !t.correct() {
                continue;
            }
            row.correct += 1;
            let Some(loc) = t.localization_error(model) else { continue };
            row.localization.push(loc);
            if r.location_determined() == Some(false) {
                row.flagged += 1;
            } else {
                row.unflagged_localization.push(loc);
            }
        }
        row
    }

    fn absorb(&mut self, other: StudyRow) {
        self.touches += other.touches;
        self.correct += other.correct;
        self.tied += other.tied;
        self.tied_wrong += other.tied_wrong;
        self.localization.extend(other.localization);
        self.flagged += other.flagged;
        self.unflagged_localization.extend(other.unflagged_localization);
        self.widened += other.widened;
        self.seconds.extend(other.seconds);
    }

    fn markdown(&self, name: &str) -> String {
        let (lm, lp) = median_p90(&self.localization).unwrap_or((f64::NAN, f64::NAN));
        // Every right answer flagged: no rest to take a median of.
        let um = median_p90(&self.unflagged_localization).map_or("–".to_string(), |(m, _)| format!("{m:.2}"));
        let (sm, _) = median_p90(&self.seconds).unwrap_or((f64::NAN, f64::NAN));
        format!(
            "| {name} | {}/{} ({:.0}%) | {} ({}) | {lm:.2} | {lp:.2} | {}/{} | {um} | {} | {sm:.2} |\n",
            self.correct,
            self.touches,
            100.0 * self.correct as f64 / self.touches.max(1) as f64,
            self.tied,
            self.tied_wrong,
            self.flagged,
            self.localization.len(),
            self.widened
        )
    }
}

/// Sampling of the mesh study (method §1): 21 points at 1.2 mm, ±0.1 mm.
pub fn mesh_sampling() -> SimulateParams {
    SimulateParams::default()
}

/// The mesh study (method §VI): the models table, the registration-error matrix of one touch per
/// model (and its diagonal over `matrix_repeats` more seeds), then recognition rate and
/// localization over `touches` random touches per model, with how often the answer flagged its
/// own ambiguity (a tie between models, an undetermined location).
/// Returns the Markdown and the one-touch-per-model trials.
pub fn mesh_study(
    db: &[Model],
    params: &RecognizeParams,
    touches: usize,
    seed: u64,
    matrix_repeats: usize,
) -> anyhow::Result<(String, Vec<Trial>)> {
    use crate::recognition::ModelGeometry;
    let mut md = String::new();
    md += "| model | vertices | faces | mean edge, mm | table entries | table build, s |\n|---|---:|---:|---:|---:|---:|\n";
    for m in db {
        if let ModelGeometry::Mesh(mesh) = &m.geometry {
            let _ = writeln!(
                md,
                "| {} | {} | {} | {:.3} | {} | {:.2}{} |",
                m.name,
                mesh.vertices().len(),
                mesh.triangles().len(),
                mesh.mean_edge_length(),
                m.table.entries.len(),
                m.table_secs,
                if m.table_from_cache { " (cached)" } else { "" }
            );
        }
    }
    let sim = mesh_sampling();
    let _ = writeln!(
        md,
        "\nTouches: {} points per curve at {} mm, noise ±{} mm, random rigid motion. Lookup τ = {}, σ-scale {}, ≤ {} candidates per side; sides {:?}; mesh distance {:?}; refine {}.\n",
        sim.n_points,
        sim.spacing_mm,
        sim.noise_mm,
        params.lookup.tolerance,
        params.lookup.sigma_scale,
        params.lookup.max_candidates,
        params.sides,
        params.search.mesh_distance,
        params.search.refine
    );
    md += "### Registration-error matrix (one touch per model)\n\nmm; rows are models, columns the touched model; bold is the column minimum, NC = no candidate.\n\n";
    let mut one = Vec::new();
    for (i, m) in db.iter().enumerate() {
        one.append(&mut run_trials(m, db, &sim, params, 1, seed.wrapping_add(i as u64))?);
    }
    md += &error_matrix_markdown(db, &one);
    let _ = writeln!(md, "\nMinimum on the diagonal of every column: **{}**.\n", if diagonal_minimum(&one) { "yes" } else { "no" });
    if matrix_repeats > 0 {
        // The same matrix with other seeds: how often a column's minimum is its diagonal.
        let mut rows = String::new();
        let (mut on, mut all) = (0, 0);
        for r in 1..=matrix_repeats as u64 {
            let s = seed.wrapping_add(1000u64.wrapping_mul(r));
            let mut misses = Vec::new();
            for (i, m) in db.iter().enumerate() {
                for t in run_trials(m, db, &sim, params, 1, s.wrapping_add(i as u64))? {
                    all += 1;
                    if t.correct() {
                        on += 1;
                    } else {
                        misses.push(format!("{} → {}", m.name, t.recognition.recognized.as_deref().unwrap_or("nothing")));
                    }
                }
            }
            let _ = writeln!(
                rows,
                "| {s} | {}/{} | {} |",
                db.len() - misses.len(),
                db.len(),
                if misses.is_empty() { "—".into() } else { misses.join(", ") }
            );
        }
        let _ = writeln!(
            md,
            "The same matrix with {matrix_repeats} other seeds ({on}/{all} columns with their minimum on the diagonal):\n\n| seed | diagonal | columns missed (touched → winner) |\n|---|---:|---|\n{rows}"
        );
    }
    if touches > 0 {
        let _ = writeln!(md, "### Recognition over {touches} random touches per model\n");
        md += "Top-1 counts the touched model winning; *tied* counts touches whose answer named other models fitting \
               within the noise (of them, how many the winner was wrong); *location flagged* counts right answers that \
               said their contact was not determined, with the localization error of the others beside.\n\n";
        md += "| model | top-1 | tied (wrong) | localization median, mm | p90, mm | location flagged | median of the rest, mm | widened | s per touch (median) |\n\
               |---|---:|---:|---:|---:|---:|---:|---:|---:|\n";
        let mut all = StudyRow::default();
        for (i, m) in db.iter().enumerate() {
            let trials = run_trials(m, db, &sim, params, touches, seed.wrapping_add(500 + i as u64))?;
            let row = StudyRow::of(m, &trials);
            md += &row.markdown(&m.name);
            all.absorb(row);
        }
        md += &all.markdown("**all**");
    }
    Ok((md, one))
}
