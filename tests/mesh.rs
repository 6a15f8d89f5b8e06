//! Triangle-mesh models: loading errors, the table cache, curvature output, and recognition over
//! a database of bundled meshes.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use tactus::recognition::model::load_models;
use tactus::recognition::simulate_on_model;
use tactus::recognition::{Model, ModelStatus, RecognizeParams, TableParams, recognize};
use tactus::touch::simulate::{ContactSpec, SimulateParams};

use crate::support::{root, scratch, stderr, tactus, write};

fn mesh_rejected(name: &str, bytes: &[u8], needle: &str) {
    let dir = scratch(&format!("bad-mesh-{name}"));
    let p = dir.join(name);
    std::fs::write(&p, bytes).unwrap();
    let o = tactus(&["curvature", "--mesh", p.to_str().unwrap(), "--out", dir.join("k.csv").to_str().unwrap()]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{name}: {err}");
    assert!(err.contains(name), "{name}: message does not name the file: {err}");
    assert!(err.to_lowercase().contains(&needle.to_lowercase()), "{name}: expected `{needle}` in {err}");
    assert!(!err.contains("panicked"), "{name}: {err}");
    assert!(!dir.join("k.csv").exists(), "{name}: an output was written for bad input");
}

const TETRA: &str = "v 0 0 0\nv 10 0 0\nv 0 10 0\nv 0 0 10\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n";

#[test]
fn a_mesh_with_an_out_of_range_index_is_rejected_naming_the_line() {
    mesh_rejected("bad-index.obj", TETRA.replace("f 2 3 4", "f 2 3 9").as_bytes(), "line 8");
}

#[test]
fn a_mesh_with_nan_is_rejected() {
    mesh_rejected("nan.obj", TETRA.replace("v 10 0 0", "v nan 0 0").as_bytes(), "non-finite");
}

#[test]
fn empty_and_garbage_meshes_are_rejected() {
    mesh_rejected("empty.obj", b"", "no faces");
    mesh_rejected("only-vertices.obj", b"v 0 0 0\nv 1 0 0\n", "no faces");
    let garbage: Vec<u8> = (0..4096u32).map(|i| (i.wrapping_mul(2_654_435_761) >> 13) as u8).collect();
    mesh_rejected("garbage.obj", &garbage, "cannot parse the OBJ file");
}

/// The rows of a `tactus curvature` CSV, after checking its header.
fn curvature_rows(path: &std::path::Path) -> Vec<Vec<f64>> {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("vertex,k1,k2,nx,ny,nz"));
    lines.map(|l| l.split(',').map(|x| x.parse().unwrap()).collect()).collect()
}

#[test]
fn curvature_csv_has_one_row_per_vertex_with_all_and_the_spheres_curvature_in_each() {
    let dir = scratch("curv");
    let obj = crate::support::ball_obj(&dir, "ball.obj", 25.0);
    let n_vertices = tactus::geometry::mesh::Mesh::load(&obj).unwrap().0.vertices().len();
    let all = dir.join("all.csv");
    let o = tactus(&["curvature", "--mesh", obj.to_str().unwrap(), "--all", "--out", all.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let rows = curvature_rows(&all);
    let mut ids: Vec<usize> = rows.iter().map(|r| r[0] as usize).collect();
    ids.dedup();
    assert_eq!(ids, (0..n_vertices).collect::<Vec<_>>(), "--all: one row per vertex, in order");
    for r in &rows {
        assert_eq!(r.len(), 6);
        assert!(r[1] >= r[2], "k1 < k2 in {r:?}");
        // Within 15% everywhere (the tessellation's poles fit worst), 3% typically.
        assert!((r[1] * 25.0 - 1.0).abs() < 0.15 && (r[2] * 25.0 - 1.0).abs() < 0.15, "not 1/25 on the 25 mm ball: {r:?}");
        assert!(((r[3] * r[3] + r[4] * r[4] + r[5] * r[5]).sqrt() - 1.0).abs() < 1e-4);
    }
    let mut k: Vec<f64> = rows.iter().map(|r| r[1] * 25.0).collect();
    k.sort_by(f64::total_cmp);
    assert!((k[k.len() / 2] - 1.0).abs() < 0.03, "median k1 × radius {}", k[k.len() / 2]);
    // Without --all: the table's sampled vertices only, a strict subset.
    let table = dir.join("table.csv");
    let o = tactus(&["curvature", "--mesh", obj.to_str().unwrap(), "--out", table.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let sampled = curvature_rows(&table);
    assert!(sampled.len() > 10 && sampled.len() < rows.len(), "{} table vertices of {}", sampled.len(), rows.len());
    for r in &sampled {
        assert_eq!(Some(r), rows.get(r[0] as usize), "a table vertex's row differs from its --all row");
    }
}

#[test]
fn a_touch_on_a_bundled_mesh_is_recognized_and_registered_at_least_as_well_as_the_truth() {
    let dir = root().join("assets/meshes");
    let files: Vec<_> = ["hammer", "teddy_bear", "toy_turtle"].iter().map(|n| dir.join(format!("{n}.obj"))).collect();
    let db = load_models(&files, &TableParams::default(), &|_| {}).unwrap();
    let sim = SimulateParams::default();
    for (i, m) in db.iter().enumerate() {
        let mut rng = ChaCha8Rng::seed_from_u64(40 + i as u64);
        let (touch, truth) = simulate_on_model(m, ContactSpec::Random, &sim, 40 + i as u64, &mut rng).unwrap();
        let r = recognize(&db, &touch, &RecognizeParams::default()).unwrap();
        assert_eq!(
            r.recognized.as_deref(),
            Some(m.name.as_str()),
            "{:?}",
            r.models.iter().map(|x| (&x.name, x.error())).collect::<Vec<_>>()
        );
        let best = r.best().unwrap();
        // The registration fits at least as well as the true pose (up to noise): where the
        // geometry pins the place down, that is the true place; where it does not (a surface
        // of revolution), any place that fits as well is an honest answer.
        let true_pose = truth.model_from_data();
        for est in &r.estimates {
            let mut sp = tactus::recognition::SearchParams::default().superposer(m, est);
            let e_true = tactus::recognition::search::pose_error(&mut sp, &true_pose);
            assert!(best.error <= 1.05 * e_true + 0.005, "{}: registered error {} vs {} at the true pose", m.name, best.error, e_true);
        }
        let (on_surface, _) = m.closest_point(&best.contact_model).unwrap();
        assert!((on_surface - best.contact_model).norm() < 1e-6, "the contact is on the surface");
        assert!(best.error < 0.1, "{}: error {} above the noise level", m.name, best.error);
    }
}

#[test]
fn the_noise_floor_follows_the_simulated_noise_and_a_right_registration_reaches_it() {
    let m = Model::load(&root().join("assets/meshes/teddy_bear.obj"), &TableParams::default()).unwrap();
    for (noise, seed) in [(0.1, 60u64), (0.1, 61), (0.2, 62), (0.2, 63)] {
        let sim = SimulateParams { noise_mm: noise, ..SimulateParams::default() };
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let (touch, _) = simulate_on_model(&m, ContactSpec::Random, &sim, seed, &mut rng).unwrap();
        // Uniform noise on [−a, a] per coordinate has σ = a / √3.
        let sigma = tactus::touch::noise_sigma(&touch).unwrap();
        let expected = noise / 3f64.sqrt();
        assert!((sigma / expected - 1.0).abs() < 0.25, "noise ±{noise}: σ estimated {sigma}, expected {expected}");
        let r = recognize(std::slice::from_ref(&m), &touch, &RecognizeParams::default()).unwrap();
        let ratio = r.fit_ratio().unwrap();
        assert!((0.6..1.4).contains(&ratio), "noise ±{noise}: the right model fits at {ratio} × the noise floor");
    }
}

#[test]
fn the_widened_pass_finds_the_right_registration_where_a_starved_first_pass_misses() {
    let files: Vec<_> = ["apple", "mug"].iter().map(|n| root().join(format!("assets/meshes/{n}.obj"))).collect();
    let db = load_models(&files, &TableParams::default(), &|_| {}).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(70);
    let (touch, _) = simulate_on_model(&db[0], ContactSpec::Random, &SimulateParams::default(), 70, &mut rng).unwrap();
    // A first pass that sees one candidate per side, at the nearest curvature in a narrow box:
    // it misses the touched place, as a touch across a rim or a flute does.
    let mut starved = RecognizeParams::default();
    starved.lookup.sigma_scale = 0.0;
    starved.lookup.tolerance = 1e-3;
    starved.screen.candidates = 1;
    let first_only = RecognizeParams { widen: tactus::recognition::WidenParams::off(), ..starved };
    let a = recognize(&db, &touch, &first_only).unwrap();
    let ranking = |r: &tactus::recognition::Recognition| r.models.iter().map(|m| (m.name.clone(), m.status, m.error())).collect::<Vec<_>>();
    assert!(!a.widened);
    assert!(
        a.fit_ratio().is_none_or(|f| f > starved.widen.ratio),
        "the starved pass fitted already: {:?} {:?}",
        a.fit_ratio(),
        ranking(&a)
    );
    // With widening, the second pass finds the apple at the noise floor.
    let b = recognize(&db, &touch, &starved).unwrap();
    assert!(b.widened, "{:?}", ranking(&b));
    assert_eq!(b.recognized.as_deref(), Some("apple"), "{:?}", ranking(&b));
    let ratio = b.fit_ratio().unwrap();
    assert!(ratio < 1.4, "the widened pass fits at {ratio} × the noise floor: {:?}", ranking(&b));
    assert!(b.models[0].widened, "the winning registration is not the widened pass's");
    assert!(b.models.iter().all(|m| m.status == ModelStatus::Ok));
}

#[test]
fn twin_models_tie_and_a_sphere_leaves_the_location_undetermined() {
    let dir = scratch("twins");
    let twin = write(&dir, "sphere_twin.toml", "family = \"sphere\"\nradius = 33.0\n");
    let db = load_models(&[root().join("assets/models/sphere_r33.toml"), twin], &TableParams::default(), &|_| {}).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(80);
    let (touch, _) = simulate_on_model(&db[0], ContactSpec::Random, &SimulateParams::default(), 80, &mut rng).unwrap();
    let r = recognize(&db, &touch, &RecognizeParams::default()).unwrap();
    let winner = r.recognized.clone().unwrap();
    let other = if winner == "sphere_r33" { "sphere_twin" } else { "sphere_r33" };
    assert_eq!(r.tied_with(), vec![other], "{:?}", r.models.iter().map(|m| (&m.name, m.error())).collect::<Vec<_>>());
    assert_eq!(r.location_determined(), Some(false), "spread {:?}", r.location_spread_mm());
    assert!(r.verdict().iter().any(|l| l.starts_with("location: not determined")));
}
