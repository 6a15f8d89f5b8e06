//! Bad input never panics: each malformed touch, model or mesh file exits with code 2 and one
//! line that names the file and the problem.

use crate::support::{good_touch_json, scratch, stderr, tactus, write};

/// Runs `tactus estimate` on a touch text and returns (exit code, stderr).
fn estimate(name: &str, text: &str) -> (i32, String) {
    let dir = scratch(&format!("bad-touch-{name}"));
    let p = write(&dir, name, text);
    let o = tactus(&["estimate", "--touch", p.to_str().unwrap()]);
    (o.status.code().unwrap_or(-1), stderr(&o))
}

fn assert_rejected(name: &str, text: &str, needle: &str) {
    let (code, err) = estimate(name, text);
    assert_eq!(code, 2, "{name}: exit code {code}, stderr: {err}");
    let lines: Vec<&str> = err.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(lines.len(), 1, "{name}: expected one line, got {err:?}");
    assert!(lines[0].contains(name), "{name}: the message does not name the file: {}", lines[0]);
    assert!(lines[0].contains(needle), "{name}: expected `{needle}` in: {}", lines[0]);
    assert!(!err.contains("panicked"), "{name}: panic: {err}");
}

#[test]
fn a_well_formed_touch_is_accepted() {
    let (code, err) = estimate("good.json", &good_touch_json());
    assert_eq!(code, 0, "{err}");
}

#[test]
fn a_touch_with_a_byte_order_mark_is_accepted() {
    let (code, err) = estimate("bom.json", &format!("\u{feff}{}", good_touch_json()));
    assert_eq!(code, 0, "{err}");
}

#[test]
fn a_touch_with_two_curves_is_rejected() {
    let text = good_touch_json();
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    let mut v2 = v.clone();
    v2["curves"].as_array_mut().unwrap().pop();
    assert_rejected("two-curves.json", &v2.to_string(), "exactly 3 curves, this one has 2");
}

#[test]
fn a_touch_with_nan_is_rejected() {
    let text = good_touch_json().replacen("[0, 0, 0]", "[NaN, 0, 0]", 1);
    assert_rejected("nan.json", &text, "not valid JSON");
    let v: serde_json::Value = serde_json::from_str(&good_touch_json()).unwrap();
    let mut v2 = v.clone();
    v2["curves"][1][4][2] = serde_json::Value::String("NaN".into());
    assert_rejected("nan-string.json", &v2.to_string(), "curve 1, point 4: coordinate 2 is not a finite number");
}

/// A coordinate beyond a kilometre is a unit or file error, refused before the fits: at 1e50
/// their sums overflowed the window's width (a panic), at 1e308 they gave NaN curvatures and an
/// "unknown" at confidence 1.
#[test]
fn a_touch_with_a_coordinate_beyond_a_kilometre_is_rejected() {
    for (value, shown) in [(1e50, "1e50"), (1e308, "1e308"), (-2e6, "-2e6")] {
        let mut v: serde_json::Value = serde_json::from_str(&good_touch_json()).unwrap();
        v["curves"][0][3][1] = serde_json::json!(value);
        let name = format!("far-{shown}.json");
        assert_rejected(&name, &v.to_string(), &format!("curve 0, point 3: coordinate 1 is {shown} mm, beyond ±1e6 mm"));
    }
    let dir = scratch("bad-touch-far-recognize");
    let mut v: serde_json::Value = serde_json::from_str(&good_touch_json()).unwrap();
    v["curves"][2][5][0] = serde_json::json!(1e50);
    let p = write(&dir, "far.json", &v.to_string());
    let o = tactus(&["recognize", "--models", "assets/models/sphere_r33.toml", "--touch", p.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("curve 2, point 5: coordinate 0 is 1e50 mm"), "{}", stderr(&o));
}

/// A sample far off its curve (a spike) or a jump inside a curve is refused: the curve fits
/// would run across it, and the answer changed silently.
#[test]
fn a_touch_with_a_stray_sample_or_a_jump_is_rejected() {
    let mut v: serde_json::Value = serde_json::from_str(&good_touch_json()).unwrap();
    let z = v["curves"][1][6][2].as_f64().unwrap();
    v["curves"][1][6][2] = serde_json::json!(z + 1000.0);
    assert_rejected("spike.json", &v.to_string(), "curve 1, points 5 to 6: a step of");
    let mut v: serde_json::Value = serde_json::from_str(&good_touch_json()).unwrap();
    let curve = v["curves"][0].as_array_mut().unwrap();
    let n = curve.len();
    for p in curve[n - 3..].iter_mut() {
        p[0] = serde_json::json!(p[0].as_f64().unwrap() + 500.0);
    }
    assert_rejected("jump.json", &v.to_string(), &format!("curve 0, points {} to {}: a step of", n - 4, n - 3));
}

#[test]
fn a_curve_of_two_points_is_rejected() {
    let mut v: serde_json::Value = serde_json::from_str(&good_touch_json()).unwrap();
    v["curves"][2] = serde_json::json!([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]);
    assert_rejected("two-points.json", &v.to_string(), "curve 2 has 2 points");
}

#[test]
fn curves_that_do_not_cross_are_rejected() {
    let mut v: serde_json::Value = serde_json::from_str(&good_touch_json()).unwrap();
    for p in v["curves"][1].as_array_mut().unwrap() {
        p[2] = serde_json::json!(p[2].as_f64().unwrap() + 50.0);
    }
    assert_rejected("apart.json", &v.to_string(), "the curves do not cross");
}

#[test]
fn a_truncated_touch_is_rejected() {
    let text = good_touch_json();
    assert_rejected("truncated.json", &text[..text.len() / 2], "not valid JSON");
    assert_rejected("empty.json", "", "not valid JSON");
}

#[test]
fn a_touch_of_another_format_is_rejected() {
    let text = good_touch_json().replace("tactus.touch.v1", "tactus.touch.v9");
    assert_rejected("v9.json", &text, "expected `tactus.touch.v1`");
}

/// Curves laid along one line at the contact, within a degree of one another or one laid back
/// along another, are refused by name: one line of samples does not give the curvature (the
/// estimate had an uncertainty of 300 mm⁻¹, and the recognition still named a model).
#[test]
fn curves_along_one_line_are_rejected_by_name() {
    let curve = |dx: f64, dy: f64, bend: f64| -> String {
        let pts: Vec<String> = (-3..=3).map(|i| format!("[{}, {}, {}]", dx * i as f64, dy * i as f64, bend * (i * i) as f64)).collect();
        format!("[{}]", pts.join(", "))
    };
    let touch = |a: String, b: String, c: String| format!(r#"{{"format": "tactus.touch.v1", "curves": [{a}, {b}, {c}]}}"#);
    let close = touch(curve(1.0, 0.0, 0.01), curve(1.0, 0.012, 0.011), curve(1.0, -0.012, 0.009));
    assert_rejected("aligned.json", &close, "curves 0 and 1 run within 0.69° of one line at the contact");
    let back = touch(curve(1.0, 0.0, 0.01), curve(0.5, 0.866, 0.01), curve(-1.0, -0.01, 0.01));
    assert_rejected("laid_back.json", &back, "curves 0 and 2 run within 0.57° of one line");
    // The method's 60° and a sloppier 20° both pass.
    let (code, err) = estimate("twenty.json", &touch(curve(1.0, 0.0, 0.01), curve(0.94, 0.342, 0.01), curve(0.766, 0.643, 0.01)));
    assert_eq!(code, 0, "{err}");
}

/// A key given twice in one object is refused, not read as its last value.
#[test]
fn a_key_given_twice_is_rejected() {
    let text = good_touch_json().replace("\"units\": \"mm\"", "\"contact\": [0, 0, 0], \"units\": \"mm\", \"contact\": [9, 9, 9]");
    assert_rejected("two_contacts.json", &text, "the key `contact` is given twice in one object");
    let text = good_touch_json().replace("\"units\": \"mm\"", "\"units\": \"mm\", \"units\": \"mm\"");
    assert_rejected("two_units.json", &text, "the key `units` is given twice");
}

/// `units` is the string "mm" or absent: a number or a null is refused, not read as millimetres.
#[test]
fn units_that_are_not_a_string_are_rejected() {
    for (name, units) in [("units5.json", "5"), ("units_null.json", "null"), ("units_list.json", "[\"mm\"]")] {
        let text = good_touch_json().replace("\"units\": \"mm\"", &format!("\"units\": {units}"));
        assert!(text.contains(&format!("\"units\": {units}")), "{text}");
        assert_rejected(name, &text, "`units` must be the string \"mm\" (or left out)");
    }
}

fn model_rejected(name: &str, text: &str, needle: &str) {
    let dir = scratch(&format!("bad-model-{name}"));
    let m = write(&dir, name, text);
    let t = write(&dir, "touch.json", &good_touch_json());
    let o = tactus(&["recognize", "--models", m.to_str().unwrap(), "--touch", t.to_str().unwrap()]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{name}: {err}");
    let lines: Vec<&str> = err.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(lines.len(), 1, "{name}: expected one line, got {err:?}");
    assert!(lines[0].contains(name) && lines[0].contains(needle), "{name}: expected `{needle}` in: {}", lines[0]);
}

#[test]
fn a_model_of_unknown_family_is_rejected() {
    model_rejected("blob.toml", "family = \"blob\"\n", "unknown family `blob`");
}

#[test]
fn a_model_missing_a_parameter_is_rejected() {
    model_rejected("ell.toml", "family = \"ellipsoid\"\na = 1.0\nb = 2.0\n", "needs parameter `c`");
}

#[test]
fn a_model_with_broken_toml_is_rejected() {
    model_rejected(
        "broken.toml",
        "family = \"sphere\nradius = 3\n",
        "not valid TOML: invalid basic string, expected `\"` (line 1, column 17)",
    );
}

/// A typo inside `[table]` or `[domain]` is refused as one at the top level is (it used to be
/// ignored: `nuu = 500` built the default 100 × 100 table).
#[test]
fn a_model_with_an_unknown_key_in_its_table_or_domain_is_rejected() {
    model_rejected(
        "table-typo.toml",
        "family = \"sphere\"\nradius = 30.0\n[table]\nnuu = 500\n",
        "unknown key `table.nuu` for family `sphere` (expected: table.nu, table.nv)",
    );
    model_rejected(
        "domain-typo.toml",
        "family = \"sphere\"\nradius = 30.0\n[domain]\nu = [0.0, 1.0]\nw = [0.0, 1.0]\n",
        "unknown key `domain.w` for family `sphere` (expected: domain.u, domain.v)",
    );
}

/// A model path that is a loop of symbolic links says so, not "no such file".
#[cfg(unix)]
#[test]
fn a_model_path_that_loops_says_so() {
    let dir = scratch("bad-model-loop");
    let (a, b) = (dir.join("a.toml"), dir.join("b.toml"));
    let _ = (std::fs::remove_file(&a), std::fs::remove_file(&b));
    std::os::unix::fs::symlink(&b, &a).unwrap();
    std::os::unix::fs::symlink(&a, &b).unwrap();
    let touch = write(&dir, "t.json", &good_touch_json());
    let o = tactus(&["recognize", "--models", a.to_str().unwrap(), "--touch", touch.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    let err = stderr(&o);
    assert!(err.contains("a.toml") && err.contains("symbolic links") && !err.contains("no such model"), "{err}");
}

#[test]
fn a_model_with_a_negative_radius_is_rejected() {
    model_rejected("neg.toml", "family = \"sphere\"\nradius = -3\n", "must be positive");
}

#[test]
fn csv_import_builds_a_touch_and_rejects_bad_rows() {
    let dir = scratch("csv");
    let v: serde_json::Value = serde_json::from_str(&good_touch_json()).unwrap();
    let mut paths = Vec::new();
    for c in 0..3 {
        let rows: Vec<String> = v["curves"][c].as_array().unwrap().iter().map(|p| format!("{},{},{}", p[0], p[1], p[2])).collect();
        paths.push(write(&dir, &format!("c{c}.csv"), &format!("x,y,z\n{}\n", rows.join("\n"))));
    }
    let out = dir.join("touch.json");
    // `touch import` of the three curves' files, the middle one given.
    let import = |middle: &std::path::Path, out: &std::path::Path| {
        tactus(&[
            "touch",
            "import",
            paths[0].to_str().unwrap(),
            middle.to_str().unwrap(),
            paths[2].to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ])
    };
    let o = import(&paths[1], &out);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let t = tactus::touch::Touch::read(&out).unwrap();
    assert_eq!(t.n_points(), 21);
    // A spreadsheet's quoted fields are the same rows (the first was skipped as a header).
    let quoted: Vec<String> =
        v["curves"][1].as_array().unwrap().iter().map(|p| format!("\"{}\",\"{}\",\"{}\"", p[0], p[1], p[2])).collect();
    let q = write(&dir, "quoted.csv", &quoted.join("\n"));
    let again = dir.join("quoted.json");
    let o = import(&q, &again);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert_eq!(tactus::touch::Touch::read(&again).unwrap(), t);
    let bad = write(&dir, "bad.csv", "1,2,3\n4,5\n");
    let o = import(&bad, &out);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("bad.csv: line 2: expected 3 numbers"), "{}", stderr(&o));
}

#[test]
fn a_missing_model_path_is_rejected() {
    let dir = scratch("missing-model");
    let t = write(&dir, "touch.json", &good_touch_json());
    let missing = dir.join("no-such-models");
    let o = tactus(&["recognize", "--models", missing.to_str().unwrap(), "--touch", t.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("no-such-models: no such model file or folder"), "{}", stderr(&o));
}
