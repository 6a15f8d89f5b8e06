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

    /// Bytes this table holds: its entries, and the order by `k1` once built.
    pub fn memory(&self) -> usize {
        std::mem::size_of_val(self.entries.as_slice())
            + self.by_k1.get().map_or(0, |o| std::mem::size_of_val(o.sorted.as_slice()) + std::mem::size_of_val(o.other.as_slice()))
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
        self.lookup_with(k1, k2, sigma, params, side, LookupSpeed::ALL)
    }

    /// [`LookupTable::lookup`] with its speed-ups chosen (the same candidates either way; off,
    /// to measure the saving).
    pub fn lookup_with(&self, k1: f64, k2: f64, sigma: f64, params: &LookupParams, side: u8, speed: LookupSpeed) -> Vec<Candidate> {
        let ordered = speed.ordered;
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
            hits = if speed.grid_thinning {
                thin(hits, params.min_separation_mm, params.max_candidates)
            } else {
                thin_by_pairs(hits, params.min_separation_mm, params.max_candidates)
            };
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

/// The lookup's speed-ups, each of which leaves the candidates as they are.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LookupSpeed {
    /// Read only the entries whose `k1` is inside the box (in an order by `k1` built on the
    /// first lookup), not every entry.
    pub ordered: bool,
    /// Thin with a hash grid of the kept candidates ([`thin`]), not against every kept one.
    pub grid_thinning: bool,
}

impl LookupSpeed {
    /// Both on.
    pub const ALL: LookupSpeed = LookupSpeed { ordered: true, grid_thinning: true };
}

/// Greedy thinning in order: a candidate is kept when it is at least `separation` (mm) from
/// every candidate kept before it; at most `max` kept (`0` = no limit). The kept candidates sit
/// in a hash grid of cells a little wider than `separation`, so each test reads the 27 cells
/// around its point (points in any other cell are farther than `separation`): the same choice
/// as comparing with every kept candidate, which [`thin_by_pairs`] does where a point is not
/// finite or too far out for the cell numbers.
fn thin(hits: Vec<Candidate>, separation: f64, max: usize) -> Vec<Candidate> {
    // Cells a little wider than `separation`: two points closer than it are then in neighbouring
    // cells whatever the rounding of `1 / separation` and of the products below.
    let inv = (1.0 / separation) * (1.0 - 1e-9);
    // Cell numbers far inside i64 (and no NaN or infinity), or the pairwise test.
    let in_range = inv.is_finite() && hits.iter().all(|c| c.point_model.iter().all(|x| (x * inv).abs() < 1e15));
    if !in_range {
        return thin_by_pairs(hits, separation, max);
    }
    let cell = |p: &Point3<f64>| [(p.x * inv).floor() as i64, (p.y * inv).floor() as i64, (p.z * inv).floor() as i64];
    let mut grid: std::collections::HashMap<[i64; 3], Vec<u32>> = std::collections::HashMap::new();
    let mut kept: Vec<Candidate> = Vec::new();
    for c in hits {
        let [x, y, z] = cell(&c.point_model);
        let clear = (-1..=1).all(|dx| {
            (-1..=1).all(|dy| {
                (-1..=1).all(|dz| {
                    grid.get(&[x + dx, y + dy, z + dz])
                        .is_none_or(|ks| ks.iter().all(|&k| (kept[k as usize].point_model - c.point_model).norm() >= separation))
                })
            })
        });
        if clear {
            grid.entry([x, y, z]).or_default().push(kept.len() as u32);
            kept.push(c);
            if max > 0 && kept.len() >= max {
                break;
            }
        }
    }
    kept
}

/// [`thin`] by comparing each candidate with every one kept before it.
fn thin_by_pairs(hits: Vec<Candidate>, separation: f64, max: usize) -> Vec<Candidate> {
    let mut kept: Vec<Candidate> = Vec::new();
    for c in hits {
        if kept.iter().all(|k| (k.point_model - c.point_model).norm() >= separation) {
            kept.push(c);
            if max > 0 && kept.len() >= max {
                break;
            }
        }
    }
    kept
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
                let all = key(table.lookup_with(k1, k2, sigma, &params, 1, LookupSpeed { ordered: false, ..LookupSpeed::ALL }));
                assert!(fast == all, "query {k1} {k2} {sigma} {params:?}: {} against {} candidates", fast.len(), all.len());
                compared += fast.len();
            }
        }
        assert!(compared > 10_000, "{compared} candidates compared");
    }

    #[test]
    fn the_grid_thinning_keeps_what_the_pairwise_thinning_keeps() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(12);
        for (n, spread, separation, max) in
            [(4000, 60.0, 3.0, 0), (4000, 60.0, 2.5, 250), (500, 5.0, 1.0, 0), (300, 1e6, 7.0, 0), (50, 10.0, 1e-30, 0)]
        {
            let hits: Vec<Candidate> = (0..n)
                .map(|i| {
                    // Some points repeated and some on cell boundaries.
                    let p = if i % 9 == 0 {
                        Point3::new(separation * (i % 5) as f64, 0.0, -separation)
                    } else {
                        Point3::new(rng.random_range(-spread..spread), rng.random_range(-spread..spread), rng.random_range(-spread..spread))
                    };
                    Candidate { entry: i, site: Site::Vertex(i as u32), point_model: p, k1: 0.0, k2: 0.0, curvature_distance: 0.0, side: 0 }
                })
                .collect();
            let a: Vec<usize> = thin(hits.clone(), separation, max).iter().map(|c| c.entry).collect();
            let b: Vec<usize> = thin_by_pairs(hits, separation, max).iter().map(|c| c.entry).collect();
            assert!(a.len() > 1, "{n} points: {} kept", a.len());
            assert_eq!(a, b, "{n} points, separation {separation}, at most {max}");
        }
        // Two points a hair closer than the separation, on either side of a cell boundary (an
        // earlier grid of cells exactly `separation` wide put them two cells apart).
        let at = |x: f64, entry: usize| Candidate {
            entry,
            site: Site::Vertex(entry as u32),
            point_model: Point3::new(x, 0.0, 0.0),
            k1: 0.0,
            k2: 0.0,
            curvature_distance: 0.0,
            side: 0,
        };
        let pair = vec![at(0.7999999999999999, 0), at(0.8999999999999999, 1)];
        assert!((pair[1].point_model - pair[0].point_model).norm() < 0.1);
        assert_eq!(thin(pair.clone(), 0.1, 0).len(), 1);
        assert_eq!(thin_by_pairs(pair, 0.1, 0).len(), 1);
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
