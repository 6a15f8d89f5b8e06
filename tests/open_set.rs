//! Answers a robot can act on: "unknown" when nothing fits, a floor that never collapses to 0,
//! and a confidence that is a probability (ties share it).

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use tactus::recognition::model::load_models;
use tactus::recognition::simulate_on_model;
use tactus::recognition::{RecognizeParams, TableParams, recognize};
use tactus::touch::simulate::{ContactSpec, SimulateParams};

use crate::support::{meshes, root, scratch, stderr, tactus, write};

#[test]
fn a_touch_on_an_object_outside_the_database_is_answered_unknown_with_the_reason() {
    let all = meshes(&["teddy_bear", "hammer", "toy_turtle"]);
    let (bear, others) = all.split_first().unwrap();
    let mut unknown = 0;
    for seed in 90..93u64 {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let (touch, _) = simulate_on_model(bear, ContactSpec::Random, &SimulateParams::default(), seed, &mut rng).unwrap();
        let inside = recognize(&all, &touch, &RecognizeParams::default()).unwrap();
        assert_eq!(inside.recognized.as_deref(), Some("teddy_bear"), "seed {seed}: {:?}", inside.verdict());
        assert!(inside.unknown.is_none());
        assert!(inside.confidence > 0.5 && inside.confidence <= 1.0, "seed {seed}: confidence {}", inside.confidence);
        let outside = recognize(others, &touch, &RecognizeParams::default()).unwrap();
        if outside.recognized.is_none() {
            unknown += 1;
            let why = outside.unknown.as_deref().unwrap();
            assert!(why.contains("no model fits the touch within its noise"), "{why}");
            assert!(outside.fit_ratio().unwrap() > RecognizeParams::default().confidence.unknown_ratio);
            assert!(outside.confidence > 0.5, "unknown answered with confidence {}", outside.confidence);
            assert!((outside.confidence - outside.p_unknown).abs() < 1e-12);
            assert!(outside.verdict()[0].starts_with("answer: unknown, no model fits"), "{:?}", outside.verdict());
        }
        let total: f64 = outside.models.iter().map(|m| m.confidence).sum::<f64>() + outside.p_unknown;
        assert!((total - 1.0).abs() < 1e-9, "probabilities sum to {total}");
    }
    assert_eq!(unknown, 3, "every touch of the left-out bear comes back unknown");
}

#[test]
fn a_noise_free_touch_has_a_floor_above_zero_and_is_still_recognized() {
    let db = meshes(&["teddy_bear", "hammer"]);
    let sim = SimulateParams { noise_mm: 0.0, ..SimulateParams::default() };
    let mut rng = ChaCha8Rng::seed_from_u64(95);
    let (touch, _) = simulate_on_model(&db[0], ContactSpec::Random, &sim, 95, &mut rng).unwrap();
    let r = recognize(&db, &touch, &RecognizeParams::default()).unwrap();
    let floor = r.floor_mm().unwrap();
    // The bear's precision: its median chord error, about a thousandth of a millimetre.
    assert!(floor > 1e-4 && floor < 0.02, "floor {floor} mm");
    assert!(r.noise_floor_mm.unwrap() < floor, "the touch's own noise is below the model's precision");
    assert!(r.fit_ratio().unwrap() < 5.0, "fit ratio {:?}", r.fit_ratio());
    assert_eq!(r.recognized.as_deref(), Some("teddy_bear"), "{:?}", r.verdict());
    assert!(!r.widened, "a noise-free touch that fits does not trigger the widened pass");
}

#[test]
fn twin_models_share_the_confidence() {
    let dir = scratch("open-set-twins");
    let twin = write(&dir, "sphere_twin.toml", "family = \"sphere\"\nradius = 33.0\n");
    let db = load_models(&[root().join("assets/models/sphere_r33.toml"), twin], &TableParams::default(), &|_| {}).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(80);
    let (touch, _) = simulate_on_model(&db[0], ContactSpec::Random, &SimulateParams::default(), 80, &mut rng).unwrap();
    let r = recognize(&db, &touch, &RecognizeParams::default()).unwrap();
    assert!(r.recognized.is_some());
    assert!(r.confidence < 0.55 && r.confidence > 0.3, "a coin toss between twins: {}", r.confidence);
    let (a, b) = (r.models[0].confidence, r.models[1].confidence);
    assert!((a - b).abs() < 0.15, "twins get about the same probability: {a} vs {b}");
}

#[test]
fn recognize_json_says_unknown_with_a_null_name_and_a_reason() {
    let dir = scratch("open-set-json");
    let sim = tactus(&[
        "simulate",
        "--model",
        root().join("assets/meshes/teddy_bear.obj").to_str().unwrap(),
        "--random",
        "--count",
        "1",
        "--seed",
        "91",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert_eq!(sim.status.code(), Some(0), "{}", stderr(&sim));
    let touch = dir.join("teddy_bear_00.json");
    let models = [root().join("assets/meshes/hammer.obj"), root().join("assets/meshes/toy_turtle.obj")];
    let (m0, m1, t) = (models[0].to_str().unwrap(), models[1].to_str().unwrap(), touch.to_str().unwrap());
    let recognize = |extra: &[&str]| {
        let mut args = vec!["recognize", "--models", m0, m1, "--touch", t];
        args.extend_from_slice(extra);
        tactus(&args)
    };
    let out = recognize(&["--json"]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(v["recognized"].is_null(), "{v}");
    assert!(v["unknown"].as_str().unwrap().contains("within its noise"), "{v}");
    let c = v["confidence"].as_f64().unwrap();
    assert!((0.5..=1.0).contains(&c), "{c}");
    assert_eq!(v["p_unknown"].as_f64().unwrap(), c);
    for m in v["models"].as_array().unwrap() {
        let p = m["confidence"].as_f64().unwrap();
        assert!((0.0..=1.0).contains(&p));
        assert!(m["fit_ratio"].as_f64().unwrap() > 1.0);
        assert!(m["floor_mm"].as_f64().unwrap() > 0.0);
    }
    let table = recognize(&[]);
    let text = String::from_utf8_lossy(&table.stdout);
    assert!(text.contains(": unknown in") && text.contains("answer: unknown, no model fits"), "{text}");
    // `--unknown-ratio 0` names the best fit whatever its error, the method's rule.
    let forced = recognize(&["--json", "--unknown-ratio", "0"]);
    let v: serde_json::Value = serde_json::from_slice(&forced.stdout).unwrap();
    assert!(v["recognized"].is_string() && v["unknown"].is_null(), "{v}");
    assert!(v["confidence"].as_f64().unwrap() < 0.5, "a forced name on a bad fit is not confident: {v}");
}

#[test]
fn the_last_resort_scan_finds_the_touch_when_every_curvature_lookup_misses() {
    let db = meshes(&["teddy_bear", "hammer"]);
    let mut rng = ChaCha8Rng::seed_from_u64(97);
    let (touch, truth) = simulate_on_model(&db[1], ContactSpec::Random, &SimulateParams::default(), 97, &mut rng).unwrap();
    // A lookup box no table entry falls in, and no widened pass: only the scan can find it.
    let mut starved = RecognizeParams::default();
    starved.lookup.tolerance = 1e-12;
    starved.lookup.sigma_scale = 0.0;
    starved.widen.ratio = 0.0;
    let mut no_scan = starved;
    no_scan.widen.scan_ratio = 0.0;
    let missed = recognize(&db, &touch, &no_scan).unwrap();
    assert!(missed.models.iter().all(|m| m.status == tactus::recognition::ModelStatus::NoCandidates));
    assert!(missed.recognized.is_none() && missed.unknown.as_deref().is_some_and(|u| u.contains("every lookup came back empty")));
    let r = recognize(&db, &touch, &starved).unwrap();
    assert!(r.scanned && !missed.scanned);
    assert_eq!(r.recognized.as_deref(), Some("hammer"), "{:?}", r.verdict());
    assert!(r.fit_ratio().unwrap() < 1.3, "{:?}", r.fit_ratio());
    // The scan's placements on the touch's patch normal are sides 2 and 3 of the estimates.
    assert_eq!(r.estimates.len(), 4);
    assert!(r.models.iter().flat_map(|m| &m.candidates).all(|c| (c.side as usize) < r.estimates.len()));
    let contact = r.model("hammer").unwrap().best().unwrap().contact_model;
    let loc = (contact - truth.contact()).norm();
    assert!(loc < 2.0 || r.location_determined() == Some(false), "contact {loc:.2} mm from the truth");
}

#[test]
fn a_patch_normal_averages_a_crease_and_a_new_normal_keeps_the_data_points() {
    use nalgebra::{Point3, Vector3};
    use tactus::touch::{EstimateParams, Touch, estimate_contact};
    // Three straight curves across a symmetric roof crease (two planes at ±20° about x).
    let roof = |x: f64, y: f64| Point3::new(x, y, 0.36 * y.abs());
    let curve = |dir: f64| -> Vec<Point3<f64>> {
        (-10..=10)
            .map(|i| {
                let s = i as f64 * 1.2;
                roof(s * dir.cos(), s * dir.sin())
            })
            .collect()
    };
    let touch = Touch { curves: [curve(0.3), curve(0.3 + 1.047), curve(0.3 + 2.094)], contact: Some(Point3::origin()) };
    let e = estimate_contact(&touch, &EstimateParams::default()).unwrap();
    let n = e.patch_normal().unwrap();
    assert!(n.z.abs() > 0.99, "the plane through a symmetric roof is level: {n:?}");
    let want = Vector3::new(0.2, -0.1, 1.0).normalize();
    let tilted = e.with_normal(want).unwrap();
    let (a, b) = (e.data_from_local(), tilted.data_from_local());
    for (q0, q1) in e.local_points.iter().zip(&tilted.local_points) {
        let p0 = a * Vector3::new(q0[0], q0[1], q0[2]);
        let p1 = b * Vector3::new(q1[0], q1[1], q1[2]);
        assert!((p0 - p1).norm() < 1e-9, "the data points do not move");
    }
    assert!((tilted.normal - want).norm() < 1e-12);
    assert!(tilted.dir1.dot(&tilted.normal).abs() < 1e-12 && (tilted.dir2 - tilted.normal.cross(&tilted.dir1)).norm() < 1e-12);
}
