//! The method's closed-form simulation study, reproduced: every run recognized, localization
//! well below the curve spacing, and the real objects' error matrix minimal on its diagonal.

use tactus::recognition::TableParams;
use tactus::recognition::model::load_models;

use crate::support::root;

#[test]
fn the_closed_form_study_recognizes_40_of_40_and_localizes_below_the_spacing() {
    let dir = root().join("assets/models");
    let names = |ns: &[&str]| ns.iter().map(|n| dir.join(format!("{n}.toml"))).collect::<Vec<_>>();
    let sim =
        load_models(&names(&["ellipsoid", "elliptic_paraboloid", "monkey_saddle", "crossed_trough"]), &TableParams::default(), &|_| {})
            .unwrap();
    let real = load_models(&names(&["cylinder_d50", "cylinder_d94", "elliptic_cylinder", "sphere_r33"]), &TableParams::default(), &|_| {})
        .unwrap();
    let study = tactus::experiment::closed_form_study(&sim, &real, &tactus::cli::experiment::closed_form_params(), 2012).unwrap();
    assert_eq!((study.recognized, study.runs), (40, 40), "{}", study.markdown);
    let spacing = tactus::experiment::simulation_sampling().spacing_mm;
    assert!(study.mean_localization < 0.5 * spacing, "mean localization {} vs spacing {spacing}", study.mean_localization);
    assert!(study.real_diagonal, "{}", study.markdown);
}

#[test]
fn the_noise_study_counts_every_touch_once_shares_the_base_condition_and_plots_it() {
    use tactus::experiment::noise::{Axis, Plan, markdown, plot, run};
    let db = vec![crate::support::closed_form("sphere_r33"), crate::support::closed_form("cylinder_d50")];
    let plan = Plan {
        base: tactus::experiment::mesh_sampling(),
        axes: vec![(Axis::Noise, vec![0.0, 0.1]), (Axis::Points, vec![11.0, 21.0])],
        per_model: 2,
        open_set: vec![Axis::Noise],
        seed: 7,
    };
    let mut heard = 0;
    let cells = run("two closed forms", &db, &tactus::recognition::RecognizeParams::default(), &plan, &mut |_| heard += 1).unwrap();
    assert_eq!(cells.len(), 4);
    for c in &cells {
        assert_eq!(c.touches + c.skipped, 4, "{c:?}");
        assert_eq!(c.right + c.unknown + c.wrong, c.touches, "{c:?}");
        assert!(c.wrong_untied <= c.wrong);
        assert_eq!(c.localization_mm.len(), c.right, "every right answer is localized");
    }
    let (noise0, noise01, points11, points21) = (&cells[0], &cells[1], &cells[2], &cells[3]);
    // Sphere against cylinder without noise: every touch named right, and with its model left
    // out every touch is answered unknown.
    assert_eq!((noise0.right, noise0.touches), (4, 4), "{noise0:?}");
    assert_eq!((noise0.open_unknown, noise0.open_touches), (4, 4), "{noise0:?}");
    // The points axis has no open-set run; its 21-point value is the base condition, shared.
    assert_eq!(points11.open_touches, 0);
    assert_eq!((points21.axis, points21.value), (Some(Axis::Points), 21.0));
    assert_eq!((points21.right, points21.touches, points21.open_touches), (noise01.right, noise01.touches, noise01.open_touches));
    assert_eq!(points21.localization_mm, noise01.localization_mm);
    // In-database and open-set recognitions: 3 distinct conditions × 4, plus 2 × 4 left out.
    assert_eq!(heard, 3 * 4 + 2 * 4);
    let md = markdown(&cells);
    assert!(md.contains("### two closed forms") && md.contains("| noise half-width, mm |") && md.contains("| points per curve |"), "{md}");
    assert!(md.contains("| 0 | 4 | 4/4 (100%) | 0 | 0 (0) |"), "{md}");
    let png = plot(&cells, "two closed forms", "test").unwrap();
    let img = image::load_from_memory(&png).unwrap();
    assert_eq!((img.width(), img.height()), tactus::experiment::plot::SIZE);
    // Not a blank canvas: lines of four colours were drawn.
    let rgb = img.to_rgb8();
    let coloured = rgb.pixels().filter(|p| !(p[0] == p[1] && p[1] == p[2])).count();
    assert!(coloured > 2000, "{coloured} coloured pixels");
}

#[test]
fn the_noise_study_refuses_a_condition_the_simulator_cannot_make_naming_the_axis() {
    use tactus::experiment::noise::{Axis, Plan};
    let plan = Plan {
        base: tactus::experiment::mesh_sampling(),
        axes: vec![(Axis::Points, vec![21.0, 8.0])],
        per_model: 1,
        open_set: vec![],
        seed: 1,
    };
    let e = plan.validate().unwrap_err().to_string();
    assert!(e.contains("points per curve = 8") && e.contains("must be odd"), "{e}");
    let angle = Plan { axes: vec![(Axis::Angle, vec![95.0])], ..plan.clone() };
    assert!(angle.validate().unwrap_err().to_string().contains("plane angle"));
    let none = Plan { per_model: 0, ..plan };
    assert!(none.validate().unwrap_err().to_string().contains("--touches"));
}

#[test]
fn calibrate_writes_every_record_and_leaves_no_partial_file_when_it_finishes() {
    use crate::support::{scratch, stderr, tactus, write};
    let dir = scratch("calibrate-data");
    let db = dir.join("db");
    std::fs::create_dir_all(&db).unwrap();
    write(&db, "sphere.toml", "family = \"sphere\"\nradius = 33.0\n");
    write(&db, "cylinder.toml", "family = \"cylinder\"\nradius = 25.2\nheight = 120.0\n");
    let data = dir.join("records.jsonl");
    let out = dir.join("E.md");
    let o = tactus(&[
        "experiment",
        "calibrate",
        "--models",
        db.to_str().unwrap(),
        "--touches",
        "2",
        "--noise",
        "0.1",
        "--data",
        data.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let text = std::fs::read_to_string(&data).unwrap();
    // 2 models × 1 noise level × 2 touches, each recognized with and without its model.
    assert_eq!(text.lines().count(), 8, "{text}");
    for line in text.lines() {
        let v: serde_json::Value = serde_json::from_str(line).unwrap();
        assert!(v["ratios"].as_array().is_some_and(|r| !r.is_empty()), "{line}");
    }
    let mut partial = data.clone().into_os_string();
    partial.push(".partial");
    assert!(!std::path::Path::new(&partial).exists(), "the partial file was left behind");
    let md = std::fs::read_to_string(&out).unwrap();
    assert!(md.contains("<!-- confidence:begin -->") && md.contains("| stated confidence |"), "{md}");
}

#[test]
fn the_scaling_summary_separates_the_touches_answered_with_and_without_the_scan_and_refuses_a_summary_without_them() {
    use crate::support::{scratch, stderr, stdout, tactus, write};
    let dir = scratch("scaling");
    let summary = |models: u32, secs: &[(f64, bool)]| {
        let per_touch: Vec<String> = secs.iter().map(|(s, scan)| format!(r#"{{"seconds": {s}, "scanned": {scan}}}"#)).collect();
        format!(
            r#"{{"models": {models}, "touches": {}, "top1": 1.0, "seconds_per_touch_median": 2.0, "seconds_per_touch_p90": 9.0,
                "load_seconds": 0.5, "peak_resident_mb": {}, "per_touch": [{}]}}"#,
            secs.len(),
            100 * models,
            per_touch.join(",")
        )
    };
    let small = write(&dir, "small.json", &summary(6, &[(0.1, false), (0.3, false), (9.0, true)]));
    let large = write(&dir, "large.json", &summary(50, &[(0.5, false), (1.5, false), (20.0, true), (40.0, true)]));
    let png = dir.join("scaling.png");
    let o = tactus(&["experiment", "scaling", "--from", large.to_str().unwrap(), small.to_str().unwrap(), "--out", png.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let table = stdout(&o);
    // Sorted by size; mean 9.4/3 and 62/4; the median of each kind as `tactus bench` takes it (the
    // upper middle of an even count).
    let rows: Vec<&str> = table.lines().filter(|l| l.starts_with("| 6 ") || l.starts_with("| 50 ")).collect();
    assert_eq!(rows.len(), 2, "{table}");
    assert!(rows[0].starts_with("| 6 | 3 | 100.0% | 3.133 / 2.000 / 9.000 | 2, 0.300 | 1, 9.000 | 0.5 | 600 |"), "{table}");
    assert!(rows[1].starts_with("| 50 | 4 | 100.0% | 15.500 / 2.000 / 9.000 | 2, 1.500 | 2, 40.000 | 0.5 | 5000 |"), "{table}");
    let bytes = std::fs::read(&png).unwrap();
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");

    // A summary whose touches do not say whether they ran the scan is refused with exit 2.
    let bare = write(&dir, "bare.json", &summary(6, &[(0.1, false)]).replace(r#""scanned": false"#, r#""scanned": 1"#));
    let o = tactus(&["experiment", "scaling", "--from", bare.to_str().unwrap(), "--out", dir.join("x.png").to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    let err = stderr(&o);
    assert!(err.contains("bare.json") && err.contains("per_touch[0]") && err.contains("scanned"), "{err}");
    assert!(!dir.join("x.png").exists());
}

#[test]
fn the_retrieval_study_ranks_a_balls_touches_before_the_other_ball_and_refuses_a_bad_radius() {
    use crate::support::{ball_obj, scratch, stderr, stdout, tactus_with_cache};
    let dir = scratch("retrieval_study");
    let db = dir.join("db");
    std::fs::create_dir_all(&db).unwrap();
    ball_obj(&db, "big.obj", 40.0);
    ball_obj(&db, "small.obj", 25.0);
    let touches = dir.join("touches");
    let cache = dir.join("cache");
    let sim = tactus_with_cache(
        &["simulate", "--model", db.join("big.obj").to_str().unwrap(), "--count", "2", "--seed", "5", "--out", touches.to_str().unwrap()],
        &cache,
    );
    assert!(sim.status.success(), "{}", stderr(&sim));
    // The study on these touches and balls, with `extra` arguments.
    let study = |extra: &[&str]| {
        let mut args = vec!["experiment", "retrieval", "--models", db.to_str().unwrap(), "--touches", touches.to_str().unwrap()];
        args.extend_from_slice(extra);
        tactus_with_cache(&args, &cache)
    };
    let out = study(&[]);
    assert!(out.status.success(), "{}", stderr(&out));
    let md = stdout(&out);
    // Two touch rows, then the summary: both touches' true sites found under every weight
    // (the ranks themselves are checked in `experiment::retrieval`'s unit test).
    for name in ["big_00", "big_01"] {
        assert!(md.contains(&format!("| {name} |")), "{md}");
    }
    let summary: Vec<&str> = md.lines().filter(|l| l.starts_with("| 0 |") || l.starts_with("| 0.5 |")).collect();
    assert_eq!(summary.len(), 2, "{md}");
    for line in summary {
        assert!(line.contains("| 2 |"), "two touches ranked: {line}");
    }
    let refused = |extra: &[&str], message: &str| {
        let bad = study(extra);
        assert_eq!(bad.status.code(), Some(2), "{}", stderr(&bad));
        assert!(stderr(&bad).contains(message), "{message} in {}", stderr(&bad));
    };
    refused(&["--radius", "0"], "--radius must be from 1 to 100 mm, got 0");
    // The height rings: both touches' true sites ranked by every way of scoring them.
    let rings = study(&["--weights", "0", "--rings", "5.5,11"]);
    assert!(rings.status.success(), "{}", stderr(&rings));
    let md = stdout(&rings);
    assert!(md.contains("Height rings at 5.5, 11 mm") && md.contains("Positions among the first pass's candidates"), "{md}");
    for order in ["| rings, every turn | 2 |", "| detrended, every turn | 2 |", "| detrended, seeded turns + 10 × Δk | 2 |"] {
        assert!(md.contains(order), "{order} in {md}");
    }
    // Among the first pass's candidates: the big ball's 250 nearest in curvature on its convex
    // side (the concave side's box holds nothing), none of them near the contact on a ball whose
    // every entry has the same curvature (the unit test places the site with an uncapped lookup).
    for name in ["big_00", "big_01"] {
        assert!(md.contains(&format!("| {name} | 250 | none near |")), "{md}");
    }
    assert!(md.contains("Detrended, seeded turns + 3 × Δk over the entries thinned to 2.5 mm"), "{md}");
    refused(&["--rings", "0.5"], "--rings must be radii from 1 to 30 mm, got [0.5]");
    refused(&["--rings", "5.5,11", "--ring-thinning=-1"], "--ring-thinning must be from 0 to 100 mm, got -1");
}
