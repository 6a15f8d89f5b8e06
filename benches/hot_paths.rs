//! The hot paths of a recognition, one at a time, on a bundled mesh (`assets/meshes/mug.obj`)
//! and a touch simulated on it (±0.1 mm, seed 2012):
//!
//! - `distance_query`: one point-to-mesh closest point (the unit every error sum is made of),
//!   `distance_query_kd_tree`: the same without the nearest-vertex grid, and
//!   `distance_query_grid_layout`: the grid's query on a copy of the mesh, its blocks sharing
//!   their candidates (`false`) or its cells each keeping their own list (`true`, the layout
//!   before);
//! - `exact_projection_near` and `exact_projection_far`: the exact closest point on the whole
//!   mesh (the BVH's query: every query point outside the grid's band takes it), for the touch's
//!   points and for them moved 20 mm off;
//! - `lookup`: one curvature lookup of the touch's estimate in the model's table, and
//!   `lookup_every_entry`: the same reading every entry;
//! - `screen_candidates`: the screening of that lookup's candidates (their count is printed),
//!   `screen_candidates_kd_tree` without the grid, `screen_candidates_unbounded` without the
//!   bounded distance sums;
//! - `near_grid_build`: building the mug's nearest-vertex grid;
//! - `full_search`: one local search from the best screened candidate;
//! - `recognize_one_model`: a whole recognition against this one model;
//! - `cached_table_load`: decoding the model's table-cache file (with its grid);
//! - `mesh_parse`, `cached_mesh_load`, `cached_mesh_load_and_bvh` and `model_load`: the mug's
//!   OBJ parsed and built, its stored copy read back, the same with the BVH its first exact
//!   query builds, and a whole model load from both cache files.
//!
//! Run: `cargo bench --bench hot_paths` (the `bench` profile: thin LTO, one codegen unit), or
//! `cargo bench --no-default-features --bench hot_paths` to skip egui and rerun in the build.
//! Figures and the machine are in BENCHMARKS.md.

use std::path::PathBuf;
use std::sync::OnceLock;

use nalgebra::Point3;
use rand::SeedableRng;
use tactus::recognition::recognize::screen;
use tactus::recognition::simulate_on_model;
use tactus::recognition::{LocalSearch, LookupParams, Model, Progress, RecognizeParams, TableParams, cache, recognize_with};
use tactus::touch::simulate::{ContactSpec, SimulateParams};
use tactus::touch::{ContactEstimate, Touch, estimate_contact};
use tactus::trace::Candidate;

fn main() {
    divan::main();
}

struct Fixture {
    model: Model,
    touch: Touch,
    estimate: ContactEstimate,
    candidates: Vec<Candidate>,
    params: RecognizeParams,
    queries: Vec<Point3<f64>>,
    cache_file: PathBuf,
    cache_hash: [u8; 32],
    path: PathBuf,
}

fn fixture() -> &'static Fixture {
    static F: OnceLock<Fixture> = OnceLock::new();
    F.get_or_init(|| {
        let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("assets/meshes/mug.obj");
        let model = Model::load(&path, &TableParams::default()).expect("the bundled mug loads");
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2012);
        let (touch, truth) = simulate_on_model(&model, ContactSpec::Random, &SimulateParams::default(), 2012, &mut rng).expect("a touch");
        let params = RecognizeParams::default();
        let estimate = estimate_contact(&touch, &params.estimate).expect("an estimate");
        let lookup = LookupParams { max_candidates: params.screen.candidates, ..params.lookup };
        let candidates = model.table.lookup(estimate.k1, estimate.k2, estimate.curvature_sigma, &lookup, 0);
        // Query points near the surface: the touch's points under the true pose, as a search sees them.
        let pose = truth.model_from_data();
        let queries: Vec<Point3<f64>> = touch.curves.iter().flatten().map(|p| pose * p).collect();
        let tactus::recognition::ModelGeometry::Mesh(mesh) = &model.geometry else { unreachable!("mug.obj is a mesh") };
        let cache_hash = cache::content_hash(mesh, &TableParams::default());
        let cache_file = cache::cache_path(&path, &cache_hash);
        eprintln!(
            "fixture: {} ({} table entries), {} candidates, {} query points, cache {}",
            model.name,
            model.table.entries.len(),
            candidates.len(),
            queries.len(),
            cache_file.display()
        );
        Fixture { model, touch, estimate, candidates, params, queries, cache_file, cache_hash, path }
    })
}

#[divan::bench]
fn distance_query(b: divan::Bencher) {
    let f = fixture();
    let mut i = 0usize;
    b.bench_local(|| {
        i = (i + 1) % f.queries.len();
        f.model.closest_point(divan::black_box(&f.queries[i]))
    });
}

#[divan::bench]
fn distance_query_kd_tree(b: divan::Bencher) {
    let f = fixture();
    let tactus::recognition::ModelGeometry::Mesh(mesh) = &f.model.geometry else { unreachable!("mug.obj is a mesh") };
    let mut i = 0usize;
    b.bench_local(|| {
        i = (i + 1) % f.queries.len();
        let p = mesh.local_projection_kd(divan::black_box(&f.queries[i]));
        (p.point, mesh.surface_point_frame(p.face, &p.point))
    });
}

/// A copy of the mug with its grid in the layout of `cells` (shared per block, or each cell's
/// own list), for [`distance_query_grid_layout`].
fn mug_with_grid(cell_lists: bool) -> tactus::geometry::mesh::Mesh {
    let f = fixture();
    let tactus::recognition::ModelGeometry::Mesh(mesh) = &f.model.geometry else { unreachable!("mug.obj is a mesh") };
    let grid = mesh.prepare_near_grid();
    let grid = if cell_lists { grid.with_cell_lists() } else { grid.clone() };
    let (copy, _) = tactus::geometry::mesh::Mesh::from_stored(&mesh.to_stored(&[])).expect("the mug reads back");
    copy.install_near_grid(grid).expect("the grid indexes the mug");
    copy
}

/// The grid's local projection on a copy of the mug, its blocks sharing their candidates
/// (`false`) or each cell keeping its own list (`true`, the layout before).
#[divan::bench(args = [false, true])]
fn distance_query_grid_layout(b: divan::Bencher, cell_lists: bool) {
    let f = fixture();
    let mesh = mug_with_grid(cell_lists);
    let mut i = 0usize;
    b.bench_local(|| {
        i = (i + 1) % f.queries.len();
        let p = mesh.local_projection(divan::black_box(&f.queries[i]));
        (p.point, mesh.surface_point_frame(p.face, &p.point))
    });
}

#[divan::bench]
fn exact_projection_near(b: divan::Bencher) {
    let f = fixture();
    let tactus::recognition::ModelGeometry::Mesh(mesh) = &f.model.geometry else { unreachable!("mug.obj is a mesh") };
    let mut i = 0usize;
    b.bench_local(|| {
        i = (i + 1) % f.queries.len();
        mesh.project_point(divan::black_box(&f.queries[i]))
    });
}

#[divan::bench]
fn exact_projection_far(b: divan::Bencher) {
    let f = fixture();
    let tactus::recognition::ModelGeometry::Mesh(mesh) = &f.model.geometry else { unreachable!("mug.obj is a mesh") };
    let off = nalgebra::Vector3::new(20.0, 0.0, 0.0);
    let mut i = 0usize;
    b.bench_local(|| {
        i = (i + 1) % f.queries.len();
        mesh.project_point(divan::black_box(&(f.queries[i] + off)))
    });
}

#[divan::bench(sample_count = 10)]
fn near_grid_build(b: divan::Bencher) {
    let f = fixture();
    let tactus::recognition::ModelGeometry::Mesh(mesh) = &f.model.geometry else { unreachable!("mug.obj is a mesh") };
    b.bench_local(|| {
        let (fresh, _) =
            tactus::geometry::mesh::Mesh::from_triangles(mesh.vertices().to_vec(), mesh.triangles().to_vec()).expect("the mug again");
        fresh.prepare_near_grid().counts()
    });
}

#[divan::bench]
fn lookup_every_entry(b: divan::Bencher) {
    let f = fixture();
    let e = &f.estimate;
    let p = LookupParams { max_candidates: f.params.screen.candidates, ..f.params.lookup };
    b.bench_local(|| {
        f.model.table.lookup_with(
            e.k1,
            e.k2,
            e.curvature_sigma,
            &p,
            0,
            tactus::recognition::table::LookupSpeed { ordered: false, ..tactus::recognition::table::LookupSpeed::ALL },
        )
    });
}

#[divan::bench(sample_count = 20)]
fn screen_candidates_kd_tree(b: divan::Bencher) {
    let f = fixture();
    let estimates = std::slice::from_ref(&f.estimate);
    let mut params = f.params;
    params.search.mesh_distance = tactus::recognition::superposition::MeshDistance::LocalKdTree;
    b.bench_local(|| screen(&f.model, estimates, &f.candidates, &params));
}

#[divan::bench(sample_count = 20)]
fn screen_candidates_unbounded(b: divan::Bencher) {
    let f = fixture();
    let estimates = std::slice::from_ref(&f.estimate);
    let mut params = f.params;
    params.search.bounded_sums = false;
    b.bench_local(|| screen(&f.model, estimates, &f.candidates, &params));
}

#[divan::bench]
fn lookup(b: divan::Bencher) {
    let f = fixture();
    let e = &f.estimate;
    let p = LookupParams { max_candidates: f.params.screen.candidates, ..f.params.lookup };
    b.bench_local(|| f.model.table.lookup(e.k1, e.k2, e.curvature_sigma, &p, 0));
}

/// The lookup as a recognition's first pass makes it: capped at the screening's candidates and
/// thinned at its separation.
fn screened_lookup(speed: tactus::recognition::table::LookupSpeed) -> Vec<tactus::trace::Candidate> {
    let f = fixture();
    let e = &f.estimate;
    let radius = 1.0 / e.k1.abs().max(e.k2.abs()).max(1e-9);
    let p = LookupParams {
        max_candidates: f.params.screen.candidates,
        min_separation_mm: f.params.screen.lookup_separation_mm.min(radius),
        ..f.params.lookup
    };
    f.model.table.lookup_with(e.k1, e.k2, e.curvature_sigma, &p, 0, speed)
}

#[divan::bench]
fn lookup_thinned(b: divan::Bencher) {
    b.bench_local(|| screened_lookup(tactus::recognition::table::LookupSpeed::ALL));
}

#[divan::bench]
fn lookup_thinned_full_sort(b: divan::Bencher) {
    b.bench_local(|| {
        screened_lookup(tactus::recognition::table::LookupSpeed { partial_order: false, ..tactus::recognition::table::LookupSpeed::ALL })
    });
}

#[divan::bench(sample_count = 20)]
fn screen_candidates(b: divan::Bencher) {
    let f = fixture();
    let estimates = std::slice::from_ref(&f.estimate);
    b.bench_local(|| screen(&f.model, estimates, &f.candidates, &f.params));
}

#[divan::bench(sample_count = 20)]
fn full_search(b: divan::Bencher) {
    let f = fixture();
    let estimates = std::slice::from_ref(&f.estimate);
    let s = screen(&f.model, estimates, &f.candidates, &f.params);
    let rank = *s.chosen.first().expect("a screened candidate");
    b.bench_local(|| {
        LocalSearch::new(&f.model, &f.estimate, f.candidates[rank], rank, &f.params.search).map(|s| s.run(&|| false).registration.error)
    });
}

#[divan::bench(sample_count = 10)]
fn recognize_one_model(b: divan::Bencher) {
    let f = fixture();
    let db = std::slice::from_ref(&f.model);
    b.bench_local(|| recognize_with(db, &f.touch, &f.params, &Progress::default()).map(|r| r.confidence));
}

#[divan::bench(sample_count = 20)]
fn cached_table_load(b: divan::Bencher) {
    let f = fixture();
    let bytes = std::fs::read(&f.cache_file).expect("the fixture's load wrote the cache file");
    b.bench_local(|| cache::decode(divan::black_box(&bytes), &f.cache_hash).map(|(t, g)| (t.entries.len(), g.is_some())));
}

/// Parsing and building the mug from its OBJ file's bytes: what a load does without a stored
/// copy of the mesh.
#[divan::bench(sample_count = 20)]
fn mesh_parse(b: divan::Bencher) {
    let f = fixture();
    let bytes = std::fs::read(&f.path).expect("the bundled mug reads");
    b.bench_local(|| tactus::geometry::mesh::Mesh::from_file_bytes(&f.path, divan::black_box(&bytes)).map(|(m, _)| m.n_vertices()));
}

/// The same mesh from its stored copy in the model cache (checksum, arrays and the BVH's
/// order; the BVH itself waits for the first exact query).
#[divan::bench(sample_count = 20)]
fn cached_mesh_load(b: divan::Bencher) {
    let (key, stored) = stored_mesh();
    b.bench_local(|| cache::decode_mesh(divan::black_box(&stored), &key).map(|(m, _)| m.n_vertices()));
}

/// [`cached_mesh_load`] and one exact projection, which builds the BVH: what reading a mesh
/// back cost when the BVH was built there.
#[divan::bench(sample_count = 20)]
fn cached_mesh_load_and_bvh(b: divan::Bencher) {
    let (key, stored) = stored_mesh();
    let p = Point3::new(0.0, 0.0, 500.0);
    b.bench_local(|| cache::decode_mesh(divan::black_box(&stored), &key).map(|(m, _)| m.project_point(&p).distance));
}

/// The fixture's mesh key and its stored mesh file's bytes.
fn stored_mesh() -> ([u8; 32], Vec<u8>) {
    let f = fixture();
    let bytes = std::fs::read(&f.path).expect("the bundled mug reads");
    let key = cache::mesh_key(&f.path, &bytes);
    let stored = std::fs::read(cache::mesh_cache_path(&f.path, &key)).expect("the fixture's load stored the mesh");
    (key, stored)
}

/// A whole model load with both cache files in place: the mesh file's key from its stamp
/// (the file is not read), the stored mesh, the table and the grid.
#[divan::bench(sample_count = 20)]
fn model_load(b: divan::Bencher) {
    let f = fixture();
    b.bench_local(|| Model::load(divan::black_box(&f.path), &TableParams::default()).map(|m| m.table.entries.len()));
}
