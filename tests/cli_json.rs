//! The `--json` contract of `recognize` and `estimate` (README "recognize --json"): every
//! documented field with its type, the statuses, and the direction of the poses: `recognize`
//! maps data to model coordinates, `estimate` reports the contact in the data frame.

use std::path::{Path, PathBuf};

use nalgebra::{Matrix3, Point3, Vector3};
use serde_json::Value;
use tactus::geometry::surface::curvature_at;
use tactus::recognition::ModelGeometry;
use tactus::touch::{Touch, Truth};

use crate::support::{closed_form, root, scratch, stderr, stdout, tactus, write};

/// The closed-form study's sampling: 61 points 0.02 apart, ±0.001 noise.
const STUDY_SAMPLING: [&str; 3] = ["61", "0.02", "0.001"];

fn model_path(name: &str) -> String {
    root().join("assets/models").join(format!("{name}.toml")).display().to_string()
}

/// Simulates `count` touches on the ellipsoid at `(u, v) = (1.0, 0.4)` into `dir`, with curves
/// of `points` samples `spacing` apart and noise ±`noise`; returns the touch files.
fn simulate_on_the_ellipsoid(dir: &Path, count: usize, [points, spacing, noise]: [&str; 3], seed: &str) -> Vec<PathBuf> {
    let count_s = count.to_string();
    let o = tactus(&[
        "simulate",
        "--model",
        &model_path("ellipsoid"),
        "--uv",
        "1.0,0.4",
        "--count",
        &count_s,
        "--points",
        points,
        "--spacing",
        spacing,
        "--noise",
        noise,
        "--seed",
        seed,
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let files: Vec<PathBuf> = (0..count).map(|k| dir.join(format!("ellipsoid_{k:02}.json"))).collect();
    for f in &files {
        assert!(f.exists() && Truth::path_for(f)[0].exists(), "{} or its truth file missing", f.display());
    }
    files
}

/// `recognize --json` of `touches` against the ellipsoid and a flat sphere no ellipsoid touch
/// can match (curvature 0.01 against the ellipsoid's ≥ 0.25), with the closed-form study's fit.
fn recognize_json(dir: &Path, touches: &[PathBuf]) -> Vec<Value> {
    let flat = write(dir, "flat_sphere.toml", "family = \"sphere\"\nradius = 100.0\n");
    let mut args: Vec<String> =
        vec!["recognize".into(), "--models".into(), model_path("ellipsoid"), flat.display().to_string(), "--touch".into()];
    args.extend(touches.iter().map(|t| t.display().to_string()));
    args.extend(["--json", "--half-window", "0", "--degree", "4"].map(String::from));
    let o = tactus(&args.iter().map(String::as_str).collect::<Vec<_>>());
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    stdout(&o).lines().map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("not a JSON line ({e}): {l}"))).collect()
}

fn num(v: &Value, key: &str) -> f64 {
    v[key].as_f64().unwrap_or_else(|| panic!("`{key}` is not a number in {v}"))
}

fn vec3(v: &Value) -> Vector3<f64> {
    let a = v.as_array().unwrap_or_else(|| panic!("not an array: {v}"));
    assert_eq!(a.len(), 3, "{v}");
    Vector3::new(a[0].as_f64().unwrap(), a[1].as_f64().unwrap(), a[2].as_f64().unwrap())
}

fn mat3(v: &Value) -> Matrix3<f64> {
    let rows = v.as_array().unwrap_or_else(|| panic!("not an array: {v}"));
    assert_eq!(rows.len(), 3, "{v}");
    let r: Vec<Vector3<f64>> = rows.iter().map(vec3).collect();
    Matrix3::from_rows(&[r[0].transpose(), r[1].transpose(), r[2].transpose()])
}

#[test]
fn recognize_json_has_every_documented_field_with_its_type_one_line_per_touch() {
    let dir = scratch("json-fields");
    let touches = simulate_on_the_ellipsoid(&dir, 2, STUDY_SAMPLING, "5");
    let lines = recognize_json(&dir, &touches);
    assert_eq!(lines.len(), 2, "one line per touch");
    for (line, touch) in lines.iter().zip(&touches) {
        assert_eq!(line["touch"].as_str(), Some(touch.to_str().unwrap()));
        assert_eq!(line["recognized"].as_str(), Some("ellipsoid"), "{line}");
        for key in ["seconds", "k1", "k2", "noise_floor_mm", "fit_ratio", "location_spread_mm"] {
            assert!(num(line, key).is_finite(), "{key}");
        }
        assert!(num(line, "k1") >= num(line, "k2"));
        assert!(line["widened"].is_boolean() && line["location_determined"].is_boolean(), "{line}");
        assert_eq!(line["averaged"].as_u64(), Some(1), "a touch within the method's sampling is not averaged: {line}");
        assert!(line["tied_with"].as_array().is_some_and(|a| a.iter().all(Value::is_string)), "{line}");
        let models = line["models"].as_array().expect("models is an array");
        assert_eq!(models.len(), 2);
        // Ranked: the registered model first, the rejected one last.
        let (ok, nc) = (&models[0], &models[1]);
        assert_eq!((ok["name"].as_str(), ok["status"].as_str()), (Some("ellipsoid"), Some("ok")), "{ok}");
        assert!(num(ok, "error") >= 0.0 && num(ok, "error") < 0.01, "{ok}");
        assert!(ok["candidates"].as_u64().is_some_and(|n| n >= 1), "{ok}");
        assert!(ok["evaluations"].as_u64().is_some_and(|n| n >= 1), "{ok}");
        assert!(num(ok, "lookup_secs") >= 0.0 && num(ok, "search_secs") >= 0.0);
        vec3(&ok["contact"]);
        vec3(&ok["translation"]);
        let r = mat3(&ok["rotation"]);
        assert!((r.transpose() * r - Matrix3::identity()).norm() < 1e-9 && (r.determinant() - 1.0).abs() < 1e-9, "not a rotation: {r}");
        // The winner's fit over the noise floor is what `fit_ratio` says.
        assert!((num(line, "fit_ratio") - num(ok, "error") / num(line, "noise_floor_mm")).abs() < 1e-9);
        // The flat sphere: no candidates, nothing registered, nothing spent on searching.
        assert_eq!((nc["name"].as_str(), nc["status"].as_str()), (Some("flat_sphere"), Some("no_candidates")), "{nc}");
        assert_eq!(nc["candidates"].as_u64(), Some(0));
        assert_eq!(nc["evaluations"].as_u64(), Some(0));
        for key in ["error", "contact", "rotation", "translation"] {
            assert!(nc[key].is_null(), "`{key}` of a model without candidates: {}", nc[key]);
        }
        assert!(nc["lookup_secs"].is_number() && nc["search_secs"].is_number());
    }
}

#[test]
fn recognize_json_pose_maps_data_points_to_model_points() {
    let dir = scratch("json-pose");
    let touches = simulate_on_the_ellipsoid(&dir, 2, STUDY_SAMPLING, "9");
    let lines = recognize_json(&dir, &touches);
    let model = closed_form("ellipsoid");
    let ModelGeometry::ClosedForm(spec) = &model.geometry else { unreachable!() };
    let symmetries = spec.surface.symmetries();
    for (line, path) in lines.iter().zip(&touches) {
        let touch = Touch::read(path).unwrap();
        let truth = Truth::read(&Truth::path_for(path)[0]).unwrap();
        let best = &line["models"][0];
        let (r, t, contact) = (mat3(&best["rotation"]), vec3(&best["translation"]), vec3(&best["contact"]));
        // p_model = R p_data + t: the data contact lands on the reported contact (model frame)...
        let mapped = r * touch.contact_point().coords + t;
        assert!((mapped - contact).norm() < 0.01, "{}: R·contact + t = {mapped:?}, contact {contact:?}", path.display());
        // ...and every data point lands on the ellipsoid x²/4 + y²/2.25 + z² = 1.
        let worst =
            touch.curves.iter().flatten().map(|p| spec.surface.taylor_distance(&Point3::from(r * p.coords + t))).fold(0.0, f64::max);
        assert!(worst < 0.01, "{}: a registered data point lies {worst} from the surface", path.display());
        // The truth says data = Rt·model + tt, so R = S·Rtᵀ and t = −R·tt, for the symmetry S
        // of the ellipsoid that relates the reported contact to the true one.
        let (rt, tt) = (truth.rotation_matrix(), Vector3::from(truth.translation));
        let s = symmetries
            .iter()
            .min_by(|a, b| ((*a * truth.contact().coords) - contact).norm().total_cmp(&((*b * truth.contact().coords) - contact).norm()))
            .unwrap();
        assert!(
            (s * truth.contact().coords - contact).norm() < 0.01,
            "{}: contact {contact:?}, truth {:?}",
            path.display(),
            truth.contact()
        );
        assert!((r - s * rt.transpose()).norm() < 0.02, "{}: rotation {r} is not S·Rᵀ = {}", path.display(), s * rt.transpose());
        assert!((t + r * tt).norm() < 0.02, "{}: translation {t:?}, expected {:?}", path.display(), -(r * tt));
    }
}

#[test]
fn estimate_json_reports_the_contact_geometry_in_the_data_frame() {
    let dir = scratch("json-estimate");
    let touches = simulate_on_the_ellipsoid(&dir, 1, ["21", "0.002", "0"], "3");
    let o = tactus(&["estimate", "--touch", touches[0].to_str().unwrap(), "--json", "--half-window", "0", "--degree", "4"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let out = stdout(&o);
    assert_eq!(out.lines().count(), 1, "{out}");
    let e: Value = serde_json::from_str(out.trim()).unwrap();
    assert_eq!(e["touch"].as_str(), Some(touches[0].to_str().unwrap()));
    let (contact, normal, dir1, dir2) = (vec3(&e["contact"]), vec3(&e["normal"]), vec3(&e["dir1"]), vec3(&e["dir2"]));
    let (k1, k2, sigma) = (num(&e, "k1"), num(&e, "k2"), num(&e, "curvature_sigma"));
    for key in ["normal_curvatures", "residual_rms"] {
        let a = e[key].as_array().unwrap_or_else(|| panic!("`{key}` is not an array"));
        assert!(a.len() == 3 && a.iter().all(Value::is_f64), "{key}: {}", e[key]);
    }
    // Short noise-free sections: a quartic follows each exactly.
    assert!(e["residual_rms"].as_array().unwrap().iter().all(|r| (0.0..1e-6).contains(&r.as_f64().unwrap())), "{}", e["residual_rms"]);
    assert!(sigma >= 0.0 && sigma.is_finite());
    // The exact geometry at (1.0, 0.4), moved into the data frame by the truth's motion.
    let truth = Truth::read(&Truth::path_for(&touches[0])[0]).unwrap();
    let (rt, tt) = (truth.rotation_matrix(), Vector3::from(truth.translation));
    let model = closed_form("ellipsoid");
    let ModelGeometry::ClosedForm(spec) = &model.geometry else { unreachable!() };
    let exact = curvature_at(spec.surface.as_ref(), 1.0, 0.4).unwrap();
    let p_data = rt * spec.surface.point(1.0, 0.4).coords + tt;
    assert!((contact - p_data).norm() < 1e-9, "contact {contact:?} is not R·p + t = {p_data:?}");
    assert!(
        (normal.norm() - 1.0).abs() < 1e-9 && normal.dot(&(rt * exact.normal)) > 1.0 - 1e-6,
        "normal {normal:?}, exact {:?}",
        rt * exact.normal
    );
    assert!(k1 >= k2 && k2 > 0.0, "the ellipsoid is convex: ({k1}, {k2})");
    assert!(
        (k1 - exact.k1).abs() < 1e-3 * exact.k1 && (k2 - exact.k2).abs() < 1e-3 * exact.k1,
        "({k1}, {k2}) vs exact ({}, {})",
        exact.k1,
        exact.k2
    );
    assert!(dir1.dot(&(rt * exact.dir1)).abs() > 0.999, "dir1 {dir1:?} is not the k1 direction {:?}", rt * exact.dir1);
    assert!(dir1.dot(&normal).abs() < 1e-9 && dir2.dot(&normal).abs() < 1e-9 && dir1.dot(&dir2).abs() < 1e-9, "not an orthonormal frame");
}

#[test]
fn bench_json_summarizes_counts_stages_memory_and_every_touch() {
    let dir = scratch("bench-json");
    let touches = simulate_on_the_ellipsoid(&dir, 3, STUDY_SAMPLING, "5");
    let flat = write(&dir, "flat_sphere.toml", "family = \"sphere\"\nradius = 100.0\n");
    let ellipsoid = model_path("ellipsoid");
    let bench = |extra: &[&str]| {
        let mut args = vec!["bench", "--models", &ellipsoid, flat.to_str().unwrap(), "--touches", dir.to_str().unwrap(), "--json"];
        args.extend(["--half-window", "0", "--degree", "4"]);
        args.extend(extra);
        tactus(&args)
    };
    let o = bench(&[]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let out = stdout(&o);
    assert_eq!(out.lines().count(), 1, "one JSON object: {out}");
    let v: Value = serde_json::from_str(out.trim()).unwrap();
    assert_eq!(v["touches"], 3);
    assert_eq!(v["right"], 3, "{v}");
    assert_eq!(v["top1"], 1.0);
    assert_eq!((v["unknown"].as_u64(), v["wrong"].as_u64(), v["confidently_wrong"].as_u64()), (Some(0), Some(0), Some(0)));
    // The localization figures are those of the touches (raw distances: the ellipsoid's
    // mirror placements are not folded here, unlike in the experiments).
    let mut locs: Vec<f64> = v["per_touch"].as_array().unwrap().iter().map(|t| num(t, "localization_mm")).collect();
    locs.sort_by(f64::total_cmp);
    assert_eq!(num(&v, "localization_median_mm"), locs[1], "{v}");
    assert_eq!(num(&v, "localization_p90_mm"), locs[2], "{v}");
    assert!(num(&v, "seconds_per_touch_median") > 0.0 && num(&v, "wall_seconds") > 0.0);
    // Linux: the peak resident memory is read from /proc and is at least a few MB.
    assert!(num(&v, "peak_resident_mb") > 5.0, "{v}");
    // What ran it: this machine's cores and memory (Linux: from /proc), the build's version,
    // its debug assertions (a test build has them) and its features.
    let m = &v["machine"];
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get()) as u64;
    assert_eq!(m["cores"].as_u64(), Some(cores), "{m}");
    assert!(m["threads"].as_u64().is_some_and(|t| t >= 1), "{m}");
    assert!(m["memory_mb"].as_f64().is_some_and(|mb| mb > 100.0), "{m}");
    // The processor's model where /proc/cpuinfo names one (it does on x86), else null.
    assert!(m["cpu"].is_null() || m["cpu"].as_str().is_some_and(|c| !c.is_empty()), "{m}");
    assert_eq!(m["build"]["version"], env!("CARGO_PKG_VERSION"), "{m}");
    assert_eq!(m["build"]["debug_assertions"], cfg!(debug_assertions), "{m}");
    assert_eq!(
        (m["build"]["gui"].as_bool(), m["build"]["rerun"].as_bool()),
        (Some(cfg!(feature = "gui")), Some(cfg!(feature = "rerun"))),
        "{m}"
    );
    let stages = &v["stages"];
    // Closed forms are not screened: every distance query is the searches'.
    assert_eq!(stages["screening_queries"], 0, "{stages}");
    assert!(stages["search_queries"].as_u64().unwrap() > 100, "{stages}");
    assert!(num(stages, "search_s") > 0.0 && num(stages, "lookup_s") >= 0.0);
    let per = v["per_touch"].as_array().unwrap();
    assert_eq!(per.len(), 3);
    // The location counts are those of the right answers' per-touch flags.
    let right = || per.iter().filter(|t| t["recognized"] == t["truth"]);
    let flagged = right().filter(|t| t["location_determined"] == false).count();
    let off = right().filter(|t| t["location_determined"] == true && num(t, "localization_mm") > 5.0).count();
    assert_eq!(v["right_location_not_determined"].as_u64(), Some(flagged as u64), "{v}");
    assert_eq!(v["right_location_determined_but_off"].as_u64(), Some(off as u64), "{v}");
    for t in per {
        assert!(t["location_determined"].is_boolean() && num(t, "location_spread_mm") >= 0.0, "{t}");
    }
    let names: Vec<&str> = per.iter().map(|t| t["touch"].as_str().unwrap()).collect();
    assert_eq!(names, touches.iter().map(|t| t.file_name().unwrap().to_str().unwrap()).collect::<Vec<_>>());
    for t in per {
        assert_eq!(t["recognized"], "ellipsoid");
        assert_eq!(t["truth"], "ellipsoid");
        assert!(num(t, "confidence") > 0.5, "{t}");
        let s = &t["stages"];
        assert!(s["search_queries"].as_u64().unwrap() > 0);
        // A closed form's candidates are all searched from their sites, none from a screened
        // pose; the kept searches' queries are part of the stage's (which also counts the
        // closest-point measurements and the winner's slack).
        let by = &t["search_queries_by_start"];
        let q = |k: &str| by[k].as_u64().unwrap_or_else(|| panic!("{k}: {by}"));
        assert_eq!((q("screened_pose"), q("site_in_contention")), (0, 0), "{by}");
        assert!(q("site_other") > 0 && q("site_other") <= s["search_queries"].as_u64().unwrap(), "{by} {s}");
    }
    let summed: u64 = per.iter().map(|t| t["stages"]["search_queries"].as_u64().unwrap()).sum();
    assert_eq!(summed, stages["search_queries"].as_u64().unwrap(), "the summary is the sum of the touches");
    // No warm-up unless asked for; with `--warm` it is timed apart and the answers are the same.
    assert!(v["warm_seconds"].is_null(), "{v}");
    let o = bench(&["--warm"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let w: Value = serde_json::from_str(stdout(&o).trim()).unwrap();
    assert!(num(&w, "warm_seconds") >= 0.0, "{w}");
    let answers = |v: &Value| {
        v["per_touch"]
            .as_array()
            .unwrap()
            .iter()
            .map(|t| (t["recognized"].clone(), t["confidence"].clone(), t["localization_mm"].clone()))
            .collect::<Vec<_>>()
    };
    assert_eq!(answers(&w), answers(&v));
    // What each touch's results hold: their parts add up, closed forms hold no screening, and
    // the summary's largest is the largest touch's.
    for t in per {
        let m = &t["result_mb"];
        assert!(num(m, "candidates") > 0.0 && num(m, "searches") > 0.0, "{m}");
        assert_eq!(num(m, "screening"), 0.0, "{m}");
        assert!((num(m, "candidates") + num(m, "screening") + num(m, "searches") - num(m, "total")).abs() < 1e-12, "{m}");
    }
    let largest = per.iter().map(|t| num(&t["result_mb"], "total")).fold(0.0, f64::max);
    assert_eq!(num(&v["largest_result_mb"], "total"), largest, "{v}");
}
