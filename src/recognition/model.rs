//! A model of the database: a closed-form surface or a triangle mesh, with its lookup table and
//! the geometric queries the registration asks of it (frames at sites, distances, neighbours).

use std::path::{Path, PathBuf};
use std::time::Instant;

use nalgebra::{Point3, Vector3};

use super::cache;
pub use super::table::TableParams;
use super::table::{LookupTable, TableEntry};
use crate::geometry::mesh::{Mesh, MeshMemory};
use crate::geometry::mesh_curvature;
use crate::geometry::surface::{self, Domain};
use crate::geometry::surfaces::{self, ClosedFormSpec};
use crate::trace::Site;

/// What can go wrong loading a model.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// A closed-form model file is bad.
    #[error(transparent)]
    ClosedForm(#[from] surfaces::ModelFileError),
    /// A mesh file is bad.
    #[error(transparent)]
    Mesh(#[from] crate::geometry::mesh::MeshError),
    /// A model file could not be read, or is larger than a model file may be.
    #[error("{path}: {source}")]
    Read { path: PathBuf, source: std::io::Error },
    /// A folder could not be listed.
    #[error("{path}: cannot list the folder: {source}")]
    Folder { path: PathBuf, source: std::io::Error },
    /// Nothing to load.
    #[error("{path}: no model files (.toml closed forms, .obj, .ply or .stl meshes) found")]
    Empty { path: PathBuf },
    /// A named file or folder does not exist.
    #[error("{path}: no such model file or folder")]
    Missing { path: PathBuf },
    /// An unknown file type was named explicitly.
    #[error("{path}: not a model file (expected .toml for a closed form or .obj, .ply or .stl for a mesh)")]
    UnknownType { path: PathBuf },
    /// The table has no entries.
    #[error("{path}: the lookup table came out empty ({reason})")]
    EmptyTable { path: PathBuf, reason: String },
    /// A closed form whose surface over its domain is too large or too small to be an object
    /// in millimetres.
    #[error(
        "{path}: the surface over its domain is {size_mm:e} mm across; a model must be between {min:e} and {max:e} mm across (touches are in millimetres, within a kilometre): check its parameters and its `[domain]`",
        min = MIN_MODEL_SIZE_MM,
        max = MAX_MODEL_SIZE_MM
    )]
    OutOfScale { path: PathBuf, size_mm: f64 },
    /// A closed form whose surface over its domain has no width along one parameter: a curve
    /// or a point, not a surface a touch can lie on.
    #[error(
        "{path}: the surface over its domain is {width_mm:e} mm wide along {along}; a model must span an area at least {min:e} mm wide each way: check its `[domain]`",
        min = MIN_MODEL_SIZE_MM
    )]
    Degenerate { path: PathBuf, along: &'static str, width_mm: f64 },
    /// Two models share a name.
    #[error("two models are both named `{name}`: {first} and {second}")]
    DuplicateName { name: String, first: PathBuf, second: PathBuf },
}

/// The geometry of a model.
#[derive(Debug)]
pub enum ModelGeometry {
    /// A closed-form surface over a parameter domain.
    ClosedForm(ClosedFormSpec),
    /// A triangle mesh, millimetres.
    Mesh(Box<Mesh>),
}

/// A model with its lookup table.
#[derive(Debug)]
pub struct Model {
    /// The file stem.
    pub name: String,
    /// Where it was read from.
    pub path: PathBuf,
    /// The surface.
    pub geometry: ModelGeometry,
    /// Its curvature table.
    pub table: LookupTable,
    /// Seconds spent building (or loading) the table, and building a mesh's nearest-vertex
    /// grid ([`crate::geometry::near_grid`]).
    pub table_secs: f64,
    /// Whether the table came from the on-disk cache.
    pub table_from_cache: bool,
    /// Whether its mesh came from the copy stored in the cache rather than a parse of its file
    /// (`false` for closed forms and meshes built in memory).
    pub mesh_from_cache: bool,
    /// Warnings met while loading (dropped faces, rebuilt cache, ...).
    pub warnings: Vec<String>,
}

/// A model's reference frame at a site: point, outward normal, and a tangent basis.
#[derive(Clone, Copy, Debug)]
pub struct SiteFrame {
    /// The point, model frame.
    pub point: Point3<f64>,
    /// First tangent.
    pub t1: Vector3<f64>,
    /// Second tangent, `t1 × t2 = n`.
    pub t2: Vector3<f64>,
    /// Outward unit normal.
    pub normal: Vector3<f64>,
}

/// Whether a path looks like a model file: `.toml` (closed form) or `.obj`, `.ply`, `.stl` (mesh),
/// any case.
pub fn is_model_file(path: &Path) -> bool {
    matches!(path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase).as_deref(), Some("toml" | "obj" | "ply" | "stl"))
}

/// Every model file named by `paths` (files, or folders whose model files are taken, sorted).
pub fn model_files(paths: &[PathBuf]) -> Result<Vec<PathBuf>, ModelError> {
    let mut out = Vec::new();
    for path in paths {
        if path.is_dir() {
            let rd = std::fs::read_dir(path).map_err(|source| ModelError::Folder { path: path.clone(), source })?;
            let mut files: Vec<PathBuf> = rd.filter_map(|e| e.ok().map(|e| e.path())).filter(|p| p.is_file() && is_model_file(p)).collect();
            files.sort();
            if files.is_empty() {
                return Err(ModelError::Empty { path: path.clone() });
            }
            out.extend(files);
        } else if let Err(source) = std::fs::metadata(path) {
            // Missing, or there but not reachable (a loop of links, no permission): say which.
            return Err(if source.kind() == std::io::ErrorKind::NotFound {
                ModelError::Missing { path: path.clone() }
            } else {
                ModelError::Read { path: path.clone(), source }
            });
        } else if is_model_file(path) {
            out.push(path.clone());
        } else {
            return Err(ModelError::UnknownType { path: path.clone() });
        }
    }
    Ok(out)
}

/// A model's memory by part, bytes ([`Model::memory`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct ModelMemory {
    /// Its mesh's parts (zero for a closed form).
    #[serde(flatten)]
    pub mesh: MeshMemory,
    /// Its curvature table.
    pub table: usize,
    /// Its table's height rings, once built ([`LookupTable::rings`]).
    #[serde(default)]
    pub rings: usize,
}

impl ModelMemory {
    /// All parts.
    pub fn total(&self) -> usize {
        self.mesh.total() + self.table + self.rings
    }
}

impl std::ops::AddAssign for ModelMemory {
    fn add_assign(&mut self, o: ModelMemory) {
        self.mesh += o.mesh;
        self.table += o.table;
        self.rings += o.rings;
    }
}

impl Model {
    /// A model of a mesh already in memory (generated or tested), its table built with
    /// `params` and not cached; `name` is also its path.
    pub fn from_mesh(name: &str, mesh: Mesh, params: &TableParams) -> Model {
        let t = Instant::now();
        let table = mesh_table(&mesh, params);
        mesh.prepare_near_grid();
        // The table's sampling and the grid were the tree's users: the next is a scan, if any.
        mesh.release_kd_tree();
        Model {
            name: name.to_string(),
            path: PathBuf::from(name),
            geometry: ModelGeometry::Mesh(Box::new(mesh)),
            table,
            table_secs: t.elapsed().as_secs_f64(),
            table_from_cache: false,
            mesh_from_cache: false,
            warnings: Vec::new(),
        }
    }

    /// Loads one model file and builds (or loads from cache) its table.
    pub fn load(path: &Path, params: &TableParams) -> Result<Model, ModelError> {
        let name = path.file_stem().and_then(|s| s.to_str()).unwrap_or("model").to_string();
        let ext = path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase);
        if ext.as_deref() != Some("toml") && path.is_file() {
            // Meshes are read in one go by their parsers: refuse a huge one before it starts.
            crate::io::check_size(path, crate::io::MAX_MESH_FILE_BYTES, "mesh file")
                .map_err(|source| ModelError::Read { path: path.to_owned(), source })?;
        }
        match ext.as_deref() {
            Some("toml") => {
                let spec = surfaces::read_model_file(path)?;
                let start = Instant::now();
                let table = closed_form_table(&spec);
                if table.entries.is_empty() {
                    return Err(ModelError::EmptyTable { path: path.to_owned(), reason: "no regular point in the domain".into() });
                }
                // Its floor and its proposed touches scale with its size: a cylinder 1e300 mm
                // long had an infinite floor and was named for any touch.
                let size_mm = table_extent_mm(&table);
                if !(MIN_MODEL_SIZE_MM..=MAX_MODEL_SIZE_MM).contains(&size_mm) {
                    return Err(ModelError::OutOfScale { path: path.to_owned(), size_mm });
                }
                // A domain a few ulps wide is a curve: the table lies on it and any touch is "unknown".
                for (along, width_mm) in [("u", parametric_width_mm(&spec, true)), ("v", parametric_width_mm(&spec, false))] {
                    if width_mm.is_nan() || width_mm < MIN_MODEL_SIZE_MM {
                        return Err(ModelError::Degenerate { path: path.to_owned(), along, width_mm });
                    }
                }
                Ok(Model {
                    name,
                    path: path.to_owned(),
                    geometry: ModelGeometry::ClosedForm(spec),
                    table,
                    table_secs: start.elapsed().as_secs_f64(),
                    table_from_cache: false,
                    mesh_from_cache: false,
                    warnings: Vec::new(),
                })
            }
            Some("obj" | "ply" | "stl") => {
                let cache::LoadedMesh { mesh, mut warnings, from_cache: mesh_from_cache, cache_warnings: mesh_cache_warnings, mut memo } =
                    cache::load_mesh_file(path)?;
                warnings.extend(mesh_cache_warnings);
                let start = Instant::now();
                let (table, from_cache, cache_warnings) =
                    cache::load_or_build(path, &mesh, params, memo.as_mut(), || mesh_table(&mesh, params));
                // A table and grid just built leave the k-d tree behind, which a recognition
                // asks for only in the scan (which builds it again, and lets go of it).
                mesh.release_kd_tree();
                warnings.extend(cache_warnings);
                if table.entries.is_empty() {
                    return Err(ModelError::EmptyTable {
                        path: path.to_owned(),
                        reason: "no vertex had enough neighbours for a curvature fit".into(),
                    });
                }
                Ok(Model {
                    name,
                    path: path.to_owned(),
                    geometry: ModelGeometry::Mesh(Box::new(mesh)),
                    table,
                    table_secs: start.elapsed().as_secs_f64(),
                    table_from_cache: from_cache,
                    mesh_from_cache,
                    warnings,
                })
            }
            _ => Err(ModelError::UnknownType { path: path.to_owned() }),
        }
    }

    /// `"closed-form"` or `"mesh"`.
    pub fn kind(&self) -> &'static str {
        match self.geometry {
            ModelGeometry::ClosedForm(_) => "closed-form",
            ModelGeometry::Mesh(_) => "mesh",
        }
    }

    /// Builds a mesh model's query structures now rather than on its first recognition
    /// ([`crate::geometry::mesh::Mesh::prepare_queries`]); nothing to do for a closed form.
    pub fn prepare_queries(&self) {
        if let ModelGeometry::Mesh(mesh) = &self.geometry {
            mesh.prepare_queries();
        }
    }

    /// Its table's height rings at [`crate::recognition::rings::RING_RADII_MM`], built on the
    /// first ask ([`LookupTable::rings`]); `None` for a closed form, whose candidates are not
    /// screened.
    pub fn rings(&self) -> Option<&[i16]> {
        match &self.geometry {
            ModelGeometry::Mesh(mesh) => Some(self.table.rings(mesh)),
            ModelGeometry::ClosedForm(_) => None,
        }
    }

    /// A length scale of the model: its bounding-box diagonal, mm (closed forms: over the domain).
    pub fn size_mm(&self) -> f64 {
        match &self.geometry {
            ModelGeometry::Mesh(m) => m.diagonal(),
            ModelGeometry::ClosedForm(_) => table_extent_mm(&self.table),
        }
    }

    /// The reference frame at a site.
    pub fn frame_at(&self, site: Site) -> Option<SiteFrame> {
        match (&self.geometry, site) {
            (ModelGeometry::ClosedForm(spec), Site::Uv { u, v }) => {
                let (point, t1, t2, normal) = surface::tangent_frame(spec.surface.as_ref(), u, v)?;
                Some(SiteFrame { point, t1, t2, normal })
            }
            (ModelGeometry::Mesh(mesh), Site::Vertex(i)) => {
                let point = mesh.vertices().get(i as usize)?;
                let normal = mesh.vertex_normal(i);
                let normal = normal.try_normalize(1e-12)?;
                let t1 = crate::geometry::any_perpendicular(&normal);
                Some(SiteFrame { point, t1, t2: normal.cross(&t1), normal })
            }
            _ => None,
        }
    }

    /// The reference frame at a site with the normal of the patch around it (ours): on a mesh,
    /// the normal of the plane fitted through the vertices within `radius_mm`, each weighted by
    /// `1 / distance` so that every distance from the site counts as much as on the touch's
    /// radial curves ([`crate::touch::ContactEstimate::patch_normal`]), oriented like the vertex
    /// normal. Closed forms and degenerate patches: [`Model::frame_at`].
    pub fn patch_frame_at(&self, site: Site, radius_mm: f64) -> Option<SiteFrame> {
        let frame = self.frame_at(site)?;
        let ModelGeometry::Mesh(mesh) = &self.geometry else { return Some(frame) };
        if radius_mm.is_nan() || radius_mm <= 0.0 {
            return Some(frame);
        }
        let floor = 0.5 * mesh.mean_edge_length().max(1e-9);
        let near = mesh.vertices_within(&frame.point, radius_mm);
        let (mut wsum, mut mean) = (0.0, Vector3::zeros());
        let weighted: Vec<(f64, Vector3<f64>)> = near
            .iter()
            .map(|&v| {
                let d = mesh.vertex(v) - frame.point;
                (1.0 / d.norm().max(floor), d)
            })
            .collect();
        for (w, d) in &weighted {
            wsum += w;
            mean += *d * *w;
        }
        if weighted.len() < 6 || wsum <= 0.0 {
            return Some(frame);
        }
        mean /= wsum;
        let mut cov = nalgebra::Matrix3::zeros();
        for (w, d) in &weighted {
            let c = d - mean;
            cov += c * c.transpose() * *w;
        }
        let eig = cov.symmetric_eigen();
        let (imin, _) = eig.eigenvalues.iter().enumerate().min_by(|a, b| a.1.total_cmp(b.1))?;
        let mut normal: Vector3<f64> = eig.eigenvectors.column(imin).into_owned();
        normal = normal.try_normalize(1e-12)?;
        if normal.dot(&frame.normal) < 0.0 {
            normal = -normal;
        }
        let t1 = crate::geometry::any_perpendicular(&normal);
        Some(SiteFrame { point: frame.point, t1, t2: normal.cross(&t1), normal })
    }

    /// The closed form's domain, if it is one.
    pub fn domain(&self) -> Option<&Domain> {
        match &self.geometry {
            ModelGeometry::ClosedForm(spec) => Some(&spec.domain),
            ModelGeometry::Mesh(_) => None,
        }
    }

    /// What this model holds in memory, bytes, by part (the mesh's structures and the table).
    pub fn memory(&self) -> ModelMemory {
        let mesh = match &self.geometry {
            ModelGeometry::Mesh(m) => m.memory(),
            ModelGeometry::ClosedForm(_) => MeshMemory::default(),
        };
        ModelMemory { mesh, table: self.table.memory(), rings: self.table.rings_memory() }
    }

    /// The closest surface point to `p` and the outward normal there (for the rigid refinement
    /// and for reporting the contact on the surface). Closed forms: one Newton step of the
    /// implicit function; meshes: BVH projection.
    pub fn closest_point(&self, p: &Point3<f64>) -> Option<(Point3<f64>, Vector3<f64>)> {
        match &self.geometry {
            ModelGeometry::ClosedForm(spec) => {
                let s = spec.surface.as_ref();
                let mut x = *p;
                for _ in 0..3 {
                    let g = s.gradient(&x);
                    let gg = g.norm_squared();
                    if gg < 1e-300 {
                        break;
                    }
                    x -= g * (s.implicit(&x) / gg);
                }
                Some((x, s.normal_at(&x)?))
            }
            ModelGeometry::Mesh(mesh) => {
                let proj = mesh.local_projection(p);
                let n = mesh.surface_point_frame(proj.face, &proj.point).unwrap_or_else(Vector3::z);
                Some((proj.point, n))
            }
        }
    }
}

/// The smallest closed form a database takes, mm across (a nanometre).
pub const MIN_MODEL_SIZE_MM: f64 = 1e-6;
/// The largest, mm across: twice the kilometre within which touches lie
/// ([`crate::geometry::MAX_COORDINATE_MM`]).
pub const MAX_MODEL_SIZE_MM: f64 = 2.0 * crate::geometry::MAX_COORDINATE_MM;

/// How far a closed form's surface reaches along one parameter over its domain, mm: on a 9 × 9
/// grid of the domain, the largest distance from a point to the one at the low end of that
/// parameter with the other held (NaN where the surface is not finite there).
fn parametric_width_mm(spec: &ClosedFormSpec, along_u: bool) -> f64 {
    let d = &spec.domain;
    let at = |range: (f64, f64), k: usize| range.0 + (range.1 - range.0) * k as f64 / 8.0;
    let mut widest = 0.0f64;
    for j in 0..9 {
        for i in 1..9 {
            let (a, b) = if along_u {
                (spec.surface.point(d.u.0, at(d.v, j)), spec.surface.point(at(d.u, i), at(d.v, j)))
            } else {
                (spec.surface.point(at(d.u, j), d.v.0), spec.surface.point(at(d.u, j), at(d.v, i)))
            };
            let w = (b - a).norm();
            if !w.is_finite() {
                return f64::NAN;
            }
            widest = widest.max(w);
        }
    }
    widest
}

/// The bounding-box diagonal of a table's points, mm (NaN for an empty table).
fn table_extent_mm(table: &LookupTable) -> f64 {
    if table.entries.is_empty() {
        return f64::NAN;
    }
    let (mut lo, mut hi) = (Vector3::repeat(f64::INFINITY), Vector3::repeat(f64::NEG_INFINITY));
    for e in &table.entries {
        lo = lo.inf(&e.point.coords);
        hi = hi.sup(&e.point.coords);
    }
    (hi - lo).norm()
}

/// The closed-form table: `(k1, k2)` on a uniform `nu × nv` grid of the domain (method §V).
pub fn closed_form_table(spec: &ClosedFormSpec) -> LookupTable {
    let (nu, nv) = spec.grid;
    let d = spec.domain;
    let (eu, ev) = d.extent();
    let mut entries = Vec::with_capacity(nu * nv);
    for j in 0..nv {
        for i in 0..nu {
            // Cell centres, so periodic seams are not sampled twice.
            let u = d.u.0 + (i as f64 + 0.5) * eu / nu as f64;
            let v = d.v.0 + (j as f64 + 0.5) * ev / nv as f64;
            if let Some(c) = surface::curvature_at(spec.surface.as_ref(), u, v) {
                let point = spec.surface.point(u, v);
                if c.k1.is_finite() && c.k2.is_finite() {
                    entries.push(TableEntry { site: Site::Uv { u, v }, point, normal: c.normal, k1: c.k1, k2: c.k2, dir1: c.dir1 });
                }
            }
        }
    }
    LookupTable::new(entries)
}

/// The mesh table: curvature at the sampled vertices (or at all) by paraboloid fits (method §6).
pub fn mesh_table(mesh: &Mesh, params: &TableParams) -> LookupTable {
    let vertices: Vec<u32> = if params.all_vertices {
        (0..mesh.vertices().len() as u32).collect()
    } else if params.spacing_mm > 0.0 {
        mesh_curvature::sample_spaced_vertices(mesh, params.spacing_mm, params.sampling.seed)
    } else {
        mesh_curvature::sample_table_vertices(mesh, &params.sampling)
    };
    use rayon::prelude::*;
    let entries: Vec<TableEntry> = vertices
        .par_iter()
        .filter_map(|&v| {
            let c = mesh_curvature::curvature_at_vertex(mesh, v, &params.curvature)?;
            // As the closed-form table: a fit that is not finite is no sample (and a cached
            // table holding one would not pass its check, [`LookupTable::check`]).
            let finite = [c.k1, c.k2].into_iter().chain(c.normal.iter().copied()).chain(c.dir1.iter().copied()).all(f64::is_finite);
            if !finite {
                return None;
            }
            Some(TableEntry { site: Site::Vertex(v), point: mesh.vertex(v), normal: c.normal, k1: c.k1, k2: c.k2, dir1: c.dir1 })
        })
        .collect();
    LookupTable::new(entries)
}

/// Loads every model named by `paths` (files or folders), building their tables in parallel.
/// `on_loaded` is called after each model (for progress bars).
pub fn load_models(paths: &[PathBuf], params: &TableParams, on_loaded: &(dyn Fn(&Model) + Sync)) -> Result<Vec<Model>, ModelError> {
    let files = model_files(paths)?;
    use rayon::prelude::*;
    let models: Vec<Model> = files
        .par_iter()
        .map(|f| {
            let m = Model::load(f, params)?;
            on_loaded(&m);
            Ok(m)
        })
        .collect::<Result<_, ModelError>>()?;
    for (i, a) in models.iter().enumerate() {
        if let Some(b) = models[..i].iter().find(|b| b.name == a.name) {
            return Err(ModelError::DuplicateName { name: a.name.clone(), first: b.path.clone(), second: a.path.clone() });
        }
    }
    Ok(models)
}

/// Simulates one touch on `model` (see [`crate::touch::simulate::simulate_on`]).
pub fn simulate_on_model(
    model: &Model,
    contact: crate::touch::simulate::ContactSpec,
    params: &crate::touch::simulate::SimulateParams,
    seed: u64,
    rng: &mut rand_chacha::ChaCha8Rng,
) -> Result<(crate::touch::Touch, crate::touch::Truth), crate::touch::simulate::SimulateError> {
    use crate::touch::simulate::{Target, simulate_on};
    let target = match &model.geometry {
        ModelGeometry::ClosedForm(spec) => Target::ClosedForm(spec),
        ModelGeometry::Mesh(mesh) => Target::Mesh(mesh),
    };
    simulate_on(&model.name, target, contact, params, seed, rng)
}
