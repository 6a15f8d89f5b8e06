//! Triangle mesh in millimetres with the connectivity the method needs (method §6): vertex and
//! face normals, vertex→triangle and triangle→triangle adjacency, vertex 1-rings and k-rings,
//! a k-d tree over the vertices (built on the first query that needs it) and a parry3d BVH over
//! clusters of triangles for closest-point and ray queries ([`crate::geometry::face_bvh`]).
//!
//! Built once from a vertex and an index buffer (or an OBJ, PLY or STL file: [`Mesh::load`]) and
//! immutable afterwards.
//! The positions are rounded to the mesh's f32 precision first ([`crate::geometry::positions`]);
//! then exactly duplicated vertices are merged, degenerate and unreferenced elements dropped, so
//! the stored [`Mesh::vertices`] and [`Mesh::triangles`] are canonical and hashing them is stable.

use std::collections::HashMap;
use std::fmt;
use std::io::{BufReader, Write};
use std::num::NonZeroUsize;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use crate::geometry::face_bvh::FaceBvh;
use crate::geometry::indices::{IndexSlice, Indices};
use crate::geometry::mesh_io::{self, FormatError, MeshFormat};
use crate::geometry::near_grid::{NearGrid, NearGridParams};
use crate::geometry::positions::{self, Positions, VertexPositions};
use kiddo::{ImmutableKdTree, SquaredEuclidean};
use nalgebra::{Point3, Vector3};

mod store;
mod triangles;

pub use triangles::Triangles;

/// Marker in [`Mesh::face_neighbours`] for an edge with no neighbour (boundary or unpaired
/// non-manifold edge).
pub const NO_FACE: u32 = u32::MAX;

/// Problems found while building, loading or writing a mesh.
#[derive(Debug, thiserror::Error)]
pub enum MeshError {
    /// The vertex or index buffer is empty, or nothing is left after cleaning.
    #[error("the mesh is empty: {what}")]
    Empty {
        /// What was missing.
        what: String,
    },
    /// A vertex too far out to be one of a mesh in millimetres.
    #[error(
        "vertex {vertex} is at ({x:e}, {y:e}, {z:e}), beyond ±{max:e} mm (a kilometre): not a mesh in millimetres",
        max = super::MAX_COORDINATE_MM
    )]
    FarVertex {
        /// Index of the offending vertex in the input buffer.
        vertex: usize,
        /// Its x coordinate.
        x: f64,
        /// Its y coordinate.
        y: f64,
        /// Its z coordinate.
        z: f64,
    },
    /// A vertex coordinate is NaN or infinite.
    #[error("vertex {vertex} has a non-finite coordinate ({x}, {y}, {z})")]
    NonFiniteVertex {
        /// Index of the offending vertex in the input buffer.
        vertex: usize,
        /// Its x coordinate.
        x: f64,
        /// Its y coordinate.
        y: f64,
        /// Its z coordinate.
        z: f64,
    },
    /// A face references a vertex that does not exist.
    #[error("face {face} references vertex {vertex} but the mesh has {n_vertices} vertices")]
    IndexOutOfRange {
        /// Index of the offending face in the input buffer.
        face: usize,
        /// The out-of-range vertex index.
        vertex: u32,
        /// Number of vertices in the input buffer.
        n_vertices: usize,
    },
    /// More vertices than a `u32` index can address.
    #[error("the mesh has {n_vertices} vertices and {n_triangles} triangles; at most {max} of each fit u32 indices")]
    TooLarge {
        /// Number of vertices given.
        n_vertices: usize,
        /// Number of triangles given.
        n_triangles: usize,
        /// The largest supported count.
        max: usize,
    },
    /// The OBJ parser rejected the file.
    #[error("cannot parse the OBJ file: {reason}")]
    Obj {
        /// The parser's message.
        reason: String,
    },
    /// A PLY or STL file is malformed (see [`FormatError`]), or the extension names no format.
    #[error(transparent)]
    Format(#[from] FormatError),
    /// An I/O operation failed.
    #[error("cannot {action}: {source}")]
    Io {
        /// What was being done ("read the file", "rename the temporary file", ...).
        action: String,
        /// The underlying error.
        source: std::io::Error,
    },
    /// Any of the above, while reading or writing the named file.
    #[error("{}: {source}", path.display())]
    InFile {
        /// The file concerned.
        path: PathBuf,
        /// What went wrong.
        source: Box<MeshError>,
    },
}

impl MeshError {
    fn in_file(self, path: &Path) -> MeshError {
        MeshError::InFile { path: path.to_path_buf(), source: Box::new(self) }
    }
}

/// Closest point on the mesh surface to a query point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MeshProjection {
    /// The closest surface point (mm).
    pub point: Point3<f64>,
    /// The triangle that contains it.
    pub face: u32,
    /// Unsigned distance from the query point to `point` (mm).
    pub distance: f64,
}

/// A mesh's memory by part, bytes ([`Mesh::memory`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct MeshMemory {
    /// Positions (f32), triangles (u16 up to 65,536 vertices, else u32) and vertex normals
    /// (f32).
    pub geometry: usize,
    /// Vertex → faces, face → neighbours, vertex → 1-ring.
    pub adjacency: usize,
    /// The k-d tree of the vertices.
    pub kd_tree: usize,
    /// The BVH over clusters of triangles (parry3d's, and the triangles' order).
    pub bvh: usize,
    /// The nearest-vertex grid.
    pub near_grid: usize,
    /// The per-vertex bounds of the local distance ([`Mesh::local_floor`]), once asked for.
    pub local_bounds: usize,
}

impl MeshMemory {
    /// All parts.
    pub fn total(&self) -> usize {
        self.geometry + self.adjacency + self.kd_tree + self.bvh + self.near_grid + self.local_bounds
    }
}

impl std::ops::AddAssign for MeshMemory {
    fn add_assign(&mut self, o: MeshMemory) {
        self.geometry += o.geometry;
        self.adjacency += o.adjacency;
        self.kd_tree += o.kd_tree;
        self.bvh += o.bvh;
        self.near_grid += o.near_grid;
        self.local_bounds += o.local_bounds;
    }
}

/// First intersection of a ray with the mesh surface.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RayHit {
    /// Ray parameter: `point = origin + t * dir`, in units of `dir` (mm when `dir` is unit).
    pub t: f64,
    /// The triangle hit.
    pub face: u32,
    /// The hit point (mm).
    pub point: Point3<f64>,
}

/// The 1-rings of every vertex of one mesh (CSR, each ascending) and reusable visited-stamps,
/// for callers that walk many k-rings ([`Mesh::ring_walker`]; the table's sampling). A mesh
/// does not keep its rings: [`Mesh::vertex_neighbours`] derives one from the incident triangles.
#[derive(Clone, Debug)]
pub struct RingWalker {
    offsets: Vec<u32>,
    ring: Vec<u32>,
    stamp: Vec<u32>,
    generation: u32,
}

impl RingWalker {
    /// Vertices sharing an edge with `v`, ascending (what [`Mesh::vertex_neighbours`] gives).
    pub fn neighbours(&self, v: u32) -> &[u32] {
        let v = v as usize;
        &self.ring[self.offsets[v] as usize..self.offsets[v + 1] as usize]
    }

    /// Starts a new query; returns the stamp that marks "visited".
    fn begin(&mut self) -> u32 {
        self.generation = self.generation.wrapping_add(1);
        if self.generation == 0 {
            self.stamp.iter_mut().for_each(|s| *s = 0);
            self.generation = 1;
        }
        self.generation
    }

    /// The k-ring of `v` in BFS order into `out`, with `layer_ends[j]` the end in `out` of the
    /// vertices at exactly `j` edges (so `out[..layer_ends[j]]` is the j-ring).
    pub fn layers_into(&mut self, v: u32, k: usize, out: &mut Vec<u32>, layer_ends: &mut Vec<usize>) {
        out.clear();
        layer_ends.clear();
        if v as usize >= self.stamp.len() {
            return;
        }
        let stamp = self.begin();
        self.stamp[v as usize] = stamp;
        out.push(v);
        layer_ends.push(1);
        let mut layer_start = 0;
        for _ in 0..k {
            let layer_end = out.len();
            for i in layer_start..layer_end {
                let u = out[i] as usize;
                for &w in &self.ring[self.offsets[u] as usize..self.offsets[u + 1] as usize] {
                    if self.stamp[w as usize] != stamp {
                        self.stamp[w as usize] = stamp;
                        out.push(w);
                    }
                }
            }
            layer_ends.push(out.len());
            if out.len() == layer_end {
                break;
            }
            layer_start = layer_end;
        }
        // Keep one entry per requested layer even when the component ran out.
        while layer_ends.len() < k + 1 {
            layer_ends.push(out.len());
        }
    }
}

/// What pairing the triangles across their edges gives ([`face_adjacency`]).
struct FaceAdjacency {
    /// Per triangle, the neighbour across each edge or [`NO_FACE`].
    neighbours: Vec<[u32; 3]>,
    /// Every edge once, `(lower, higher)` vertex, ascending.
    unique_edges: Vec<(u32, u32)>,
    n_boundary: usize,
    n_non_manifold: usize,
}

/// Pairs the triangles across their edges: equal edges are made adjacent by a sort; an edge of
/// two triangles pairs them, a non-manifold one pairs the triangles that run it in opposite
/// directions (a consistently oriented sheet), first come first served, and leaves the others
/// unpaired.
fn face_adjacency(triangles: &[[u32; 3]]) -> FaceAdjacency {
    let nf = triangles.len();
    // Edges: (min, max, face, local edge), sorted so that equal edges are adjacent.
    let mut edges: Vec<(u32, u32, u32, u8)> = Vec::with_capacity(3 * nf);
    for (f, t) in triangles.iter().enumerate() {
        for i in 0..3 {
            let (a, b) = (t[i], t[(i + 1) % 3]);
            edges.push((a.min(b), a.max(b), f as u32, i as u8));
        }
    }
    edges.sort_unstable();
    let mut neighbours = vec![[NO_FACE; 3]; nf];
    let (mut n_boundary, mut n_non_manifold) = (0usize, 0usize);
    let mut unique_edges: Vec<(u32, u32)> = Vec::with_capacity(3 * nf / 2 + 1);
    let mut start = 0;
    while start < edges.len() {
        let (a, b) = (edges[start].0, edges[start].1);
        let mut end = start + 1;
        while end < edges.len() && edges[end].0 == a && edges[end].1 == b {
            end += 1;
        }
        unique_edges.push((a, b));
        let group = &edges[start..end];
        match group.len() {
            1 => n_boundary += 1,
            2 => {
                let (f0, e0) = (group[0].2, group[0].3);
                let (f1, e1) = (group[1].2, group[1].3);
                neighbours[f0 as usize][e0 as usize] = f1;
                neighbours[f1 as usize][e1 as usize] = f0;
            }
            _ => {
                n_non_manifold += 1;
                let forward = |&(_, _, f, e): &(u32, u32, u32, u8)| triangles[f as usize][e as usize] == a;
                let mut paired = vec![false; group.len()];
                for i in 0..group.len() {
                    if paired[i] {
                        continue;
                    }
                    if let Some(j) = (i + 1..group.len()).find(|&j| !paired[j] && forward(&group[i]) != forward(&group[j])) {
                        paired[i] = true;
                        paired[j] = true;
                        let (fi, ei) = (group[i].2, group[i].3);
                        let (fj, ej) = (group[j].2, group[j].3);
                        neighbours[fi as usize][ei as usize] = fj;
                        neighbours[fj as usize][ej as usize] = fi;
                    }
                }
            }
        }
        start = end;
    }
    FaceAdjacency { neighbours, unique_edges, n_boundary, n_non_manifold }
}

/// An immutable triangle mesh (mm; positions and normals stored in f32, computed with in f64)
/// with connectivity and spatial indices (method §6).
///
/// Triangles are counter-clockwise seen from outside; face and vertex normals follow that
/// winding. Edge `i` of triangle `t` runs from `t[i]` to `t[(i + 1) % 3]`.
#[derive(Clone)]
pub struct Mesh {
    /// f32 offsets from an origin ([`crate::geometry::positions`]), read back into f64.
    vertices: Positions,
    /// Two bytes an index up to 65,536 vertices ([`Triangles`]).
    triangles: Triangles,
    /// Unit, f32.
    vertex_normals: Vec<[f32; 3]>,
    vertex_face_offsets: Vec<u32>,
    /// Each vertex's triangles, vertex after vertex (two bytes a triangle up to 65,536 of them).
    vertex_faces: Indices,
    /// Built on request ([`Mesh::face_neighbours`]): a recognition never asks, a touch's
    /// simulation does. Shared by clones.
    face_neighbours: Arc<std::sync::OnceLock<Vec<[u32; 3]>>>,
    mean_edge_length: f64,
    aabb: (Point3<f64>, Point3<f64>),
    /// Built on the first query that needs it ([`Mesh::kd_tree`]): a recognition's distances
    /// go through the nearest-vertex grid and the BVH, so only the table's sampling, a
    /// simulation and the scan's patch normals ask (and every distance of the grid's ablation,
    /// `MeshDistance::LocalKdTree`); a pass lets go of the trees it built for the patch normals
    /// ([`Mesh::release_kd_tree`]). Shared by clones.
    kdtree: Arc<KdCell>,
    faces: Arc<FaceBvh>,
    /// The nearest-vertex grid, built on request ([`Mesh::prepare_near_grid`]); shared by clones.
    near: Arc<std::sync::OnceLock<NearGrid>>,
    /// What bounds the local distance from below around each vertex ([`Mesh::local_floor`]),
    /// built on the first screening that asks; shared by clones.
    local_bounds: Arc<std::sync::OnceLock<LocalBounds>>,
}

/// Per vertex `v`, what bounds from below the distance from a point `p` whose nearest vertex
/// is `v` to the triangles around `v` (the local distance, [`Mesh::local_projection`]): with
/// `a = p − v`, every point `q` of a triangle `T` around `v` is within `reach` of `v`, so
/// `|p − q| ≥ |a| − reach`; and `|p − q| ≥ |a · n_T| ≥ |a · n_v| − |a| |n_T ∓ n_v|`, so with
/// `tilt` the largest `min(|n_T − n_v|, |n_T + n_v|)` over those triangles, `|p − q| ≥ |a · n_v|
/// − |a| tilt` (no bound from the planes, `tilt = 2`, around a triangle without a plane).
/// Stored as u16 multiples of a unit, rounded up: a bound only gets looser (by at most
/// `reach_unit`, 1/65,535 of the largest reach, and 2/65,535 times `|a|` for the tilt), and
/// takes 4 bytes per vertex.
#[derive(Clone, Debug, Default)]
struct LocalBounds {
    /// mm per step of `reach`.
    reach_unit: f64,
    reach: Vec<u16>,
    /// In steps of [`TILT_UNIT`].
    tilt: Vec<u16>,
}

/// The step of [`LocalBounds`]'s tilts, which lie in `[0, 2]`.
const TILT_UNIT: f64 = step_for(2.0);

/// A step a little over 1/65,535 of `largest`, so that no value up to it takes more than
/// 65,535 steps ([`steps_up`]).
const fn step_for(largest: f64) -> f64 {
    largest / 65_535.0 * (1.0 + 4.0 * f64::EPSILON)
}

impl LocalBounds {
    fn of(mesh: &Mesh) -> LocalBounds {
        // One pass over the triangles: each one's edges and unit normal once (none for a sliver:
        // its computed plane is not one its points lie in, so it gives no bound), and at each
        // corner the larger of its two edges (the farthest other corner) and the normal's squared
        // difference; then one root per vertex.
        let n = mesh.vertices.len();
        let (mut r2, mut t2) = (vec![0.0f64; n], vec![0.0f64; n]);
        for [i, j, k] in mesh.triangles.iter() {
            let (a, b, c) = (mesh.vertex(i), mesh.vertex(j), mesh.vertex(k));
            let (ab, ac, bc) = ((b - a).norm_squared(), (c - a).norm_squared(), (c - b).norm_squared());
            let cross = (b - a).cross(&(c - a));
            let len = cross.norm();
            let nt = (len > 1e-6 * ab.max(ac).max(bc)).then(|| cross / len);
            for (v, far) in [(i, ab.max(ac)), (j, ab.max(bc)), (k, ac.max(bc))] {
                let (v, nv) = (v as usize, mesh.vertex_normal(v));
                r2[v] = r2[v].max(far);
                t2[v] = t2[v].max(nt.map_or(4.0, |nt| (nt - nv).norm_squared().min((nt + nv).norm_squared())));
            }
        }
        let reach: Vec<f64> = r2.into_iter().map(f64::sqrt).collect();
        let largest = reach.iter().copied().fold(0.0, f64::max);
        let reach_unit = if largest > 0.0 && largest.is_finite() { step_for(largest) } else { 1.0 };
        LocalBounds {
            reach_unit,
            reach: reach.into_iter().map(|r| steps_up(r, reach_unit)).collect(),
            tilt: t2.into_iter().map(|t2| steps_up(t2.sqrt().min(2.0), TILT_UNIT)).collect(),
        }
    }

    /// The reach and tilt of vertex `i`, never below their values.
    #[inline]
    fn at(&self, i: usize) -> (f64, f64) {
        (f64::from(self.reach[i]) * self.reach_unit, f64::from(self.tilt[i]) * TILT_UNIT)
    }
}

/// The fewest steps of `unit` whose product is at least `x` (`x` in `[0, 65,535 unit]`; as
/// many as fit otherwise, and 65,535 for a NaN, the loosest bound).
fn steps_up(x: f64, unit: f64) -> u16 {
    if x.is_nan() {
        return u16::MAX;
    }
    let mut q = (x / unit).ceil().clamp(0.0, 65_535.0);
    // The quotient and the product are rounded: one step more where the product fell below,
    // one fewer where that one is already enough.
    if q * unit < x && q < 65_535.0 {
        q += 1.0;
    } else if q > 0.0 && (q - 1.0) * unit >= x {
        q -= 1.0;
    }
    q as u16
}

impl fmt::Debug for Mesh {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Mesh")
            .field("n_vertices", &self.vertices.len())
            .field("n_triangles", &self.triangles.len())
            .field("mean_edge_length", &self.mean_edge_length)
            .field("aabb", &self.aabb)
            .finish_non_exhaustive()
    }
}

/// The vertices' k-d tree.
type KdTree = ImmutableKdTree<f64, 3>;

/// A mesh's k-d tree, built on demand and shared by the mesh's clones, that can be let go of
/// ([`Mesh::release_kd_tree`]) and is then built again on the next demand. A query holds the
/// tree it started with, so a release never pulls it from under a running query.
#[derive(Default)]
struct KdCell(std::sync::Mutex<Option<Arc<Option<KdTree>>>>);

impl KdCell {
    /// The slot, whether or not a build panicked in another thread (it then holds nothing).
    fn slot(&self) -> std::sync::MutexGuard<'_, Option<Arc<Option<KdTree>>>> {
        self.0.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    /// The tree, built by `build` if there is none (under the lock: one build at a time).
    fn get_or_build(&self, build: impl FnOnce() -> Option<KdTree>) -> Arc<Option<KdTree>> {
        self.slot().get_or_insert_with(|| Arc::new(build())).clone()
    }

    /// The tree, if built.
    fn built(&self) -> Option<Arc<Option<KdTree>>> {
        self.slot().clone()
    }

    /// Lets go of the tree; whether there was one.
    fn release(&self) -> bool {
        self.slot().take().is_some()
    }
}

/// Squared-length threshold factor below which a triangle counts as zero-area: `|e1 × e2| <=
/// ZERO_AREA_REL * (longest edge)²`, i.e. the triangle's smallest angle is numerically zero.
const ZERO_AREA_REL: f64 = 1e-12;

impl Mesh {
    /// Builds a mesh from vertex positions (mm) and triangles, cleaning the input.
    ///
    /// Rounds the positions to f32 offsets from an origin of the mesh (within `2⁻²⁴` of its
    /// extent, [`Positions::round`]), then merges bit-equal vertices, drops faces with a repeated index or zero area and vertices no
    /// face uses; each cleaning step that changed something adds a warning. Errors on an empty
    /// input, a non-finite coordinate or an out-of-range index, naming the element.
    pub fn from_triangles(vertices: Vec<Point3<f64>>, triangles: Vec<[u32; 3]>) -> Result<(Mesh, Vec<String>), MeshError> {
        let mut warnings = Vec::new();
        if vertices.is_empty() {
            return Err(MeshError::Empty { what: "it has no vertices".into() });
        }
        if triangles.is_empty() {
            return Err(MeshError::Empty { what: format!("it has {} vertices but no triangles", vertices.len()) });
        }
        let max = u32::MAX as usize - 1;
        if vertices.len() > max || triangles.len() > max {
            return Err(MeshError::TooLarge { n_vertices: vertices.len(), n_triangles: triangles.len(), max });
        }
        if let Some((i, p)) = vertices.iter().enumerate().find(|(_, p)| !(p.x.is_finite() && p.y.is_finite() && p.z.is_finite())) {
            return Err(MeshError::NonFiniteVertex { vertex: i, x: p.x, y: p.y, z: p.z });
        }
        if let Some((i, p)) = vertices.iter().enumerate().find(|(_, p)| p.coords.iter().any(|c| c.abs() > super::MAX_COORDINATE_MM)) {
            return Err(MeshError::FarVertex { vertex: i, x: p.x, y: p.y, z: p.z });
        }
        for (f, t) in triangles.iter().enumerate() {
            if let Some(&v) = t.iter().find(|&&v| v as usize >= vertices.len()) {
                return Err(MeshError::IndexOutOfRange { face: f, vertex: v, n_vertices: vertices.len() });
            }
        }

        // Round to the mesh's precision ([`crate::geometry::positions`]), once: everything
        // below and everything derived from the mesh sees the rounded positions.
        let rounded = Positions::round(&vertices);
        let n_input = vertices.len();
        drop(vertices);

        // Merge bit-equal positions (-0.0 and 0.0 count as equal).
        let key = |o: &[f32; 3]| [(o[0] + 0.0).to_bits(), (o[1] + 0.0).to_bits(), (o[2] + 0.0).to_bits()];
        let mut first_of: HashMap<[u32; 3], u32> = HashMap::with_capacity(n_input);
        let mut remap: Vec<u32> = Vec::with_capacity(n_input);
        let mut firsts: Vec<u32> = Vec::with_capacity(n_input);
        for (i, o) in rounded.offsets().iter().enumerate() {
            let next = firsts.len() as u32;
            let id = *first_of.entry(key(o)).or_insert(next);
            if id == next {
                firsts.push(i as u32);
            }
            remap.push(id);
        }
        let merged = rounded.pick(&firsts);
        drop(rounded);
        let n_merged = n_input - merged.len();
        if n_merged > 0 {
            warnings.push(format!(
                "merged {n_merged} duplicate vertices (bit-equal positions, once rounded to the mesh's f32 precision) of {n_input}"
            ));
        }

        // Drop degenerate faces.
        let n_input_faces = triangles.len();
        let mut repeated = 0usize;
        let mut zero_area = 0usize;
        let mut kept: Vec<[u32; 3]> = Vec::with_capacity(triangles.len());
        for t in &triangles {
            let t = [remap[t[0] as usize], remap[t[1] as usize], remap[t[2] as usize]];
            if t[0] == t[1] || t[1] == t[2] || t[0] == t[2] {
                repeated += 1;
                continue;
            }
            let (a, b, c) = (merged.at(t[0] as usize), merged.at(t[1] as usize), merged.at(t[2] as usize));
            let cross = (b - a).cross(&(c - a)).norm();
            let longest = (b - a).norm_squared().max((c - b).norm_squared()).max((a - c).norm_squared());
            if cross <= ZERO_AREA_REL * longest {
                zero_area += 1;
                continue;
            }
            kept.push(t);
        }
        if repeated + zero_area > 0 {
            warnings.push(format!(
                "dropped {} degenerate faces of {n_input_faces} ({repeated} with a repeated vertex, {zero_area} with zero area)",
                repeated + zero_area
            ));
        }
        if kept.is_empty() {
            return Err(MeshError::Empty { what: format!("all {n_input_faces} faces are degenerate") });
        }

        // Drop vertices no face uses, so every vertex has a normal and a 1-ring.
        let mut new_index = vec![u32::MAX; merged.len()];
        let mut used: Vec<u32> = Vec::with_capacity(merged.len());
        for t in kept.iter_mut() {
            for v in t.iter_mut() {
                let slot = &mut new_index[*v as usize];
                if *slot == u32::MAX {
                    *slot = used.len() as u32;
                    used.push(*v);
                }
                *v = *slot;
            }
        }
        let compact = merged.pick(&used);
        let n_unused = merged.len() - compact.len();
        if n_unused > 0 {
            warnings.push(format!("dropped {n_unused} vertices that no face uses"));
        }

        let mesh = Self::build(compact, kept, &mut warnings)?;
        Ok((mesh, warnings))
    }

    /// Computes the derived data from clean buffers (no degenerate faces, no unused vertices).
    fn build(vertices: Positions, triangles: Vec<[u32; 3]>, warnings: &mut Vec<String>) -> Result<Mesh, MeshError> {
        let nv = vertices.len();
        let nf = triangles.len();

        let face_normals: Vec<Vector3<f64>> = triangles.iter().map(|t| winding_normal(&vertices, t)).collect();

        // Vertex → incident faces (CSR).
        let mut vertex_face_offsets = vec![0u32; nv + 1];
        for t in &triangles {
            for &v in t {
                vertex_face_offsets[v as usize + 1] += 1;
            }
        }
        for i in 0..nv {
            vertex_face_offsets[i + 1] += vertex_face_offsets[i];
        }
        let mut fill = vertex_face_offsets.clone();
        let mut vertex_faces = vec![0u32; 3 * nf];
        for (f, t) in triangles.iter().enumerate() {
            for &v in t {
                vertex_faces[fill[v as usize] as usize] = f as u32;
                fill[v as usize] += 1;
            }
        }

        // Vertex normals: normalized sum of the unit normals of the incident faces (method §6).
        let mut n_fallback = 0usize;
        let vertex_normals: Vec<[f32; 3]> = (0..nv)
            .map(|v| {
                let faces = &vertex_faces[vertex_face_offsets[v] as usize..vertex_face_offsets[v + 1] as usize];
                let sum: Vector3<f64> = faces.iter().map(|&f| face_normals[f as usize]).sum();
                positions::unit_f32(&sum.try_normalize(1e-12).unwrap_or_else(|| {
                    n_fallback += 1;
                    face_normals[faces[0] as usize]
                }))
            })
            .collect();
        if n_fallback > 0 {
            warnings.push(format!(
                "{n_fallback} vertices have incident face normals that cancel out; they take the normal of one incident face"
            ));
        }

        let FaceAdjacency { unique_edges, n_boundary, n_non_manifold, .. } = face_adjacency(&triangles);
        if n_non_manifold > 0 {
            warnings.push(format!(
                "{n_non_manifold} non-manifold edges (shared by more than two faces); each face keeps at most one oppositely oriented neighbour across them"
            ));
        }
        if n_boundary > 0 {
            log::debug!("mesh has {n_boundary} boundary edges");
        }
        let edge_length_sum: f64 = unique_edges.iter().map(|&(a, b)| (vertices.at(b as usize) - vertices.at(a as usize)).norm()).sum();
        let mean_edge_length = edge_length_sum / unique_edges.len() as f64;

        let triangles = Triangles::of(triangles, vertices.len());
        let faces = FaceBvh::build(&vertices, &triangles);
        let vertex_faces = Indices::of(vertex_faces, nf);
        Ok(Self::assemble(vertices, triangles, vertex_normals, vertex_face_offsets, vertex_faces, mean_edge_length, faces))
    }

    /// The mesh of its stored parts (built here or read back by [`Mesh::from_stored`]): the box
    /// computed from the positions, the k-d tree, the grid and the face neighbours built on
    /// request.
    fn assemble(
        vertices: Positions,
        triangles: Triangles,
        vertex_normals: Vec<[f32; 3]>,
        vertex_face_offsets: Vec<u32>,
        vertex_faces: Indices,
        mean_edge_length: f64,
        faces: FaceBvh,
    ) -> Mesh {
        let first = vertices.get(0).unwrap_or_else(Point3::origin);
        let aabb = vertices.iter().fold((first, first), |(lo, hi), p| (lo.inf(&p), hi.sup(&p)));
        Mesh {
            vertices,
            triangles,
            vertex_normals,
            vertex_face_offsets,
            vertex_faces,
            face_neighbours: Arc::new(std::sync::OnceLock::new()),
            mean_edge_length,
            aabb,
            kdtree: Arc::new(KdCell::default()),
            faces: Arc::new(faces),
            near: Arc::new(std::sync::OnceLock::new()),
            local_bounds: Arc::new(std::sync::OnceLock::new()),
        }
    }

    /// The k-d tree over the vertices, built on the first call after the mesh was made or the
    /// tree released (every later call and every clone shares it). Holds `None` only if kiddo
    /// refuses the points, which its immutable tree never does for fewer than 2⁶⁴ of them; the
    /// queries then scan every vertex.
    fn kd_tree(&self) -> Arc<Option<KdTree>> {
        self.kdtree.get_or_build(|| {
            let points: Vec<[f64; 3]> = self.vertices.iter().map(|p| [p.x, p.y, p.z]).collect();
            ImmutableKdTree::<f64, 3>::new_from_slice(&points).ok()
        })
    }

    /// Whether the k-d tree is built now.
    pub fn has_kd_tree(&self) -> bool {
        self.kdtree.built().is_some()
    }

    /// Lets go of the k-d tree (for this mesh and its clones; a query running meanwhile keeps
    /// its own until it ends): the next query that needs one builds it again, the same tree,
    /// so every answer stays the same. The scan builds one per model for its patch normals
    /// and releases it once the model is scanned, so that a database does not keep 1 MB per
    /// model of trees after it. Whether there was one.
    pub fn release_kd_tree(&self) -> bool {
        self.kdtree.release()
    }

    /// Every vertex by squared distance from `p` (ties by index), nearest first, while `keep`
    /// holds: the k-d tree's answers by brute force (the fallback of [`Mesh::kd_tree`]).
    fn vertices_by_distance(&self, p: &Point3<f64>, keep: impl Fn(f64) -> bool) -> Vec<(u32, f64)> {
        let mut all: Vec<(u32, f64)> =
            self.vertices.iter().enumerate().map(|(i, v)| (i as u32, (v - p).norm_squared())).filter(|&(_, d2)| keep(d2)).collect();
        all.sort_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)));
        all
    }

    /// Loads a mesh file, the format chosen by the extension (`.obj`, `.ply`, `.stl`, any case),
    /// and cleans it as [`Mesh::from_triangles`] does: OBJ with all objects and groups merged and
    /// polygons triangulated; PLY ascii or binary, faces triangulated as fans
    /// ([`mesh_io::read_ply`]); STL ascii or binary ([`mesh_io::read_stl`]). Materials, normals,
    /// colours and texture coordinates are ignored.
    ///
    /// Every error names the file and, where the format allows, the element and its line or
    /// byte offset.
    ///
    /// # Example
    /// ```
    /// # use tactus::geometry::mesh::Mesh;
    /// let path = std::env::temp_dir().join(format!("tactus-doc-{}.ply", std::process::id()));
    /// std::fs::write(&path, "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\n\
    ///     property float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\n\
    ///     end_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n").unwrap();
    /// let (mesh, _warnings) = Mesh::load(&path).unwrap();
    /// assert_eq!((mesh.n_vertices(), mesh.n_triangles()), (3, 1));
    /// # std::fs::remove_file(&path).unwrap();
    /// ```
    pub fn load(path: &Path) -> Result<(Mesh, Vec<String>), MeshError> {
        let bytes = Self::read_file(path)?;
        Self::from_file_bytes(path, &bytes)
    }

    /// The bytes of a mesh file, after checking that its extension names a format ([`Mesh::load`]
    /// in two steps, so that the model cache can hash the bytes before parsing them).
    pub fn read_file(path: &Path) -> Result<Vec<u8>, MeshError> {
        (|| {
            if MeshFormat::from_path(path).is_none() {
                let ext = path.extension().map(|e| e.to_string_lossy().into_owned()).unwrap_or_default();
                return Err(FormatError::UnknownExtension { ext }.into());
            }
            crate::io::read_capped(path, crate::io::MAX_MESH_FILE_BYTES, "mesh file")
                .map_err(|source| MeshError::Io { action: "read the file".into(), source })
        })()
        .map_err(|e| e.in_file(path))
    }

    /// Parses the bytes of the mesh file `path` ([`Mesh::read_file`]) as its extension says.
    pub fn from_file_bytes(path: &Path, bytes: &[u8]) -> Result<(Mesh, Vec<String>), MeshError> {
        Self::parse(path, bytes).map_err(|e| e.in_file(path))
    }

    fn parse(path: &Path, bytes: &[u8]) -> Result<(Mesh, Vec<String>), MeshError> {
        let (vertices, triangles) = match MeshFormat::from_path(path) {
            Some(MeshFormat::Obj) => return Self::parse_obj(bytes),
            Some(MeshFormat::Ply) => mesh_io::read_ply(bytes)?,
            Some(MeshFormat::Stl) => mesh_io::read_stl(bytes)?,
            None => {
                let ext = path.extension().map(|e| e.to_string_lossy().into_owned()).unwrap_or_default();
                return Err(FormatError::UnknownExtension { ext }.into());
            }
        };
        Self::from_triangles(vertices, triangles)
    }

    /// Reads an OBJ file's bytes through tobj (positions as `f64`).
    fn parse_obj(bytes: &[u8]) -> Result<(Mesh, Vec<String>), MeshError> {
        let text = std::str::from_utf8(bytes).map_err(|_| MeshError::Obj { reason: "read error (is it a text OBJ file?)".into() })?;
        // A byte-order mark would glue itself to the first keyword, and that line (a vertex,
        // most often) would be skipped and every index after it shifted.
        let text = text.strip_prefix('\u{feff}').unwrap_or(text);
        let mut reader = BufReader::new(std::io::Cursor::new(positions_and_faces_only(text)));
        let options = tobj::LoadOptions { triangulate: true, single_index: true, ignore_points: true, ignore_lines: true };
        // Materials are irrelevant here; refusing them keeps tobj from opening other files.
        let (models, _materials) =
            tobj::load_obj_buf(&mut reader, &options, |_| Err(tobj::LoadError::GenericFailure)).map_err(|e| MeshError::Obj {
                reason: match e {
                    tobj::LoadError::ReadError => "read error (is it a text OBJ file?)".to_string(),
                    tobj::LoadError::FaceVertexOutOfBounds | tobj::LoadError::FaceParseError => {
                        locate_bad_face(text).unwrap_or_else(|| e.to_string())
                    }
                    tobj::LoadError::PositionParseError | tobj::LoadError::ScalingByZeroError | tobj::LoadError::ColorParseError => {
                        locate_bad_position(text).unwrap_or_else(|| e.to_string())
                    }
                    other => other.to_string(),
                },
            })?;
        let mut vertices: Vec<Point3<f64>> = Vec::new();
        let mut triangles: Vec<[u32; 3]> = Vec::new();
        for model in &models {
            let m = &model.mesh;
            let base = vertices.len();
            if m.positions.len() % 3 != 0 {
                return Err(MeshError::Obj {
                    reason: format!("object '{}' has a position array whose length is not a multiple of 3", model.name),
                });
            }
            vertices.extend(m.positions.chunks_exact(3).map(|c| Point3::new(c[0], c[1], c[2])));
            let n_model = m.positions.len() / 3;
            for (k, t) in m.indices.chunks_exact(3).enumerate() {
                let mut tri = [0u32; 3];
                for (slot, &i) in tri.iter_mut().zip(t) {
                    if i as usize >= n_model {
                        return Err(MeshError::IndexOutOfRange { face: triangles.len() + k, vertex: i, n_vertices: n_model });
                    }
                    *slot = (base + i as usize) as u32;
                }
                triangles.push(tri);
            }
        }
        if vertices.is_empty() {
            return Err(MeshError::Empty { what: "the file has no faces".into() });
        }
        // tobj renumbers vertices in order of use, so name the face rather than the vertex.
        if let Some(bad) = vertices.iter().position(|p| !p.coords.iter().all(|c| c.is_finite())) {
            let face = triangles.iter().position(|t| t.contains(&(bad as u32))).unwrap_or(0);
            let p = vertices[bad];
            return Err(MeshError::Obj {
                reason: format!("face {face} uses a vertex with a non-finite coordinate ({}, {}, {})", p.x, p.y, p.z),
            });
        }
        Self::from_triangles(vertices, triangles)
    }

    /// Writes the mesh as an OBJ file (`v` and `f` lines), atomically: a temporary file in the
    /// same folder, then a rename over `path`.
    pub fn write_obj(&self, path: &Path) -> Result<(), MeshError> {
        self.write_obj_inner(path).map_err(|e| e.in_file(path))
    }

    fn write_obj_inner(&self, path: &Path) -> Result<(), MeshError> {
        let tmp = crate::io::temp_path_beside(path);
        let io = |action: &str| {
            let action = action.to_string();
            move |source| MeshError::Io { action: action.clone(), source }
        };
        let result = (|| {
            let file = std::fs::File::create(&tmp).map_err(io(&format!("create the temporary file {}", tmp.display())))?;
            let mut w = std::io::BufWriter::new(file);
            let write = io("write the temporary file");
            writeln!(w, "# {} vertices, {} triangles (mm)", self.vertices.len(), self.triangles.len()).map_err(&write)?;
            for p in self.vertices.iter() {
                writeln!(w, "v {} {} {}", p.x, p.y, p.z).map_err(&write)?;
            }
            for t in self.triangles.iter() {
                writeln!(w, "f {} {} {}", t[0] + 1, t[1] + 1, t[2] + 1).map_err(&write)?;
            }
            let file = w.into_inner().map_err(|e| MeshError::Io { action: "flush the temporary file".into(), source: e.into_error() })?;
            file.sync_all().map_err(io("sync the temporary file"))?;
            std::fs::rename(&tmp, path).map_err(io("rename the temporary file over the target"))
        })();
        if result.is_err() {
            let _ = std::fs::remove_file(&tmp);
        }
        result
    }

    /// Vertex positions (mm), canonical after cleaning, rounded to the mesh's f32 precision
    /// ([`crate::geometry::positions`]).
    pub fn vertices(&self) -> &Positions {
        &self.vertices
    }

    /// Triangles as vertex indices, counter-clockwise seen from outside.
    pub fn triangles(&self) -> &Triangles {
        &self.triangles
    }

    /// Number of vertices.
    pub fn n_vertices(&self) -> usize {
        self.vertices.len()
    }

    /// Number of triangles.
    pub fn n_triangles(&self) -> usize {
        self.triangles.len()
    }

    /// Position of vertex `v` (mm); `v` must be below [`Mesh::n_vertices`] (indices come from this mesh).
    #[inline]
    pub fn vertex(&self, v: u32) -> Point3<f64> {
        self.vertices.at(v as usize)
    }

    /// The three corner positions of triangle `f` (mm); `f` must be below [`Mesh::n_triangles`].
    #[inline]
    pub fn triangle_points(&self, f: u32) -> [Point3<f64>; 3] {
        let t = self.triangles.at(f as usize);
        [self.vertices.at(t[0] as usize), self.vertices.at(t[1] as usize), self.vertices.at(t[2] as usize)]
    }

    /// Unit normal of triangle `f` (from the winding; `+z` for a triangle without area),
    /// computed when asked: a mesh does not store them.
    pub fn face_normal(&self, f: u32) -> Vector3<f64> {
        winding_normal(&self.vertices, &self.triangles.at(f as usize))
    }

    /// Unit vertex normals: normalized sum of the unit normals of the incident triangles (method
    /// §6), stored as f32.
    pub fn vertex_normals(&self) -> impl ExactSizeIterator<Item = Vector3<f64>> + '_ {
        self.vertex_normals.iter().map(positions::widen)
    }

    /// Unit normal of vertex `v`.
    #[inline]
    pub fn vertex_normal(&self, v: u32) -> Vector3<f64> {
        positions::widen(&self.vertex_normals[v as usize])
    }

    /// Triangles incident to vertex `v`.
    #[inline]
    pub fn vertex_faces(&self, v: u32) -> IndexSlice<'_> {
        let v = v as usize;
        self.vertex_faces.slice(self.vertex_face_offsets[v] as usize..self.vertex_face_offsets[v + 1] as usize)
    }

    /// Vertices sharing an edge with `v` (its 1-ring, without `v`), ascending: the other
    /// corners of its triangles.
    pub fn vertex_neighbours(&self, v: u32) -> Vec<u32> {
        let mut out = Vec::new();
        self.vertex_neighbours_into(v, &mut out);
        out
    }

    /// [`Mesh::vertex_neighbours`] into `out`.
    pub fn vertex_neighbours_into(&self, v: u32, out: &mut Vec<u32>) {
        out.clear();
        for f in self.vertex_faces(v).iter() {
            out.extend(self.triangles.at(f as usize).into_iter().filter(|&w| w != v));
        }
        out.sort_unstable();
        out.dedup();
    }

    /// Every vertex's 1-ring at once, for walking many k-rings ([`RingWalker`]).
    pub fn ring_walker(&self) -> RingWalker {
        let n = self.vertices.len();
        let mut offsets = Vec::with_capacity(n + 1);
        let mut ring = Vec::with_capacity(2 * self.vertex_faces.len());
        let mut one = Vec::new();
        offsets.push(0u32);
        for v in 0..n as u32 {
            self.vertex_neighbours_into(v, &mut one);
            ring.extend_from_slice(&one);
            offsets.push(ring.len() as u32);
        }
        RingWalker { offsets, ring, stamp: vec![0; n], generation: 0 }
    }

    /// For each triangle, the neighbour across edge `i` (from corner `i` to corner `i+1`), or
    /// [`NO_FACE`] on a boundary or an unpaired non-manifold edge. Built on the first call.
    pub fn face_neighbours(&self) -> &[[u32; 3]] {
        self.face_neighbours.get_or_init(|| face_adjacency(&self.triangles.to_vec()).neighbours)
    }

    /// The neighbour of triangle `f` across its edge `edge` (0..3), if any.
    pub fn face_neighbour(&self, f: u32, edge: usize) -> Option<u32> {
        let n = self.face_neighbours()[f as usize][edge];
        (n != NO_FACE).then_some(n)
    }

    /// The k-ring of `v` by breadth-first search over edges: every vertex at most `k` edges
    /// away, `v` first, in BFS order (method §6).
    pub fn ring(&self, v: u32, k: usize) -> Vec<u32> {
        if v as usize >= self.vertices.len() {
            return Vec::new();
        }
        let mut out = vec![v];
        let mut seen = std::collections::HashSet::from([v]);
        let (mut layer_start, mut one) = (0, Vec::new());
        for _ in 0..k {
            let layer_end = out.len();
            for i in layer_start..layer_end {
                self.vertex_neighbours_into(out[i], &mut one);
                for &w in &one {
                    if seen.insert(w) {
                        out.push(w);
                    }
                }
            }
            if out.len() == layer_end {
                break;
            }
            layer_start = layer_end;
        }
        out
    }

    /// The `k` vertices nearest to `p` (Euclidean), nearest first.
    pub fn nearest_vertices(&self, p: &Point3<f64>, k: usize) -> Vec<u32> {
        let Some(k) = NonZeroUsize::new(k) else {
            return Vec::new();
        };
        match self.kd_tree().as_ref() {
            Some(kd) => kd.query(&[p.x, p.y, p.z]).nearest_n::<SquaredEuclidean<f64>>(k).execute().into_iter().map(|r| r.item).collect(),
            None => self.vertices_by_distance(p, |_| true).into_iter().take(k.get()).map(|(v, _)| v).collect(),
        }
    }

    /// The vertex nearest to `p` and its distance, mm: from the nearest-vertex grid where it
    /// covers `p` (once [`Mesh::prepare_near_grid`] built it), else from the k-d tree (the
    /// same answer).
    pub fn nearest_vertex(&self, p: &Point3<f64>) -> (u32, f64) {
        if let Some((v, d2)) = self.near.get().and_then(|g| g.nearest(&self.vertices, p)) {
            return (v, d2.sqrt());
        }
        self.nearest_vertex_kd(p)
    }

    /// [`Mesh::nearest_vertex`] from the k-d tree alone.
    pub fn nearest_vertex_kd(&self, p: &Point3<f64>) -> (u32, f64) {
        match self.kd_tree().as_ref() {
            Some(kd) => {
                let nn = kd.query(&[p.x, p.y, p.z]).nearest_one::<SquaredEuclidean<f64>>().execute();
                (nn.item, nn.distance.max(0.0).sqrt())
            }
            None => self.vertices_by_distance(p, |_| true).first().map_or((0, f64::NAN), |&(v, d2)| (v, d2.max(0.0).sqrt())),
        }
    }

    /// Builds the nearest-vertex grid ([`NearGrid`], cells of 1.5 mean edge lengths in a band
    /// of four cells) if it is not built yet, and returns it. Until then every nearest-vertex
    /// query goes to the k-d tree; the answers are the same either way.
    pub fn prepare_near_grid(&self) -> &NearGrid {
        self.near.get_or_init(|| match self.kd_tree().as_ref() {
            Some(kd) => NearGrid::build(&self.vertices, kd, NearGridParams::for_edge_length(self.mean_edge_length)),
            None => NearGrid::empty(),
        })
    }

    /// Builds what a recognition's queries otherwise build on their first use: the triangles'
    /// BVH (a query outside the grid's band, a ray) and the local distance's per-vertex bounds
    /// ([`Mesh::local_floor`]), so that no later query pays for them (a server's warm-up;
    /// `tactus bench --warm`). Every answer is the same either way.
    pub fn prepare_queries(&self) {
        let _ = self.faces.tree(&self.vertices, &self.triangles);
        let _ = self.local_bounds.get_or_init(|| LocalBounds::of(self));
    }

    /// The nearest-vertex grid, if built.
    pub fn near_grid(&self) -> Option<&NearGrid> {
        self.near.get()
    }

    /// Takes a nearest-vertex grid built earlier for this mesh (read from the table cache),
    /// after checking that it indexes this mesh ([`NearGrid::check`]). A grid already in place
    /// stays.
    pub fn install_near_grid(&self, grid: NearGrid) -> Result<(), String> {
        grid.check(self.vertices.len())?;
        let _ = self.near.set(grid);
        Ok(())
    }

    /// What this mesh holds in memory, bytes, by part: the geometry (positions, triangles and
    /// vertex normals: f32, u16 or u32, f32), the adjacency, the k-d tree once built (estimated from its points:
    /// coordinates and item per point), the BVH over clusters of triangles, and the
    /// nearest-vertex grid once built.
    pub fn memory(&self) -> MeshMemory {
        fn bytes<T>(v: &[T]) -> usize {
            std::mem::size_of_val(v)
        }
        MeshMemory {
            geometry: self.vertices.heap_bytes() + self.triangles.heap_bytes() + bytes(&self.vertex_normals),
            adjacency: bytes(&self.vertex_face_offsets)
                + self.vertex_faces.heap_bytes()
                + self.face_neighbours.get().map_or(0, |n| bytes(n)),
            kd_tree: self
                .kdtree
                .built()
                .and_then(|kd| kd.as_ref().as_ref().map(|kd| kd.size() * (3 * std::mem::size_of::<f64>() + std::mem::size_of::<u64>())))
                .unwrap_or(0),
            bvh: self.faces.heap_bytes(),
            near_grid: self.near.get().map_or(0, NearGrid::heap_bytes),
            local_bounds: self.local_bounds.get().map_or(0, |b| bytes(&b.reach) + bytes(&b.tilt)),
        }
    }

    /// Distance from `p` to the triangles around its nearest vertex, and the closest point and
    /// face found there. Exact whenever the closest surface point lies on one of those
    /// triangles, as it does for points near the surface (the registration's case); an upper
    /// bound otherwise. Much cheaper than [`Mesh::project_point`].
    ///
    /// Once the nearest-vertex grid is built ([`Mesh::prepare_near_grid`]), a point outside
    /// its band (more than four cells from every vertex, a placement far from fitting) gets
    /// the exact projection ([`Mesh::project_point`], never more than the local value): a k-d
    /// tree query from far away visits many leaves, the BVH few.
    #[inline]
    pub fn local_projection(&self, p: &Point3<f64>) -> MeshProjection {
        match self.local_vertex(p) {
            Some(v) => self.projection_around(p, v),
            None => self.project_point(p),
        }
    }

    /// The vertex whose triangles a local projection of `p` searches: the grid's nearest vertex
    /// in its band, the k-d tree's before the grid is built; `None` off the band (the exact
    /// projection's case).
    #[inline]
    fn local_vertex(&self, p: &Point3<f64>) -> Option<u32> {
        match self.near.get() {
            Some(grid) => grid.nearest(&self.vertices, p).map(|(v, _)| v),
            None => Some(self.nearest_vertex_kd(p).0),
        }
    }

    /// [`Mesh::local_projection`] of a point whose distance matters only below `cap`, mm (a
    /// term of a bounded sum): the same projection when [`Mesh::local_projection`]'s distance is
    /// below `cap`, and `None` exactly when it is not. Only a point outside the grid's band
    /// gains: its exact projection starts the BVH's search at `cap`
    /// ([`Mesh::project_point_below`]).
    #[inline]
    pub fn local_projection_below(&self, p: &Point3<f64>, cap: f64) -> Option<MeshProjection> {
        match self.local_vertex(p) {
            Some(v) => Some(self.projection_around(p, v)).filter(|q| q.distance < cap || q.distance.is_nan()),
            None => self.project_point_below(p, cap),
        }
    }

    /// A lower bound of [`Mesh::local_projection`]'s distance of `p` that costs only the nearest
    /// vertex (see [`LocalBounds`]), and that vertex, for [`Mesh::local_projection_from`] to
    /// finish the query without looking it up again. Off the grid's band, `0` and no vertex
    /// (the exact projection's case). The bound is lowered by a relative `1e-9` and `1e-9` mm,
    /// far above the rounding of either side, so that it stays below the computed distance.
    #[inline]
    pub fn local_floor(&self, p: &Point3<f64>) -> (Option<u32>, f64) {
        let found = match self.near.get() {
            Some(grid) => grid.nearest(&self.vertices, p),
            None => {
                let (v, d) = self.nearest_vertex_kd(p);
                Some((v, d * d))
            }
        };
        let Some((v, d2)) = found else { return (None, 0.0) };
        let b = self.local_bounds.get_or_init(|| LocalBounds::of(self));
        let (i, a) = (v as usize, p - self.vertex(v));
        let d = d2.max(0.0).sqrt();
        let (reach, tilt) = b.at(i);
        let lb = (d - reach).max(a.dot(&self.vertex_normal(v)).abs() - d * tilt);
        (Some(v), (lb * (1.0 - 1e-9) - 1e-9).max(0.0))
    }

    /// [`Mesh::local_projection_below`] (or, with an infinite `cap`, [`Mesh::local_projection`])
    /// of a point whose nearest vertex [`Mesh::local_floor`] gave: the same answer.
    #[inline]
    pub fn local_projection_from(&self, p: &Point3<f64>, vertex: Option<u32>, cap: f64) -> Option<MeshProjection> {
        match vertex {
            Some(v) => Some(self.projection_around(p, v)).filter(|q| q.distance < cap || q.distance.is_nan()),
            None if cap.is_finite() => self.project_point_below(p, cap),
            None => Some(self.project_point(p)),
        }
    }

    /// [`Mesh::local_projection`] without the grid: the nearest vertex from the k-d tree for
    /// every point (to measure what the grid saves).
    pub fn local_projection_kd(&self, p: &Point3<f64>) -> MeshProjection {
        self.projection_around(p, self.nearest_vertex_kd(p).0)
    }

    /// The closest point to `p` on the triangles around vertex `v`.
    // Marked `#[inline]`, as are the local query's other small functions: the `dev` profile
    // compiles the crate in many codegen units, and a function is inlined into another unit
    // only when marked (1.2 × per touch: BENCHMARKS.md, the twenty-seventh round).
    #[inline]
    fn projection_around(&self, p: &Point3<f64>, v: u32) -> MeshProjection {
        let faces = self.vertex_faces(v);
        let mut best = MeshProjection { point: self.vertex(v), face: faces.first().unwrap_or(0), distance: f64::INFINITY };
        // Compared in squares first: the root is monotone, so a face no nearer in square is no
        // nearer, and only a nearer one pays for its root (the same face and distance, bit for
        // bit, as comparing the distances themselves).
        let mut best_sq = f64::INFINITY;
        faces.for_each(|f| {
            let [a, b, c] = self.triangle_points(f);
            let q = closest_point_on_triangle(p, &a, &b, &c);
            let sq = (q - p).norm_squared();
            if sq < best_sq {
                let d = sq.sqrt();
                if d < best.distance {
                    best = MeshProjection { point: q, face: f, distance: d };
                    best_sq = sq;
                }
            }
        });
        if !best.distance.is_finite() {
            best.distance = (best.point - p).norm();
        }
        best
    }

    /// The vertices within `radius` (mm, inclusive) of `p`, nearest first.
    pub fn vertices_within(&self, p: &Point3<f64>, radius: f64) -> Vec<u32> {
        if radius.is_nan() || radius < 0.0 {
            return Vec::new();
        }
        match self.kd_tree().as_ref() {
            Some(kd) => {
                let at = [p.x, p.y, p.z];
                let found = kd.query(&at).within::<SquaredEuclidean<f64>>(radius * radius).unsorted().execute();
                if found.iter().any(|r| r.distance.is_nan()) {
                    return kd.query(&at).within::<SquaredEuclidean<f64>>(radius * radius).execute().into_iter().map(|r| r.item).collect();
                }
                // The tree's sorted answer is these, in this order, sorted stably by distance:
                // so by the distance's bits (a squared distance is never negative, and such
                // numbers order as their bits) and then their place here. One unstable sort of
                // plain integers does that faster (the scan's patch frames).
                let mut keyed: Vec<(u64, u32, u32)> =
                    found.iter().enumerate().map(|(i, r)| (r.distance.to_bits(), i as u32, r.item)).collect();
                keyed.sort_unstable();
                keyed.into_iter().map(|k| k.2).collect()
            }
            None => self.vertices_by_distance(p, |d2| d2 <= radius * radius).into_iter().map(|(v, _)| v).collect(),
        }
    }

    /// Closest point on the surface to `p`, its triangle and the unsigned distance (mm): the
    /// closest triangle in f64 ([`FaceBvh::project`]). A non-finite `p` gives a NaN distance.
    pub fn project_point(&self, p: &Point3<f64>) -> MeshProjection {
        let c = self.faces.project(&self.vertices, &self.triangles, p);
        MeshProjection { point: c.point, face: c.face, distance: c.distance }
    }

    /// [`Mesh::project_point`] of a point whose distance matters only below `cap`, mm: the same
    /// projection when its distance is below `cap`, `None` exactly when it is not
    /// ([`FaceBvh::project_below`]: the search prunes from `cap` on). A non-finite `p` gives a
    /// NaN distance.
    pub fn project_point_below(&self, p: &Point3<f64>, cap: f64) -> Option<MeshProjection> {
        let c = self.faces.project_below(&self.vertices, &self.triangles, p, cap)?;
        Some(MeshProjection { point: c.point, face: c.face, distance: c.distance })
    }

    /// First hit of the ray `origin + t dir`, `t >= 0`, with the surface (either side), if any.
    pub fn cast_ray(&self, origin: &Point3<f64>, dir: &Vector3<f64>) -> Option<RayHit> {
        let dir_ok = dir.iter().all(|c| c.is_finite()) && dir.norm_squared() > 0.0;
        if !dir_ok || !origin.coords.iter().all(|c| c.is_finite()) {
            return None;
        }
        let (face, t) = self.faces.cast_ray(&self.vertices, &self.triangles, origin, dir)?;
        Some(RayHit { t, face, point: origin + dir * t })
    }

    /// Mean length of the unique edges (mm).
    pub fn mean_edge_length(&self) -> f64 {
        self.mean_edge_length
    }

    /// Axis-aligned bounding box `(min, max)` (mm).
    pub fn aabb(&self) -> (Point3<f64>, Point3<f64>) {
        self.aabb
    }

    /// Length of the bounding-box diagonal (mm).
    pub fn diagonal(&self) -> f64 {
        (self.aabb.1 - self.aabb.0).norm()
    }

    /// Interpolated unit normal at `point` in triangle `face`: barycentric blend of the corner
    /// vertex normals (the face normal if the blend vanishes). `None` if `face` is out of range.
    pub fn surface_point_frame(&self, face: u32, point: &Point3<f64>) -> Option<Vector3<f64>> {
        let t = self.triangles.get(face as usize)?;
        let [a, b, c] = self.triangle_points(face);
        let w = barycentric(point, &a, &b, &c);
        let n = self.vertex_normal(t[0]) * w[0] + self.vertex_normal(t[1]) * w[1] + self.vertex_normal(t[2]) * w[2];
        Some(n.try_normalize(1e-12).unwrap_or_else(|| self.face_normal(face)))
    }
}

/// The OBJ text with what tactus ignores removed before tobj sees it: `vt`/`vn` lines become
/// empty (line numbers stay), continued lines are joined ([`obj_lines`]) and face corners keep
/// only their vertex index. tobj 4.0.5 computes
/// `vt * 2 + 1` and `vn * 3 + 2` unchecked, so a huge texture or normal index made it overflow
/// (found by `tactus fuzz --target obj`).
fn positions_and_faces_only(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    for (_, line, physical) in obj_lines(text) {
        let trimmed = line.trim_start();
        let mut words = trimmed.split_whitespace();
        match words.next() {
            Some("vt" | "vn" | "vp") => {}
            Some("f") => {
                out.push('f');
                for w in words {
                    out.push(' ');
                    out.push_str(w.split('/').next().unwrap_or(""));
                }
            }
            _ => out.push_str(&line),
        }
        // One line out for each line in, so that tobj's count of lines stays the file's.
        for _ in 0..physical {
            out.push('\n');
        }
    }
    out
}

/// The logical lines of an OBJ text: a vertex or face line ending in `\` continues on the next
/// (the format's line continuation, which tobj does not read; every such line failed to parse
/// before, so no stored mesh changes). Other lines are taken as they are: a comment or a name
/// may end in a backslash (`# C:\models\`). Each with its first line's number (from 1) and how
/// many lines of the text it took.
fn obj_lines(text: &str) -> impl Iterator<Item = (usize, std::borrow::Cow<'_, str>, usize)> {
    let mut lines = text.lines().enumerate();
    std::iter::from_fn(move || {
        let (i, first) = lines.next()?;
        let continues = matches!(first.split_whitespace().next(), Some("v" | "f"));
        let Some(head) = first.trim_end().strip_suffix('\\').filter(|_| continues) else {
            return Some((i + 1, std::borrow::Cow::Borrowed(first), 1));
        };
        let mut joined = head.to_string();
        let mut count = 1;
        for (_, next) in lines.by_ref() {
            count += 1;
            joined.push(' ');
            match next.trim_end().strip_suffix('\\') {
                Some(head) => joined.push_str(head),
                None => {
                    joined.push_str(next);
                    break;
                }
            }
        }
        Some((i + 1, std::borrow::Cow::Owned(joined), count))
    })
}

/// The first vertex line of an OBJ text that is not `v x y z` (optionally `w`, or a colour
/// `r g b`): its line number and what it holds.
fn locate_bad_position(text: &str) -> Option<String> {
    for (line_no, line, _) in obj_lines(text) {
        let mut words = line.split_whitespace();
        if words.next() != Some("v") {
            continue;
        }
        let rest: Vec<&str> = words.collect();
        let numbers = rest.iter().all(|w| w.parse::<f64>().is_ok());
        if !numbers || !matches!(rest.len(), 3 | 4 | 6) {
            return Some(format!("line {line_no}: a vertex is `v x y z` (3 numbers), this one is '{}'", line.trim()));
        }
        // A fourth number is a homogeneous weight, which divides the position.
        if rest.len() == 4 && rest[3].parse::<f64>().is_ok_and(|w| w == 0.0) {
            return Some(format!(
                "line {line_no}: the vertex's weight w (its fourth number) is 0, which puts it at infinity: '{}'",
                line.trim()
            ));
        }
    }
    None
}

/// The first `f` line of an OBJ text with an unparsable or out-of-range vertex index,
/// described, to sharpen tobj's bare message.
fn locate_bad_face(text: &str) -> Option<String> {
    let mut n_vertices: i64 = 0;
    for (line_no, line, _) in obj_lines(text) {
        let mut words = line.split_whitespace();
        match words.next() {
            Some("v") => n_vertices += 1,
            Some("f") => {
                for w in words {
                    let first = w.split('/').next().unwrap_or("");
                    let Ok(i) = first.parse::<i64>() else {
                        return Some(format!("line {line_no}: cannot read the vertex index in '{w}'"));
                    };
                    let resolved = if i < 0 { n_vertices + 1 + i } else { i };
                    if resolved < 1 || resolved > n_vertices {
                        return Some(format!(
                            "line {line_no}: face references vertex {i} but only {n_vertices} vertices are defined before it (OBJ indices start at 1)"
                        ));
                    }
                }
            }
            _ => {}
        }
    }
    None
}

/// Barycentric coordinates of the projection of `p` onto the plane of triangle `abc`, clamped
/// to the triangle and renormalized.
fn barycentric(p: &Point3<f64>, a: &Point3<f64>, b: &Point3<f64>, c: &Point3<f64>) -> [f64; 3] {
    let q = closest_point_on_triangle(p, a, b, c);
    let (v0, v1, v2) = (b - a, c - a, q - a);
    let (d00, d01, d11) = (v0.dot(&v0), v0.dot(&v1), v1.dot(&v1));
    let (d20, d21) = (v2.dot(&v0), v2.dot(&v1));
    let denom = d00 * d11 - d01 * d01;
    if denom.is_nan() || denom.abs() == 0.0 {
        return [1.0 / 3.0; 3];
    }
    let v = ((d11 * d20 - d01 * d21) / denom).clamp(0.0, 1.0);
    let w = ((d00 * d21 - d01 * d20) / denom).clamp(0.0, 1.0);
    let u = (1.0 - v - w).max(0.0);
    let s = u + v + w;
    [u / s, v / s, w / s]
}

/// The unit normal of triangle `t` from its winding (`+z` for a triangle without area).
fn winding_normal(vertices: &(impl VertexPositions + ?Sized), t: &[u32; 3]) -> Vector3<f64> {
    let (a, b, c) = (vertices.at(t[0] as usize), vertices.at(t[1] as usize), vertices.at(t[2] as usize));
    (b - a).cross(&(c - a)).try_normalize(0.0).unwrap_or_else(Vector3::z)
}

/// Closest point to `p` on the triangle `abc`, in f64 (Ericson, Real-Time Collision Detection §5.1.5).
#[inline]
pub fn closest_point_on_triangle(p: &Point3<f64>, a: &Point3<f64>, b: &Point3<f64>, c: &Point3<f64>) -> Point3<f64> {
    let ab = b - a;
    let ac = c - a;
    let ap = p - a;
    let d1 = ab.dot(&ap);
    let d2 = ac.dot(&ap);
    if d1 <= 0.0 && d2 <= 0.0 {
        return *a;
    }
    let bp = p - b;
    let d3 = ab.dot(&bp);
    let d4 = ac.dot(&bp);
    if d3 >= 0.0 && d4 <= d3 {
        return *b;
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        return a + ab * (d1 / (d1 - d3));
    }
    let cp = p - c;
    let d5 = ab.dot(&cp);
    let d6 = ac.dot(&cp);
    if d6 >= 0.0 && d5 <= d6 {
        return *c;
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        return a + ac * (d2 / (d2 - d6));
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        return b + (c - b) * ((d4 - d3) / ((d4 - d3) + (d5 - d6)));
    }
    let denom = 1.0 / (va + vb + vc);
    a + ab * (vb * denom) + ac * (vc * denom)
}

#[cfg(test)]
pub(crate) mod test_shapes {
    //! Tessellated closed-form shapes shared by the geometry tests.
    use super::*;

    /// Geodesic sphere: each icosahedron face split into `m²` triangles, vertices pushed onto
    /// the sphere of radius `r` about the origin (10 m² + 2 vertices after merging).
    pub fn icosphere(r: f64, m: usize) -> Mesh {
        let (verts, tris) = icosphere_buffers(r, m);
        Mesh::from_triangles(verts, tris).expect("icosphere builds").0
    }

    /// Unmerged buffers of [`icosphere`]: shared edge vertices are repeated bit-equal.
    pub fn icosphere_buffers(r: f64, m: usize) -> (Vec<Point3<f64>>, Vec<[u32; 3]>) {
        let t = (1.0 + 5f64.sqrt()) / 2.0;
        let base = [
            [-1.0, t, 0.0],
            [1.0, t, 0.0],
            [-1.0, -t, 0.0],
            [1.0, -t, 0.0],
            [0.0, -1.0, t],
            [0.0, 1.0, t],
            [0.0, -1.0, -t],
            [0.0, 1.0, -t],
            [t, 0.0, -1.0],
            [t, 0.0, 1.0],
            [-t, 0.0, -1.0],
            [-t, 0.0, 1.0],
        ];
        let faces: [[usize; 3]; 20] = [
            [0, 11, 5],
            [0, 5, 1],
            [0, 1, 7],
            [0, 7, 10],
            [0, 10, 11],
            [1, 5, 9],
            [5, 11, 4],
            [11, 10, 2],
            [10, 7, 6],
            [7, 1, 8],
            [3, 9, 4],
            [3, 4, 2],
            [3, 2, 6],
            [3, 6, 8],
            [3, 8, 9],
            [4, 9, 5],
            [2, 4, 11],
            [6, 2, 10],
            [8, 6, 7],
            [9, 8, 1],
        ];
        let p = |i: usize| Vector3::new(base[i][0], base[i][1], base[i][2]);
        let mut verts = Vec::new();
        let mut tris = Vec::new();
        for f in faces {
            let (a, b, c) = (p(f[0]), p(f[1]), p(f[2]));
            let first = verts.len() as u32;
            // Row i (0..=m) has m - i + 1 points; point (i, j) = a*(m-i-j) + b*j + c*i.
            let mut row_start = Vec::new();
            for i in 0..=m {
                row_start.push(verts.len() as u32 - first);
                for j in 0..=(m - i) {
                    let k = m - i - j;
                    // Sum the nonzero terms in corner order so shared edges are bit-equal.
                    let mut s = Vector3::zeros();
                    for (w, v) in [(k, a), (j, b), (i, c)] {
                        if w > 0 {
                            s += v * (w as f64);
                        }
                    }
                    let s = s / (m as f64);
                    verts.push(Point3::from(s.normalize() * r));
                }
            }
            let idx = |i: usize, j: usize| first + row_start[i] + j as u32;
            for i in 0..m {
                for j in 0..(m - i) {
                    tris.push([idx(i, j), idx(i, j + 1), idx(i + 1, j)]);
                    if j + 1 < m - i {
                        tris.push([idx(i, j + 1), idx(i + 1, j + 1), idx(i + 1, j)]);
                    }
                }
            }
        }
        (verts, tris)
    }

    /// Flat `n × n`-quad grid in z = 0 over `[0, size]²`, normals +z (an open surface).
    pub fn grid(size: f64, n: usize) -> Mesh {
        let mut verts = Vec::new();
        for i in 0..=n {
            for j in 0..=n {
                verts.push(Point3::new(size * j as f64 / n as f64, size * i as f64 / n as f64, 0.0));
            }
        }
        let id = |i: usize, j: usize| (i * (n + 1) + j) as u32;
        let mut tris = Vec::new();
        for i in 0..n {
            for j in 0..n {
                tris.push([id(i, j), id(i, j + 1), id(i + 1, j + 1)]);
                tris.push([id(i, j), id(i + 1, j + 1), id(i + 1, j)]);
            }
        }
        Mesh::from_triangles(verts, tris).expect("grid builds").0
    }

    /// Torus about the z axis, major radius `big_r`, tube radius `small_r`, `nu × nv` quads.
    pub fn torus(big_r: f64, small_r: f64, nu: usize, nv: usize) -> Mesh {
        let mut verts = Vec::new();
        for i in 0..nu {
            let u = std::f64::consts::TAU * i as f64 / nu as f64;
            for j in 0..nv {
                let v = std::f64::consts::TAU * j as f64 / nv as f64;
                let rho = big_r + small_r * v.cos();
                verts.push(Point3::new(rho * u.cos(), rho * u.sin(), small_r * v.sin()));
            }
        }
        let id = |i: usize, j: usize| ((i % nu) * nv + (j % nv)) as u32;
        let mut tris = Vec::new();
        for i in 0..nu {
            for j in 0..nv {
                tris.push([id(i, j), id(i + 1, j), id(i + 1, j + 1)]);
                tris.push([id(i, j), id(i + 1, j + 1), id(i, j + 1)]);
            }
        }
        Mesh::from_triangles(verts, tris).expect("torus builds").0
    }

    /// Ellipsoid with semi-axes `(a, b, c)`: the geodesic sphere scaled per axis.
    pub fn ellipsoid(a: f64, b: f64, c: f64, m: usize) -> Mesh {
        let (verts, tris) = icosphere_buffers(1.0, m);
        let verts = verts.into_iter().map(|p| Point3::new(a * p.x, b * p.y, c * p.z)).collect();
        Mesh::from_triangles(verts, tris).expect("ellipsoid builds").0
    }
}

#[cfg(test)]
mod tests {
    use super::test_shapes::*;
    use super::*;

    fn tmp_path(name: &str) -> PathBuf {
        crate::io::test_scratch("mesh").join(name)
    }

    fn tetrahedron() -> (Vec<Point3<f64>>, Vec<[u32; 3]>) {
        let v = vec![Point3::new(0.0, 0.0, 0.0), Point3::new(1.0, 0.0, 0.0), Point3::new(0.0, 1.0, 0.0), Point3::new(0.0, 0.0, 1.0)];
        let t = vec![[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2]];
        (v, t)
    }

    /// A bound's steps are the fewest whose product is at least the value, and never more than
    /// a u16 holds.
    #[test]
    fn steps_up_never_rounds_a_bound_down() {
        let unit = step_for(3.7);
        assert_eq!(steps_up(0.0, unit), 0);
        assert_eq!(steps_up(3.7, unit), 65_535);
        assert_eq!(steps_up(f64::NAN, unit), u16::MAX);
        assert_eq!(steps_up(1e9, unit), u16::MAX);
        let mut x = 0.0;
        for k in 0..20_000 {
            x += 1.7e-4 + 1e-9 * f64::from(k % 7);
            if x > 3.7 {
                break;
            }
            let q = steps_up(x, unit);
            assert!(f64::from(q) * unit >= x, "{x}: {q} steps");
            assert!(q == 0 || f64::from(q - 1) * unit < x, "{x}: {q} steps, one fewer would do");
            // Exactly on a step: that step.
            assert_eq!(steps_up(f64::from(q) * unit, unit), q, "{x}");
        }
        assert!(f64::from(steps_up(2.0, TILT_UNIT)) * TILT_UNIT >= 2.0);
    }

    #[test]
    fn mesh_is_send_sync_and_clone() {
        fn check<T: Send + Sync + Clone>() {}
        check::<Mesh>();
    }

    /// Positions that differ only below the mesh's f32 precision are one vertex: the rounding
    /// comes before the merging, so the mesh has no edge of length 0.
    #[test]
    fn positions_equal_once_rounded_to_f32_are_merged() {
        let a = Point3::new(10.0, 0.0, 0.0);
        let vertices =
            vec![Point3::origin(), a, Point3::new(0.0, 10.0, 0.0), a + Vector3::new(1e-7, 0.0, 0.0), Point3::new(0.0, 0.0, 10.0)];
        let (mesh, warnings) = Mesh::from_triangles(vertices, vec![[0, 1, 2], [0, 4, 3]]).unwrap();
        assert_eq!(mesh.n_vertices(), 4);
        assert_eq!(mesh.triangles().to_vec(), [[0, 1, 2], [0, 3, 1]]);
        assert_eq!(warnings, ["merged 1 duplicate vertices (bit-equal positions, once rounded to the mesh's f32 precision) of 5"]);
        assert_eq!(mesh.vertex(1), a);
    }

    #[test]
    fn icosphere_merges_duplicates_and_is_closed_manifold() {
        let (verts, tris) = icosphere_buffers(33.0, 8);
        let n_input = verts.len();
        let (mesh, warnings) = Mesh::from_triangles(verts, tris).unwrap();
        assert_eq!(mesh.n_vertices(), 10 * 64 + 2);
        assert_eq!(mesh.n_triangles(), 20 * 64);
        assert_eq!(warnings.len(), 1, "{warnings:?}");
        assert!(warnings[0].contains(&format!("merged {} duplicate", n_input - mesh.n_vertices())));
        // Closed 2-manifold: every edge has a neighbour, and neighbourhood is symmetric.
        for (f, nb) in mesh.face_neighbours().iter().enumerate() {
            for &g in nb {
                assert_ne!(g, NO_FACE);
                assert!(mesh.face_neighbours()[g as usize].contains(&(f as u32)));
            }
        }
        // Euler: V - E + F = 2.
        let n_edges: usize = (0..mesh.n_vertices() as u32).map(|v| mesh.vertex_neighbours(v).len()).sum::<usize>() / 2;
        assert_eq!(mesh.n_vertices() as i64 - n_edges as i64 + mesh.n_triangles() as i64, 2);
        // Outward normals on a sphere about the origin.
        for (v, n) in mesh.vertex_normals().enumerate() {
            let radial = mesh.vertex(v as u32).coords.normalize();
            assert!(n.dot(&radial) > 0.999, "vertex {v}");
        }
        for f in 0..mesh.n_triangles() as u32 {
            let n = mesh.face_normal(f);
            let [a, b, c] = mesh.triangle_points(f);
            assert!(n.dot(&((a.coords + b.coords + c.coords) / 3.0).normalize()) > 0.99);
        }
        let d = mesh.diagonal();
        assert!((d - 66.0 * 3f64.sqrt()).abs() < 1e-9, "{d}");
    }

    /// A mesh with a boundary and a non-manifold edge: a fan of four triangles around edge
    /// 0-1 and a square beside it.
    fn fan_and_square() -> Mesh {
        let v = vec![
            Point3::new(0.0, 0.0, 0.0),
            Point3::new(1.0, 0.0, 0.0),
            Point3::new(0.5, 1.0, 0.0),
            Point3::new(0.5, -1.0, 0.0),
            Point3::new(0.5, 0.0, 1.0),
            Point3::new(0.5, 0.0, -1.0),
            Point3::new(2.0, 1.0, 0.0),
        ];
        let t = vec![[0, 1, 2], [1, 0, 3], [0, 1, 4], [1, 0, 5], [1, 6, 2]];
        Mesh::from_triangles(v, t).unwrap().0
    }

    #[test]
    fn one_rings_are_the_ascending_other_corners_and_every_walk_agrees() {
        for mesh in [icosphere(10.0, 5), fan_and_square()] {
            // The rings from the edges, as the mesh once stored them.
            let mut edges: Vec<(u32, u32)> =
                mesh.triangles().iter().flat_map(|t| (0..3).map(move |i| (t[i].min(t[(i + 1) % 3]), t[i].max(t[(i + 1) % 3])))).collect();
            edges.sort_unstable();
            edges.dedup();
            let mut rings = vec![Vec::new(); mesh.n_vertices()];
            for &(a, b) in &edges {
                rings[a as usize].push(b);
                rings[b as usize].push(a);
            }
            let mut walker = mesh.ring_walker();
            let (mut out, mut ends) = (Vec::new(), Vec::new());
            for v in 0..mesh.n_vertices() as u32 {
                assert_eq!(mesh.vertex_neighbours(v), rings[v as usize], "vertex {v}");
                assert_eq!(walker.neighbours(v), rings[v as usize].as_slice());
                for k in 0..4 {
                    walker.layers_into(v, k, &mut out, &mut ends);
                    assert_eq!(out, mesh.ring(v, k), "vertex {v}, {k}-ring");
                    assert_eq!(ends.len(), k + 1);
                    assert_eq!(mesh.ring(v, k.saturating_sub(1)).len(), ends[k.saturating_sub(1)]);
                }
            }
        }
        let mesh = fan_and_square();
        assert_eq!(mesh.vertex_neighbours(0), vec![1, 2, 3, 4, 5]);
        assert_eq!(mesh.vertex_neighbours(6), vec![1, 2]);
        // The non-manifold edge 0-1 pairs oppositely oriented faces, first come first served.
        assert_eq!(mesh.face_neighbours()[0], [1, 4, NO_FACE]);
        assert_eq!(mesh.face_neighbours()[2], [3, NO_FACE, NO_FACE]);
        // Offsets in four bytes, the vertices' 15 triangles in two (5 triangles), the face
        // neighbours in twelve a triangle.
        assert_eq!(mesh.memory().adjacency, 4 * 8 + 2 * 15 + 12 * 5, "the face neighbours count once built");
    }

    #[test]
    fn rings_grow_like_a_hexagonal_lattice() {
        let mesh = icosphere(33.0, 16);
        // A valence-6 vertex far from the 12 icosahedron corners: ring sizes 1, 7, 19, 37.
        let v = (0..mesh.n_vertices() as u32)
            .find(|&v| {
                let ring = mesh.ring(v, 3);
                ring.iter().all(|&w| mesh.vertex_neighbours(w).len() == 6)
            })
            .unwrap();
        for (k, expected) in [(0, 1), (1, 7), (2, 19), (3, 37)] {
            assert_eq!(mesh.ring(v, k).len(), expected);
        }
        let ring1 = mesh.ring(v, 1);
        assert_eq!(ring1[0], v);
        let mut a: Vec<u32> = ring1[1..].to_vec();
        let mut b: Vec<u32> = mesh.vertex_neighbours(v).to_vec();
        a.sort();
        b.sort();
        assert_eq!(a, b);
        assert_eq!(mesh.vertex_faces(v).len(), 6);
    }

    #[test]
    fn kd_tree_queries_agree_with_brute_force() {
        let mesh = icosphere(33.0, 12);
        let p = Point3::new(10.0, -20.0, 25.0);
        let mut by_dist: Vec<(f64, u32)> = mesh.vertices().iter().enumerate().map(|(i, q)| ((q - p).norm(), i as u32)).collect();
        by_dist.sort_by(|a, b| a.0.total_cmp(&b.0));
        let nearest = mesh.nearest_vertices(&p, 10);
        assert_eq!(nearest.len(), 10);
        for (i, &v) in nearest.iter().enumerate() {
            assert!(((mesh.vertex(v) - p).norm() - by_dist[i].0).abs() < 1e-12);
        }
        let radius = by_dist[25].0 + 1e-9;
        let within = mesh.vertices_within(&p, radius);
        assert_eq!(within.len(), 26);
        assert!(within.windows(2).all(|w| (mesh.vertex(w[0]) - p).norm() <= (mesh.vertex(w[1]) - p).norm()));
        assert!(mesh.nearest_vertices(&p, 0).is_empty());
        assert!(mesh.vertices_within(&p, -1.0).is_empty());
        // A released tree is built again on the next query, the same one, for every clone.
        let clone = mesh.clone();
        assert!(mesh.has_kd_tree() && mesh.memory().kd_tree > 0);
        assert!(clone.release_kd_tree() && !clone.release_kd_tree());
        assert!(!mesh.has_kd_tree() && mesh.memory().kd_tree == 0);
        assert_eq!(mesh.vertices_within(&p, radius), within);
        assert!(clone.has_kd_tree());
        assert_eq!(clone.nearest_vertices(&p, 10), nearest);
    }

    /// [`Mesh::vertices_within`] sorts the tree's unsorted answer itself: the same vertices in
    /// the same order as the tree's own sorted query, exact ties of distance included (a
    /// regular grid has many, queried at its vertices and at the centres of its squares).
    #[test]
    fn vertices_within_keeps_the_trees_sorted_order_ties_included() {
        let grid = test_shapes::grid(40.0, 40);
        let sphere = icosphere(33.0, 12);
        let mut compared = 0;
        for (mesh, points) in [
            (
                &grid,
                vec![Point3::new(20.0, 20.0, 0.0), Point3::new(20.5, 20.5, 0.0), Point3::new(3.0, 4.0, 1.0), Point3::new(0.0, 0.0, 0.0)],
            ),
            (&sphere, vec![Point3::new(10.0, -20.0, 25.0), Point3::new(0.0, 0.0, 33.0), Point3::origin()]),
        ] {
            let tree = mesh.kd_tree();
            let kd = tree.as_ref().as_ref().unwrap();
            for p in points {
                for radius in [0.0, 1.0, 2.5, 7.0, 40.0] {
                    let at = [p.x, p.y, p.z];
                    let sorted: Vec<u32> =
                        kd.query(&at).within::<SquaredEuclidean<f64>>(radius * radius).execute().into_iter().map(|r| r.item).collect();
                    assert_eq!(mesh.vertices_within(&p, radius), sorted, "{p} within {radius}");
                    compared += sorted.len();
                }
            }
        }
        assert!(compared > 3000, "{compared}");
        // Ties there were: on the grid, four vertices as near as each other around a square's centre.
        let centre = Point3::new(20.5, 20.5, 0.0);
        let d: Vec<f64> = grid.vertices_within(&centre, 1.0).iter().map(|&v| (grid.vertex(v) - centre).norm_squared()).collect();
        assert!(d.windows(2).any(|w| w[0] == w[1]), "{d:?}");
    }

    #[test]
    fn project_point_matches_sphere_distance_and_brute_force() {
        let mesh = icosphere(33.0, 20);
        // Sag of a triangle on this sphere bounds how far the surface sits inside r.
        let sag = mesh.mean_edge_length().powi(2) / (2.0 * 33.0);
        for (i, q) in [Point3::new(50.0, 1.0, 2.0), Point3::new(0.3, -10.0, 5.0), Point3::new(-20.0, 20.0, 20.0)].iter().enumerate() {
            let proj = mesh.project_point(q);
            let expected = (q.coords.norm() - 33.0).abs();
            assert!((proj.distance - expected).abs() < sag, "query {i}: {} vs {expected}", proj.distance);
            // Brute force over all triangles in f64.
            let best = (0..mesh.n_triangles() as u32)
                .map(|f| {
                    let [a, b, c] = mesh.triangle_points(f);
                    (q - closest_point_on_triangle(q, &a, &b, &c)).norm()
                })
                .fold(f64::INFINITY, f64::min);
            assert!((proj.distance - best).abs() < 1e-4, "query {i}: {} vs {best}", proj.distance);
            let [a, b, c] = mesh.triangle_points(proj.face);
            assert!((closest_point_on_triangle(&proj.point, &a, &b, &c) - proj.point).norm() < 1e-12);
        }
    }

    /// The nearest-vertex lower bound of the local distance is never above it, in the band and
    /// before the grid is built, on a smooth surface and on a tetrahedron's sharp edges and
    /// corners; it gives the same vertex the local projection searches around, nothing off
    /// the band, and close to the distance itself for points well off a smooth surface.
    #[test]
    fn the_local_floor_stays_below_the_local_distance_and_near_it_off_a_smooth_surface() {
        use rand::{Rng, SeedableRng};
        let (v, t) = tetrahedron();
        let sharp = Mesh::from_triangles(v.into_iter().map(|p| p * 20.0).collect(), t).unwrap().0;
        let smooth = torus(40.0, 15.0, 180, 70);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(8);
        for (mesh, lo, hi) in [(&sharp, -5.0, 25.0), (&smooth, -60.0, 60.0)] {
            for with_grid in [false, true] {
                if with_grid {
                    mesh.prepare_near_grid();
                }
                let (mut checked, mut off_band) = (0, 0);
                for _ in 0..4000 {
                    let q = Point3::new(rng.random_range(lo..hi), rng.random_range(lo..hi), rng.random_range(lo / 3.0..hi / 3.0));
                    let (vertex, lb) = mesh.local_floor(&q);
                    let exact = mesh.local_projection(&q);
                    assert!(lb >= 0.0 && lb <= exact.distance, "{q:?}: bound {lb} above {}", exact.distance);
                    assert_eq!(mesh.local_projection_from(&q, vertex, f64::INFINITY), Some(exact));
                    match vertex {
                        Some(v) => assert_eq!(v, mesh.nearest_vertex(&q).0),
                        None => {
                            assert!(with_grid && lb == 0.0);
                            off_band += 1;
                        }
                    }
                    checked += 1;
                }
                assert_eq!(checked, 4000);
                // The tetrahedron's band (four cells of 1.5 of its 20 mm edges) holds the box.
                assert_eq!(off_band > 0, with_grid && std::ptr::eq(mesh, &smooth), "{off_band} off the band");
            }
        }
        // Off the torus along its normal, the bound is most of the distance.
        for k in 0..200 {
            let v = (k * 61) as u32 % smooth.n_vertices() as u32;
            let q = smooth.vertex(v) + smooth.vertex_normal(v) * 2.0;
            let (_, lb) = smooth.local_floor(&q);
            let d = smooth.local_projection(&q).distance;
            assert!(lb > 0.9 * d && d > 1.9, "vertex {v}: bound {lb}, distance {d}");
        }
        assert_eq!(smooth.memory().local_bounds, 4 * smooth.n_vertices());
        // The one pass over the triangles gives each vertex, rounded up to its step, the farthest
        // corner of its triangles and the largest angle to their normals, as asked vertex by
        // vertex: on closed surfaces and on an open one, whose corners have a single triangle.
        let flat = grid(30.0, 6);
        let jittered = (0..flat.n_vertices() as u32)
            .map(|v| flat.vertex(v) + Vector3::new(rng.random_range(-1.5..1.5), rng.random_range(-1.5..1.5), rng.random_range(-2.0..2.0)));
        let open = Mesh::from_triangles(jittered.collect(), flat.triangles.to_vec()).unwrap().0;
        for mesh in [&smooth, &sharp, &open] {
            mesh.local_floor(&Point3::new(1.0, 2.0, 3.0));
            let b = mesh.local_bounds.get().unwrap();
            for v in 0..mesh.n_vertices() as u32 {
                let (p, nv) = (mesh.vertex(v), mesh.vertex_normal(v));
                let faces = mesh.vertex_faces(v);
                let reach = faces.iter().flat_map(|f| mesh.triangle_points(f)).map(|q| (q - p).norm()).fold(0.0, f64::max);
                let tilt = faces.iter().map(|f| mesh.face_normal(f)).map(|n| (n - nv).norm().min((n + nv).norm())).fold(0.0, f64::max);
                let (r, t) = b.at(v as usize);
                assert!(r >= reach && r <= reach + b.reach_unit * (1.0 + 1e-9), "vertex {v}: reach {r} against {reach}");
                assert!(t >= tilt - 1e-12 && t <= tilt + TILT_UNIT * (1.0 + 1e-9) + 1e-12, "vertex {v}: tilt {t} against {tilt}");
            }
        }
    }

    #[test]
    fn the_near_grid_gives_the_k_d_trees_local_projection_and_the_exact_one_far_away() {
        let mesh = icosphere(25.0, 24);
        let before = mesh.local_projection(&Point3::new(0.0, 0.0, 26.0));
        let grid = mesh.prepare_near_grid();
        let band = NearGridParams::for_edge_length(mesh.mean_edge_length()).band_mm;
        assert!(grid.counts().0 > 1000);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        use rand::{Rng, SeedableRng};
        let (mut near, mut far) = (0, 0);
        for _ in 0..5000 {
            let dir = Vector3::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0f64)).normalize();
            let q = Point3::from(dir * rng.random_range(15.0..40.0));
            let got = mesh.local_projection(&q);
            if grid.nearest(mesh.vertices(), &q).is_some() {
                near += 1;
                assert_eq!(got, mesh.local_projection_kd(&q), "query {q:?}");
            } else {
                far += 1;
                assert!(mesh.nearest_vertex_kd(&q).1 > band - 1e-9);
                assert_eq!(got, mesh.project_point(&q));
                // The BVH searches in f32: its triangle can be off by rounding.
                assert!(got.distance <= mesh.local_projection_kd(&q).distance + 1e-4);
            }
            assert_eq!(mesh.nearest_vertex(&q), mesh.nearest_vertex_kd(&q));
            // Capped, in the band and off it: the same projection below the cap, none above.
            for cap in [0.5 * got.distance, got.distance, got.distance.next_up(), 2.0 * got.distance + 0.1] {
                match mesh.local_projection_below(&q, cap) {
                    Some(c) => assert!(got.distance < cap && c == got, "query {q:?}, cap {cap}"),
                    None => assert!(got.distance >= cap, "query {q:?}, cap {cap}"),
                }
            }
        }
        assert!(near > 1000 && far > 300, "{near} near, {far} far");
        assert_eq!(mesh.local_projection(&Point3::new(0.0, 0.0, 26.0)), before);
        // Clones share the grid.
        assert!(mesh.clone().near_grid().is_some());
    }

    #[test]
    fn a_mesh_in_four_byte_indices_answers_exactly_as_in_two() {
        // A mesh of at most 65,536 vertices and triangles keeps its triangles, its vertices'
        // triangles and its BVH's order in two bytes a number; a larger one in four. The same
        // mesh at the two widths gives the same answers, bit for bit.
        let narrow = icosphere(25.0, 12);
        assert_eq!((narrow.triangles.width(), narrow.vertex_faces.width(), narrow.faces.order().width()), (2, 2, 2));
        let wide = Mesh {
            triangles: Triangles::of(narrow.triangles.to_vec(), 1 << 20),
            vertex_faces: Indices::Wide(narrow.vertex_faces.to_vec()),
            faces: Arc::new(narrow.faces.widened()),
            near: Arc::new(std::sync::OnceLock::new()),
            local_bounds: Arc::new(std::sync::OnceLock::new()),
            ..narrow.clone()
        };
        assert_eq!((wide.triangles.width(), wide.vertex_faces.width(), wide.faces.order().width()), (4, 4, 4));
        let (n, w) = (narrow.memory(), wide.memory());
        assert_eq!(w.geometry - n.geometry, 2 * 3 * narrow.n_triangles());
        assert_eq!(w.adjacency - n.adjacency, 2 * 3 * narrow.n_triangles());
        assert_eq!(w.bvh - n.bvh, 2 * narrow.n_triangles());
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        use rand::{Rng, SeedableRng};
        for _ in 0..2000 {
            let dir = Vector3::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0f64)).normalize();
            let q = Point3::from(dir * rng.random_range(10.0..45.0));
            let (a, b) = (narrow.local_projection(&q), wide.local_projection(&q));
            assert_eq!((a.face, a.point, a.distance.to_bits()), (b.face, b.point, b.distance.to_bits()), "query {q:?}");
            assert_eq!(narrow.project_point(&q), wide.project_point(&q));
            assert_eq!(narrow.local_projection_below(&q, 1.0), wide.local_projection_below(&q, 1.0));
            assert_eq!(narrow.cast_ray(&q, &-dir), wide.cast_ray(&q, &-dir));
        }
        let v = 17;
        assert_eq!(narrow.vertex_faces(v).iter().collect::<Vec<_>>(), wide.vertex_faces(v).iter().collect::<Vec<_>>());
        assert_eq!(narrow.vertex_neighbours(v), wide.vertex_neighbours(v));
    }

    #[test]
    fn cast_ray_hits_sphere_at_radius() {
        let mesh = icosphere(33.0, 20);
        let sag = mesh.mean_edge_length().powi(2) / (2.0 * 33.0);
        let origin = Point3::new(0.0, 0.0, -100.0);
        let hit = mesh.cast_ray(&origin, &Vector3::new(0.0, 0.0, 1.0)).unwrap();
        assert!((hit.t - 67.0).abs() < sag, "{}", hit.t);
        assert!((hit.point.z + 33.0).abs() < sag);
        let dir = Vector3::new(1.0, 2.0, 3.0).normalize();
        let hit = mesh.cast_ray(&Point3::origin(), &dir).unwrap();
        assert!((hit.t - 33.0).abs() < sag);
        assert!(mesh.face_normal(hit.face).dot(&dir) > 0.99);
        assert!(mesh.cast_ray(&origin, &Vector3::new(0.0, 0.0, -1.0)).is_none());
        assert!(mesh.cast_ray(&origin, &Vector3::zeros()).is_none());
    }

    #[test]
    fn prepared_queries_are_built_ahead_and_answer_the_same() {
        let warm = icosphere(30.0, 3);
        let before = warm.memory();
        assert_eq!(before.local_bounds, 0, "nothing built before a query");
        warm.prepare_queries();
        let after = warm.memory();
        assert!(after.local_bounds > 0 && after.bvh > before.bvh, "{after:?} against {before:?}");
        // A mesh whose queries build them on first use gives the same answers, bit for bit.
        let cold = icosphere(30.0, 3);
        for p in [Point3::new(0.0, 0.0, 45.0), Point3::new(3.0, -2.0, 29.0), Point3::new(200.0, 0.0, 0.0)] {
            let (a, b) = (warm.project_point(&p), cold.project_point(&p));
            assert_eq!((a.face, a.distance.to_bits()), (b.face, b.distance.to_bits()), "{p:?}");
            assert_eq!(warm.local_floor(&p), cold.local_floor(&p), "{p:?}");
        }
        assert_eq!(cold.memory(), warm.memory());
    }

    #[test]
    fn interpolated_normal_blends_vertex_normals() {
        let mesh = icosphere(33.0, 10);
        let f = 17;
        let t = mesh.triangles().at(f as usize);
        let [a, b, c] = mesh.triangle_points(f);
        // The vertex normals are stored in f32: unit within 1e-7, normalized again here.
        assert!((mesh.surface_point_frame(f, &a).unwrap() - mesh.vertex_normal(t[0])).norm() < 1e-7);
        let centre = Point3::from((a.coords + b.coords + c.coords) / 3.0);
        let n = mesh.surface_point_frame(f, &centre).unwrap();
        let expected = (mesh.vertex_normal(t[0]) + mesh.vertex_normal(t[1]) + mesh.vertex_normal(t[2])).normalize();
        assert!((n - expected).norm() < 1e-7);
        assert!((n.norm() - 1.0).abs() < 1e-12);
        assert!(mesh.surface_point_frame(u32::MAX, &centre).is_none());
    }

    #[test]
    fn open_grid_has_boundary_edges_and_up_normals() {
        let mesh = grid(10.0, 10);
        let boundary: usize = mesh.face_neighbours().iter().flatten().filter(|&&g| g == NO_FACE).count();
        assert_eq!(boundary, 40);
        assert!(mesh.vertex_normals().all(|n| (n - Vector3::z()).norm() < 1e-12));
        assert!((mesh.mean_edge_length() - (220.0 + 100.0 * 2f64.sqrt()) / 320.0).abs() < 1e-12);
        let (lo, hi) = mesh.aabb();
        assert_eq!((lo, hi), (Point3::new(0.0, 0.0, 0.0), Point3::new(10.0, 10.0, 0.0)));
    }

    #[test]
    fn degenerate_faces_and_unused_vertices_are_dropped_with_warnings() {
        let (mut v, mut t) = tetrahedron();
        v.push(Point3::new(2.0, 0.0, 0.0)); // collinear with 0 and 1
        v.push(Point3::new(9.0, 9.0, 9.0)); // unused
        t.push([0, 0, 1]);
        t.push([0, 1, 4]);
        let (mesh, warnings) = Mesh::from_triangles(v, t).unwrap();
        assert_eq!(mesh.n_triangles(), 4);
        assert_eq!(mesh.n_vertices(), 4);
        assert!(
            warnings.iter().any(|w| w.contains("dropped 2 degenerate faces of 6 (1 with a repeated vertex, 1 with zero area)")),
            "{warnings:?}"
        );
        assert!(warnings.iter().any(|w| w.contains("dropped 2 vertices")), "{warnings:?}");
    }

    #[test]
    fn bad_input_gives_errors_naming_the_element() {
        let (v, _) = tetrahedron();
        let e = Mesh::from_triangles(v.clone(), vec![[0, 1, 2], [0, 1, 9001]]).unwrap_err();
        assert_eq!(e.to_string(), "face 1 references vertex 9001 but the mesh has 4 vertices");
        let mut bad = v.clone();
        bad[2].y = f64::NAN;
        let e = Mesh::from_triangles(bad, vec![[0, 1, 2]]).unwrap_err();
        assert!(e.to_string().starts_with("vertex 2 has a non-finite coordinate"), "{e}");
        assert!(matches!(Mesh::from_triangles(vec![], vec![]), Err(MeshError::Empty { .. })));
        assert!(matches!(Mesh::from_triangles(v.clone(), vec![]), Err(MeshError::Empty { .. })));
        let e = Mesh::from_triangles(v, vec![[0, 0, 1], [1, 1, 2]]).unwrap_err();
        assert_eq!(e.to_string(), "the mesh is empty: all 2 faces are degenerate");
    }

    #[test]
    fn non_manifold_edge_does_not_panic_and_pairs_opposite_faces() {
        // Three triangles on edge (0, 1): two run it 0→1, one runs it 1→0.
        let v = vec![
            Point3::new(0.0, 0.0, 0.0),
            Point3::new(1.0, 0.0, 0.0),
            Point3::new(0.5, 1.0, 0.0),
            Point3::new(0.5, -1.0, 0.0),
            Point3::new(0.5, 0.0, 1.0),
        ];
        let t = vec![[0, 1, 2], [1, 0, 3], [0, 1, 4]];
        let (mesh, warnings) = Mesh::from_triangles(v, t).unwrap();
        assert!(warnings.iter().any(|w| w.contains("1 non-manifold")), "{warnings:?}");
        assert_eq!(mesh.face_neighbour(0, 0), Some(1));
        assert_eq!(mesh.face_neighbour(1, 0), Some(0));
        assert_eq!(mesh.face_neighbour(2, 0), None);
        // Two components: a second tetrahedron far away also works.
        let (mut v2, t2) = tetrahedron();
        let (mut v, mut t) = tetrahedron();
        for p in v2.iter_mut() {
            p.x += 10.0;
        }
        t.extend(t2.iter().map(|f| [f[0] + 4, f[1] + 4, f[2] + 4]));
        v.append(&mut v2);
        let (mesh, _) = Mesh::from_triangles(v, t).unwrap();
        assert_eq!(mesh.ring(0, 5).len(), 4);
        assert!(mesh.project_point(&Point3::new(10.1, 0.1, -1.0)).face >= 4);
    }

    #[test]
    fn obj_round_trip_merges_objects_and_triangulates_quads() {
        let path = tmp_path("quads.obj");
        std::fs::write(&path, "o a\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvn 0 0 1\nf 1//1 2//1 3//1 4//1\no b\nv 2 0 0\nf 2 5 3\n").unwrap();
        let (mesh, _) = Mesh::load(&path).unwrap();
        assert_eq!(mesh.n_triangles(), 3);
        assert_eq!(mesh.n_vertices(), 5, "the shared corners of the two objects merge");
        let out = tmp_path("written.obj");
        mesh.write_obj(&out).unwrap();
        let (again, _) = Mesh::load(&out).unwrap();
        assert_eq!(again.vertices(), mesh.vertices());
        assert_eq!(again.triangles(), mesh.triangles());
        let _ = std::fs::remove_file(&path);
        let _ = std::fs::remove_file(&out);
    }

    #[test]
    fn bad_obj_files_give_clean_errors_naming_the_file() {
        let cases: [(&str, &[u8], &str); 6] = [
            ("empty.obj", b"", "no faces"),
            ("garbage.obj", &[0xff, 0xfe, 0x00, 0x9c, 0x80, 0x0a, 0xc3, 0x28], "OBJ"),
            ("nan.obj", b"v 0 0 0\nv nan 0 0\nv 0 1 0\nf 1 2 3\n", "face 0 uses a vertex with a non-finite"),
            ("badindex.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n", "line 4: face references vertex 9 but only 3"),
            ("zeroindex.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n", "line 4: face references vertex 0"),
            ("badnumber.obj", b"v 0 zero 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", "OBJ"),
        ];
        for (name, bytes, needle) in cases {
            let path = tmp_path(name);
            std::fs::write(&path, bytes).unwrap();
            let e = Mesh::load(&path).unwrap_err().to_string();
            assert!(e.contains(name) && e.contains(needle), "{name}: {e}");
            let _ = std::fs::remove_file(&path);
        }
        let e = Mesh::load(Path::new("/nonexistent/x.obj")).unwrap_err().to_string();
        assert!(e.contains("/nonexistent/x.obj") && e.contains("cannot read the file"), "{e}");
    }

    /// A mesh with a vertex beyond a kilometre is refused by name (at 1e160 every face came
    /// out degenerate, and that was the message).
    #[test]
    fn a_mesh_with_a_vertex_beyond_a_kilometre_is_refused() {
        let tri = vec![[0, 1, 2], [0, 2, 3], [0, 3, 1], [1, 3, 2]];
        let at =
            |x: f64| vec![Point3::new(0.0, 0.0, 0.0), Point3::new(x, 0.0, 0.0), Point3::new(0.0, 1.0, 0.0), Point3::new(0.0, 0.0, 1.0)];
        assert!(Mesh::from_triangles(at(1.0), tri.clone()).is_ok());
        assert!(Mesh::from_triangles(at(9.9e5), tri.clone()).is_ok());
        let e = Mesh::from_triangles(at(-1e160), tri).unwrap_err().to_string();
        assert_eq!(e, "vertex 1 is at (-1e160, 0e0, 0e0), beyond ±1e6 mm (a kilometre): not a mesh in millimetres");
    }

    /// An OBJ file that starts with a UTF-8 byte-order mark is the same mesh as without it (the
    /// mark used to hide the first vertex and shift every index); a vertex line without three
    /// numbers is refused with its line.
    #[test]
    fn an_obj_with_a_byte_order_mark_reads_as_without_and_a_bad_vertex_line_is_located() {
        let text = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n";
        let plain = Mesh::from_file_bytes(Path::new("t.obj"), text.as_bytes()).unwrap().0;
        let marked = Mesh::from_file_bytes(Path::new("t.obj"), format!("\u{feff}{text}").as_bytes()).unwrap().0;
        assert_eq!(marked.vertices(), plain.vertices());
        assert_eq!(marked.triangles(), plain.triangles());
        assert_eq!(plain.vertices().len(), 4);
        let e = Mesh::from_file_bytes(Path::new("t.obj"), b"v 0 0 0\nv 1 0 0\nv 0 1\nf 1 2 3\n").unwrap_err().to_string();
        assert!(e.contains("line 3: a vertex is `v x y z` (3 numbers), this one is 'v 0 1'"), "{e}");
        let e = Mesh::from_file_bytes(Path::new("t.obj"), b"v 0 0 0\nv 1 0 0 0\nv 0 1 0\nf 1 2 3\n").unwrap_err().to_string();
        assert!(e.contains("line 2: the vertex's weight w (its fourth number) is 0"), "{e}");
        // A line ending in a backslash continues on the next; errors still name the file's lines.
        let continued = text.replace("v 1 0 0\n", "v 1 \\\n  0 \\\n 0\n");
        let joined = Mesh::from_file_bytes(Path::new("t.obj"), continued.as_bytes()).unwrap().0;
        assert_eq!(joined.vertices(), plain.vertices());
        let e = Mesh::from_file_bytes(Path::new("t.obj"), format!("{continued}f 1 2 9\n").as_bytes()).unwrap_err().to_string();
        assert!(e.contains("line 11: face references vertex 9 but only 4 vertices"), "{e}");
        // A comment ending in a backslash is a comment, and the vertex after it stays.
        let commented = text.replace("v 1 0 0\n", "# C:\\models\\\nv 1 0 0\n");
        assert_eq!(Mesh::from_file_bytes(Path::new("t.obj"), commented.as_bytes()).unwrap().0.vertices(), plain.vertices());
        let e = Mesh::from_file_bytes(Path::new("t.obj"), b"v 0 0 0\nv 1 0 0 1 2 3 4\nv 0 1 0\nf 1 2 3\n").unwrap_err().to_string();
        assert!(e.contains("line 2: a vertex is `v x y z`"), "{e}");
    }
}
