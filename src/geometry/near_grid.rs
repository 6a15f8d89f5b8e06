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
//! candidate lies in that ball. Of those, a vertex is kept only if, for each of the centre's 16
//! nearest vertices `w` (its witnesses), some point of the cell is at least as close to it as to
//! `w` (the bisector half-space meets the box: a linear test at one corner), a necessary
//! condition for being nearest anywhere in the cell. Both are read from the block's pool (one
//! k-d tree range query over the same ball of the whole block), ordered by distance to the
//! block's centre, and a cell stops reading it where no vertex can be a witness or in its ball.
//! The cells are stored in blocks of 4×4×4 behind a dense block index, so empty space costs four
//! bytes per block. Neighbouring cells
//! share most of their candidates, so each block lists its distinct candidates once and each cell
//! holds one-byte indices into that list (a block with more than 256, far out in the band or
//! over a cluster of small triangles, keeps its cells' own lists): a little over half the bytes
//! of one list per cell.

use kiddo::{ImmutableKdTree, SquaredEuclidean};
use nalgebra::Point3;

use super::indices::Indices;
use super::positions::VertexPositions;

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
    #[serde(with = "crate::io::le_array")]
    block_index: Vec<u32>,
    /// The candidates of the occupied blocks' cells.
    cells: Cells,
}

/// Where the candidates of each cell of the occupied blocks are. An empty list: the cell is
/// outside the band.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
enum Cells {
    /// Each cell's own list of candidate vertices (the layout of the table cache's format 5, and
    /// the grid of a mesh with a block of more than 256 distinct candidates).
    Lists {
        /// Per cell, block by block: where its candidates start in `candidates`; one more
        /// entry at the end.
        #[serde(with = "crate::io::le_array")]
        cell_start: Vec<u32>,
        /// The candidate vertices, cell after cell, each cell's ascending.
        candidates: Indices,
    },
    /// Each block's distinct candidates once, and each cell's as one-byte indices into them;
    /// a block of more than 256 distinct candidates (a direct block) keeps its cells' own lists.
    Shared {
        /// Per occupied block, [`HEAD`] entries, so that a query reads one place: where its
        /// vertices start in `vertices` (two entries, low half first), where its cells' indices
        /// start in `local` (two entries, [`DIRECT`] set for a direct block, which has none),
        /// then [`B3`] + 1 offsets: where each cell's candidates start, counted from the
        /// block's start in `local` (in `vertices` for a direct block).
        #[serde(with = "crate::io::le_array")]
        blocks: Vec<u16>,
        /// Each block's distinct candidate vertices, ascending; a direct block's cells' lists,
        /// cell after cell.
        vertices: Indices,
        /// Each cell's candidates as indices into its block's distinct ones, ascending.
        #[serde(with = "crate::io::le_array")]
        local: Vec<u8>,
    },
}

/// Entries per block of [`Cells::Shared`]'s `blocks`: two starts of two entries, and the cells'
/// offsets.
const HEAD: usize = 4 + B3 + 1;
/// Marks a direct block in its local start.
const DIRECT: u32 = 1 << 31;

/// One block of [`Cells::Shared`]: where its vertices and indices start, whether it is direct,
/// and its cells' offsets.
#[inline]
fn block_head(blocks: &[u16], b: usize) -> (usize, usize, bool, &[u16]) {
    let h = &blocks[b * HEAD..(b + 1) * HEAD];
    let vb = u32::from(h[0]) | u32::from(h[1]) << 16;
    let lb = u32::from(h[2]) | u32::from(h[3]) << 16;
    (vb as usize, (lb & !DIRECT) as usize, lb & DIRECT != 0, &h[4..])
}

/// The grid as the table cache's format 5 stored it (one list per cell), read back from an
/// older cache file and turned into today's ([`NearGridV5::upgrade`]).
#[derive(serde::Deserialize, serde::Serialize)]
pub struct NearGridV5 {
    head: VarintHead,
    cell_start: Vec<u32>,
    candidates: VarintIndices,
}

/// The fields that the grids of formats 5 and 6 start with. postcard writes a nested struct's
/// fields in place, so the bytes are those of the flat structs those formats were written from.
#[derive(serde::Deserialize, serde::Serialize)]
struct VarintHead {
    origin: [f64; 3],
    inv_cell: f64,
    dims: [usize; 3],
    block_dims: [usize; 3],
    block_index: Vec<u32>,
}

impl VarintHead {
    fn of(grid: &NearGrid) -> VarintHead {
        VarintHead {
            origin: grid.origin,
            inv_cell: grid.inv_cell,
            dims: grid.dims,
            block_dims: grid.block_dims,
            block_index: grid.block_index.clone(),
        }
    }

    /// The grid of these fields and `cells`, if its layout checks (the bound on the vertices
    /// is checked when it is installed on its mesh: [`NearGrid::check`]).
    fn with(self, cells: Cells) -> Result<NearGrid, String> {
        let grid = NearGrid {
            origin: self.origin,
            inv_cell: self.inv_cell,
            dims: self.dims,
            block_dims: self.block_dims,
            block_index: self.block_index,
            cells,
        };
        grid.check_layout()?;
        Ok(grid)
    }
}

impl NearGridV5 {
    /// Today's grid of the same cells and candidates, if its layout checks (the bound on the
    /// vertices is checked when it is installed on its mesh: [`NearGrid::check`]).
    pub fn upgrade(self) -> Result<NearGrid, String> {
        Ok(self.head.with(Cells::Lists { cell_start: self.cell_start, candidates: self.candidates.into() })?.shared())
    }

    /// Puts the last cell's start before the first's (for the tests of damaged old files).
    #[doc(hidden)]
    pub fn corrupt_cell_start_for_tests(&mut self) {
        if let Some(last) = self.cell_start.last_mut() {
            *last = last.saturating_add(1);
        }
        if let Some(first) = self.cell_start.first_mut() {
            *first = u32::MAX;
        }
    }

    /// The format-5 layout of `grid` (to write old cache files in the tests).
    #[doc(hidden)]
    pub fn of(grid: &NearGrid) -> NearGridV5 {
        let (cell_start, candidates) = grid.lists();
        NearGridV5 { head: VarintHead::of(grid), cell_start, candidates: candidates.into() }
    }
}

/// [`Indices`] as the table cache's formats 5 and 6 stored them: a postcard varint per index.
#[derive(serde::Serialize, serde::Deserialize)]
enum VarintIndices {
    Narrow(Vec<u16>),
    Wide(Vec<u32>),
}

impl From<VarintIndices> for Indices {
    fn from(v: VarintIndices) -> Indices {
        match v {
            VarintIndices::Narrow(v) => Indices::Narrow(v),
            VarintIndices::Wide(v) => Indices::Wide(v),
        }
    }
}

impl From<Indices> for VarintIndices {
    fn from(v: Indices) -> VarintIndices {
        match v {
            Indices::Narrow(v) => VarintIndices::Narrow(v),
            Indices::Wide(v) => VarintIndices::Wide(v),
        }
    }
}

/// The grid as the table cache's format 6 stored it: today's layout, each number a postcard
/// varint ([`NearGridV6::into_grid`]).
#[derive(serde::Serialize, serde::Deserialize)]
pub struct NearGridV6 {
    head: VarintHead,
    cells: VarintCells,
}

/// [`Cells`] in format 6.
#[derive(serde::Serialize, serde::Deserialize)]
enum VarintCells {
    Lists { cell_start: Vec<u32>, candidates: VarintIndices },
    Shared { blocks: Vec<u16>, vertices: VarintIndices, local: Vec<u8> },
}

impl NearGridV6 {
    /// The same grid, if its layout checks (the bound on the vertices is checked when it is
    /// installed on its mesh: [`NearGrid::check`]).
    pub fn into_grid(self) -> Result<NearGrid, String> {
        let cells = match self.cells {
            VarintCells::Lists { cell_start, candidates } => Cells::Lists { cell_start, candidates: candidates.into() },
            VarintCells::Shared { blocks, vertices, local } => Cells::Shared { blocks, vertices: vertices.into(), local },
        };
        self.head.with(cells)
    }

    /// The format-6 layout of `grid` (to write old cache files in the tests and the fuzzer).
    #[doc(hidden)]
    pub fn of(grid: &NearGrid) -> NearGridV6 {
        let cells = match grid.cells.clone() {
            Cells::Lists { cell_start, candidates } => VarintCells::Lists { cell_start, candidates: candidates.into() },
            Cells::Shared { blocks, vertices, local } => VarintCells::Shared { blocks, vertices: vertices.into(), local },
        };
        NearGridV6 { head: VarintHead::of(grid), cells }
    }
}

/// The block of cell `c` (by its place in the dense block index) and the cell's place within
/// the block.
#[inline]
fn block_and_cell(block_dims: &[usize; 3], c: [usize; 3]) -> (usize, usize) {
    ((c[2] / B * block_dims[1] + c[1] / B) * block_dims[0] + c[0] / B, ((c[2] % B) * B + c[1] % B) * B + c[0] % B)
}

impl NearGrid {
    /// Builds the grid over `vertices` (indexed by `tree`, built from the same points in order).
    pub fn build(vertices: &(impl VertexPositions + ?Sized), tree: &ImmutableKdTree<f64, 3>, params: NearGridParams) -> NearGrid {
        let h = params.cell_mm.max(1e-9);
        let band = params.band_mm.max(0.0);
        let (mut lo, mut hi) = (Point3::from([f64::INFINITY; 3]), Point3::from([f64::NEG_INFINITY; 3]));
        for i in 0..vertices.count() {
            let p = vertices.at(i);
            lo = lo.inf(&p);
            hi = hi.sup(&p);
        }
        if vertices.count() == 0 || !lo.iter().chain(hi.iter()).all(|c| c.is_finite()) {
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
        let max_blocks = (64 * vertices.count()).clamp(1 << 16, 1 << 24);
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
        for i in 0..vertices.count() {
            let p = vertices.at(i);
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
                let block_centre = Point3::from(bc);
                // Nearest the block's centre first, each distance computed once, so that each
                // cell reads only the part of the pool that can reach it ([`cell_candidates`]).
                let mut by_distance: Vec<(f64, (u32, Point3<f64>))> = tree
                    .query(&bc)
                    .within::<SquaredEuclidean<f64>>(reach * reach)
                    .execute()
                    .into_iter()
                    .map(|n| {
                        let p = vertices.at(n.item as usize);
                        ((p - block_centre).norm(), (n.item, p))
                    })
                    .collect();
                by_distance.sort_by(|a, b| a.0.total_cmp(&b.0));
                let (from_centre, pool): (Vec<f64>, Vec<(u32, Point3<f64>)>) = by_distance.into_iter().unzip();
                let mut d2 = Vec::with_capacity(pool.len());
                (0..B3)
                    .map(|i| {
                        if !occupied[b * B3 + i] {
                            return Vec::new();
                        }
                        let cell = [bx * B + i % B, by * B + (i / B) % B, bz * B + i / (B * B)];
                        let cmin: [f64; 3] = std::array::from_fn(|k| origin[k] + cell[k] as f64 * h);
                        let centre = Point3::new(cmin[0] + 0.5 * h, cmin[1] + 0.5 * h, cmin[2] + 0.5 * h);
                        let pool = Pool { points: &pool, from_centre: &from_centre, offset: (centre - block_centre).norm() };
                        cell_candidates(&pool, &centre, &cmin, h, r, &mut d2)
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
        let candidates = Indices::of(all, vertices.count());
        NearGrid { origin, inv_cell: 1.0 / h, dims, block_dims, block_index, cells: Cells::Lists { cell_start, candidates } }.shared()
    }

    /// The same grid with each block's distinct candidates listed once and its cells' as
    /// one-byte indices into them ([`Cells::Shared`]), unless some block has more than 256
    /// (then as it is). For a grid whose layout checks ([`NearGrid::check_layout`]).
    fn shared(self) -> NearGrid {
        match self.shared_cells() {
            Some(cells) => NearGrid { cells, ..self },
            None => self,
        }
    }

    /// The cells of [`NearGrid::shared`], or `None` to keep them as they are.
    fn shared_cells(&self) -> Option<Cells> {
        let Cells::Lists { cell_start, candidates } = &self.cells else { return None };
        let occupied = (cell_start.len().saturating_sub(1)) / B3;
        let mut blocks: Vec<u16> = Vec::with_capacity(occupied * HEAD);
        let mut vertices: Vec<u32> = Vec::new();
        let mut local: Vec<u8> = Vec::with_capacity(candidates.len());
        let mut distinct: Vec<u32> = Vec::new();
        for b in 0..occupied {
            let cells = &cell_start[b * B3..=(b + 1) * B3];
            let (lo, hi) = (cells[0] as usize, cells[B3] as usize);
            // Offsets within a block are two bytes: a block of more is left as it is.
            if hi - lo > usize::from(u16::MAX) {
                return None;
            }
            distinct.clear();
            distinct.extend((lo..hi).map(|i| candidates.at(i)));
            distinct.sort_unstable();
            distinct.dedup();
            let is_direct = distinct.len() > 256;
            let (vb, lb) = (vertices.len() as u32, local.len() as u32 | if is_direct { DIRECT } else { 0 });
            blocks.extend_from_slice(&[vb as u16, (vb >> 16) as u16, lb as u16, (lb >> 16) as u16]);
            // `cells` holds the block's B3 starts and its end.
            blocks.extend(cells.iter().map(|&c| (c as usize - lo) as u16));
            if is_direct {
                vertices.extend((lo..hi).map(|i| candidates.at(i)));
            } else {
                vertices.extend_from_slice(&distinct);
                for i in lo..hi {
                    let v = candidates.at(i);
                    local.push(distinct.partition_point(|&d| d < v) as u8);
                }
            }
            // Starts below 2³¹ (the direct mark is the top bit).
            if vertices.len() >= DIRECT as usize || local.len() >= DIRECT as usize {
                return None;
            }
        }
        Some(Cells::Shared { blocks, vertices: candidates.like(vertices), local })
    }

    /// Each cell's own list ([`Cells::Lists`]): where each cell's candidates start, and the
    /// candidates cell after cell.
    fn lists(&self) -> (Vec<u32>, Indices) {
        match &self.cells {
            Cells::Lists { cell_start, candidates } => (cell_start.clone(), candidates.clone()),
            Cells::Shared { blocks, vertices, local } => {
                let occupied = blocks.len() / HEAD;
                let mut cell_start = Vec::with_capacity(occupied * B3 + 1);
                let mut all: Vec<u32> = Vec::with_capacity(local.len());
                for b in 0..occupied {
                    let (vb, lb, direct, offsets) = block_head(blocks, b);
                    for i in 0..B3 {
                        cell_start.push(all.len() as u32);
                        let (from, to) = (offsets[i] as usize, offsets[i + 1] as usize);
                        if direct {
                            all.extend((vb + from..vb + to).map(|k| vertices.at(k)));
                        } else {
                            all.extend(local[lb + from..lb + to].iter().map(|&l| vertices.at(vb + l as usize)));
                        }
                    }
                }
                cell_start.push(all.len() as u32);
                (cell_start, vertices.like(all))
            }
        }
    }

    /// A grid that answers nothing (every query goes to the k-d tree).
    pub fn empty() -> NearGrid {
        NearGrid {
            origin: [0.0; 3],
            inv_cell: 1.0,
            dims: [0; 3],
            block_dims: [0; 3],
            block_index: Vec::new(),
            cells: Cells::Lists { cell_start: vec![0], candidates: Indices::Wide(Vec::new()) },
        }
    }

    /// The occupied block holding `p` (its number) and the cell's place in it; `None` outside
    /// the band.
    #[inline]
    fn cell_of(&self, p: &Point3<f64>) -> Option<(usize, usize)> {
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
        Some((block as usize, in_block))
    }

    /// The candidates of the cell holding `p`, ascending, each given to `visit` (no dynamic
    /// dispatch: a query's inner loop is monomorphic for each layout); `false` outside the
    /// band.
    #[inline]
    fn for_candidates(&self, p: &Point3<f64>, mut visit: impl FnMut(u32)) -> bool {
        let Some((block, in_block)) = self.cell_of(p) else { return false };
        match &self.cells {
            Cells::Lists { cell_start, candidates } => {
                let i = block * B3 + in_block;
                candidates.slice(cell_start[i] as usize..cell_start[i + 1] as usize).for_each(visit);
            }
            Cells::Shared { blocks, vertices, local } => {
                let (vb, lb, direct, offsets) = block_head(blocks, block);
                let (from, to) = (offsets[in_block] as usize, offsets[in_block + 1] as usize);
                if direct {
                    vertices.slice(vb + from..vb + to).for_each(visit);
                    return true;
                }
                match vertices {
                    Indices::Narrow(v) => {
                        let own = &v[vb..];
                        local[lb + from..lb + to].iter().for_each(|&l| visit(u32::from(own[l as usize])));
                    }
                    Indices::Wide(v) => {
                        let own = &v[vb..];
                        local[lb + from..lb + to].iter().for_each(|&l| visit(own[l as usize]));
                    }
                }
            }
        }
        true
    }

    /// The candidates of the cell holding `p`; empty outside the band.
    pub fn candidates_at(&self, p: &Point3<f64>) -> Vec<u32> {
        let mut out = Vec::new();
        self.for_candidates(p, |v| out.push(v));
        out
    }

    /// The nearest of `vertices` to `p` and its squared distance, if `p` lies in the band.
    #[inline]
    pub fn nearest(&self, vertices: &(impl VertexPositions + ?Sized), p: &Point3<f64>) -> Option<(u32, f64)> {
        let mut best: Option<(u32, f64)> = None;
        let inside = self.for_candidates(p, |v| {
            let d2 = (vertices.at(v as usize) - p).norm_squared();
            match best {
                Some((bv, bd)) if d2 > bd || (d2 == bd && v > bv) => {}
                _ => best = Some((v, d2)),
            }
        });
        if inside { best } else { None }
    }

    /// Whether this grid can serve a mesh of `n_vertices` vertices without reading out of
    /// bounds (a grid read from a file): its layout ([`NearGrid::check_layout`]) and every
    /// candidate vertex in range.
    pub fn check(&self, n_vertices: usize) -> Result<(), String> {
        self.check_layout()?;
        let max = match &self.cells {
            Cells::Lists { candidates, .. } => candidates.max(),
            Cells::Shared { vertices, .. } => vertices.max(),
        };
        if max.is_some_and(|v| v as usize >= n_vertices) {
            return Err(format!("nearest-vertex grid: a candidate vertex beyond the mesh's {n_vertices}"));
        }
        Ok(())
    }

    /// Whether every index of this grid but its vertices' stays in bounds: the block and cell
    /// tables of the right lengths, the ranges in order, each cell's indices within its block's
    /// candidates.
    fn check_layout(&self) -> Result<(), String> {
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
        let ordered = |starts: &[u32], end: usize| {
            starts.first() == Some(&0) && starts.windows(2).all(|w| w[0] <= w[1]) && starts.last().map(|&e| e as usize) == Some(end)
        };
        match &self.cells {
            Cells::Lists { cell_start, candidates } => {
                if cell_start.len() != occupied * B3 + 1 {
                    return bad("cell table of the wrong length");
                }
                if !ordered(cell_start, candidates.len()) {
                    return bad("cell ranges out of order");
                }
            }
            Cells::Shared { blocks, vertices, local } => {
                if blocks.len() != occupied * HEAD {
                    return bad("cell table of the wrong length");
                }
                // Each block's starts, then the ends: the next block's starts, or the totals.
                let heads: Vec<(usize, usize, bool, &[u16])> = (0..occupied).map(|b| block_head(blocks, b)).collect();
                let ends = |b: usize| heads.get(b + 1).map_or((vertices.len(), local.len()), |h| (h.0, h.1));
                // The starts in order up to the totals first: then every block's range is in
                // bounds.
                if heads.first().is_some_and(|h| h.0 != 0 || h.1 != 0)
                    || (0..occupied).any(|b| ends(b).0 < heads[b].0 || ends(b).1 < heads[b].1)
                {
                    return bad("block ranges out of order");
                }
                for (b, &(vb, lb, direct, offsets)) in heads.iter().enumerate() {
                    let (ve, le) = ends(b);
                    let (n, m) = (ve - vb, le - lb);
                    // A direct block's cells index its vertices; a shared block's its indices.
                    let len = if direct { n } else { m };
                    if offsets[0] != 0 || offsets.windows(2).any(|w| w[1] < w[0]) || offsets[B3] as usize != len {
                        return bad("cell ranges out of order");
                    }
                    if direct && m != 0 {
                        return bad("a block listing its cells' vertices has indices too");
                    }
                    if !direct && n > 256 {
                        return bad(&format!("a block indexing {n} candidates with one byte"));
                    }
                    if local[lb..le].iter().copied().max().is_some_and(|l| l as usize >= n) {
                        return bad(&format!("a cell index beyond its block's {n} candidates"));
                    }
                }
                if occupied == 0 && (!vertices.is_empty() || !local.is_empty()) {
                    return bad("candidates without a block");
                }
            }
        }
        Ok(())
    }

    /// Replaces the first stored candidate by `vertex` (for the tests of damaged cache files).
    #[doc(hidden)]
    pub fn corrupt_first_candidate_for_tests(&mut self, vertex: u32) {
        let (Cells::Lists { candidates, .. } | Cells::Shared { vertices: candidates, .. }) = &mut self.cells;
        match candidates {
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
        self.block_index.len() * 4
            + match &self.cells {
                Cells::Lists { cell_start, candidates } => cell_start.len() * 4 + candidates.len() * candidates.width(),
                Cells::Shared { blocks, vertices, local } => blocks.len() * 2 + vertices.len() * vertices.width() + local.len(),
            }
    }

    /// Cells that hold candidates, and the candidates stored in all.
    pub fn counts(&self) -> (usize, usize) {
        match &self.cells {
            Cells::Lists { cell_start, candidates } => (cell_start.windows(2).filter(|w| w[1] > w[0]).count(), candidates.len()),
            Cells::Shared { blocks, .. } => (
                blocks.chunks(HEAD).map(|h| h[4..].windows(2).filter(|w| w[1] > w[0]).count()).sum(),
                blocks.chunks(HEAD).map(|h| usize::from(h[HEAD - 1])).sum(),
            ),
        }
    }

    /// The same grid with each cell's own list of candidates (the layout before the blocks
    /// shared theirs: to measure what the sharing costs a query).
    #[doc(hidden)]
    pub fn with_cell_lists(&self) -> NearGrid {
        let (cell_start, candidates) = self.lists();
        NearGrid { cells: Cells::Lists { cell_start, candidates }, ..self.clone() }
    }

    /// Whether each block lists its distinct candidates once ([`Cells::Shared`]), not each
    /// cell its own.
    pub fn is_shared(&self) -> bool {
        matches!(self.cells, Cells::Shared { .. })
    }
}

/// The vertices a cell's candidates are chosen from: every vertex that can be the nearest
/// anywhere in the cell's block, ordered by their distance to a point (the block's centre)
/// `offset` from the cell's centre.
struct Pool<'a> {
    points: &'a [(u32, Point3<f64>)],
    /// Each point's distance to that point, ascending.
    from_centre: &'a [f64],
    offset: f64,
}

/// Every vertex of `pool` that can be the nearest to some point of the cell `[cmin, cmin + h]³`
/// with centre `centre` and half-diagonal `r` (see the module documentation), in index order.
/// The pool is read in its order only as far as a vertex could still be one of the centre's
/// witnesses or within the candidates' ball: past that, every vertex is farther from the
/// centre, by the triangle inequality, than both (with a margin far above the rounding), so the
/// candidates are those of the whole pool. `d2` is scratch space.
fn cell_candidates(pool: &Pool, centre: &Point3<f64>, cmin: &[f64; 3], h: f64, r: f64, d2: &mut Vec<f64>) -> Vec<u32> {
    let points = pool.points;
    if points.is_empty() {
        return Vec::new();
    }
    let reach_of = |d1_squared: f64| {
        let d1 = d1_squared.max(0.0).sqrt();
        // A little slack so that rounding never drops the true nearest vertex.
        d1 + 2.0 * r + 1e-9 * (1.0 + d1 + r)
    };
    debug_assert_eq!(points.len(), pool.from_centre.len());
    d2.clear();
    let mut witnesses: Vec<(f64, u32, usize)> = Vec::with_capacity(WITNESSES + 1);
    for (i, &(v, p)) in points.iter().enumerate() {
        if witnesses.len() == WITNESSES {
            let lower = pool.from_centre[i] - pool.offset;
            let farthest = witnesses[WITNESSES - 1].0.max(0.0).sqrt().max(reach_of(witnesses[0].0));
            if lower - 1e-9 * (1.0 + pool.from_centre[i] + pool.offset) > farthest * (1.0 + 1e-9) {
                break;
            }
        }
        let d = (p - centre).norm_squared();
        d2.push(d);
        keep_nearest(&mut witnesses, (d, v, i), WITNESSES);
    }
    let reach = reach_of(witnesses.first().map_or(f64::INFINITY, |w| w.0));
    let mut out: Vec<u32> = points
        .iter()
        .zip(d2.iter())
        .filter(|&(&(_, p), &d)| d <= reach * reach && witnesses.iter().all(|w| can_be_as_close(&p, &points[w.2].1, cmin, h)))
        .map(|(&(v, _), _)| v)
        .collect();
    out.sort_unstable();
    out
}

/// Puts `entry` (squared distance, vertex, place in the pool) among `best`, the nearest `k` so
/// far, nearest first, by squared distance and then by vertex (a strict order, so the `k`
/// kept of any sequence are those of any selection by it). Most entries leave after one
/// comparison with the last: a fraction of the cost of selecting among all of them.
#[inline]
fn keep_nearest(best: &mut Vec<(f64, u32, usize)>, entry: (f64, u32, usize), k: usize) {
    use std::cmp::Ordering;
    let before = |a: &(f64, u32, usize), b: &(f64, u32, usize)| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)) == Ordering::Less;
    if k == 0 || (best.len() == k && !before(&entry, &best[k - 1])) {
        return;
    }
    let at = best.partition_point(|b| before(b, &entry));
    best.insert(at, entry);
    best.truncate(k);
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

    /// The nearest of `points` to `q` by brute force (the lower index on a tie) and its squared
    /// distance.
    fn brute_nearest(points: &[Point3<f64>], q: &Point3<f64>) -> (u32, f64) {
        points
            .iter()
            .enumerate()
            .map(|(i, p)| (i as u32, (p - q).norm_squared()))
            .min_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)))
            .expect("points to search")
    }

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

    /// A cell's candidates as the builds before the thirtieth round chose them: the witnesses
    /// selected among the whole pool at once.
    fn cell_candidates_by_selection(pool: &[(u32, Point3<f64>)], centre: &Point3<f64>, cmin: &[f64; 3], h: f64, r: f64) -> Vec<u32> {
        if pool.is_empty() {
            return Vec::new();
        }
        let mut by_distance: Vec<(f64, u32, Point3<f64>)> = pool.iter().map(|&(v, p)| ((p - centre).norm_squared(), v, p)).collect();
        let k = WITNESSES.min(by_distance.len());
        by_distance.select_nth_unstable_by(k - 1, |a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        let witnesses: Vec<Point3<f64>> = by_distance[..k].iter().map(|w| w.2).collect();
        let d1 = by_distance[..k].iter().map(|w| w.0).fold(f64::INFINITY, f64::min).max(0.0).sqrt();
        let reach = d1 + 2.0 * r + 1e-9 * (1.0 + d1 + r);
        let mut out: Vec<u32> = by_distance
            .iter()
            .filter(|(d2, _, p)| *d2 <= reach * reach && witnesses.iter().all(|w| can_be_as_close(p, w, cmin, h)))
            .map(|w| w.1)
            .collect();
        out.sort_unstable();
        out
    }

    /// The witnesses kept in a sorted array are the nearest by distance and then by vertex, and
    /// a cell that reads its block's pool only as far as it can reach gets exactly the
    /// candidates that selecting the witnesses among the whole pool gave: on random pools and
    /// on pools of lattice points, whose distances to a cell centre on the lattice tie many
    /// times over (the order then decides which vertices witness), of sizes from one to a few
    /// hundred, near the origin and 10⁷ mm from it, each ordered by its distance to a block
    /// centre anywhere near the cell.
    #[test]
    fn a_cell_reading_its_pool_as_far_as_it_reaches_gets_the_candidates_of_a_full_selection() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(13);
        let mut d2 = Vec::new();
        let (mut ties, mut stopped) = (0, 0);
        for trial in 0..400 {
            let lattice = trial % 2 == 0;
            let n = [1, 2, 15, 16, 17, 60, 300][trial % 7];
            let mut pool: Vec<(u32, Point3<f64>)> = (0..n)
                .map(|_| {
                    let p = if lattice {
                        Point3::new(rng.random_range(-4..=4) as f64, rng.random_range(-4..=4) as f64, rng.random_range(-4..=4) as f64)
                    } else {
                        Point3::new(rng.random_range(-4.0..4.0), rng.random_range(-4.0..4.0), rng.random_range(-4.0..4.0))
                    };
                    (rng.random_range(0..100_000u32), p)
                })
                .collect();
            pool.sort_by_key(|p| p.0);
            pool.dedup_by_key(|p| p.0);
            // Some far from the origin, every coordinate large against the distances.
            let shift = if trial % 5 == 4 { 1e7 } else { 0.0 };
            for p in &mut pool {
                p.1 += nalgebra::Vector3::repeat(shift);
            }
            let h = if lattice { 1.0 } else { rng.random_range(0.3..2.0) };
            let cmin: [f64; 3] = if lattice { [-0.5, -0.5, -0.5] } else { std::array::from_fn(|_| rng.random_range(-2.0..2.0)) };
            let cmin = cmin.map(|c| c + shift);
            let centre = Point3::new(cmin[0] + 0.5 * h, cmin[1] + 0.5 * h, cmin[2] + 0.5 * h);
            let r = 0.5 * h * 3f64.sqrt();
            let want = cell_candidates_by_selection(&pool, &centre, &cmin, h, r);
            let block_centre =
                centre + nalgebra::Vector3::new(rng.random_range(-2.0..2.0), rng.random_range(-2.0..2.0), rng.random_range(-2.0..2.0));
            let mut by_distance: Vec<(f64, (u32, Point3<f64>))> = pool.iter().map(|&(v, p)| ((p - block_centre).norm(), (v, p))).collect();
            by_distance.sort_by(|a, b| a.0.total_cmp(&b.0));
            let (from_centre, pool): (Vec<f64>, Vec<(u32, Point3<f64>)>) = by_distance.into_iter().unzip();
            let sorted = Pool { points: &pool, from_centre: &from_centre, offset: (centre - block_centre).norm() };
            assert_eq!(cell_candidates(&sorted, &centre, &cmin, h, r, &mut d2), want, "trial {trial}");
            stopped += usize::from(d2.len() < pool.len());
            // The witnesses kept in any order of arrival are the first of the sorted order.
            let mut all: Vec<(f64, u32, usize)> = pool.iter().enumerate().map(|(i, &(v, p))| ((p - centre).norm_squared(), v, i)).collect();
            for i in (1..all.len()).rev() {
                all.swap(i, rng.random_range(0..=i));
            }
            let mut kept = Vec::new();
            for &e in &all {
                keep_nearest(&mut kept, e, WITNESSES);
            }
            all.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
            assert_eq!(kept, all[..WITNESSES.min(all.len())], "trial {trial}");
            ties += usize::from(all.len() > WITNESSES && all[WITNESSES - 1].0 == all[WITNESSES].0);
        }
        assert!(ties > 20, "only {ties} pools tie at their last witness");
        assert!(stopped > 50, "only {stopped} cells stopped before the end of their pool");
        let empty = Pool { points: &[], from_centre: &[], offset: 0.0 };
        assert!(cell_candidates(&empty, &Point3::origin(), &[0.0; 3], 1.0, 1.0, &mut d2).is_empty());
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
            let brute = brute_nearest(&points, &q);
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
        // Shared per block here; each cell's own list (the old layout, and the fallback), and
        // four-byte indices (a mesh of more than 65,536 vertices), answer alike.
        assert!(grid.is_shared());
        let (cell_start, candidates) = grid.lists();
        let lists = NearGrid { cells: Cells::Lists { cell_start, candidates }, ..grid.clone() };
        let wide = |g: &NearGrid| {
            let widen = |v: &Indices| match v {
                Indices::Narrow(n) => Indices::Wide(n.iter().map(|&x| u32::from(x)).collect()),
                Indices::Wide(_) => panic!("3000 vertices take two-byte indices"),
            };
            let cells = match g.cells.clone() {
                Cells::Lists { cell_start, candidates } => Cells::Lists { cell_start, candidates: widen(&candidates) },
                Cells::Shared { blocks, vertices, local } => Cells::Shared { blocks, vertices: widen(&vertices), local },
            };
            NearGrid { cells, ..g.clone() }
        };
        let variants = [wide(&grid), lists.clone(), wide(&lists), lists.clone().shared()];
        assert_eq!(variants[3], grid, "the lists share back into the same grid");
        for v in &variants {
            assert_eq!(v.check(points.len()), Ok(()));
            assert_eq!(v.counts(), grid.counts());
            assert!(v.heap_bytes() > grid.heap_bytes() || v == &grid);
        }
        for i in 0..4000 {
            let q = Point3::new((i % 40) as f64 - 20.0, ((i / 40) % 50) as f64 - 25.0, 20.0 - (i % 7) as f64);
            for v in &variants {
                assert_eq!(v.nearest(&points, &q), grid.nearest(&points, &q));
                assert_eq!(v.candidates_at(&q), grid.candidates_at(&q));
            }
        }
        // The shared layout holds a little over half the bytes of the lists.
        assert!(grid.heap_bytes() * 10 < lists.heap_bytes() * 7, "{} against {}", grid.heap_bytes(), lists.heap_bytes());
        assert!(grid.nearest(&points, &Point3::new(f64::NAN, 0.0, 0.0)).is_none());
        assert!(grid.nearest(&points, &Point3::new(1e9, 0.0, 0.0)).is_none());
    }

    /// A block with more than 256 distinct candidates (a dense cluster of small triangles among
    /// large ones) keeps its cells' own lists beside the shared blocks, and the grid still finds
    /// the nearest vertex, as the cells' lists do.
    #[test]
    fn a_block_of_more_than_256_candidates_keeps_the_cells_own_lists() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        // A dense cube of points, and a sparse line of them beside it.
        let mut points: Vec<Point3<f64>> =
            (0..3000).map(|_| Point3::new(rng.random_range(0.0..4.0), rng.random_range(0.0..4.0), rng.random_range(0.0..4.0))).collect();
        points.extend((0..60).map(|i| Point3::new(8.0 + 0.5 * i as f64, 2.0, 2.0)));
        let grid = NearGrid::build(&points, &kd(&points), NearGridParams { cell_mm: 1.0, band_mm: 1.0 });
        let Cells::Shared { blocks, .. } = &grid.cells else { panic!("the grid keeps every cell's list") };
        let direct: Vec<bool> = (0..blocks.len() / HEAD).map(|b| block_head(blocks, b).2).collect();
        assert!(direct.iter().any(|&d| d) && direct.iter().any(|&d| !d), "{direct:?}");
        assert_eq!(grid.check(points.len()), Ok(()));
        let (cell_start, candidates) = grid.lists();
        let lists = NearGrid { cells: Cells::Lists { cell_start, candidates }, ..grid.clone() };
        assert_eq!(lists.counts(), grid.counts());
        for _ in 0..2000 {
            let q = Point3::new(rng.random_range(-0.5..40.0), rng.random_range(-0.5..4.5), rng.random_range(-0.5..4.5));
            let brute = brute_nearest(&points, &q);
            match grid.nearest(&points, &q) {
                Some(got) => assert_eq!(got, brute, "query {q:?}"),
                None => assert!(brute.1.sqrt() > 1.0 - 1e-9, "query {q:?} in the band got no vertex"),
            }
            assert_eq!(grid.candidates_at(&q), lists.candidates_at(&q));
        }
        // A direct block's cells are checked against its own vertices.
        let mut g = grid.clone();
        if let Cells::Shared { blocks, .. } = &mut g.cells {
            let b = direct.iter().position(|&d| d).unwrap();
            blocks[b * HEAD + HEAD - 1] += 1;
        }
        assert!(g.check(points.len()).unwrap_err().contains("out of order"));
    }

    #[test]
    fn a_damaged_grid_is_refused() {
        let points: Vec<Point3<f64>> = (0..200).map(|i| Point3::new((i % 20) as f64, (i / 20) as f64, 0.0)).collect();
        let grid = NearGrid::build(&points, &kd(&points), NearGridParams { cell_mm: 1.0, band_mm: 2.0 });
        assert_eq!(grid.check(points.len()), Ok(()));
        assert!(grid.check(10).unwrap_err().contains("beyond the mesh's 10"));
        let damaged = |f: &dyn Fn(&mut Cells)| {
            let mut g = grid.clone();
            f(&mut g.cells);
            g.check(points.len()).unwrap_err()
        };
        let Cells::Shared { .. } = &grid.cells else { panic!("a small grid shares its blocks' candidates") };
        let shared = |f: &dyn Fn(&mut Vec<u16>, &mut Vec<u8>)| {
            damaged(&|c: &mut Cells| {
                if let Cells::Shared { blocks, local, .. } = c {
                    f(blocks, local);
                }
            })
        };
        // A cell's offset, the first cell's, the second block's vertex start, a block's
        // direct mark, the table's length, and an index past its block's candidates.
        assert!(shared(&|h, _| h[4 + 3] = u16::MAX).contains("out of order"));
        assert!(shared(&|h, _| h[4] = 1).contains("out of order"));
        let e = shared(&|h, _| h[HEAD + 1] = u16::MAX);
        assert!(e.contains("with one byte") || e.contains("out of order"), "{e}");
        // A start past the totals in a later block (found by the fuzzer: the earlier block's
        // range then reached past the end before the later start was checked).
        assert!(shared(&|h, _| h[HEAD + 2] = u16::MAX).contains("out of order"));
        assert!(shared(&|h, _| h[HEAD] = u16::MAX).contains("out of order"));
        let e = shared(&|h, _| h[3] |= 0x8000);
        assert!(e.contains("out of order") || e.contains("indices too"), "{e}");
        assert!(
            shared(&|h, _| {
                h.pop();
            })
            .contains("wrong length")
        );
        assert!(shared(&|_, l| l[0] = u8::MAX).contains("beyond its block's"));
        let (cell_start, candidates) = grid.lists();
        let mut g = NearGrid { cells: Cells::Lists { cell_start, candidates }, ..grid.clone() };
        assert_eq!(g.check(points.len()), Ok(()));
        if let Cells::Lists { cell_start, .. } = &mut g.cells {
            cell_start[3] = u32::MAX;
        }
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
        let grid = NearGrid::build(&[][..], &kd(&[Point3::origin()]), NearGridParams::for_edge_length(1.0));
        assert!(grid.nearest(&[][..], &Point3::origin()).is_none());
        assert_eq!(grid.counts(), (0, 0));
    }
}
