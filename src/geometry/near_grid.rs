//! The nearest vertex of a point near a mesh in a few dozen nanoseconds (ours, issue 11): a
//! sparse grid of cubic cells in a band around the vertices, each cell holding every vertex that
//! can be the nearest one to some point of the cell. A query reads its cell and compares those
//! few vertices; it returns exactly what a k-d tree returns (the nearest vertex; between vertices
//! at exactly equal distance, the lower index), and `None` outside the band, where the caller
//! asks the k-d tree.
//!
//! A cell's candidates are found conservatively. With `c` the cell's centre, `r` its
//! half-diagonal and `d₁` the distance from `c` to its nearest vertex, the nearest vertex `u` of
//! any point `p` of the cell satisfies `|u − c| ≤ |u − p| + r ≤ |w₁ − p| + r ≤ d₁ + 2r`: every
//! candidate lies in that ball (a k-d tree range query). Of those, a vertex is kept only if, for
//! each of the centre's few nearest vertices `w`, some point of the cell is at least as close to
//! it as to `w` (the bisector half-space meets the box: a linear test at one corner), a necessary
//! condition for being nearest anywhere in the cell. The cells are stored in blocks of 4×4×4
//! behind a dense block index, so empty space costs four bytes per block.

use kiddo::{ImmutableKdTree, SquaredEuclidean};
use nalgebra::Point3;

/// Cells per block edge.
const B: usize = 4;
/// Cells per block.
const B3: usize = B * B * B;
/// Marks a block with no occupied cell.
const EMPTY: u32 = u32::MAX;
/// The nearest vertices of a cell's centre that every candidate is tested against.
const WITNESSES: usize = 16;

/// How a [`NearGrid`] is laid out.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NearGridParams {
    /// Cell edge, mm.
    pub cell_mm: f64,
    /// Cells farther than this from every vertex (mm) are left empty.
    pub band_mm: f64,
}

impl NearGridParams {
    /// The layout for a mesh with this mean edge length, mm: cells of about one and a half edges
    /// (a handful of candidates each), a band of four cells.
    pub fn for_edge_length(mean_edge_mm: f64) -> NearGridParams {
        let cell_mm = (1.5 * mean_edge_mm).max(1e-6);
        NearGridParams { cell_mm, band_mm: 4.0 * cell_mm }
    }
}

/// The sparse nearest-vertex grid of one mesh (see the module documentation). Stored in the
/// model's table cache ([`crate::recognition::cache`]), and checked against its mesh when read
/// back ([`NearGrid::check`]).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct NearGrid {
    origin: [f64; 3],
    inv_cell: f64,
    /// Cells per axis.
    dims: [usize; 3],
    /// Blocks per axis.
    block_dims: [usize; 3],
    /// Per block: its number among the occupied blocks, or [`EMPTY`].
    block_index: Vec<u32>,
    /// Per cell of the occupied blocks, block by block: where its candidates start in
    /// `candidates`; one more entry at the end. An empty range: the cell is outside the band.
    cell_start: Vec<u32>,
    /// The candidate vertices, cell after cell.
    candidates: Indices,
}

/// Vertex indices, two bytes each when the mesh has at most 65,536 vertices (the grid's bulk).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
enum Indices {
    Narrow(Vec<u16>),
    Wide(Vec<u32>),
}

impl Indices {
    fn len(&self) -> usize {
        match self {
            Indices::Narrow(v) => v.len(),
            Indices::Wide(v) => v.len(),
        }
    }

    fn max(&self) -> Option<u32> {
        match self {
            Indices::Narrow(v) => v.iter().max().map(|&x| u32::from(x)),
            Indices::Wide(v) => v.iter().max().copied(),
        }
    }
}

/// The block of cell `c` (by its place in the dense block index) and the cell's place within
/// the block.
#[inline]
fn block_and_cell(block_dims: &[usize; 3], c: [usize; 3]) -> (usize, usize) {
    ((c[2] / B * block_dims[1] + c[1] / B) * block_dims[0] + c[0] / B, ((c[2] % B) * B + c[1] % B) * B + c[0] % B)
}

/// The nearest of the vertices `ids` to `p` (lower index on a tie) and its squared distance.
#[inline]
fn nearest_of<I: Copy + Into<u32>>(ids: &[I], vertices: &[Point3<f64>], p: &Point3<f64>) -> Option<(u32, f64)> {
    let mut best: Option<(u32, f64)> = None;
    for &v in ids {
        let v: u32 = v.into();
        let d2 = (vertices[v as usize] - p).norm_squared();
        match best {
            Some((bv, bd)) if d2 > bd || (d2 == bd && v > bv) => {}
            _ => best = Some((v, d2)),
        }
    }
    best
}

impl NearGrid {
    /// Builds the grid over `vertices` (indexed by `tree`, built from the same points in order).
    pub fn build(vertices: &[Point3<f64>], tree: &ImmutableKdTree<f64, 3>, params: NearGridParams) -> NearGrid {
        let h = params.cell_mm.max(1e-9);
        let band = params.band_mm.max(0.0);
        let (mut lo, mut hi) = (Point3::from([f64::INFINITY; 3]), Point3::from([f64::NEG_INFINITY; 3]));
        for p in vertices {
            lo = lo.inf(p);
            hi = hi.sup(p);
        }
        if vertices.is_empty() || !lo.iter().chain(hi.iter()).all(|c| c.is_finite()) {
            return NearGrid::empty();
        }
        let margin = band + h;
        let origin = [lo.x - margin, lo.y - margin, lo.z - margin];
        let mut dims = [0usize; 3];
        for k in 0..3 {
            dims[k] = (((hi[k] - lo[k] + 2.0 * margin) / h).ceil() as usize).max(1);
        }
        let block_dims = [dims[0].div_ceil(B), dims[1].div_ceil(B), dims[2].div_ceil(B)];
        // A grid too fine for its mesh (a huge mesh of tiny triangles, or a few tiny ones far
        // apart) is not built: every query takes the exact projection. Its dense tables cost
        // 68 bytes a block, so the blocks are bounded by the vertices (a real scan needs under
        // one block per vertex) as well as in all.
        let max_blocks = (64 * vertices.len()).clamp(1 << 16, 1 << 24);
        let n_blocks = match block_dims.iter().try_fold(1usize, |a, &d| a.checked_mul(d)) {
            Some(n) if n <= max_blocks => n,
            _ => return NearGrid::empty(),
        };
        // The occupied cells: within `band` of some vertex (boxes of cells around each vertex).
        let reach = (band / h).ceil() as i64;
        let mut occupied = vec![false; n_blocks * B3];
        let slot = |c: [usize; 3]| -> usize {
            let (b, i) = block_and_cell(&block_dims, c);
            b * B3 + i
        };
        for p in vertices {
            let c: Vec<i64> = (0..3).map(|k| ((p[k] - origin[k]) / h).floor() as i64).collect();
            for z in (c[2] - reach).max(0)..=(c[2] + reach).min(dims[2] as i64 - 1) {
                for y in (c[1] - reach).max(0)..=(c[1] + reach).min(dims[1] as i64 - 1) {
                    for x in (c[0] - reach).max(0)..=(c[0] + reach).min(dims[0] as i64 - 1) {
                        occupied[slot([x as usize, y as usize, z as usize])] = true;
                    }
                }
            }
        }
        let mut block_index = vec![EMPTY; n_blocks];
        let mut blocks: Vec<usize> = Vec::new();
        for (b, cells) in occupied.chunks(B3).enumerate() {
            if cells.iter().any(|&o| o) {
                block_index[b] = blocks.len() as u32;
                blocks.push(b);
            }
        }
        use rayon::prelude::*;
        let r = 0.5 * h * 3f64.sqrt();
        let block_h = h * B as f64;
        let block_r = 0.5 * block_h * 3f64.sqrt();
        let per_block: Vec<Vec<Vec<u32>>> = blocks
            .par_iter()
            .map(|&b| {
                let (bx, by, bz) = (b % block_dims[0], (b / block_dims[0]) % block_dims[1], b / (block_dims[0] * block_dims[1]));
                let bmin = [origin[0] + (bx * B) as f64 * h, origin[1] + (by * B) as f64 * h, origin[2] + (bz * B) as f64 * h];
                // Every vertex that can be the nearest to some point of the block (the same
                // ball argument as for a cell), found once per block; each cell then filters it.
                let bc = [bmin[0] + 0.5 * block_h, bmin[1] + 0.5 * block_h, bmin[2] + 0.5 * block_h];
                let d1 = tree.query(&bc).nearest_one::<SquaredEuclidean<f64>>().execute().distance.max(0.0).sqrt();
                let reach = d1 + 2.0 * block_r + 1e-9 * (1.0 + d1 + block_r);
                let pool: Vec<(u32, Point3<f64>)> = tree
                    .query(&bc)
                    .within::<SquaredEuclidean<f64>>(reach * reach)
                    .execute()
                    .into_iter()
                    .map(|n| (n.item, vertices[n.item as usize]))
                    .collect();
                (0..B3)
                    .map(|i| {
                        if !occupied[b * B3 + i] {
                            return Vec::new();
                        }
                        let cell = [bx * B + i % B, by * B + (i / B) % B, bz * B + i / (B * B)];
                        let cmin: [f64; 3] = std::array::from_fn(|k| origin[k] + cell[k] as f64 * h);
                        let centre = Point3::new(cmin[0] + 0.5 * h, cmin[1] + 0.5 * h, cmin[2] + 0.5 * h);
                        cell_candidates(&pool, &centre, &cmin, h, r)
                    })
                    .collect()
            })
            .collect();
        let mut cell_start = Vec::with_capacity(blocks.len() * B3 + 1);
        let mut all = Vec::new();
        for cells in &per_block {
            for c in cells {
                cell_start.push(all.len() as u32);
                all.extend_from_slice(c);
            }
        }
        cell_start.push(all.len() as u32);
        // Cell ranges are four-byte offsets: a grid that would need more is not built.
        if u32::try_from(all.len()).is_err() {
            return NearGrid::empty();
        }
        let candidates =
            if vertices.len() <= 1 << 16 { Indices::Narrow(all.iter().map(|&v| v as u16).collect()) } else { Indices::Wide(all) };
        NearGrid { origin, inv_cell: 1.0 / h, dims, block_dims, block_index, cell_start, candidates }
    }

    /// A grid that answers nothing (every query goes to the k-d tree).
    pub fn empty() -> NearGrid {
        NearGrid {
            origin: [0.0; 3],
            inv_cell: 1.0,
            dims: [0; 3],
            block_dims: [0; 3],
            block_index: Vec::new(),
            cell_start: vec![0],
            candidates: Indices::Wide(Vec::new()),
        }
    }

    /// Where the candidates of the cell holding `p` lie in `candidates`; `None` outside the band.
    #[inline]
    fn cell_range(&self, p: &Point3<f64>) -> Option<std::ops::Range<usize>> {
        let mut c = [0usize; 3];
        for k in 0..3 {
            let x = (p[k] - self.origin[k]) * self.inv_cell;
            // Also rejects NaN.
            if !(x >= 0.0 && x < self.dims[k] as f64) {
                return None;
            }
            c[k] = x as usize;
        }
        let (b, in_block) = block_and_cell(&self.block_dims, c);
        let block = self.block_index[b];
        if block == EMPTY {
            return None;
        }
        let i = block as usize * B3 + in_block;
        Some(self.cell_start[i] as usize..self.cell_start[i + 1] as usize)
    }

    /// The candidates of the cell holding `p`; empty outside the band.
    pub fn candidates_at(&self, p: &Point3<f64>) -> Vec<u32> {
        match (self.cell_range(p), &self.candidates) {
            (None, _) => Vec::new(),
            (Some(r), Indices::Narrow(v)) => v[r].iter().map(|&x| u32::from(x)).collect(),
            (Some(r), Indices::Wide(v)) => v[r].to_vec(),
        }
    }

    /// The nearest of `vertices` to `p` and its squared distance, if `p` lies in the band.
    #[inline]
    pub fn nearest(&self, vertices: &[Point3<f64>], p: &Point3<f64>) -> Option<(u32, f64)> {
        let r = self.cell_range(p)?;
        match &self.candidates {
            Indices::Narrow(v) => nearest_of(&v[r], vertices, p),
            Indices::Wide(v) => nearest_of(&v[r], vertices, p),
        }
    }

    /// Whether this grid can serve a mesh of `n_vertices` vertices without reading out of
    /// bounds (a grid read from a file): every index in range, the cell ranges in order.
    pub fn check(&self, n_vertices: usize) -> Result<(), String> {
        let bad = |what: &str| Err(format!("nearest-vertex grid: {what}"));
        if !(self.origin.iter().all(|c| c.is_finite()) && self.inv_cell.is_finite() && self.inv_cell > 0.0) {
            return bad("non-finite origin or cell size");
        }
        for k in 0..3 {
            if self.block_dims[k] != self.dims[k].div_ceil(B) {
                return bad("block counts do not match the cell counts");
            }
        }
        let n_blocks = self.block_dims.iter().try_fold(1usize, |a, &d| a.checked_mul(d));
        if n_blocks != Some(self.block_index.len()) {
            return bad("block index of the wrong length");
        }
        let occupied = self.block_index.iter().filter(|&&b| b != EMPTY).count();
        let mut seen = vec![false; occupied];
        for &b in self.block_index.iter().filter(|&&b| b != EMPTY) {
            match seen.get_mut(b as usize) {
                Some(s) if !*s => *s = true,
                _ => return bad("block numbers out of range or repeated"),
            }
        }
        if self.cell_start.len() != occupied * B3 + 1 {
            return bad("cell table of the wrong length");
        }
        if self.cell_start.first() != Some(&0)
            || self.cell_start.windows(2).any(|w| w[1] < w[0])
            || self.cell_start.last().map(|&e| e as usize) != Some(self.candidates.len())
        {
            return bad("cell ranges out of order");
        }
        if self.candidates.max().is_some_and(|v| v as usize >= n_vertices) {
            return bad(&format!("a candidate vertex beyond the mesh's {n_vertices}"));
        }
        Ok(())
    }

    /// Replaces the first stored candidate by `vertex` (for the tests of damaged cache files).
    #[doc(hidden)]
    pub fn corrupt_first_candidate_for_tests(&mut self, vertex: u32) {
        match &mut self.candidates {
            Indices::Narrow(v) => {
                if let Some(c) = v.first_mut() {
                    *c = vertex.min(u32::from(u16::MAX)) as u16;
                }
            }
            Indices::Wide(v) => {
                if let Some(c) = v.first_mut() {
                    *c = vertex;
                }
            }
        }
    }

    /// Bytes held.
    pub fn heap_bytes(&self) -> usize {
        let width = if matches!(self.candidates, Indices::Narrow(_)) { 2 } else { 4 };
        self.block_index.len() * 4 + self.cell_start.len() * 4 + self.candidates.len() * width
    }

    /// Cells that hold candidates, and the candidates stored in all.
    pub fn counts(&self) -> (usize, usize) {
        (self.cell_start.windows(2).filter(|w| w[1] > w[0]).count(), self.candidates.len())
    }
}

/// Every vertex of `pool` (which holds every vertex that can be the nearest anywhere in the
/// cell's block) that can be the nearest to some point of the cell `[cmin, cmin + h]³` with
/// centre `centre` and half-diagonal `r` (see the module documentation), in index order.
fn cell_candidates(pool: &[(u32, Point3<f64>)], centre: &Point3<f64>, cmin: &[f64; 3], h: f64, r: f64) -> Vec<u32> {
    if pool.is_empty() {
        return Vec::new();
    }
    let mut by_distance: Vec<(f64, u32, Point3<f64>)> = pool.iter().map(|&(v, p)| ((p - centre).norm_squared(), v, p)).collect();
    let k = WITNESSES.min(by_distance.len());
    by_distance.select_nth_unstable_by(k - 1, |a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    let witnesses: Vec<Point3<f64>> = by_distance[..k].iter().map(|w| w.2).collect();
    let d1 = by_distance[..k].iter().map(|w| w.0).fold(f64::INFINITY, f64::min).max(0.0).sqrt();
    // A little slack so that rounding never drops the true nearest vertex.
    let reach = d1 + 2.0 * r + 1e-9 * (1.0 + d1 + r);
    let mut out: Vec<u32> = by_distance
        .iter()
        .filter(|(d2, _, p)| *d2 <= reach * reach && witnesses.iter().all(|w| can_be_as_close(p, w, cmin, h)))
        .map(|w| w.1)
        .collect();
    out.sort_unstable();
    out
}

/// Whether some point `p` of the box `[cmin, cmin + h]³` has `|p − u| ≤ |p − w|`: the half-space
/// `2 p·(w − u) ≤ |w|² − |u|²` meets the box, tested at the corner minimizing the left side (with
/// a relative slack for rounding, so the test only ever keeps too much).
fn can_be_as_close(u: &Point3<f64>, w: &Point3<f64>, cmin: &[f64; 3], h: f64) -> bool {
    let d = w - u;
    let mut lhs = 0.0;
    let mut scale = 0.0;
    for k in 0..3 {
        let x = if d[k] > 0.0 { cmin[k] } else { cmin[k] + h };
        lhs += 2.0 * x * d[k];
        scale += (2.0 * x * d[k]).abs();
    }
    let rhs = w.coords.norm_squared() - u.coords.norm_squared();
    lhs <= rhs + 1e-9 * (scale + rhs.abs() + 1.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    fn kd(points: &[Point3<f64>]) -> ImmutableKdTree<f64, 3> {
        let coords: Vec<[f64; 3]> = points.iter().map(|p| [p.x, p.y, p.z]).collect();
        ImmutableKdTree::new_from_slice(&coords).unwrap()
    }

    #[test]
    fn a_grid_that_would_need_more_blocks_than_its_vertices_justify_is_not_built() {
        // Tiny triangles 10^20 mm apart (more cells per axis than a usize counts), and 1 m
        // apart (a dense grid of 10^15 blocks for four vertices): neither is built.
        for far in [1e20, 1e3] {
            let pts = vec![
                Point3::new(0.0, 0.0, 0.0),
                Point3::new(1e-3, 0.0, 0.0),
                Point3::new(far, far, far),
                Point3::new(far, far, far + 1e-3),
            ];
            let g = NearGrid::build(&pts, &kd(&pts), NearGridParams::for_edge_length(1e-3));
            assert_eq!(g.counts(), (0, 0));
            assert!(g.nearest(&pts, &pts[0]).is_none(), "every query takes the exact projection");
            assert!(g.check(pts.len()).is_ok());
        }
    }

    /// On a noisy sphere of points, every query inside the band gets the brute-force nearest
    /// vertex, and the cells keep few candidates.
    #[test]
    fn the_grid_finds_the_brute_force_nearest_vertex_in_its_band() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let points: Vec<Point3<f64>> = (0..3000)
            .map(|_| {
                let v = nalgebra::Vector3::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0f64));
                Point3::from(v.normalize() * (20.0 + rng.random_range(-0.2..0.2)))
            })
            .collect();
        let tree = kd(&points);
        let params = NearGridParams { cell_mm: 1.2, band_mm: 3.0 };
        let grid = NearGrid::build(&points, &tree, params);
        let (cells, stored) = grid.counts();
        assert!(cells > 1000, "{cells} cells");
        assert!((stored as f64 / cells as f64) < 30.0, "{stored} candidates in {cells} cells");
        let (mut inside, mut outside) = (0, 0);
        for _ in 0..20_000 {
            let dir = nalgebra::Vector3::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0f64));
            let q = Point3::from(dir.normalize() * rng.random_range(14.0..26.0));
            let brute = points
                .iter()
                .enumerate()
                .map(|(i, p)| (i as u32, (p - q).norm_squared()))
                .min_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)))
                .unwrap();
            match grid.nearest(&points, &q) {
                Some(got) => {
                    inside += 1;
                    assert_eq!(got, brute, "query {q:?}");
                }
                None => {
                    outside += 1;
                    let (_, d) = brute;
                    assert!(d.sqrt() > params.band_mm - 1e-9, "a query {:.3} mm from the nearest vertex fell outside the band", d.sqrt());
                }
            }
        }
        assert!(inside > 10_000 && outside > 300, "{inside} inside, {outside} outside");
        // Two-byte indices here; four-byte ones (a mesh of more than 65,536 vertices) answer alike.
        let Indices::Narrow(narrow) = &grid.candidates else { panic!("3000 vertices take two-byte indices") };
        let wide = NearGrid { candidates: Indices::Wide(narrow.iter().map(|&v| u32::from(v)).collect()), ..grid.clone() };
        assert_eq!(wide.check(points.len()), Ok(()));
        for i in 0..2000 {
            let q = Point3::new((i % 40) as f64 - 20.0, ((i / 40) % 50) as f64 - 25.0, 20.0 - (i % 7) as f64);
            assert_eq!(wide.nearest(&points, &q), grid.nearest(&points, &q));
        }
        assert!(wide.heap_bytes() > grid.heap_bytes());
        assert!(grid.nearest(&points, &Point3::new(f64::NAN, 0.0, 0.0)).is_none());
        assert!(grid.nearest(&points, &Point3::new(1e9, 0.0, 0.0)).is_none());
    }

    #[test]
    fn a_damaged_grid_is_refused() {
        let points: Vec<Point3<f64>> = (0..200).map(|i| Point3::new((i % 20) as f64, (i / 20) as f64, 0.0)).collect();
        let grid = NearGrid::build(&points, &kd(&points), NearGridParams { cell_mm: 1.0, band_mm: 2.0 });
        assert_eq!(grid.check(points.len()), Ok(()));
        assert!(grid.check(10).unwrap_err().contains("beyond the mesh's 10"));
        let mut g = grid.clone();
        g.cell_start[3] = u32::MAX;
        assert!(g.check(points.len()).unwrap_err().contains("out of order"));
        let mut g = grid.clone();
        g.block_index.pop();
        assert!(g.check(points.len()).unwrap_err().contains("wrong length"));
        let mut g = grid.clone();
        let i = g.block_index.iter().position(|&b| b != EMPTY).unwrap();
        g.block_index[i] = 1 << 30;
        assert!(g.check(points.len()).unwrap_err().contains("out of range"));
        let mut g = grid;
        g.inv_cell = f64::NAN;
        assert!(g.check(points.len()).is_err());
    }

    #[test]
    fn an_empty_grid_answers_nothing() {
        let grid = NearGrid::build(&[], &kd(&[Point3::origin()]), NearGridParams::for_edge_length(1.0));
        assert!(grid.nearest(&[], &Point3::origin()).is_none());
        assert_eq!(grid.counts(), (0, 0));
    }
}
