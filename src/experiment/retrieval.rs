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

use std::fmt::Write as _;

use nalgebra::Point3;

use crate::geometry::mesh_curvature::{MeshCurvatureParams, Neighbourhood, curvature_at_point, paraboloid_curvatures};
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
        let mut ranks: Vec<usize> = rows.iter().filter_map(|r| r.ranks[w]).collect();
        ranks.sort_unstable();
        if ranks.is_empty() {
            let _ = writeln!(md, "| {lambda} | 0 | | | | | |");
            continue;
        }
        let n = ranks.len();
        let median = if n % 2 == 1 { ranks[n / 2] as f64 } else { 0.5 * (ranks[n / 2 - 1] + ranks[n / 2]) as f64 };
        let geo = (ranks.iter().map(|&k| ((k + 1) as f64).ln()).sum::<f64>() / n as f64).exp();
        let within = |b: usize| ranks.iter().filter(|&&k| k <= b).count();
        let _ = writeln!(md, "| {lambda} | {n} | {median} | {geo:.0} | {} | {} | {} |", within(500), within(2000), within(5000));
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
}
