//! Hostile files and parameters: sessions with out-of-range indices, oversized files, curves too
//! long, degenerate command-line parameters and seeds at `u64::MAX` all get a message and exit
//! code 2, never a panic or an hour of work; the fuzzer's short fixed-seed runs and its crash
//! corpus (`tests/fuzz_corpus/`) find no panic; recordings are written atomically.

use std::path::{Path, PathBuf};

use tactus::app::session::{Session, SessionError};
use tactus::fuzz::{Target, corpus_files, fuzz, run_one};
use tactus::touch::Touch;

use crate::support::{root, scratch, stderr, tactus, write};

/// The fuzzer's seed session (a complete, valid one) as JSON.
fn seed_session() -> serde_json::Value {
    let text = Target::Session.seeds().expect("seed session builds").remove(0);
    serde_json::from_slice(&text).expect("seed session is JSON")
}

/// Writes a session JSON value and returns its path.
fn write_session(dir: &Path, name: &str, v: &serde_json::Value) -> PathBuf {
    write(dir, name, &v.to_string())
}

fn read_error(v: &serde_json::Value, name: &str) -> String {
    let dir = scratch("hostile-session-read");
    let p = write_session(&dir, name, v);
    match Session::read(&p) {
        Err(e @ SessionError::Invalid { .. }) => e.to_string(),
        other => panic!("{name}: expected SessionError::Invalid, got {other:?}"),
    }
}

#[test]
fn the_seed_session_is_valid() {
    let dir = scratch("hostile-seed-session");
    let p = write_session(&dir, "seed.json", &seed_session());
    let s = Session::read(&p).expect("valid session reads");
    let r = s.recognition.expect("it has a recognition");
    assert_eq!(r.models.len(), 2);
    let winner = &r.models[0];
    assert_eq!(r.recognized.as_deref(), Some(winner.name.as_str()));
    assert!(winner.searches.len() >= 2 && winner.best_search.is_some() && winner.candidates.len() >= 2);
}

#[test]
fn a_session_with_an_out_of_range_search_index_exits_2_with_the_field_not_101() {
    let mut v = seed_session();
    let n = v["recognition"]["models"][0]["searches"].as_array().unwrap().len();
    v["recognition"]["models"][0]["best_search"] = serde_json::json!(7);
    let dir = scratch("hostile-best-search");
    let p = write_session(&dir, "bad_index.json", &v);
    let png = dir.join("out.png");
    for args in [
        vec!["screenshot", "--session", p.to_str().unwrap(), "--out", png.to_str().unwrap()],
        vec!["gui", "--headless", "--session", p.to_str().unwrap(), "--screenshot", png.to_str().unwrap()],
    ] {
        let o = tactus(&args);
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        let expected = format!("recognition.models[0].best_search is 7 but that model has {n} searches");
        assert!(err.contains("bad_index.json") && err.contains(&expected), "{args:?}: {err}");
        assert!(!err.contains("panicked"), "{err}");
        assert!(!png.exists(), "nothing is written");
    }
}

/// An edit of a session JSON value.
type Edit = Box<dyn Fn(&mut serde_json::Value)>;

#[test]
fn every_stored_index_of_a_session_is_checked() {
    let base = seed_session();
    let n_candidates = base["recognition"]["models"][0]["candidates"].as_array().unwrap().len();
    let n_searches = base["recognition"]["models"][0]["searches"].as_array().unwrap().len();
    let n_steps = base["recognition"]["models"][0]["searches"][0]["steps"].as_array().unwrap().len();
    let shown = base["model"].as_str().unwrap().to_string();
    let cases: Vec<(&str, Edit, String)> = vec![
        (
            "rank.json",
            Box::new(|v| v["recognition"]["models"][0]["searches"][0]["candidate_rank"] = 999.into()),
            format!("recognition.models[0].searches[0].candidate_rank is 999 but that model has {n_candidates} candidates"),
        ),
        (
            "side.json",
            Box::new(|v| v["recognition"]["models"][0]["candidates"][0]["side"] = 5.into()),
            "recognition.models[0].candidates[0].side is 5 but the recognition has 2 estimates".into(),
        ),
        ("search.json", Box::new(|v| v["search"] = 40.into()), format!("search is 40 but model `{shown}` has {n_searches} searches")),
        ("step.json", Box::new(|v| v["step"] = 1000.into()), format!("step is 1000 but search 0 of model `{shown}` has {n_steps} steps")),
        (
            "recognized.json",
            Box::new(|v| v["recognition"]["recognized"] = "ghost".into()),
            "recognition.recognized is `ghost` but no result of that name is stored".into(),
        ),
        (
            "screening.json",
            Box::new(|v| v["recognition"]["models"][0]["screening"] = serde_json::json!([1.0])),
            format!("recognition.models[0].screening has 1 scores for {n_candidates} candidates"),
        ),
        (
            "theta.json",
            Box::new(|v| v["params"]["search"]["theta_step_deg"] = 0.0.into()),
            "params.search.theta_step_deg must be in [0.001, 90] degrees, got 0.0".into(),
        ),
        (
            "points.json",
            Box::new(|v| v["simulate"]["n_points"] = 1_000_001.into()),
            "simulate: points per curve must be at most 10000".into(),
        ),
        (
            "quaternion.json",
            Box::new(|v| {
                v["recognition"]["models"][0]["searches"][0]["registration"]["model_from_data"]["rotation"] =
                    serde_json::json!([0.0, 0.0, 0.0, 0.0])
            }),
            "recognition.models[0].searches[0].registration.model_from_data has a rotation that is not a unit quaternion (norm 0)".into(),
        ),
        ("camera.json", Box::new(|v| v["camera"]["distance"] = 0.0.into()), "camera.distance must be positive, got 0.0".into()),
        (
            "alternatives.json",
            Box::new(|v| v["params"]["screen"]["alternatives"] = 10_000_000.into()),
            "params.screen.alternatives is 10000000, at most 10000 are allowed".into(),
        ),
        (
            "ring_box.json",
            Box::new(|v| v["params"]["screen"]["ring_box_scale"] = 1e9.into()),
            "params.screen.ring_box_scale must be from 0 to 100, got 1000000000.0".into(),
        ),
        (
            "ring_candidates.json",
            Box::new(|v| v["params"]["screen"]["ring_candidates"] = 20_000.into()),
            "params.screen.ring_candidates is 20000, at most 10000 are allowed".into(),
        ),
        (
            "white_min.json",
            Box::new(|v| v["params"]["widen"]["white_min"] = 5.0.into()),
            "params.widen.white_min must be from 0 to 2, got 5.0".into(),
        ),
        (
            "white_ratio.json",
            Box::new(|v| v["params"]["widen"]["white_ratio"] = (-1.0).into()),
            "params.widen.white_ratio must be zero or positive, got -1.0".into(),
        ),
        (
            "seed_half_width.json",
            Box::new(|v| v["params"]["screen"]["seed_half_width_deg"] = 1e12.into()),
            "params.screen.seed_half_width_deg must be from 0 to 180 degrees, got 1000000000000.0".into(),
        ),
        (
            "screen_stride.json",
            Box::new(|v| v["params"]["screen"]["stride"] = 0.into()),
            "params.screen.stride must be from 1 to 1000, got 0".into(),
        ),
        (
            "screen_refine_steps.json",
            Box::new(|v| v["params"]["screen"]["refine_iterations"] = 20_000.into()),
            "params.screen.refine_iterations is 20000, at most 10000".into(),
        ),
        (
            "lift_bound.json",
            Box::new(|v| v["params"]["screen"]["lift_bound"] = 0.5.into()),
            "params.screen.lift_bound must be 0 (no bound) or from 1 to 1000, got 0.5".into(),
        ),
        (
            "contention.json",
            Box::new(|v| v["params"]["screen"]["contention"] = 0.5.into()),
            "params.screen.contention must be 0 (every search from its site) or from 1 to 1000, got 0.5".into(),
        ),
        (
            "lift_bound_mm.json",
            Box::new(|v| v["recognition"]["lift_bound_mm"] = (-1.0).into()),
            "recognition.lift_bound_mm must be a positive distance, got -1.0".into(),
        ),
        (
            "scan_bound.json",
            Box::new(|v| v["params"]["widen"]["scan_bound"] = 1e9.into()),
            "params.widen.scan_bound must be 0 (no bound) or from 1 to 1000, got 1000000000.0".into(),
        ),
    ];
    for (name, edit, expected) in cases {
        let mut v = base.clone();
        edit(&mut v);
        let e = read_error(&v, name);
        assert!(e.contains(name) && e.contains(&expected), "{name}: expected `{expected}` in `{e}`");
    }
}

/// A recognition that ran the last-resort scan has four estimates (each side again with the
/// touch's patch normal) and screening scores the scan's shared bound cut (`null`): its session
/// reads back; a fifth estimate is refused.
#[test]
fn a_session_saved_after_the_last_resort_scan_reads_back() {
    let mut v = seed_session();
    let e = v["recognition"]["estimates"][0].clone();
    let estimates = v["recognition"]["estimates"].as_array_mut().unwrap();
    while estimates.len() < 4 {
        estimates.push(e.clone());
    }
    let n = v["recognition"]["models"][0]["candidates"].as_array().unwrap().len();
    assert!(n >= 2, "{n} candidates");
    let scores: Vec<serde_json::Value> = (0..n).map(|i| if i == 1 { serde_json::Value::Null } else { 0.5.into() }).collect();
    v["recognition"]["models"][0]["screening"] = scores.into();
    let dir = scratch("hostile-scanned-session");
    let s = Session::read(&write_session(&dir, "scanned.json", &v)).expect("a scanned session reads");
    let r = s.recognition.unwrap();
    assert_eq!(r.estimates.len(), 4);
    assert_eq!(r.models[0].screening[1], f64::INFINITY);
    v["recognition"]["estimates"].as_array_mut().unwrap().push(e);
    let err = read_error(&v, "five.json");
    assert!(err.contains("recognition.estimates has 5 entries, at most 4"), "{err}");
}

#[test]
fn a_session_naming_models_missing_from_its_database_is_refused() {
    let s: Session = serde_json::from_value(seed_session()).unwrap();
    let sphere = crate::support::closed_form("sphere_r33");
    let e = s.validate_against(Path::new("s.json"), std::slice::from_ref(&sphere)).unwrap_err().to_string();
    assert!(e.contains("s.json") && e.contains("is not in the session's database (sphere_r33)"), "{e}");
}

#[test]
fn a_curve_longer_than_the_limit_is_refused() {
    let long: Vec<[f64; 3]> = (0..10_001).map(|i| [i as f64 * 0.01, 0.0, 0.0]).collect();
    let short: Vec<[f64; 3]> = (-3..=3).map(|i| [0.0, i as f64, 0.0]).collect();
    let text = serde_json::json!({"format": "tactus.touch.v1", "curves": [long, short, short]}).to_string();
    let e = Touch::parse(Path::new("long.json"), &text).unwrap_err().to_string();
    assert_eq!(e, "long.json: curve 0 has more than 10000 points; a touch curve is at most 10000 samples");
    let csv = (0..10_001).map(|i| format!("{i},0,0\n")).collect::<String>();
    let paths = ["a.csv", "b.csv", "c.csv"].map(PathBuf::from);
    let e = Touch::from_csv_texts(&paths, &[csv, String::new(), String::new()]).unwrap_err().to_string();
    assert!(e.starts_with("a.csv: curve 0 has more than 10000 points"), "{e}");
}

#[test]
fn oversized_files_are_refused_before_reading() {
    let dir = scratch("hostile-oversized");
    let sparse = |name: &str, len: u64| {
        let p = dir.join(name);
        std::fs::File::create(&p).unwrap().set_len(len).unwrap();
        p
    };
    let e = Touch::read(&sparse("huge.json", 17 << 20)).unwrap_err().to_string();
    assert!(e.contains("huge.json: the file is 17.0 MiB, more than the 16.0 MiB a touch file may be"), "{e}");
    let e = Session::read(&sparse("huge.session.json", 65 << 20)).unwrap_err().to_string();
    assert!(e.contains("more than the 64.0 MiB a session file may be"), "{e}");
    let o = tactus(&["tables", "--models", sparse("huge.obj", 257 << 20).to_str().unwrap()]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("huge.obj: the file is 257.0 MiB, more than the 256.0 MiB a mesh file may be"), "{err}");
    let e = tactus::geometry::surfaces::read_model_file(&sparse("huge.toml", 2 << 20)).unwrap_err().to_string();
    assert!(e.contains("more than the 1.0 MiB a closed-form model file may be"), "{e}");
}

#[test]
fn degenerate_command_line_parameters_get_a_message() {
    let dir = scratch("hostile-params");
    let model = root().join("assets/models/sphere_r33.toml");
    let model = model.to_str().unwrap();
    let out = dir.join("t");
    let out = out.to_str().unwrap();
    for (args, needle) in [
        (vec!["simulate", "--model", model, "--count", "0", "--out", out], "--count must be from 1 to 100000, got 0"),
        (vec!["simulate", "--model", model, "--points", "100001", "--out", out], "points per curve must be at most 10000"),
        (vec!["simulate", "--model", model, "--spacing", "1e300", "--out", out], "spacing must be positive and at most 1000 mm, got 1e300"),
        (
            vec!["recognize", "--models", model, "--touch", "x.json", "--max-candidates", "0"],
            "--max-candidates must be from 1 to 10000, got 0",
        ),
        (
            vec!["recognize", "--models", model, "--touch", "x.json", "--theta-step", "0"],
            "--theta-step must be in [0.001, 90] degrees, got 0",
        ),
    ] {
        let o = tactus(&args);
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(needle) && !err.contains("panicked"), "{args:?}: expected `{needle}` in {err}");
    }
}

#[test]
fn a_seed_at_u64_max_wraps_instead_of_overflowing() {
    let dir = scratch("hostile-seed-max");
    let model = root().join("assets/models/sphere_r33.toml");
    let seed = u64::MAX.to_string();
    let o = tactus(&["simulate", "--model", model.to_str().unwrap(), "--count", "2", "--seed", &seed, "--out", dir.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let t0: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.join("sphere_r33_00.truth.json")).unwrap()).unwrap();
    let t1: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.join("sphere_r33_01.truth.json")).unwrap()).unwrap();
    assert_eq!(t0["seed"].as_u64(), Some(u64::MAX));
    assert_eq!(t1["seed"].as_u64(), Some(0), "seed + 1 wraps to 0");
}

#[test]
fn a_short_fixed_seed_fuzz_run_of_every_reader_finds_no_panic() {
    for target in Target::ALL {
        let r = fuzz(target, 2_000, 2012, None, false, &|_, _| {}).expect("fuzzer starts");
        assert_eq!(r.inputs, 2_000);
        assert!(r.panics.is_empty(), "{}: {:?}", target.name(), r.panics);
        assert!(r.accepted > 0 && r.refused > 0, "{}: {} accepted, {} refused", target.name(), r.accepted, r.refused);
    }
}

#[test]
fn every_input_of_the_crash_corpus_is_answered_without_a_panic() {
    let corpus = root().join("tests/fuzz_corpus");
    let mut n = 0;
    for target in Target::ALL {
        for f in corpus_files(&corpus, target).expect("corpus readable") {
            let bytes = std::fs::read(&f).unwrap();
            assert!(run_one(target, &bytes).is_ok(), "{}: panicked: {:?}", f.display(), run_one(target, &bytes));
            n += 1;
        }
    }
    assert!(n >= 6, "the corpus holds {n} files");
}

#[test]
fn a_recording_appears_only_when_finished() {
    let dir = scratch("hostile-rrd");
    let target = dir.join("rec.rrd");
    let logger = tactus::rerun_log::Logger::from_args(Some(&target), None, "hostile").unwrap();
    drop(logger);
    assert!(!target.exists(), "an unfinished recording leaves no target");
    let logger = tactus::rerun_log::Logger::from_args(Some(&target), None, "hostile").unwrap();
    logger.finish().unwrap();
    assert!(std::fs::metadata(&target).unwrap().len() > 0);
    let stray: Vec<_> =
        std::fs::read_dir(&dir).unwrap().filter_map(|e| e.ok()).filter(|e| e.file_name().to_string_lossy().ends_with(".tmp")).collect();
    assert!(stray.is_empty(), "temporary files left: {stray:?}");
}
