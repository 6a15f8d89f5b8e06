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

/// How far from 1 the length of a table entry's normal or principal direction may be
/// ([`LookupTable::check`]): a build normalizes them, so only rounding is left.
const UNIT_TOLERANCE: f64 = 1e-6;

/// A model's lookup table.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct LookupTable {
    /// The samples.
    pub entries: Vec<TableEntry>,
    /// The entries ordered by `k1` (built on the first lookup; never stored): a lookup reads
    /// only the entries whose `k1` is inside its box.
    #[serde(skip)]
    by_k1: std::sync::OnceLock<K1Order>,
    /// [`LookupTable::median_chord_error`] for the edge length (its bits) it was first asked
    /// with (computed on the first ask; never stored).
    #[serde(skip)]
    chord: std::sync::OnceLock<(u64, Option<f64>)>,
    /// The entries' height rings on the mesh at [`super::rings::RING_RADII_MM`] (built on the
    /// first ask, [`LookupTable::rings`]; never stored).
    #[serde(skip)]
    rings: std::sync::OnceLock<Vec<i16>>,
}

impl PartialEq for LookupTable {
    fn eq(&self, other: &Self) -> bool {
        self.entries == other.entries
    }
}

/// The entries of a table by increasing `k1`, and those whose `k1` is not finite (read by
/// every lookup, as the scan over all entries would).
#[derive(Clone, Debug, Default)]
struct K1Order {
    /// The entries with a finite `k1`, sorted by `(k1, entry)`: four bytes an entry, the `k1`
    /// read from the entry itself.
    sorted: Vec<u32>,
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
        LookupTable { entries, by_k1: std::sync::OnceLock::new(), chord: std::sync::OnceLock::new(), rings: std::sync::OnceLock::new() }
    }

    /// Whether every entry is one a table build writes ([`crate::recognition::model::mesh_table`],
    /// [`crate::recognition::model::closed_form_table`]), else the first that is not and why:
    /// every number finite, the normal and the principal direction of unit length; with the
    /// mesh's `vertices`, each site one of them and its point that vertex's own, bit for bit.
    /// A cached table is checked so when it is read: a file that passes its checksum but not
    /// this (crafted, or written by a faulty build) is rebuilt, not trusted.
    pub fn check(&self, vertices: Option<&crate::geometry::positions::Positions>) -> Result<(), String> {
        let unit = |v: &Vector3<f64>| (v.norm() - 1.0).abs() <= UNIT_TOLERANCE;
        for (i, e) in self.entries.iter().enumerate() {
            let problem = if !e.point.coords.iter().chain(e.normal.iter()).chain(e.dir1.iter()).chain([&e.k1, &e.k2]).all(|x| x.is_finite())
            {
                Some("a number that is not finite".to_string())
            } else if !unit(&e.normal) {
                Some(format!("a normal of length {}, not 1", e.normal.norm()))
            } else if !unit(&e.dir1) {
                Some(format!("a principal direction of length {}, not 1", e.dir1.norm()))
            } else {
                match (e.site, vertices) {
                    (Site::Vertex(v), Some(vs)) => match vs.get(v as usize) {
                        None => Some(format!("vertex {v}, but the mesh has {} vertices", vs.len())),
                        Some(p) if p.coords.iter().zip(e.point.coords.iter()).any(|(a, b)| a.to_bits() != b.to_bits()) => {
                            Some(format!("the point of vertex {v} is not that vertex's"))
                        }
                        Some(_) => None,
                    },
                    (Site::Uv { .. }, Some(_)) => Some("a (u, v) site in a mesh's table".to_string()),
                    (Site::Uv { u, v }, None) if !(u.is_finite() && v.is_finite()) => Some("a (u, v) site that is not finite".to_string()),
                    _ => None,
                }
            };
            if let Some(p) = problem {
                return Err(format!("table entry {i}: {p}"));
            }
        }
        Ok(())
    }

    /// The median over the entries of the chord error `max(|k1|, |k2|) ℓ² / 8` of an edge of
    /// length `edge` (mm; the finite ones only, `None` without any): a mesh model's precision
    /// ([`crate::recognition::confidence::model_precision_mm`]), which every recognition asks
    /// for every model. Computed once, for the first `edge` asked (a model's mesh has one), and
    /// again for any other.
    pub fn median_chord_error(&self, edge: f64) -> Option<f64> {
        let compute = || {
            let mut sag: Vec<f64> =
                self.entries.iter().map(|e| e.k1.abs().max(e.k2.abs()) * edge * edge / 8.0).filter(|s| s.is_finite()).collect();
            if sag.is_empty() {
                return None;
            }
            let mid = sag.len() / 2;
            let (_, median, _) = sag.select_nth_unstable_by(mid, f64::total_cmp);
            Some(*median)
        };
        let &(bits, median) = self.chord.get_or_init(|| (edge.to_bits(), compute()));
        if bits == edge.to_bits() { median } else { compute() }
    }

    /// The entries' height rings on `mesh`, the mesh this table was built for, at
    /// [`super::rings::RING_RADII_MM`] ([`super::rings::entry_rings`]: `2 × RING_ANGLES` heights
    /// per entry), built over the cores on the first ask.
    pub fn rings(&self, mesh: &crate::geometry::mesh::Mesh) -> &[i16] {
        self.rings.get_or_init(|| super::rings::entry_rings(mesh, &self.entries, &super::rings::RING_RADII_MM))
    }

    /// Bytes its height rings hold (0 until built).
    pub fn rings_memory(&self) -> usize {
        self.rings.get().map_or(0, |r| std::mem::size_of_val(r.as_slice()))
    }

    /// Bytes this table holds: its entries, and the order by `k1` once built.
    pub fn memory(&self) -> usize {
        std::mem::size_of_val(self.entries.as_slice())
            + self.by_k1.get().map_or(0, |o| std::mem::size_of_val(o.sorted.as_slice()) + std::mem::size_of_val(o.other.as_slice()))
    }

    fn k1_order(&self) -> &K1Order {
        self.by_k1.get_or_init(|| {
            let mut order = K1Order::default();
            let mut keyed = Vec::new();
            for (i, e) in self.entries.iter().enumerate() {
                if e.k1.is_finite() {
                    keyed.push((e.k1, i as u32));
                } else {
                    order.other.push(i as u32);
                }
            }
            // Sorted with the keys beside the entries (no indirection in the comparisons), then
            // kept without them.
            keyed.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
            order.sorted = keyed.into_iter().map(|(_, i)| i).collect();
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
        let tol = params.effective_tolerance(sigma);
        let mut hits = self.hits(k1, k2, tol, speed.ordered);
        let mut kept: Vec<Candidate> = Vec::new();
        let max = params.max_candidates;
        let mut thinning = (params.min_separation_mm > 0.0).then(|| Thinning::new(params.min_separation_mm, speed.grid_thinning));
        // In order of (distance, entry), as far as the thinning and the cap read.
        in_order(&mut hits, speed.partial_order.then_some(max), by_distance, |&Hit(d, entry)| {
            if thinning.as_mut().is_none_or(|t| t.offer(&self.entries[entry as usize].point)) {
                kept.push(self.candidate(Hit(d, entry), side));
            }
            max > 0 && kept.len() >= max
        });
        kept
    }

    /// The entries inside the box of half-width `tol` around `(k1, k2)`, with their distance
    /// `max(|Δk1|, |Δk2|)`, in no order; read from the order by `k1` when `ordered`.
    fn hits(&self, k1: f64, k2: f64, tol: f64, ordered: bool) -> Vec<Hit> {
        let hit = |i: u32| self.hit(i, k1, k2, tol);
        if ordered && k1.is_finite() && tol.is_finite() {
            let (start, end, _) = self.k1_box(k1, tol);
            let order = self.k1_order();
            order.sorted[start..end].iter().chain(&order.other).copied().filter_map(hit).collect()
        } else {
            (0..self.entries.len() as u32).filter_map(hit).collect()
        }
    }

    /// Entry `i` as a hit of the box of half-width `tol` around `(k1, k2)`, if it is inside.
    fn hit(&self, i: u32, k1: f64, k2: f64, tol: f64) -> Option<Hit> {
        let e = &self.entries[i as usize];
        let d = (e.k1 - k1).abs().max((e.k2 - k2).abs());
        (d <= tol).then_some(Hit(d, i))
    }

    /// The range of the order by `k1` that holds every entry with `|k1 - e.k1| <= tol`, a
    /// little wider (the test of [`LookupTable::hit`] then decides exactly as the scan of every
    /// entry would), and that slack; `k1` and `tol` finite.
    fn k1_box(&self, k1: f64, tol: f64) -> (usize, usize, f64) {
        let slack = 1e-9 * (k1.abs() + tol.abs() + 1.0);
        let sorted = &self.k1_order().sorted;
        let start = sorted.partition_point(|&i| self.k1_of(i) < k1 - tol - slack);
        let end = start + sorted[start..].partition_point(|&i| self.k1_of(i) <= k1 + tol + slack);
        (start, end, slack)
    }

    /// Entry `i`'s `k1`.
    #[inline]
    fn k1_of(&self, i: u32) -> f64 {
        self.entries[i as usize].k1
    }

    /// The candidate of a hit, placed by `side`.
    fn candidate(&self, Hit(d, entry): Hit, side: u8) -> Candidate {
        let e = &self.entries[entry as usize];
        Candidate { entry: entry as usize, site: e.site, point_model: e.point, k1: e.k1, k2: e.k2, curvature_distance: d, side }
    }

    /// For each query point, the index of the entry whose point is nearest (k-d tree); `None`
    /// when the table is empty. Used to colour a model's surface by its table's curvature.
    pub fn nearest_entries(&self, points: &(impl crate::geometry::positions::VertexPositions + ?Sized)) -> Option<Vec<usize>> {
        let coords: Vec<[f64; 3]> = self.entries.iter().map(|e| [e.point.x, e.point.y, e.point.z]).collect();
        if coords.is_empty() {
            return None;
        }
        let tree = kiddo::ImmutableKdTree::<f64, 3>::new_from_slice(&coords).ok()?;
        Some(
            (0..points.count())
                .map(|i| points.at(i))
                .map(|p| tree.query(&[p.x, p.y, p.z]).nearest_one::<kiddo::SquaredEuclidean<f64>>().execute().item as usize)
                .collect(),
        )
    }
}

/// One side of a lookup: the touch's curvature estimate, its uncertainty and how candidates
/// are chosen, for the candidates of that side ([`LookupTable::lookup_with`]'s arguments).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SideQuery {
    /// Larger principal curvature, mm⁻¹.
    pub k1: f64,
    /// Smaller principal curvature, mm⁻¹.
    pub k2: f64,
    /// The estimate's curvature uncertainty, mm⁻¹.
    pub sigma: f64,
    /// The box, the cap and the thinning.
    pub params: LookupParams,
    /// The candidates' side.
    pub side: u8,
}

/// What [`lookup_nearest_first`] gives one table.
#[derive(Clone, Debug, PartialEq)]
pub struct BudgetedLookup {
    /// Its candidates within the budget, ranked as its own lookups of every side merged by
    /// distance (then side, then entry).
    pub candidates: Vec<Candidate>,
    /// How many of its sides had more candidates than the budget let it keep: a lower bound on
    /// the candidates left out (the lookup ranks and thins no further than the budget's cut,
    /// and reads on only to find whether a side would have kept another).
    pub sides_cut: usize,
}

/// The `budget` candidates nearest the touch's curvature over several tables (the method's
/// geometric hashing across a database): the same candidates, bit for bit, as looking up every
/// side of every table on its own ([`LookupTable::lookup_with`]), ranking them all by (distance,
/// table, side, entry) and keeping the first `budget`, but read nearest first: each side of
/// each table reads its order by `k1` outwards from the estimate in doubling bands of
/// curvature, every hit nearer than the band's edge is ranked across the tables and thinned in
/// that order, and the reading stops once the budget is filled. Then, for each side, whether
/// the budget cut it: whether any hit it did not reach would have been kept (the first such,
/// in order, would have been). `None` when a query's curvature or box is not finite (the
/// bands need both); `queries[t]` are table `t`'s sides, in side order. A `budget` of 0 means
/// none (every candidate, nothing cut). The tables are always read by their order by `k1`
/// (`speed.ordered` is not consulted).
pub fn lookup_nearest_first(
    tables: &[&LookupTable],
    queries: &[Vec<SideQuery>],
    budget: usize,
    speed: LookupSpeed,
) -> Option<Vec<BudgetedLookup>> {
    // Each table's order by k1, built over the cores where this is its first lookup.
    {
        use rayon::prelude::*;
        tables.par_iter().for_each(|t| {
            t.k1_order();
        });
    }
    let mut cursors: Vec<Cursor> = Vec::new();
    for (t, (table, sides)) in tables.iter().zip(queries).enumerate() {
        for q in sides {
            cursors.push(Cursor::new(t, table, *q, speed)?);
        }
    }
    // No budget: every candidate of every side (the reference's `0`).
    let budget = if budget == 0 { usize::MAX } else { budget };
    let mut out: Vec<BudgetedLookup> = tables.iter().map(|_| BudgetedLookup { candidates: Vec::new(), sides_cut: 0 }).collect();
    let widest = cursors.iter().map(|c| c.tol).fold(0.0, f64::max);
    // The first band's edge; a tolerance so small that a 64th of it is 0 gets one band.
    let mut edge = widest / 64.0;
    if edge <= 0.0 {
        edge = widest;
    }
    let mut kept = 0usize;
    // (hit, cursor): cursors are in (table, side) order, so this is the order of a ranking of
    // every table's lookups.
    let order = |a: &(Hit, u32), b: &(Hit, u32)| a.0.0.total_cmp(&b.0.0).then(a.1.cmp(&b.1)).then(a.0.1.cmp(&b.0.1));
    loop {
        let last = edge >= widest;
        let mut band: Vec<(Hit, u32)> = Vec::new();
        for (i, c) in cursors.iter_mut().enumerate() {
            c.read_within(if last { f64::INFINITY } else { edge });
            // Every hit nearer than the edge has been read: its k1 is nearer than the edge too.
            c.pending.retain(|h| {
                let now = last || h.0 < edge;
                if now {
                    band.push((*h, i as u32));
                }
                !now
            });
        }
        let stop = in_order(&mut band, speed.partial_order.then_some(budget - kept), order, |&(Hit(d, entry), i)| {
            let c = &mut cursors[i as usize];
            if c.full() {
                return false;
            }
            if c.thinning.as_mut().is_none_or(|t| t.offer(&c.table.entries[entry as usize].point)) {
                c.kept += 1;
                kept += 1;
                out[c.t].candidates.push(c.table.candidate(Hit(d, entry), c.q.side));
            }
            kept >= budget
        });
        if let Some(at) = stop {
            // The budget is filled: put back what was not reached, and ask each side whether
            // it would have kept more.
            for &(h, i) in &band[at + 1..] {
                cursors[i as usize].pending.push(h);
            }
            for c in &cursors {
                if c.cut() {
                    out[c.t].sides_cut += 1;
                }
            }
            return Some(out);
        }
        if last {
            // Every hit read: nothing was cut.
            return Some(out);
        }
        edge *= 2.0;
    }
}

/// One side of one table in [`lookup_nearest_first`]: the part of its order by `k1` read so
/// far, the hits read and not yet ranked, and its thinning.
struct Cursor<'a> {
    /// The table's place in the lookup's tables.
    t: usize,
    table: &'a LookupTable,
    order: &'a K1Order,
    q: SideQuery,
    /// The box's half-width, and the slack of the range by `k1` ([`LookupTable::k1_box`]).
    tol: f64,
    slack: f64,
    /// The box's range of `order.sorted`, and the part of it read.
    box_range: (usize, usize),
    read: (usize, usize),
    /// Hits read, not yet ranked.
    pending: Vec<Hit>,
    thinning: Option<Thinning>,
    /// Candidates kept.
    kept: usize,
}

impl<'a> Cursor<'a> {
    fn new(t: usize, table: &'a LookupTable, q: SideQuery, speed: LookupSpeed) -> Option<Cursor<'a>> {
        let tol = q.params.effective_tolerance(q.sigma);
        if !(q.k1.is_finite() && q.k2.is_finite() && tol.is_finite()) {
            return None;
        }
        let (first, end, slack) = table.k1_box(q.k1, tol);
        let order = table.k1_order();
        let middle = first + order.sorted[first..end].partition_point(|&i| table.k1_of(i) < q.k1);
        let mut c = Cursor {
            t,
            table,
            order,
            q,
            tol,
            slack,
            box_range: (first, end),
            read: (middle, middle),
            pending: Vec::new(),
            thinning: (q.params.min_separation_mm > 0.0).then(|| Thinning::new(q.params.min_separation_mm, speed.grid_thinning)),
            kept: 0,
        };
        // The entries whose k1 is not finite are read by every lookup.
        c.pending = order.other.iter().filter_map(|&i| c.hit(i)).collect();
        Some(c)
    }

    /// Entry `i` as a hit, if it is inside the box.
    fn hit(&self, i: u32) -> Option<Hit> {
        self.table.hit(i, self.q.k1, self.q.k2, self.tol)
    }

    /// Reads the entries whose `k1` is within `r` of the estimate's (at most the box) into
    /// `pending`.
    fn read_within(&mut self, r: f64) {
        let r = r.min(self.tol);
        let sorted = &self.order.sorted;
        let (first, end) = self.box_range;
        let (lo, hi) = self.read;
        let k1_of = |i: u32| self.table.k1_of(i);
        let new_lo = first + sorted[first..lo].partition_point(|&i| k1_of(i) < self.q.k1 - r - self.slack);
        let new_hi = hi + sorted[hi..end].partition_point(|&i| k1_of(i) <= self.q.k1 + r + self.slack);
        let hits: Vec<Hit> = sorted[new_lo..lo].iter().chain(&sorted[hi..new_hi]).filter_map(|&i| self.hit(i)).collect();
        self.pending.extend(hits);
        self.read = (new_lo, new_hi);
    }

    /// Whether this side has kept as many as its cap.
    fn full(&self) -> bool {
        self.q.params.max_candidates > 0 && self.kept >= self.q.params.max_candidates
    }

    /// Whether this side would have kept another candidate had the budget allowed: some hit
    /// not ranked yet is clear of every kept one.
    fn cut(&self) -> bool {
        if self.full() {
            return false;
        }
        let kept = |i: u32| self.thinning.as_ref().is_none_or(|t| t.check(&self.table.entries[i as usize].point).0);
        let (first, end) = self.box_range;
        let (lo, hi) = self.read;
        self.pending.iter().any(|h| kept(h.1))
            || self.order.sorted[first..lo].iter().chain(&self.order.sorted[hi..end]).any(|&i| self.hit(i).is_some() && kept(i))
    }
}

/// The lookup's speed-ups, each of which leaves the candidates as they are.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LookupSpeed {
    /// Read only the entries whose `k1` is inside the box (in an order by `k1` built on the
    /// first lookup), not every entry.
    pub ordered: bool,
    /// Thin with a hash grid of the kept candidates ([`Thinning`]), not against every kept one.
    pub grid_thinning: bool,
    /// Sort the hits in growing prefixes, as far as the thinning and the cap read them, not all
    /// of them ([`in_order`]).
    pub partial_order: bool,
}

impl LookupSpeed {
    /// All on.
    pub const ALL: LookupSpeed = LookupSpeed { ordered: true, grid_thinning: true, partial_order: true };
}

/// An entry inside a lookup's box: its distance to the touch's curvature and its index.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Hit(f64, u32);

/// The lookup's order: by distance, then by entry (so no two hits are equal).
fn by_distance(a: &Hit, b: &Hit) -> std::cmp::Ordering {
    a.0.total_cmp(&b.0).then(a.1.cmp(&b.1))
}

/// Calls `f` on the items in the order `cmp` (a total order: no two items equal) until it
/// returns `true`, and returns where it stopped: the items after that position were not seen.
/// With `prefix = Some(n)`, `n > 0`, the items are sorted in growing prefixes (the first `4n`,
/// then twice as many of the rest, …), so a lookup whose cap is reached early sorts a fraction
/// of its box; otherwise all at once. Either way `f` sees the same items in the same order.
fn in_order<T>(
    items: &mut [T],
    prefix: Option<usize>,
    cmp: impl Fn(&T, &T) -> std::cmp::Ordering + Copy,
    mut f: impl FnMut(&T) -> bool,
) -> Option<usize> {
    let mut chunk = match prefix {
        Some(n) if n > 0 => n.saturating_mul(4),
        _ => items.len(),
    };
    let mut start = 0;
    while start < items.len() {
        let rest = &mut items[start..];
        let n = chunk.clamp(1, rest.len());
        if n < rest.len() {
            rest.select_nth_unstable_by(n - 1, cmp);
        }
        let head = &mut rest[..n];
        head.sort_unstable_by(cmp);
        if let Some(i) = head.iter().position(&mut f) {
            return Some(start + i);
        }
        start += n;
        chunk = chunk.saturating_mul(2);
    }
    None
}

/// Greedy thinning, one candidate at a time in the lookup's order: a point is kept when it is
/// at least `separation` (mm) from every point kept before it. With `grid`, the kept points sit
/// in a hash grid of cells a little wider than `separation`, so each test reads the 27 cells
/// around its point (points in any other cell are farther than `separation`): the same choice
/// as comparing with every kept point, which is done for a point that is not finite or too far
/// out for the cell numbers (and for every point without `grid`).
struct Thinning {
    separation: f64,
    /// `1 / cell width`, when the grid is used.
    inv: Option<f64>,
    /// Per occupied cell, the last point kept in it; `next` chains the others.
    grid: std::collections::HashMap<[i64; 3], u32, std::hash::BuildHasherDefault<CellHasher>>,
    /// Per kept point, the one kept before it in its cell ([`NONE`] for the first).
    next: Vec<u32>,
    /// Every point kept.
    kept: Vec<Point3<f64>>,
    /// The kept points that are not in the grid.
    outside: Vec<u32>,
}

/// The end of a cell's chain of kept points.
const NONE: u32 = u32::MAX;

impl Thinning {
    fn new(separation: f64, grid: bool) -> Thinning {
        // Cells a little wider than `separation`: two points closer than it are then in
        // neighbouring cells whatever the rounding of `1 / separation` and of the products below.
        let inv = (1.0 / separation) * (1.0 - 1e-9);
        Thinning {
            separation,
            inv: (grid && inv.is_finite()).then_some(inv),
            grid: Default::default(),
            next: Vec::new(),
            kept: Vec::new(),
            outside: Vec::new(),
        }
    }

    /// Whether `p` is kept (and then remembered).
    fn offer(&mut self, p: &Point3<f64>) -> bool {
        let (clear, cell) = self.check(p);
        if clear {
            let k = self.kept.len() as u32;
            match cell {
                Some(c) => {
                    let before = self.grid.insert(c, k).unwrap_or(NONE);
                    self.next.push(before);
                }
                None => {
                    self.outside.push(k);
                    self.next.push(NONE);
                }
            }
            self.kept.push(*p);
        }
        clear
    }

    /// Whether `p` would be kept now, and its cell (none where it is tested pairwise).
    fn check(&self, p: &Point3<f64>) -> (bool, Option<[i64; 3]>) {
        let far_from = |k: u32| (self.kept[k as usize] - p).norm() >= self.separation;
        // Cell numbers far inside i64 (and no NaN or infinity), or the pairwise test.
        let cell = self
            .inv
            .filter(|inv| p.iter().all(|x| (x * inv).abs() < 1e15))
            .map(|inv| [(p.x * inv).floor() as i64, (p.y * inv).floor() as i64, (p.z * inv).floor() as i64]);
        let clear = match cell {
            Some([x, y, z]) => {
                let cell_clear = |c: [i64; 3]| {
                    let mut k = self.grid.get(&c).copied().unwrap_or(NONE);
                    while k != NONE {
                        if !far_from(k) {
                            return false;
                        }
                        k = self.next[k as usize];
                    }
                    true
                };
                self.outside.iter().all(|&k| far_from(k))
                    && (-1..=1).all(|dx| (-1..=1).all(|dy| (-1..=1).all(|dz| cell_clear([x + dx, y + dy, z + dz]))))
            }
            None => (0..self.kept.len() as u32).all(far_from),
        };
        (clear, cell)
    }
}

/// A fast hash of a cell's three numbers (the thinning's cells are not chosen by an adversary
/// who could make them collide; at worst a lookup slows down).
#[derive(Default)]
struct CellHasher(u64);

impl std::hash::Hasher for CellHasher {
    fn finish(&self) -> u64 {
        self.0
    }

    fn write(&mut self, bytes: &[u8]) {
        // A slice of integers comes as one run of bytes: eight at a time.
        let mut words = bytes.chunks_exact(8);
        for w in &mut words {
            self.write_u64(u64::from_le_bytes(w.try_into().unwrap_or_default()));
        }
        for b in words.remainder() {
            self.write_u64(u64::from(*b));
        }
    }

    fn write_i64(&mut self, x: i64) {
        self.write_u64(x as u64);
    }

    fn write_u64(&mut self, x: u64) {
        self.0 = (self.0.rotate_left(5) ^ x).wrapping_mul(0x51_7c_c1_b7_27_22_0a_95);
    }

    fn write_usize(&mut self, x: usize) {
        self.write_u64(x as u64);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// The lookup from its definition: every entry inside the box, all sorted by (distance,
    /// entry), each kept when at least the separation from every one kept before it, at most
    /// `max_candidates`.
    fn lookup_by_definition(table: &LookupTable, k1: f64, k2: f64, sigma: f64, params: &LookupParams) -> Vec<(usize, u64)> {
        let tol = params.effective_tolerance(sigma);
        let mut hits: Vec<(f64, usize)> = table
            .entries
            .iter()
            .enumerate()
            .map(|(i, e)| ((e.k1 - k1).abs().max((e.k2 - k2).abs()), i))
            .filter(|&(d, _)| d <= tol)
            .collect();
        hits.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        let mut kept: Vec<(f64, usize)> = Vec::new();
        for (d, i) in hits {
            let p = table.entries[i].point;
            if kept.iter().all(|&(_, k)| (table.entries[k].point - p).norm() >= params.min_separation_mm) {
                kept.push((d, i));
            }
        }
        if params.max_candidates > 0 {
            kept.truncate(params.max_candidates);
        }
        kept.into_iter().map(|(d, i)| (i, d.to_bits())).collect()
    }

    /// A table checks against the vertices it was sampled at; each way an entry can differ
    /// from what a build writes is refused with the entry's index and the problem.
    #[test]
    fn a_table_checks_against_its_mesh_and_each_kind_of_bad_entry_is_named() {
        let points: Vec<Point3<f64>> = (0..6).map(|i| Point3::new(i as f64, 0.5, -1.0)).collect();
        let vertices = crate::geometry::positions::Positions::round(&points);
        let good: Vec<TableEntry> = (0..6u32)
            .map(|i| TableEntry {
                site: Site::Vertex(i),
                point: points[i as usize],
                normal: Vector3::new(0.6, 0.0, 0.8),
                k1: 0.2,
                k2: -0.1,
                dir1: Vector3::new(0.8, 0.0, -0.6),
            })
            .collect();
        assert_eq!(LookupTable::new(good.clone()).check(Some(&vertices)), Ok(()));
        assert_eq!(LookupTable::new(good.clone()).check(None), Ok(()));
        let bad = |f: &dyn Fn(&mut TableEntry), vs: Option<&crate::geometry::positions::Positions>| {
            let mut entries = good.clone();
            f(&mut entries[4]);
            LookupTable::new(entries).check(vs).unwrap_err()
        };
        let mesh = Some(&vertices);
        assert_eq!(bad(&|e| e.k1 = f64::NAN, None), "table entry 4: a number that is not finite");
        assert_eq!(bad(&|e| e.k2 = f64::NEG_INFINITY, mesh), "table entry 4: a number that is not finite");
        assert_eq!(bad(&|e| e.point.x = f64::INFINITY, None), "table entry 4: a number that is not finite");
        assert_eq!(bad(&|e| e.dir1.y = f64::NAN, mesh), "table entry 4: a number that is not finite");
        assert_eq!(bad(&|e| e.normal *= 2.0, None), "table entry 4: a normal of length 2, not 1");
        assert_eq!(bad(&|e| e.dir1 = Vector3::zeros(), None), "table entry 4: a principal direction of length 0, not 1");
        assert_eq!(bad(&|e| e.site = Site::Vertex(6), mesh), "table entry 4: vertex 6, but the mesh has 6 vertices");
        assert_eq!(
            bad(&|e| e.site = Site::Vertex(u32::MAX), mesh),
            format!("table entry 4: vertex {}, but the mesh has 6 vertices", u32::MAX)
        );
        // The point must be the vertex's own, to the bit: the next float up is refused.
        assert_eq!(
            bad(&|e| e.point.y = f64::from_bits(0.5f64.to_bits() + 1), mesh),
            "table entry 4: the point of vertex 4 is not that vertex's"
        );
        assert_eq!(bad(&|e| e.site = Site::Vertex(3), mesh), "table entry 4: the point of vertex 3 is not that vertex's");
        assert_eq!(bad(&|e| e.site = Site::Uv { u: 0.1, v: 0.2 }, mesh), "table entry 4: a (u, v) site in a mesh's table");
        assert_eq!(bad(&|e| e.site = Site::Uv { u: 0.1, v: f64::NAN }, None), "table entry 4: a (u, v) site that is not finite");
        // Without the mesh a vertex site is not checked, and a finite (u, v) site is fine.
        assert_eq!(LookupTable::new(vec![TableEntry { site: Site::Vertex(99), ..good[0] }]).check(None), Ok(()));
        assert_eq!(LookupTable::new(vec![TableEntry { site: Site::Uv { u: 1.0, v: 2.0 }, ..good[0] }]).check(None), Ok(()));
    }

    /// The median chord error, kept after its first computation, is the median of its
    /// definition (the middle of the sorted finite values: non-finite curvatures left out); asked
    /// with another edge length it is that edge's; a table of no finite curvature has none.
    #[test]
    fn the_median_chord_error_is_kept_and_is_that_of_its_definition() {
        let entry = |i: u32, k1: f64, k2: f64| TableEntry {
            site: Site::Vertex(i),
            point: Point3::origin(),
            normal: Vector3::z(),
            k1,
            k2,
            dir1: Vector3::x(),
        };
        // max(|k1|, |k2|): 0.5, 0.2, 0.3, 0.1, 0.4, then ∞ and NaN, which do not count (a NaN
        // beside a number is the number's: `f64::max`).
        let table = LookupTable::new(vec![
            entry(0, 0.5, 0.1),
            entry(1, 0.1, -0.2),
            entry(2, 0.3, 0.0),
            entry(3, -0.05, -0.1),
            entry(4, 0.4, 0.4),
            entry(5, f64::INFINITY, 0.0),
            entry(6, f64::NAN, f64::NAN),
        ]);
        let by_definition = |edge: f64| {
            let mut s: Vec<f64> = [0.5f64, 0.2, 0.3, 0.1, 0.4].iter().map(|k| k * edge * edge / 8.0).collect();
            s.sort_by(f64::total_cmp);
            s[s.len() / 2]
        };
        assert_eq!(table.median_chord_error(2.0), Some(by_definition(2.0)));
        assert_eq!(table.median_chord_error(2.0), Some(0.3 * 4.0 / 8.0));
        assert_eq!(table.median_chord_error(3.0), Some(by_definition(3.0)));
        assert_eq!(table.median_chord_error(2.0), Some(by_definition(2.0)));
        assert_eq!(LookupTable::new(vec![entry(0, f64::NAN, f64::NAN)]).median_chord_error(2.0), None);
        assert_eq!(LookupTable::new(Vec::new()).median_chord_error(2.0), None);
    }

    #[test]
    fn every_speed_up_of_the_lookup_returns_the_candidates_of_its_definition() {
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
        entries[18].k1 = f64::INFINITY;
        let table = LookupTable::new(entries);
        let mut compared = 0;
        let mut cut_early = 0;
        for q in 0..100 {
            let (k1, k2) = if q % 10 == 0 { (0.0, 0.0) } else { (rng.random_range(-0.2..0.3), rng.random_range(-0.3..0.2)) };
            let sigma = rng.random_range(0.0..0.02);
            for params in [
                LookupParams::default(),
                LookupParams { tolerance: 0.05, sigma_scale: 0.0, max_candidates: 250, min_separation_mm: 2.5 },
                LookupParams { tolerance: 0.08, sigma_scale: 0.0, max_candidates: 3, min_separation_mm: 0.5 },
                LookupParams { tolerance: f64::INFINITY, sigma_scale: 0.0, max_candidates: 0, min_separation_mm: 3.0 },
                LookupParams { tolerance: f64::INFINITY, sigma_scale: 0.0, max_candidates: 40, min_separation_mm: 0.0 },
            ] {
                let truth = lookup_by_definition(&table, k1, k2, sigma, &params);
                // (entry, distance bits): a candidate with a NaN curvature is not equal to itself.
                let key = |c: Vec<Candidate>| c.iter().map(|c| (c.entry, c.curvature_distance.to_bits())).collect::<Vec<_>>();
                for ordered in [true, false] {
                    for grid_thinning in [true, false] {
                        for partial_order in [true, false] {
                            let speed = LookupSpeed { ordered, grid_thinning, partial_order };
                            let got = table.lookup_with(k1, k2, sigma, &params, 1, speed);
                            assert!(got.iter().all(|c| c.side == 1));
                            assert!(key(got) == truth, "query {k1} {k2} {sigma} {params:?} {speed:?}");
                        }
                    }
                }
                compared += truth.len();
                cut_early += usize::from(params.max_candidates > 0 && truth.len() == params.max_candidates);
            }
        }
        assert!(compared > 5_000, "{compared} candidates compared");
        assert!(cut_early > 150, "{cut_early} lookups stopped at their cap");
        // The order by k1 holds four bytes an entry: 2,998 sorted, the NaN and the infinity
        // beside them.
        assert_eq!(table.memory(), 3000 * std::mem::size_of::<TableEntry>() + 4 * 3000);
    }

    /// Every side of every table looked up on its own, ranked by (distance, table, side,
    /// entry), the first `budget` kept: each table's candidates and how many it lost.
    fn budget_by_definition(tables: &[&LookupTable], queries: &[Vec<SideQuery>], budget: usize) -> Vec<(Vec<Candidate>, usize)> {
        let own: Vec<Vec<Candidate>> = tables
            .iter()
            .zip(queries)
            .map(|(t, sides)| {
                let mut c: Vec<Candidate> = sides.iter().flat_map(|q| t.lookup(q.k1, q.k2, q.sigma, &q.params, q.side)).collect();
                c.sort_by(|a, b| a.curvature_distance.total_cmp(&b.curvature_distance));
                c
            })
            .collect();
        let mut all: Vec<(f64, usize, usize)> =
            own.iter().enumerate().flat_map(|(t, c)| c.iter().enumerate().map(move |(r, c)| (c.curvature_distance, t, r))).collect();
        all.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)).then(a.2.cmp(&b.2)));
        let mut kept = vec![0; tables.len()];
        for &(_, t, _) in all.iter().take(budget) {
            kept[t] += 1;
        }
        own.into_iter()
            .zip(kept)
            .map(|(mut c, k)| {
                let lost = c.len() - k;
                c.truncate(k);
                (c, lost)
            })
            .collect()
    }

    #[test]
    fn the_lookup_nearest_first_across_tables_keeps_what_a_budget_over_their_own_lookups_keeps() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(31);
        let tables: Vec<LookupTable> = (0..5)
            .map(|t| {
                let mut entries: Vec<TableEntry> = (0..1500)
                    .map(|i| {
                        // Shared curvatures across tables (ties between them), flat patches.
                        let k1 = if i % 6 == 0 { 0.0 } else { (rng.random_range(-0.2..0.3) * 200.0f64).round() / 200.0 };
                        let k2 = if i % 7 == 0 { 0.0 } else { rng.random_range(-0.3..k1 + 1e-9) };
                        let point = Point3::new(rng.random_range(-20.0..20.0), rng.random_range(-20.0..20.0), 0.0);
                        TableEntry { site: Site::Vertex(i), point, normal: Vector3::z(), k1, k2, dir1: Vector3::x() }
                    })
                    .collect();
                entries[3 + t].k1 = f64::NAN;
                LookupTable::new(entries)
            })
            .collect();
        let refs: Vec<&LookupTable> = tables.iter().collect();
        let (mut compared, mut cut, mut whole) = (0, 0, 0);
        for q in 0..60 {
            let (k1, k2) = if q % 10 == 0 { (0.0, 0.0) } else { (rng.random_range(-0.2..0.3), rng.random_range(-0.3..0.2)) };
            let sigma = rng.random_range(0.0..0.02);
            let budget = [1, 7, 60, 250, 4000][q % 5];
            let params = LookupParams {
                tolerance: 0.03,
                sigma_scale: 3.0,
                max_candidates: [0, 40][q % 2],
                min_separation_mm: [0.0, 2.0][(q / 2) % 2],
            };
            // Each table its own box on its second side, as a pass may give.
            let queries: Vec<Vec<SideQuery>> = (0..tables.len())
                .map(|t| {
                    let flipped = LookupParams { tolerance: 0.02 + 0.005 * t as f64, ..params };
                    vec![SideQuery { k1, k2, sigma, params, side: 0 }, SideQuery { k1: -k2, k2: -k1, sigma, params: flipped, side: 1 }]
                })
                .collect();
            let truth = budget_by_definition(&refs, &queries, budget);
            for partial_order in [true, false] {
                let speed = LookupSpeed { partial_order, ..LookupSpeed::ALL };
                let got = lookup_nearest_first(&refs, &queries, budget, speed).expect("finite queries");
                // (entry, side, distance bits): a candidate with a NaN curvature is not equal to itself.
                let key = |c: &[Candidate]| c.iter().map(|c| (c.entry, c.side, c.curvature_distance.to_bits())).collect::<Vec<_>>();
                for (t, (g, (c, lost))) in got.iter().zip(&truth).enumerate() {
                    assert!(key(&g.candidates) == key(c), "query {q}, table {t}: {} against {} candidates", g.candidates.len(), c.len());
                    assert_eq!(g.sides_cut > 0, *lost > 0, "query {q}, table {t}: {} sides cut, {lost} lost", g.sides_cut);
                    assert!(g.sides_cut <= *lost);
                }
            }
            compared += truth.iter().map(|t| t.0.len()).sum::<usize>();
            cut += truth.iter().filter(|t| t.1 > 0).count();
            whole += truth.iter().filter(|t| t.1 == 0 && !t.0.is_empty()).count();
        }
        assert!(compared > 2_000 && cut > 50 && whole > 20, "{compared} candidates, {cut} tables cut, {whole} kept whole");
        // A box so narrow that a 64th of it is 0, a cap of one, no budget, and an entry whose k1
        // is infinite: the same as the definition.
        let mut odd = tables[0].entries.clone();
        odd[40].k1 = f64::INFINITY;
        odd[41] = TableEntry { k1: 0.0, k2: 0.0, ..odd[41] };
        odd[42] = TableEntry { k1: 0.0, k2: 0.0, point: odd[41].point + Vector3::new(5.0, 0.0, 0.0), ..odd[42] };
        let odd = LookupTable::new(odd);
        for (tolerance, max_candidates, budget) in [(5e-324, 0, 3), (0.0, 0, 1), (0.01, 1, 0), (0.03, 0, 0), (f64::MIN_POSITIVE, 2, 1)] {
            let params = LookupParams { tolerance, sigma_scale: 0.0, max_candidates, min_separation_mm: 1.0 };
            let queries = vec![vec![SideQuery { k1: 0.0, k2: 0.0, sigma: 0.0, params, side: 0 }]];
            let truth = budget_by_definition(&[&odd], &queries, if budget == 0 { usize::MAX } else { budget });
            let got = lookup_nearest_first(&[&odd], &queries, budget, LookupSpeed::ALL).expect("finite queries");
            let key = |c: &[Candidate]| c.iter().map(|c| (c.entry, c.curvature_distance.to_bits())).collect::<Vec<_>>();
            assert!(key(&got[0].candidates) == key(&truth[0].0), "tolerance {tolerance}, cap {max_candidates}, budget {budget}");
            assert_eq!(got[0].sides_cut > 0, truth[0].1 > 0, "tolerance {tolerance}, cap {max_candidates}, budget {budget}");
        }
        // A curvature or box that is not finite is left to the lookups per table.
        let bad = vec![vec![SideQuery { k1: f64::NAN, k2: 0.0, sigma: 0.0, params: LookupParams::default(), side: 0 }]];
        assert!(lookup_nearest_first(&refs[..1], &bad, 10, LookupSpeed::ALL).is_none());
    }

    /// The indices of the points kept by a [`Thinning`], at most `max` (`0`: all).
    fn thinned(points: &[Point3<f64>], separation: f64, max: usize, grid: bool) -> Vec<usize> {
        let mut t = Thinning::new(separation, grid);
        let mut kept = Vec::new();
        for (i, p) in points.iter().enumerate() {
            if t.offer(p) {
                kept.push(i);
                if max > 0 && kept.len() >= max {
                    break;
                }
            }
        }
        kept
    }

    #[test]
    fn the_grid_thinning_keeps_what_the_pairwise_thinning_keeps() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(12);
        for (n, spread, separation, max) in
            [(4000, 60.0, 3.0, 0), (4000, 60.0, 2.5, 250), (500, 5.0, 1.0, 0), (300, 1e6, 7.0, 0), (50, 10.0, 1e-30, 0)]
        {
            let mut points: Vec<Point3<f64>> = (0..n)
                .map(|i| {
                    // Some points repeated and some on cell boundaries.
                    if i % 9 == 0 {
                        Point3::new(separation * (i % 5) as f64, 0.0, -separation)
                    } else {
                        Point3::new(rng.random_range(-spread..spread), rng.random_range(-spread..spread), rng.random_range(-spread..spread))
                    }
                })
                .collect();
            // Points too far out for the grid's cell numbers, and one not finite, among the others.
            points[n / 2] = Point3::new(1e300, 0.0, 0.0);
            points[n / 2 + 1] = Point3::new(1e300, separation / 2.0, 0.0);
            points[n / 3] = Point3::new(f64::NAN, 0.0, 0.0);
            let a = thinned(&points, separation, max, true);
            let b = thinned(&points, separation, max, false);
            assert!(a.len() > 1, "{n} points: {} kept", a.len());
            assert_eq!(a, b, "{n} points, separation {separation}, at most {max}");
        }
        // Two points a hair closer than the separation, on either side of a cell boundary (an
        // earlier grid of cells exactly `separation` wide put them two cells apart).
        let pair = [Point3::new(0.7999999999999999, 0.0, 0.0), Point3::new(0.8999999999999999, 0.0, 0.0)];
        assert!((pair[1] - pair[0]).norm() < 0.1);
        assert_eq!(thinned(&pair, 0.1, 0, true), vec![0]);
        assert_eq!(thinned(&pair, 0.1, 0, false), vec![0]);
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
        let got = table.nearest_entries(queries.as_slice()).unwrap();
        for (q, &i) in queries.iter().zip(&got) {
            let best = table.entries.iter().map(|e| (e.point - q).norm()).fold(f64::INFINITY, f64::min);
            assert_eq!((table.entries[i].point - q).norm(), best);
        }
        assert!(LookupTable::default().nearest_entries(queries.as_slice()).is_none());
    }
}
