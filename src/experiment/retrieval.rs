//! Where the touched site ranks in the lookup across a database (issue 11): the first pass
//! screens a budget of the candidates nearest the touch's curvature over every model, so a
//! touch whose true site ranks past the budget lifts it and costs several times more. This
//! study ranks every table entry of every mesh model, on both sides, by its distance to the
//! touch's curvature as the budget ranks them, `max(|Δk1|, |Δk2|)`, and finds the rank of the
//! best entry near the true contact. It also ranks them with a second curvature added, that of
//! the paraboloid through everything within a wider radius (the touch's data points in its
//! estimate's frame; the mesh's vertices around the entry, as the table's own fits are made),
//! weighted by `λ`: `max(|Δk|, λ |ΔK|)`. Ranks are over all entries, before the lookup's
//! thinning (which keeps about one entry in three at the default spacing), so they measure
//! the order, not the budget's cut. Closed forms are left out: their tables are not screened.
//!
//! With height rings ([`entry_rings`], [`touch_rings`]) it also ranks every entry by how the
//! surface around it matches the touch's shape turn by turn ([`rank_true_site_rings`]), and
//! finds where the true site stands among the first pass's own candidates, in the budget's
//! order and in the rings' ([`budget_positions`]).

use std::fmt::Write as _;

use nalgebra::Point3;

use crate::geometry::mesh_curvature::{MeshCurvatureParams, Neighbourhood, curvature_at_point, paraboloid_curvatures};
pub use crate::recognition::rings::{
    RING_ANGLES, RingSample, detrend_basis, entry_rings, height, residual_squared, ring_error_detrended, ring_height_at, touch_rings,
};
use crate::recognition::rings::{RING_MU, SideRings};
use crate::recognition::{Model, ModelGeometry};
use crate::touch::{ContactEstimate, Truth};

/// What the study ranks by.
#[derive(Clone, Debug, PartialEq)]
pub struct RetrievalParams {
    /// The wider curvature's radius, mm.
    pub radius_mm: f64,
    /// The weights `λ` of the wider curvature (`0`: the lookup's own order).
    pub weights: Vec<f64>,
    /// An entry this close to the true contact (mm), on the touched side, is the true site.
    pub within_mm: f64,
}

impl Default for RetrievalParams {
    fn default() -> Self {
        RetrievalParams { radius_mm: 12.0, weights: vec![0.0, 0.5, 1.0, 2.0], within_mm: 3.0 }
    }
}

/// Every entry's wider curvature `(K1, K2)` over `radius_mm`, in table order; empty for a
/// closed form, `None` where the fit fails.
pub fn wide_curvatures(model: &Model, radius_mm: f64) -> Vec<Option<(f64, f64)>> {
    use rayon::prelude::*;
    let ModelGeometry::Mesh(mesh) = &model.geometry else { return Vec::new() };
    let params = MeshCurvatureParams { neighbourhoods: vec![Neighbourhood::RadiusMm(radius_mm)], fit_linear_terms: false };
    model.table.entries.par_iter().map(|e| curvature_at_point(mesh, e.point, e.normal, &params).map(|c| (c.k1, c.k2))).collect()
}

/// The touch's wider curvature: the paraboloid through its data points within `radius_mm` of
/// the contact, in the estimate's frame. `None` when the touch does not reach `0.9 ×` that far
/// (a shorter touch would measure another scale than the table's) or the fit fails.
pub fn touch_wide_curvature(estimate: &ContactEstimate, radius_mm: f64) -> Option<(f64, f64)> {
    if estimate.span_radius_mm() < 0.9 * radius_mm {
        return None;
    }
    let r2 = radius_mm * radius_mm;
    paraboloid_curvatures(estimate.local_points.iter().copied().filter(|q| q[0] * q[0] + q[1] * q[1] + q[2] * q[2] <= r2))
}

/// One touch's ranks.
#[derive(Clone, Debug, PartialEq)]
pub struct RetrievalRow {
    /// The touch's name.
    pub touch: String,
    /// The estimate's curvature uncertainty σ, mm⁻¹.
    pub sigma: f64,
    /// For each weight, the number of (entry, side) pairs of the database ranked strictly
    /// before the true site; `None` when the touched model has no entry within `within_mm`.
    pub ranks: Vec<Option<usize>>,
    /// (entry, side) pairs ranked.
    pub ranked: usize,
}

/// The ranks of one touch's true site ([`RetrievalRow`]). `wide[m]` is model `m`'s
/// [`wide_curvatures`]; `estimate` is the touch's, as the recognition makes it.
pub fn rank_true_site(
    name: &str,
    models: &[Model],
    wide: &[Vec<Option<(f64, f64)>>],
    estimate: &ContactEstimate,
    truth: &Truth,
    params: &RetrievalParams,
) -> RetrievalRow {
    let touch_wide = touch_wide_curvature(estimate, params.radius_mm);
    // Side 0 is the estimate, side 1 its flip: (k1, k2) → (−k2, −k1), and so the wide pair.
    let sides = [(estimate.k1, estimate.k2, touch_wide), (-estimate.k2, -estimate.k1, touch_wide.map(|(a, b)| (-b, -a)))];
    let score = |k: (f64, f64), w: Option<(f64, f64)>, side: usize, lambda: f64| {
        let (k1, k2, tw) = sides[side];
        let d = (k.0 - k1).abs().max((k.1 - k2).abs());
        match (w, tw) {
            (Some(w), Some(t)) if lambda > 0.0 => d.max(lambda * (w.0 - t.0).abs().max((w.1 - t.1).abs())),
            _ => d,
        }
    };
    let normal_model = truth.rotation_matrix().transpose() * estimate.normal;
    let contact: Point3<f64> = truth.contact();
    let touched = models.iter().position(|m| m.name == truth.model && matches!(m.geometry, ModelGeometry::Mesh(_)));
    let ranked_models: Vec<usize> = (0..models.len()).filter(|&m| matches!(models[m].geometry, ModelGeometry::Mesh(_))).collect();
    let ranked = ranked_models.iter().map(|&m| 2 * models[m].table.entries.len()).sum();
    let ranks = params
        .weights
        .iter()
        .map(|&lambda| {
            let t = touched?;
            let entries = &models[t].table.entries;
            let best = entries
                .iter()
                .enumerate()
                .filter(|(_, e)| (e.point - contact).norm() <= params.within_mm)
                .map(|(i, e)| {
                    let side = usize::from(e.normal.dot(&normal_model) < 0.0);
                    score((e.k1, e.k2), wide[t].get(i).copied().flatten(), side, lambda)
                })
                .fold(f64::INFINITY, f64::min);
            if !best.is_finite() {
                return None;
            }
            let before = ranked_models
                .iter()
                .map(|&m| {
                    let table = &models[m].table.entries;
                    (0..table.len())
                        .map(|i| {
                            let w = wide[m].get(i).copied().flatten();
                            (0..2).filter(|&s| score((table[i].k1, table[i].k2), w, s, lambda) < best).count()
                        })
                        .sum::<usize>()
                })
                .sum();
            Some(before)
        })
        .collect();
    RetrievalRow { touch: name.to_string(), sigma: estimate.curvature_sigma, ranks, ranked }
}

/// What a ring sample that a mesh does not reach (a ray off its edge) costs, mm, on top of the
/// touch's own height there.
const RING_MISS_MM: f64 = 1.0;

/// Every entry's height rings at `radii` ([`entry_rings`]) of a mesh model, in table order;
/// empty for a closed form.
pub fn model_rings(model: &Model, radii: &[f64]) -> Vec<i16> {
    let ModelGeometry::Mesh(mesh) = &model.geometry else { return Vec::new() };
    entry_rings(mesh, &model.table.entries, radii)
}

/// The mean height difference between a touch's ring samples and an entry's rings
/// ([`entry_rings`], one entry's `radii × RING_ANGLES`) with the touch turned by `turn` ring
/// angles about the normal, interpolated linearly between angles.
pub fn ring_error(ring: &[i16], samples: &[RingSample], turn: usize) -> f64 {
    if samples.is_empty() {
        return f64::INFINITY;
    }
    let sum: f64 = samples.iter().map(|s| ring_height_at(ring, s, turn).map_or(s.z.abs() + RING_MISS_MM, |h| (s.z - h).abs())).sum();
    sum / samples.len() as f64
}

/// The rotation-invariant harmonics of rings, per radius: the mean height `|c0|` (signed), and
/// the magnitudes `|c1|` (a tilt, or the surface's cubic terms) and `|c2|` (the difference of
/// the principal curvatures) of `Σ c_m e^{i m θ}` fitted by least squares to `(θ, z)` samples.
/// `None` for fewer than five samples at a radius or ones that do not fix the fit.
pub fn ring_harmonics(samples: &[(f64, f64)]) -> Option<[f64; 3]> {
    if samples.len() < 5 {
        return None;
    }
    let a = nalgebra::DMatrix::<f64>::from_fn(samples.len(), 5, |k, j| {
        let t = samples[k].0;
        [1.0, t.cos(), t.sin(), (2.0 * t).cos(), (2.0 * t).sin()][j]
    });
    let z = nalgebra::DVector::<f64>::from_iterator(samples.len(), samples.iter().map(|s| s.1));
    let x = (a.transpose() * &a).try_inverse()? * a.transpose() * z;
    Some([x[0], x[1].hypot(x[2]), x[3].hypot(x[4])])
}

/// [`ring_harmonics`] of every radius of one entry's rings (NaN where a ring has a miss).
pub fn entry_harmonics(ring: &[i16], radii: usize) -> Vec<[f64; 3]> {
    let step = std::f64::consts::TAU / RING_ANGLES as f64;
    (0..radii)
        .map(|r| {
            let part = &ring[r * RING_ANGLES..(r + 1) * RING_ANGLES];
            let Some(heights) = part.iter().map(|&h| height(h)).collect::<Option<Vec<f64>>>() else {
                return [f64::NAN; 3];
            };
            let samples: Vec<(f64, f64)> = heights.iter().enumerate().map(|(a, &h)| (a as f64 * step, h)).collect();
            ring_harmonics(&samples).unwrap_or([f64::NAN; 3])
        })
        .collect()
}

/// The distance between two sets of ring harmonics: the sum over radii of
/// `|Δc0| + ν |Δ|c1|| + |Δ|c2||`; infinite where either lacks a radius.
pub fn harmonics_distance(a: &[[f64; 3]], b: &[Option<[f64; 3]>], nu: f64) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| match y {
            Some(y) if x[0].is_finite() => (x[0] - y[0]).abs() + nu * (x[1] - y[1]).abs() + (x[2] - y[2]).abs(),
            _ => f64::INFINITY,
        })
        .sum()
}

/// A touch's rings on both sides (the estimate and its flip), with their detrending
/// detrending bases ([`detrend_basis`]).
struct TouchRings {
    samples: [Vec<RingSample>; 2],
    bases: [Option<nalgebra::DMatrix<f64>>; 2],
}

impl TouchRings {
    fn of(estimate: &ContactEstimate, radii: &[f64]) -> TouchRings {
        let samples = [touch_rings(estimate, radii), touch_rings(&estimate.flipped(), radii)];
        let bases = [detrend_basis(&samples[0], radii), detrend_basis(&samples[1], radii)];
        TouchRings { samples, bases }
    }

    /// One entry's ring errors on `side`, per turn: the mean difference and the detrended one.
    fn errors(&self, ring: &[i16], side: usize) -> ([f64; RING_ANGLES], [f64; RING_ANGLES]) {
        let plain = std::array::from_fn(|t| ring_error(ring, &self.samples[side], t));
        let detrended = std::array::from_fn(|t| {
            self.bases[side].as_ref().map_or(f64::INFINITY, |q| ring_error_detrended(ring, &self.samples[side], q, t))
        });
        (plain, detrended)
    }
}

/// Which of a model's table entries a spatial thinning keeps: the first entry, in table order,
/// of each cube of side `spacing_mm` (all of them when `spacing_mm` is 0). An index scores
/// only these, whatever the touch, so the thinning is fixed with the table.
pub fn thinned_entries(model: &Model, spacing_mm: f64) -> Vec<bool> {
    if spacing_mm <= 0.0 {
        return vec![true; model.table.entries.len()];
    }
    let mut seen = std::collections::HashSet::new();
    model.table.entries.iter().map(|e| seen.insert([e.point.x, e.point.y, e.point.z].map(|c| (c / spacing_mm).floor() as i64))).collect()
}

/// Every (entry, side) pair's detrended ring error over the seeded turns plus `mu × Δk`, per
/// model in table order, two per entry (the estimate's side, then the flip's); empty for a
/// model without rings, infinite for an entry `keep` leaves out ([`thinned_entries`]; every
/// entry without it). Only what that score needs is computed: the cost a lookup by it would
/// pay if it scored those entries ([`RingScore::Detrended`] with `seeded`).
pub fn detrended_seeded_scores(
    models: &[Model],
    rings: &[Vec<i16>],
    radii: &[f64],
    estimate: &ContactEstimate,
    mu: f64,
    keep: Option<&[Vec<bool>]>,
) -> Vec<Vec<f64>> {
    use rayon::prelude::*;
    let flipped = estimate.flipped();
    let sides = [estimate, &flipped];
    let touch = TouchRings::of(estimate, radii);
    let per = radii.len() * RING_ANGLES;
    models
        .par_iter()
        .zip(rings.par_iter())
        .enumerate()
        .map(|(mi, (m, ring))| {
            if ring.len() != m.table.entries.len() * per {
                return Vec::new();
            }
            let mut out = Vec::with_capacity(2 * m.table.entries.len());
            for (i, e) in m.table.entries.iter().enumerate() {
                if keep.is_some_and(|k| !k[mi].get(i).copied().unwrap_or(false)) {
                    out.extend([f64::INFINITY; 2]);
                    continue;
                }
                let r = &ring[i * per..(i + 1) * per];
                for (s, side) in sides.iter().enumerate() {
                    let Some(q) = &touch.bases[s] else {
                        out.push(f64::INFINITY);
                        continue;
                    };
                    let err = [0, RING_ANGLES / 2].map(|t| ring_error_detrended(r, &touch.samples[s], q, t));
                    out.push(err[0].min(err[1]) + mu * (e.k1 - side.k1).abs().max((e.k2 - side.k2).abs()));
                }
            }
            out
        })
        .collect()
}

/// The rank of a touch's true site among per-model (entry, side) scores laid out as
/// [`detrended_seeded_scores`] gives them: the number of pairs of the database scored strictly
/// below the best-scored entry of the touched model within `within_mm` of the contact on the
/// touched side; `None` where no such entry has a finite score.
pub fn rank_in_scores(models: &[Model], scores: &[Vec<f64>], estimate: &ContactEstimate, truth: &Truth, within_mm: f64) -> Option<usize> {
    let normal_model = truth.rotation_matrix().transpose() * estimate.normal;
    let contact: Point3<f64> = truth.contact();
    let t = models.iter().position(|m| m.name == truth.model && matches!(m.geometry, ModelGeometry::Mesh(_)))?;
    let best = models[t]
        .table
        .entries
        .iter()
        .enumerate()
        .filter(|(_, e)| (e.point - contact).norm() <= within_mm)
        .filter_map(|(i, e)| scores[t].get(2 * i + usize::from(e.normal.dot(&normal_model) < 0.0)).copied())
        .fold(f64::INFINITY, f64::min);
    best.is_finite().then(|| scores.iter().map(|m| m.iter().filter(|&&x| x < best).count()).sum())
}

/// The smallest of some errors.
fn least(errors: &[f64]) -> f64 {
    errors.iter().copied().fold(f64::INFINITY, f64::min)
}

/// What the study measures of one (entry, side) pair: ring errors, smallest over every turn
/// and over the seeded turns (`0` and half a turn: the principal directions matched), plain and
/// detrended; the curvature distance `max(|Δk1|, |Δk2|)`; the harmonics' distances without and
/// with `|c1|` ([`harmonics_distance`]).
#[derive(Clone, Copy, Debug)]
struct Measured {
    plain: f64,
    plain_seeded: f64,
    detrended: f64,
    detrended_seeded: f64,
    dk: f64,
    harmonics: [f64; 2],
}

/// A way to score an entry by its rings ([`ring_scores`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum RingScore {
    /// The mean height difference; over the seeded turns only if `seeded`; plus `mu × Δk`.
    Plain { seeded: bool, mu: f64 },
    /// The detrended difference ([`ring_error_detrended`]), likewise.
    Detrended { seeded: bool, mu: f64 },
    /// The harmonics' distance, with `|c1|` if `c1`, plus `mu × Δk`.
    Harmonics { c1: bool, mu: f64 },
}

impl RingScore {
    fn of(&self, m: &Measured) -> f64 {
        let with = |x: f64, mu: f64| if mu > 0.0 { x + mu * m.dk } else { x };
        match *self {
            RingScore::Plain { seeded, mu } => with(if seeded { m.plain_seeded } else { m.plain }, mu),
            RingScore::Detrended { seeded, mu } => with(if seeded { m.detrended_seeded } else { m.detrended }, mu),
            RingScore::Harmonics { c1, mu } => with(m.harmonics[usize::from(c1)], mu),
        }
    }

    /// Its name in the study's tables.
    pub fn name(&self) -> String {
        let k = |mu: f64| if mu > 0.0 { format!(" + {mu} × Δk") } else { String::new() };
        let turns = |seeded: bool| if seeded { "seeded turns" } else { "every turn" };
        match *self {
            RingScore::Plain { seeded, mu } => format!("rings, {}{}", turns(seeded), k(mu)),
            RingScore::Detrended { seeded, mu } => format!("detrended, {}{}", turns(seeded), k(mu)),
            RingScore::Harmonics { c1, mu } => format!("harmonics c0, {}c2{}", if c1 { "c1, " } else { "" }, k(mu)),
        }
    }
}

/// The ways the study scores by rings: plain and detrended, over every and over the seeded
/// turns, alone and plus each `μ` of `mu` (mm²) times the curvature distance; then the
/// harmonics plus each `μ`.
pub fn ring_scores(mu: &[f64]) -> Vec<RingScore> {
    let mut out = Vec::new();
    let mu: Vec<f64> = mu.iter().copied().filter(|&m| m > 0.0).collect();
    for &m in std::iter::once(&0.0).chain(&mu) {
        for seeded in [false, true] {
            out.push(RingScore::Plain { seeded, mu: m });
            out.push(RingScore::Detrended { seeded, mu: m });
        }
    }
    for &m in &mu {
        out.push(RingScore::Harmonics { c1: false, mu: m });
        out.push(RingScore::Harmonics { c1: true, mu: m });
    }
    out
}

/// One touch's ranks by its height rings (as [`RetrievalRow::ranks`]), one per score of
/// `scores` ([`ring_scores`]). `rings[m]` is model `m`'s [`entry_rings`] at `radii`.
pub fn rank_true_site_rings(
    models: &[Model],
    rings: &[Vec<i16>],
    radii: &[f64],
    estimate: &ContactEstimate,
    truth: &Truth,
    within_mm: f64,
    scores: &[RingScore],
) -> Vec<Option<usize>> {
    use rayon::prelude::*;
    let flipped = estimate.flipped();
    let sides = [estimate, &flipped];
    let touch = TouchRings::of(estimate, radii);
    let per = radii.len() * RING_ANGLES;
    let touch_harmonics: Vec<Vec<Option<[f64; 3]>>> = touch
        .samples
        .iter()
        .map(|side| {
            (0..radii.len())
                .map(|r| ring_harmonics(&side.iter().filter(|s| s.radius == r).map(|s| (s.theta, s.z)).collect::<Vec<_>>()))
                .collect()
        })
        .collect();
    let half = RING_ANGLES / 2;
    let measured: Vec<Vec<Measured>> = models
        .par_iter()
        .zip(rings.par_iter())
        .map(|(m, ring)| {
            if !matches!(m.geometry, ModelGeometry::Mesh(_)) || ring.len() != m.table.entries.len() * per {
                return Vec::new();
            }
            let mut out = Vec::with_capacity(2 * m.table.entries.len());
            for (i, e) in m.table.entries.iter().enumerate() {
                let r = &ring[i * per..(i + 1) * per];
                let harmonics = entry_harmonics(r, radii.len());
                for (s, side) in sides.iter().enumerate() {
                    let (plain, detrended) = touch.errors(r, s);
                    out.push(Measured {
                        plain: least(&plain),
                        plain_seeded: plain[0].min(plain[half]),
                        detrended: least(&detrended),
                        detrended_seeded: detrended[0].min(detrended[half]),
                        dk: (e.k1 - side.k1).abs().max((e.k2 - side.k2).abs()),
                        harmonics: [0.0, 1.0].map(|nu| harmonics_distance(&harmonics, &touch_harmonics[s], nu)),
                    });
                }
            }
            out
        })
        .collect();
    scores
        .iter()
        .map(|score| {
            let scored: Vec<Vec<f64>> = measured.iter().map(|m| m.iter().map(|x| score.of(x)).collect()).collect();
            rank_in_scores(models, &scored, estimate, truth, within_mm)
        })
        .collect()
}

/// Where a touch's true site stands among the candidates of the first pass's lookups over the
/// whole database (every screened model's lookup as the recognition makes it: at most
/// `screen.candidates` per side, thinned, in the box `params.lookup` gives), the order the
/// screening budget reads: by curvature distance (the budget's own order), by ring error over
/// every turn, by the detrended ring error, and by the detrended error over the seeded turns
/// plus [`RING_MU`] × Δk (the recognition's score, [`SideRings::score`]); `None` where no candidate
/// of the touched model lies within `within_mm` of the contact on the touched side. Also how
/// many candidates there are.
pub fn budget_positions(
    models: &[Model],
    rings: &[Vec<i16>],
    radii: &[f64],
    estimate: &ContactEstimate,
    truth: &Truth,
    within_mm: f64,
    params: &crate::recognition::RecognizeParams,
) -> ([Option<usize>; 4], usize) {
    use crate::recognition::table::LookupSpeed;
    let flipped = estimate.flipped();
    let sides = [estimate, &flipped];
    let touch = TouchRings::of(estimate, radii);
    let side_rings = sides.map(|e| SideRings::of(e, radii));
    let per = radii.len() * RING_ANGLES;
    let normal_model = truth.rotation_matrix().transpose() * estimate.normal;
    let contact: Point3<f64> = truth.contact();
    // (curvature distance, ring error, detrended ring error, seeded score; model, rank, true site)
    let mut all: Vec<([f64; 4], usize, usize, bool)> = Vec::new();
    for (m, model) in models.iter().enumerate() {
        if !matches!(model.geometry, ModelGeometry::Mesh(_)) || rings[m].len() != model.table.entries.len() * per {
            continue;
        }
        let mut cands = Vec::new();
        for (side, e) in sides.iter().enumerate() {
            let radius = 1.0 / e.k1.abs().max(e.k2.abs()).max(1e-9);
            let lp = crate::recognition::LookupParams {
                max_candidates: params.screen.candidates,
                min_separation_mm: params.screen.lookup_separation_mm.min(radius),
                ..params.lookup
            };
            cands.extend(model.table.lookup_with(e.k1, e.k2, e.curvature_sigma, &lp, side as u8, LookupSpeed::ALL));
        }
        cands.sort_by(|a, b| a.curvature_distance.total_cmp(&b.curvature_distance));
        for (rank, c) in cands.iter().enumerate() {
            let s = c.side as usize;
            let ring = &rings[m][c.entry * per..(c.entry + 1) * per];
            let (plain, detrended) = touch.errors(ring, s);
            let seeded = side_rings[s].score(ring, c.curvature_distance, RING_MU);
            let (swept, detrended) = (least(&plain), least(&detrended));
            let entry = &model.table.entries[c.entry];
            let touched_side = usize::from(entry.normal.dot(&normal_model) < 0.0);
            let near = model.name == truth.model && s == touched_side && (c.point_model - contact).norm() <= within_mm;
            all.push(([c.curvature_distance, swept, detrended, seeded], m, rank, near));
        }
    }
    let n = all.len();
    let positions = [0, 1, 2, 3].map(|k| {
        let mut order: Vec<usize> = (0..n).collect();
        order.sort_by(|&a, &b| all[a].0[k].total_cmp(&all[b].0[k]).then(all[a].1.cmp(&all[b].1)).then(all[a].2.cmp(&all[b].2)));
        order.iter().position(|&i| all[i].3)
    });
    (positions, n)
}

/// One touch's [`budget_positions`]: its name, the positions and how many candidates there are.
pub type PositionRow = (String, [Option<usize>; 4], usize);

/// The budget positions' Markdown ([`budget_positions`]): per touch the four positions and, for
/// a budget split half by curvature and half by rings, twice the smaller position (a split
/// budget `B` covers the site when this is below `B`), then how many touches each order brings
/// within 400, 800 and 1,600.
pub fn positions_markdown(rows: &[PositionRow]) -> String {
    positions_table(rows, true)
}

/// [`positions_markdown`]'s tables: the per-touch one only if `per_touch`, then the summary.
pub fn positions_table(rows: &[PositionRow], per_touch: bool) -> String {
    let mut md = String::new();
    let heads = [
        "curvature",
        "rings",
        "rings detrended",
        "detrended, seeded turns, + 3 × Δk",
        "half curvature, half rings",
        "half curvature, half detrended",
    ];
    let cols = |p: &[Option<usize>; 4]| -> [Option<usize>; 6] {
        let split = |a: Option<usize>, b: Option<usize>| match (a, b) {
            (Some(a), Some(b)) => Some(2 * a.min(b)),
            (a, b) => a.or(b).map(|x| 2 * x),
        };
        [p[0], p[1], p[2], p[3], split(p[0], p[1]), split(p[0], p[2])]
    };
    if per_touch {
        let _ = writeln!(md, "\nPositions among the first pass's candidates:\n");
        let _ = writeln!(md, "| touch | candidates | {} |", heads.join(" | "));
        let _ = writeln!(md, "|---|---:|{}", "---:|".repeat(heads.len()));
        for (name, p, n) in rows {
            let cells: Vec<String> = cols(p).iter().map(|k| k.map_or("none near".into(), |k| k.to_string())).collect();
            let _ = writeln!(md, "| {name} | {n} | {} |", cells.join(" | "));
        }
    }
    let mut counts: Vec<usize> = rows.iter().map(|r| r.2).collect();
    counts.sort_unstable();
    let median_count = counts.get(counts.len() / 2).copied().unwrap_or(0);
    let _ = writeln!(md, "\nCandidates per touch, median: {median_count}.\n");
    let _ = writeln!(md, "| order | touches with a site | median position | within 400 | within 800 | within 1,600 |");
    let _ = writeln!(md, "|---|---:|---:|---:|---:|---:|");
    for (k, head) in heads.iter().enumerate() {
        let mut v: Vec<usize> = rows.iter().filter_map(|r| cols(&r.1)[k]).collect();
        v.sort_unstable();
        let within = |b: usize| v.iter().filter(|&&x| x < b).count();
        let median = if v.is_empty() { "–".into() } else { v[v.len() / 2].to_string() };
        let _ = writeln!(md, "| {head} | {} | {median} | {} | {} | {} |", v.len(), within(400), within(800), within(1600));
    }
    md
}

/// The study's Markdown: one row per touch, then per weight the median and geometric-mean
/// rank (of the touches with a true site) and how many rank within 500, 2,000 and 5,000.
pub fn markdown(rows: &[RetrievalRow], params: &RetrievalParams) -> String {
    let mut md = String::new();
    let heads: Vec<String> = params.weights.iter().map(|l| format!("rank, λ = {l}")).collect();
    let _ = writeln!(md, "| touch | σ, mm⁻¹ | {} |", heads.join(" | "));
    let _ = writeln!(md, "|---|---:|{}", "---:|".repeat(heads.len()));
    for r in rows {
        let cells: Vec<String> = r.ranks.iter().map(|k| k.map_or("none near".into(), |k| k.to_string())).collect();
        let _ = writeln!(md, "| {} | {:.4} | {} |", r.touch, r.sigma, cells.join(" | "));
    }
    let _ = writeln!(md);
    let _ = writeln!(md, "| λ | touches | median rank | geometric mean of rank + 1 | within 500 | within 2,000 | within 5,000 |");
    let _ = writeln!(md, "|---:|---:|---:|---:|---:|---:|---:|");
    for (w, lambda) in params.weights.iter().enumerate() {
        let _ = writeln!(md, "| {lambda} | {} |", summary_cells(rows.iter().filter_map(|r| r.ranks[w]).collect()));
    }
    md
}

/// The summary cells of a set of ranks: count, median, geometric mean of rank + 1, and how
/// many are within 500, 2,000 and 5,000 (empty cells for none).
pub fn summary_cells(mut ranks: Vec<usize>) -> String {
    ranks.sort_unstable();
    let n = ranks.len();
    if n == 0 {
        return "0 | | | | | ".into();
    }
    let median = if n % 2 == 1 { ranks[n / 2] as f64 } else { 0.5 * (ranks[n / 2 - 1] + ranks[n / 2]) as f64 };
    let geo = (ranks.iter().map(|&k| ((k + 1) as f64).ln()).sum::<f64>() / n as f64).exp();
    let within = |b: usize| ranks.iter().filter(|&&k| k <= b).count();
    format!("{n} | {median} | {geo:.0} | {} | {} | {}", within(500), within(2000), within(5000))
}

/// The height rings' Markdown ([`rank_true_site_rings`] with `scores`): per touch the
/// curvature's rank (the first weight of `rows`) beside each ring score's, then their summaries as [`markdown`]'s.
pub fn rings_markdown(
    rows: &[RetrievalRow],
    ring_rows: &[(String, Vec<Option<usize>>)],
    radii: &[f64],
    scores: &[RingScore],
    first_weight: f64,
) -> String {
    let mut md = String::new();
    let first = if first_weight == 0.0 { "curvature".to_string() } else { format!("curvature, λ = {first_weight}") };
    let heads: Vec<String> = std::iter::once(first).chain(scores.iter().map(RingScore::name)).collect();
    let radii: Vec<String> = radii.iter().map(|r| format!("{r}")).collect();
    let _ = writeln!(md, "\nHeight rings at {} mm:\n", radii.join(", "));
    let _ = writeln!(md, "| touch | {} |", heads.join(" | "));
    let _ = writeln!(md, "|---|{}", "---:|".repeat(heads.len()));
    let cell = |k: &Option<usize>| k.map_or("none near".into(), |k| k.to_string());
    for (row, (name, ranks)) in rows.iter().zip(ring_rows) {
        let cells: Vec<String> =
            std::iter::once(row.ranks.first().copied().flatten()).chain(ranks.iter().copied()).map(|k| cell(&k)).collect();
        let _ = writeln!(md, "| {name} | {} |", cells.join(" | "));
    }
    let _ = writeln!(md);
    let _ = writeln!(md, "| ranked by | touches | median rank | geometric mean of rank + 1 | within 500 | within 2,000 | within 5,000 |");
    let _ = writeln!(md, "|---|---:|---:|---:|---:|---:|---:|");
    let _ = writeln!(md, "| {} | {} |", heads[0], summary_cells(rows.iter().filter_map(|r| r.ranks.first().copied().flatten()).collect()));
    for (w, head) in heads.iter().enumerate().skip(1) {
        let _ = writeln!(md, "| {head} | {} |", summary_cells(ring_rows.iter().filter_map(|r| r.1[w - 1]).collect()));
    }
    md
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::mesh::Mesh;
    use crate::geometry::surfaces::parse_model_text;
    use crate::recognition::model::mesh_table;
    use crate::recognition::{TableParams, simulate_on_model};
    use crate::touch::simulate::{ContactSpec, SimulateParams};
    use crate::touch::{EstimateParams, estimate_coarsened};
    use rand::SeedableRng;
    use std::path::Path;

    fn mesh_model(name: &str, text: &str) -> Model {
        let spec = parse_model_text(Path::new("m.toml"), text).unwrap();
        let (vs, ts) = crate::geometry::tessellate::tessellate(spec.surface.as_ref(), &spec.domain, 120, 80);
        let (mesh, _) = Mesh::from_triangles(vs, ts).unwrap();
        let table = mesh_table(&mesh, &TableParams::default());
        Model {
            name: name.into(),
            path: format!("{name}.obj").into(),
            geometry: ModelGeometry::Mesh(Box::new(mesh)),
            table,
            table_secs: 0.0,
            table_from_cache: false,
            mesh_from_cache: false,
            warnings: vec![],
        }
    }

    #[test]
    fn a_spheres_site_ranks_first_and_its_wider_curvature_is_the_spheres() {
        // Two balls: the touch on the larger ranks its own entries before every entry of the
        // smaller (curvature 1/25 against 1/40), with or without the wider curvature, which on a
        // sphere is 1/R at every radius.
        let big = mesh_model("big", "family = \"sphere\"\nradius = 40.0\n");
        let small = mesh_model("small", "family = \"sphere\"\nradius = 25.0\n");
        let params = SimulateParams { n_points: 21, spacing_mm: 1.2, noise_mm: 0.0, ..Default::default() };
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let (touch, truth) = simulate_on_model(&big, ContactSpec::Random, &params, 7, &mut rng).unwrap();
        let estimate = estimate_coarsened(&touch, &EstimateParams::default()).unwrap();
        let (k1, k2) = touch_wide_curvature(&estimate, 12.0).unwrap();
        assert!((k1 - 0.025).abs() < 1e-3 && (k2 - 0.025).abs() < 1e-3, "{k1} {k2}");
        let models = vec![big, small];
        let wide: Vec<_> = models.iter().map(|m| wide_curvatures(m, 12.0)).collect();
        let entry = wide[0].iter().flatten().next().unwrap();
        assert!((entry.0 - 0.025).abs() < 1e-3 && (entry.1 - 0.025).abs() < 1e-3, "{entry:?}");
        let row = rank_true_site("t", &models, &wide, &estimate, &truth, &RetrievalParams::default());
        assert_eq!(row.ranked, 2 * (models[0].table.entries.len() + models[1].table.entries.len()));
        for rank in &row.ranks {
            let rank = rank.unwrap();
            assert!(rank < models[0].table.entries.len(), "{rank}");
        }
        // Truth on the small ball's name but far from any of its entries: no true site.
        let mut far = truth.clone();
        far.model = "small".into();
        far.contact_model = [500.0, 0.0, 0.0];
        assert!(rank_true_site("t", &models, &wide, &estimate, &far, &RetrievalParams::default()).ranks.iter().all(Option::is_none));
        let md = markdown(&[row], &RetrievalParams::default());
        assert!(md.contains("| t |") && md.contains("| 0.5 | 1 |"), "{md}");
    }

    #[test]
    fn a_touch_shorter_than_the_radius_has_no_wider_curvature() {
        let model = mesh_model("big", "family = \"sphere\"\nradius = 40.0\n");
        let params = SimulateParams { n_points: 11, spacing_mm: 1.0, noise_mm: 0.0, ..Default::default() };
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let (touch, _) = simulate_on_model(&model, ContactSpec::Random, &params, 3, &mut rng).unwrap();
        let estimate = estimate_coarsened(&touch, &EstimateParams::default()).unwrap();
        assert_eq!(touch_wide_curvature(&estimate, 12.0), None);
        assert!(touch_wide_curvature(&estimate, 5.0).is_some());
    }

    /// The height of a ball of radius `big_r` at tangent-plane radius `r`, seen from above.
    fn ball_height(big_r: f64, r: f64) -> f64 {
        -(big_r - (big_r * big_r - r * r).sqrt())
    }

    #[test]
    fn a_balls_rings_are_its_heights_on_the_mesh_and_on_the_touch_and_rank_it_before_the_other_ball() {
        let big = mesh_model("big", "family = \"sphere\"\nradius = 40.0\n");
        let small = mesh_model("small", "family = \"sphere\"\nradius = 25.0\n");
        let radii = [5.5, 11.0];
        let models = vec![big, small];
        let rings: Vec<Vec<i16>> = models.iter().map(|m| model_rings(m, &radii)).collect();
        assert_eq!(rings[0].len(), models[0].table.entries.len() * 2 * RING_ANGLES);
        // Every entry's ring on the big ball is the ball's height there, to the tessellation's
        // chord error (about 0.015 mm at this resolution), but for those the tessellation's
        // holes at the poles leave without a surface under some samples (missing).
        let complete: Vec<&[i16]> = rings[0].chunks(2 * RING_ANGLES).filter(|r| r.iter().all(|&h| height(h).is_some())).collect();
        assert!(complete.len() * 10 > 8 * models[0].table.entries.len(), "{} of {}", complete.len(), models[0].table.entries.len());
        for ring in complete.iter().step_by(97) {
            for (ri, &r) in radii.iter().enumerate() {
                for &h in &ring[ri * RING_ANGLES..(ri + 1) * RING_ANGLES] {
                    let h = height(h).unwrap();
                    assert!((h - ball_height(40.0, r)).abs() < 0.05, "{h} against {}", ball_height(40.0, r));
                }
            }
        }
        let params = SimulateParams { n_points: 21, spacing_mm: 1.2, noise_mm: 0.0, ..Default::default() };
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let (touch, truth) = simulate_on_model(&models[0], ContactSpec::Random, &params, 11, &mut rng).unwrap();
        let estimate = estimate_coarsened(&touch, &EstimateParams::default()).unwrap();
        // Three curves, two halves each, two radii: twelve samples, each at the ball's height.
        let samples = touch_rings(&estimate, &radii);
        assert_eq!(samples.len(), 12, "{samples:?}");
        for s in &samples {
            assert!((s.z - ball_height(40.0, radii[s.radius])).abs() < 0.03, "{s:?}");
        }
        // The big ball's rings fit the touch at any turn; the small ball's do not.
        let per = 2 * RING_ANGLES;
        for turn in [0, 5, 13] {
            assert!(ring_error(&rings[0][..per], &samples, turn) < 0.05);
            assert!(ring_error(&rings[1][..per], &samples, turn) > 0.4);
        }
        let q = detrend_basis(&samples, &radii).unwrap();
        assert!(ring_error_detrended(&rings[0][..per], &samples, &q, 3) < 0.05);
        // Among the first pass's candidates (here every entry the lookup's box and thinning
        // keep, uncapped; the small ball's curvature is outside the box, so they are all the big
        // ball's) the true site is found by each order.
        let mut params = crate::recognition::RecognizeParams::default();
        params.screen.candidates = 0;
        let (_, n_big) = budget_positions(&models[..1], &rings[..1], &radii, &estimate, &truth, 3.0, &params);
        let (positions, n) = budget_positions(&models, &rings, &radii, &estimate, &truth, 3.0, &params);
        assert!(n == n_big && n_big > 100, "{n} {n_big}");
        for pos in positions {
            let pos = pos.expect("a true site among the candidates");
            assert!(pos < n_big, "position {pos} of the big ball's {n_big}");
        }
        let md = positions_markdown(&[("t".into(), positions, n)]);
        assert!(md.contains(&format!("| t | {n} |")), "{md}");
        // The lone score a lookup would use gives what the study's every-way scoring does.
        let lone = detrended_seeded_scores(&models, &rings, &radii, &estimate, 3.0, None);
        let touch = TouchRings::of(&estimate, &radii);
        for (m, model) in models.iter().enumerate() {
            assert_eq!(lone[m].len(), 2 * model.table.entries.len());
            for i in (0..model.table.entries.len()).step_by(131) {
                let e = &model.table.entries[i];
                let (_, detrended) = touch.errors(&rings[m][i * per..(i + 1) * per], 0);
                let want = detrended[0].min(detrended[RING_ANGLES / 2]) + 3.0 * (e.k1 - estimate.k1).abs().max((e.k2 - estimate.k2).abs());
                assert!(lone[m][2 * i] == want || (lone[m][2 * i].is_infinite() && want.is_infinite()), "{} {want}", lone[m][2 * i]);
            }
        }
        let ranks = rank_true_site_rings(&models, &rings, &radii, &estimate, &truth, 3.0, &ring_scores(&[10.0]));
        for rank in ranks {
            assert!(rank.unwrap() < 2 * models[0].table.entries.len(), "{rank:?}");
        }
    }

    #[test]
    fn a_plane_leaves_nothing_after_detrending_and_ring_harmonics_read_back_their_terms() {
        let radii = [5.0, 10.0];
        let samples: Vec<RingSample> = (0..12)
            .map(|k| {
                let theta = k as f64 * std::f64::consts::TAU / 6.0 + 0.1;
                let r = radii[k / 6];
                RingSample { theta, radius: k / 6, z: 0.3 + 0.02 * r * theta.cos() - 0.01 * r * theta.sin() }
            })
            .collect();
        let q = detrend_basis(&samples, &radii).unwrap();
        assert!((q.transpose() * &q - nalgebra::DMatrix::<f64>::identity(3, 3)).norm() < 1e-12, "orthonormal");
        let z = nalgebra::DVector::from_iterator(12, samples.iter().map(|s| s.z));
        assert!(residual_squared(&q, &z) < 1e-24);
        let bowl = nalgebra::DVector::from_iterator(12, samples.iter().map(|s| radii[s.radius] * radii[s.radius]));
        // 25 and 100 at six samples each: no plane holds them; the best one leaves ±37.5 at all 12.
        assert!((residual_squared(&q, &bowl) - 12.0 * 37.5 * 37.5).abs() < 1e-8, "{}", residual_squared(&q, &bowl));
        // Too few samples, or all on one line through the contact: no projection.
        assert!(detrend_basis(&samples[..3], &radii).is_none());
        let line: Vec<RingSample> =
            (0..6).map(|k| RingSample { theta: 0.4 + std::f64::consts::PI * (k % 2) as f64, radius: 0, z: 0.0 }).collect();
        assert!(detrend_basis(&line, &radii).is_none());
        let terms: Vec<(f64, f64)> = (0..7)
            .map(|k| {
                let t = k as f64 * std::f64::consts::TAU / 7.0;
                (t, 0.5 + 0.2 * (t - 0.3).cos() + 0.1 * (2.0 * t - 1.0).cos())
            })
            .collect();
        let h = ring_harmonics(&terms).unwrap();
        for (got, want) in h.iter().zip([0.5, 0.2, 0.1]) {
            assert!((got - want).abs() < 1e-12, "{h:?}");
        }
        assert!(ring_harmonics(&terms[..4]).is_none());
    }
}
