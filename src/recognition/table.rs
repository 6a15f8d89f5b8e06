//! The per-model lookup table of principal curvatures (method §4) and candidate selection.

use nalgebra::{Point3, Vector3};
use serde::{Deserialize, Serialize};

use crate::geometry::mesh_curvature::{MeshCurvatureParams, Neighbourhood, TableSamplingParams};
use crate::trace::{Candidate, Site};

/// How a model's lookup table is built.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TableParams {
    /// Mesh: which vertices get a table entry (method §6).
    pub sampling: TableSamplingParams,
    /// Mesh: the neighbourhoods of the paraboloid fits (method §6: 30…70 nearest vertices;
    /// ours: radii in mm matching the data curves' span, see EXPERIMENTS.md).
    pub curvature: MeshCurvatureParams,
    /// Mesh: put every vertex in the table instead of the sampled ones.
    pub all_vertices: bool,
    /// Mesh: when positive, sample table vertices at this minimum spacing (mm, greedy
    /// Poisson-disk in `sampling.seed` order) instead of the method's ring sampling (ours;
    /// `0` selects the method's `sampling`).
    pub spacing_mm: f64,
}

impl Default for TableParams {
    fn default() -> Self {
        TableParams {
            sampling: TableSamplingParams::default(),
            curvature: MeshCurvatureParams {
                neighbourhoods: vec![Neighbourhood::RadiusMm(6.0), Neighbourhood::RadiusMm(7.0), Neighbourhood::RadiusMm(8.0)],
                ..MeshCurvatureParams::default()
            },
            all_vertices: false,
            spacing_mm: 1.5,
        }
    }
}

impl TableParams {
    /// The method's table (method §6): ring-sampled vertices, fits over the 30…70 nearest
    /// vertices. The default instead samples vertices 1.5 mm apart and fits over 6, 7 and 8 mm
    /// radii, the scale at which the touch's own curvature estimate agrees best with the mesh
    /// (measured on the public bench, see EXPERIMENTS.md).
    pub fn method() -> TableParams {
        TableParams {
            sampling: TableSamplingParams::default(),
            curvature: MeshCurvatureParams::default(),
            all_vertices: false,
            spacing_mm: 0.0,
        }
    }
}

/// One sample of a model's curvature.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct TableEntry {
    /// Where the sample is.
    pub site: Site,
    /// Its point, model frame.
    pub point: Point3<f64>,
    /// Outward unit normal there.
    pub normal: Vector3<f64>,
    /// Larger principal curvature, mm⁻¹ (convex positive).
    pub k1: f64,
    /// Smaller principal curvature, mm⁻¹.
    pub k2: f64,
    /// Unit principal direction of `k1`, tangent there (seeds the rotation search, ours).
    pub dir1: Vector3<f64>,
}

/// A model's lookup table.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct LookupTable {
    /// The samples.
    pub entries: Vec<TableEntry>,
    /// The entries ordered by `k1` (built on the first lookup; never stored): a lookup reads
    /// only the entries whose `k1` is inside its box.
    #[serde(skip)]
    by_k1: std::sync::OnceLock<K1Order>,
}

impl PartialEq for LookupTable {
    fn eq(&self, other: &Self) -> bool {
        self.entries == other.entries
    }
}

/// The entries of a table by increasing `k1`, and those whose `k1` is not a number (read by
/// every lookup, as the scan over all entries would).
#[derive(Clone, Debug, Default)]
struct K1Order {
    /// `(k1, entry)`, sorted.
    sorted: Vec<(f64, u32)>,
    /// Entries with a non-finite `k1`.
    other: Vec<u32>,
}

/// How candidates are chosen from a table.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct LookupParams {
    /// Box half-width `τ` on each principal curvature, mm⁻¹ (method §4, mesh experiment: 0.01).
    pub tolerance: f64,
    /// Widen the box to `sigma_scale × σ` where the touch's own curvature uncertainty `σ` is
    /// larger than `τ` (ours; `0` keeps the method's fixed box).
    pub sigma_scale: f64,
    /// Keep at most this many candidates per side, closest curvature first (ours; `0` = all).
    pub max_candidates: usize,
    /// Candidates closer than this to a better-ranked one are dropped (ours, mm; `0` = keep all).
    pub min_separation_mm: f64,
}

impl Default for LookupParams {
    fn default() -> Self {
        LookupParams { tolerance: 0.01, sigma_scale: 3.0, max_candidates: 12, min_separation_mm: 0.0 }
    }
}

impl LookupParams {
    /// The tolerance actually used for an estimate with curvature uncertainty `sigma`.
    pub fn effective_tolerance(&self, sigma: f64) -> f64 {
        self.tolerance.max(self.sigma_scale * sigma)
    }
}

impl LookupTable {
    /// A table of these entries.
    pub fn new(entries: Vec<TableEntry>) -> LookupTable {
        LookupTable { entries, by_k1: std::sync::OnceLock::new() }
    }

    fn k1_order(&self) -> &K1Order {
        self.by_k1.get_or_init(|| {
            let mut order = K1Order::default();
            for (i, e) in self.entries.iter().enumerate() {
                if e.k1.is_finite() {
                    order.sorted.push((e.k1, i as u32));
                } else {
                    order.other.push(i as u32);
                }
            }
            order.sorted.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
            order
        })
    }

    /// Candidates for the estimate `(k1, k2)`: entries inside the box, ranked by
    /// `max(|Δk1|, |Δk2|)`, thinned and capped per `params`.
    pub fn lookup(&self, k1: f64, k2: f64, sigma: f64, params: &LookupParams, side: u8) -> Vec<Candidate> {
        self.lookup_with(k1, k2, sigma, params, side, true)
    }

    /// [`LookupTable::lookup`], reading only the entries whose `k1` is inside the box when
    /// `ordered` (the same candidates; `false` reads every entry, to measure the saving).
    pub fn lookup_with(&self, k1: f64, k2: f64, sigma: f64, params: &LookupParams, side: u8, ordered: bool) -> Vec<Candidate> {
        let tol = params.effective_tolerance(sigma);
        let hit = |entry: usize| {
            let e = &self.entries[entry];
            let d = (e.k1 - k1).abs().max((e.k2 - k2).abs());
            (d <= tol).then_some(Candidate { entry, site: e.site, point_model: e.point, k1: e.k1, k2: e.k2, curvature_distance: d, side })
        };
        let mut hits: Vec<Candidate> = if ordered && k1.is_finite() && tol.is_finite() {
            // Every entry with |k1 - e.k1| <= tol lies in this slightly wider range; the
            // test above then decides exactly as the scan of every entry would.
            let slack = 1e-9 * (k1.abs() + tol.abs() + 1.0);
            let order = self.k1_order();
            let start = order.sorted.partition_point(|&(x, _)| x < k1 - tol - slack);
            order.sorted[start..]
                .iter()
                .take_while(|&&(x, _)| x <= k1 + tol + slack)
                .map(|&(_, i)| i as usize)
                .chain(order.other.iter().map(|&i| i as usize))
                .filter_map(hit)
                .collect()
        } else {
            (0..self.entries.len()).filter_map(hit).collect()
        };
        hits.sort_by(|a, b| a.curvature_distance.total_cmp(&b.curvature_distance).then(a.entry.cmp(&b.entry)));
        if params.min_separation_mm > 0.0 {
            let mut kept: Vec<Candidate> = Vec::new();
            for c in hits {
                if kept.iter().all(|k| (k.point_model - c.point_model).norm() >= params.min_separation_mm) {
                    kept.push(c);
                    if params.max_candidates > 0 && kept.len() >= params.max_candidates {
                        break;
                    }
                }
            }
            hits = kept;
        }
        if params.max_candidates > 0 {
            hits.truncate(params.max_candidates);
        }
        hits
    }

    /// For each query point, the index of the entry whose point is nearest (k-d tree); `None`
    /// when the table is empty. Used to colour a model's surface by its table's curvature.
    pub fn nearest_entries(&self, points: &[Point3<f64>]) -> Option<Vec<usize>> {
        let coords: Vec<[f64; 3]> = self.entries.iter().map(|e| [e.point.x, e.point.y, e.point.z]).collect();
        if coords.is_empty() {
            return None;
        }
        let tree = kiddo::ImmutableKdTree::<f64, 3>::new_from_slice(&coords).ok()?;
        Some(
            points
                .iter()
                .map(|p| tree.query(&[p.x, p.y, p.z]).nearest_one::<kiddo::SquaredEuclidean<f64>>().execute().item as usize)
                .collect(),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    #[test]
    fn the_k1_ordered_lookup_returns_what_the_scan_of_every_entry_returns() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(8);
        let mut entries: Vec<TableEntry> = (0..3000)
            .map(|i| {
                // Many equal curvatures (flat and cylindrical patches) and a few wild ones.
                let k1 = if i % 5 == 0 { 0.0 } else { rng.random_range(-0.2..0.3) };
                let k2 = if i % 7 == 0 { 0.0 } else { rng.random_range(-0.3..k1 + 1e-9) };
                let point = Point3::new(rng.random_range(-30.0..30.0), rng.random_range(-30.0..30.0), 0.0);
                TableEntry { site: Site::Vertex(i), point, normal: Vector3::z(), k1, k2, dir1: Vector3::x() }
            })
            .collect();
        entries[17].k1 = f64::NAN;
        let table = LookupTable::new(entries);
        let mut compared = 0;
        for q in 0..300 {
            let (k1, k2) = if q % 10 == 0 { (0.0, 0.0) } else { (rng.random_range(-0.2..0.3), rng.random_range(-0.3..0.2)) };
            let sigma = rng.random_range(0.0..0.02);
            for params in [
                LookupParams::default(),
                LookupParams { tolerance: 0.05, sigma_scale: 0.0, max_candidates: 250, min_separation_mm: 2.5 },
                LookupParams { tolerance: f64::INFINITY, sigma_scale: 0.0, max_candidates: 0, min_separation_mm: 3.0 },
            ] {
                // (entry, distance bits): a candidate with a NaN curvature is not equal to itself.
                let key = |c: Vec<Candidate>| c.iter().map(|c| (c.entry, c.curvature_distance.to_bits(), c.side)).collect::<Vec<_>>();
                let fast = key(table.lookup(k1, k2, sigma, &params, 1));
                let all = key(table.lookup_with(k1, k2, sigma, &params, 1, false));
                assert!(fast == all, "query {k1} {k2} {sigma} {params:?}: {} against {} candidates", fast.len(), all.len());
                compared += fast.len();
            }
        }
        assert!(compared > 10_000, "{compared} candidates compared");
    }

    #[test]
    fn nearest_entries_agree_with_brute_force() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let entries: Vec<TableEntry> = (0..400)
            .map(|_| {
                let point = Point3::new(rng.random_range(-30.0..30.0), rng.random_range(-30.0..30.0), rng.random_range(-30.0..30.0));
                TableEntry { site: Site::Vertex(0), point, normal: Vector3::z(), k1: 0.0, k2: 0.0, dir1: Vector3::x() }
            })
            .collect();
        let table = LookupTable::new(entries);
        let queries: Vec<Point3<f64>> = (0..300)
            .map(|_| Point3::new(rng.random_range(-60.0..60.0), rng.random_range(-60.0..60.0), rng.random_range(-60.0..60.0)))
            .collect();
        let got = table.nearest_entries(&queries).unwrap();
        for (q, &i) in queries.iter().zip(&got) {
            let best = table.entries.iter().map(|e| (e.point - q).norm()).fold(f64::INFINITY, f64::min);
            assert_eq!((table.entries[i].point - q).norm(), best);
        }
        assert!(LookupTable::default().nearest_entries(&queries).is_none());
    }
}
