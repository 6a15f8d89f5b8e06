//! The degradation study (`tactus experiment noise`): how top-1, localization and "unknown"
//! answers change as the touch gets worse along one sampling axis at a time: sensor noise,
//! points per curve, arc-length spacing and the angle between the section planes. Every other
//! axis stays at the mesh study's sampling (21 points, 1.2 mm, 60°, ±0.1 mm).
//!
//! The design is paired: touch `k` of model `i` uses the same seed in every condition, so the
//! contact point and the pose are the same and only the sampling changes along an axis.

use std::borrow::Borrow;
use std::fmt::Write as _;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::recognition::simulate_on_model;
use crate::recognition::{Model, Progress, RecognizeParams, recognize_with};
use crate::touch::simulate::{ContactSpec, SimulateParams};

/// A contact counts as localized when the estimate is within this of the truth, mm.
pub const LOCALIZED_MM: f64 = 1.0;

/// One sampling axis of the study.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Axis {
    /// Half-width of the uniform noise, mm.
    Noise,
    /// Points per curve.
    Points,
    /// Arc-length spacing, mm.
    Spacing,
    /// Angle between consecutive section planes, degrees.
    Angle,
}

impl Axis {
    /// Every axis, in report order.
    pub const ALL: [Axis; 4] = [Axis::Noise, Axis::Points, Axis::Spacing, Axis::Angle];

    /// The axis's title with its unit.
    pub fn label(self) -> &'static str {
        match self {
            Axis::Noise => "noise half-width, mm",
            Axis::Points => "points per curve",
            Axis::Spacing => "spacing, mm",
            Axis::Angle => "plane angle, degrees",
        }
    }

    /// The sampling with this axis set to `value` and the others as in `base`.
    pub fn apply(self, base: &SimulateParams, value: f64) -> SimulateParams {
        let mut s = *base;
        match self {
            Axis::Noise => s.noise_mm = value,
            Axis::Points => s.n_points = value.round().max(0.0) as usize,
            Axis::Spacing => s.spacing_mm = value,
            Axis::Angle => s.plane_angle_deg = value,
        }
        s
    }

    /// Whether this axis's value equals `base`'s (the shared base condition).
    fn is_base(self, base: &SimulateParams, value: f64) -> bool {
        self.apply(base, value) == *base
    }
}

/// The study's plan: the axes and their values, the touches, and which axes also get the
/// open-set run (each touch recognized once more without its model).
#[derive(Clone, Debug)]
pub struct Plan {
    /// The sampling every axis varies from.
    pub base: SimulateParams,
    /// Each axis with its values.
    pub axes: Vec<(Axis, Vec<f64>)>,
    /// Touches per model and condition.
    pub per_model: usize,
    /// Axes whose touches are also recognized with their model left out.
    pub open_set: Vec<Axis>,
    /// Seed.
    pub seed: u64,
}

impl Plan {
    /// Checks every condition is a touch the simulator can make.
    pub fn validate(&self) -> anyhow::Result<()> {
        anyhow::ensure!((1..=1000).contains(&self.per_model), "--touches must be from 1 to 1000, got {}", self.per_model);
        for (axis, values) in &self.axes {
            anyhow::ensure!(!values.is_empty(), "no values for the {} axis", axis.label());
            for &v in values {
                axis.apply(&self.base, v).validate().map_err(|e| anyhow::anyhow!("{} = {v}: {e}", axis.label()))?;
            }
        }
        Ok(())
    }
}

/// One condition (database × axis × value): what the touches of that condition gave.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct Cell {
    /// Database label.
    pub database: String,
    /// Axis.
    pub axis: Option<Axis>,
    /// The axis's value.
    pub value: f64,
    /// Touches recognized against the whole database.
    pub touches: usize,
    /// Touches the simulator could not make (their contact's sections left the surface).
    pub skipped: usize,
    /// The touched model named.
    pub right: usize,
    /// Answered unknown although the touched model was in the database.
    pub unknown: usize,
    /// Another model named.
    pub wrong: usize,
    /// Of the wrong answers, those that do not name the touched model among their ties
    /// (confidently wrong).
    pub wrong_untied: usize,
    /// Localization errors of the right answers, mm.
    pub localization_mm: Vec<f64>,
    /// Touches recognized with their model left out.
    pub open_touches: usize,
    /// Of those, answered unknown (as they should be).
    pub open_unknown: usize,
    /// Seconds per recognition (database runs).
    pub seconds: Vec<f64>,
}

impl Cell {
    fn rate(n: usize, of: usize) -> Option<f64> {
        (of > 0).then(|| n as f64 / of as f64)
    }

    /// Top-1 rate.
    pub fn top1(&self) -> Option<f64> {
        Self::rate(self.right, self.touches)
    }

    /// Rate of touches named right and localized within [`LOCALIZED_MM`].
    pub fn localized(&self) -> Option<f64> {
        Self::rate(self.localization_mm.iter().filter(|&&e| e <= LOCALIZED_MM).count(), self.touches)
    }

    /// Rate of in-database touches answered unknown (refusals).
    pub fn refused(&self) -> Option<f64> {
        Self::rate(self.unknown, self.touches)
    }

    /// Rate of left-out touches answered unknown.
    pub fn open_unknown_rate(&self) -> Option<f64> {
        Self::rate(self.open_unknown, self.open_touches)
    }
}

/// Runs the study on one database. `on_touch` hears of every recognition (for progress).
pub fn run<M: Borrow<Model> + Sync>(
    label: &str,
    db: &[M],
    params: &RecognizeParams,
    plan: &Plan,
    on_touch: &mut dyn FnMut(&str),
) -> anyhow::Result<Vec<Cell>> {
    plan.validate()?;
    let mut cells: Vec<Cell> = Vec::new();
    // The base condition is shared by every axis: run it once and copy it.
    let mut base_cell: Option<Cell> = None;
    for (axis, values) in &plan.axes {
        let open = plan.open_set.contains(axis);
        for &value in values {
            if axis.is_base(&plan.base, value)
                && let Some(b) = &base_cell
                && (b.open_touches > 0 || !open)
            {
                cells.push(Cell { axis: Some(*axis), value, ..b.clone() });
                continue;
            }
            let sim = axis.apply(&plan.base, value);
            let cell = run_cell(label, db, params, &sim, plan, open, on_touch, *axis, value)?;
            if axis.is_base(&plan.base, value) {
                base_cell = Some(cell.clone());
            }
            cells.push(cell);
        }
    }
    Ok(cells)
}

#[allow(clippy::too_many_arguments)]
fn run_cell<M: Borrow<Model> + Sync>(
    label: &str,
    db: &[M],
    params: &RecognizeParams,
    sim: &SimulateParams,
    plan: &Plan,
    open: bool,
    on_touch: &mut dyn FnMut(&str),
    axis: Axis,
    value: f64,
) -> anyhow::Result<Cell> {
    let mut cell = Cell { database: label.to_string(), axis: Some(axis), value, ..Cell::default() };
    for (i, m) in db.iter().enumerate() {
        let model: &Model = m.borrow();
        let others: Vec<&Model> = db.iter().enumerate().filter(|(j, _)| *j != i).map(|(_, m)| m.borrow()).collect();
        for k in 0..plan.per_model {
            let s = plan.seed.wrapping_mul(1_000_003).wrapping_add((i * 1000 + k) as u64);
            let mut rng = ChaCha8Rng::seed_from_u64(s);
            let Ok((touch, truth)) = simulate_on_model(model, ContactSpec::Random, sim, s, &mut rng) else {
                cell.skipped += 1;
                continue;
            };
            let r = recognize_with(db, &touch, params, &Progress::default()).map_err(|e| anyhow::anyhow!("{}: {e}", model.name))?;
            cell.touches += 1;
            cell.seconds.push(r.seconds);
            match r.recognized.as_deref() {
                Some(n) if n == model.name => {
                    cell.right += 1;
                    if let Some(b) = r.model(&model.name).and_then(|m| m.best()) {
                        cell.localization_mm.push(super::localization_error(model, &b.contact_model, &truth.contact()));
                    }
                }
                Some(_) => {
                    cell.wrong += 1;
                    cell.wrong_untied += usize::from(!r.tied_with().contains(&model.name.as_str()));
                }
                None => cell.unknown += 1,
            }
            on_touch(&format!("{label}: {} = {value}: {} → {}", axis.label(), model.name, r.recognized.as_deref().unwrap_or("unknown")));
            if open && !others.is_empty() {
                let r =
                    recognize_with(&others, &touch, params, &Progress::default()).map_err(|e| anyhow::anyhow!("{}: {e}", model.name))?;
                cell.open_touches += 1;
                cell.open_unknown += usize::from(r.recognized.is_none());
                on_touch(&format!(
                    "{label}: {} = {value}: {} left out → {}",
                    axis.label(),
                    model.name,
                    r.recognized.as_deref().unwrap_or("unknown")
                ));
            }
        }
    }
    Ok(cell)
}

fn pct(x: Option<f64>) -> String {
    x.map_or("–".into(), |v| format!("{:.0}%", 100.0 * v))
}

/// The study's tables: one per database and axis.
pub fn markdown(cells: &[Cell]) -> String {
    let mut md = String::new();
    let mut dbs: Vec<&str> = Vec::new();
    for c in cells {
        if !dbs.contains(&c.database.as_str()) {
            dbs.push(&c.database);
        }
    }
    for db in dbs {
        let _ = writeln!(md, "### {db}\n");
        for axis in Axis::ALL {
            let rows: Vec<&Cell> = cells.iter().filter(|c| c.database == db && c.axis == Some(axis)).collect();
            if rows.is_empty() {
                continue;
            }
            let _ = writeln!(
                md,
                "| {} | touches | top-1 | unknown | wrong (untied) | localized ≤ {LOCALIZED_MM} mm | localization median / p90, mm | left out: unknown | s per touch (median) |\n|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
                axis.label()
            );
            for c in rows {
                let (lm, lp) = super::median_p90(&c.localization_mm).unwrap_or((f64::NAN, f64::NAN));
                let (sm, _) = super::median_p90(&c.seconds).unwrap_or((f64::NAN, f64::NAN));
                let open = if c.open_touches > 0 {
                    format!("{}/{} ({})", c.open_unknown, c.open_touches, pct(c.open_unknown_rate()))
                } else {
                    "–".into()
                };
                let skipped = if c.skipped > 0 { format!(" (+{} not simulated)", c.skipped) } else { String::new() };
                let _ = writeln!(
                    md,
                    "| {} | {}{skipped} | {}/{} ({}) | {} | {} ({}) | {} | {lm:.2} / {lp:.2} | {open} | {sm:.2} |",
                    c.value,
                    c.touches,
                    c.right,
                    c.touches,
                    pct(c.top1()),
                    c.unknown,
                    c.wrong,
                    c.wrong_untied,
                    pct(c.localized()),
                );
            }
            md.push('\n');
        }
    }
    md
}

/// The study's figures: per database, one panel per axis with the four rates.
pub fn plot(cells: &[Cell], database: &str, title: &str) -> anyhow::Result<Vec<u8>> {
    let panels: Vec<super::plot::Panel> = Axis::ALL
        .iter()
        .filter_map(|&axis| {
            let rows: Vec<&Cell> = cells.iter().filter(|c| c.database == database && c.axis == Some(axis)).collect();
            if rows.is_empty() {
                return None;
            }
            let series = |name: &'static str, f: fn(&Cell) -> Option<f64>| super::plot::Series {
                name,
                points: rows.iter().filter_map(|c| Some((c.value, f(c)?))).collect(),
            };
            Some(super::plot::Panel {
                x_label: axis.label().to_string(),
                series: vec![
                    series("top-1", Cell::top1),
                    series("localized ≤ 1 mm", Cell::localized),
                    series("unknown (model in database)", Cell::refused),
                    series("unknown (model left out)", Cell::open_unknown_rate),
                ],
            })
        })
        .collect();
    super::plot::rates_png(title, &panels)
}
