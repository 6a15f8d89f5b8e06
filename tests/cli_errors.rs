//! Every user-error path of every subcommand exits with code 2 and a line on stderr that names
//! the file or the flag and says what is wrong; none panics. One table per subcommand.

use std::path::{Path, PathBuf};

use crate::support::{good_touch_json, root, scratch, stderr, tactus, write};

/// One bad invocation and the words its message must contain (case-insensitive, all on one
/// line of stderr).
struct Case {
    what: &'static str,
    args: Vec<String>,
    needles: Vec<String>,
    /// Also somewhere in stderr, on any line.
    anywhere: Vec<String>,
}

fn case(what: &'static str, args: &[&str], needles: &[&str]) -> Case {
    let strings = |v: &[&str]| v.iter().map(|s| s.to_string()).collect();
    Case { what, args: strings(args), needles: strings(needles), anywhere: vec![] }
}

/// A required flag left out: clap lists it, indented, under its complaint.
fn required(what: &'static str, args: &[&str], flag: &str) -> Case {
    Case { anywhere: vec!["required arguments were not provided".into()], ..case(what, args, &[&format!("  {flag}")]) }
}

/// Runs every case and reports all that fail at once.
fn assert_each_exits_2(cases: Vec<Case>) {
    let mut failures = Vec::new();
    for c in &cases {
        let args: Vec<&str> = c.args.iter().map(String::as_str).collect();
        let o = tactus(&args);
        let err = stderr(&o);
        let code = o.status.code();
        let line = err.lines().find(|l| c.needles.iter().all(|n| l.to_lowercase().contains(&n.to_lowercase())));
        let anywhere = c.anywhere.iter().all(|n| err.contains(n.as_str()));
        if code != Some(2) || line.is_none() || !anywhere || err.contains("panicked") {
            failures.push(format!(
                "{}: `tactus {}` exited {code:?}, expected 2 and a line with {:?} (and {:?}); stderr:
{err}",
                c.what,
                args.join(" "),
                c.needles,
                c.anywhere
            ));
        }
    }
    assert!(failures.is_empty(), "{} of {} cases failed:\n\n{}", failures.len(), cases.len(), failures.join("\n\n"));
}

/// The files the cases point at, in one scratch folder per subcommand.
struct Fixtures {
    dir: PathBuf,
}

const TETRA: &str = "v 0 0 0\nv 10 0 0\nv 0 10 0\nv 0 0 10\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n";

impl Fixtures {
    fn new(name: &str) -> Fixtures {
        let dir = scratch(&format!("exit2-{name}"));
        write(&dir, "touch.json", &good_touch_json());
        // The same touch with its curves in another order, each reversed, moved by 1e-6 mm;
        // and moved by 0.01 mm (ten times the tolerance: a separate contact).
        let moved = |by: f64, reorder: bool| {
            let mut v: serde_json::Value = serde_json::from_str(&good_touch_json()).unwrap();
            let curves = v["curves"].as_array_mut().unwrap();
            if reorder {
                curves.rotate_left(1);
            }
            for c in curves.iter_mut() {
                let pts = c.as_array_mut().unwrap();
                if reorder {
                    pts.reverse();
                }
                for p in pts.iter_mut() {
                    for x in p.as_array_mut().unwrap() {
                        *x = serde_json::json!(x.as_f64().unwrap() + by);
                    }
                }
            }
            v.to_string()
        };
        write(&dir, "copied.json", &moved(1e-6, true));
        write(&dir, "separate.json", &moved(1e-2, false));
        write(&dir, "broken.json", "{\"format\": \"tactus.touch.v1\", \"curves\": [[");
        write(&dir, "broken.toml", "family = \"sphere\nradius = 3\n");
        write(&dir, "blob.toml", "family = \"blob\"\n");
        // Its floor scales with its size: a cylinder 1e300 mm long was named for any touch.
        write(&dir, "endless.toml", "family = \"cylinder\"\nradius = 25.2\nheight = 1e300\n");
        write(&dir, "meridian.toml", "family = \"sphere\"\nradius = 30.0\n[domain]\nu = [0.0, 1e-300]\nv = [-1.0, 1.0]\n");
        write(&dir, "empty.obj", "");
        write(&dir, "tetra.obj", TETRA);
        // A regular file: nothing can be written below it.
        write(&dir, "blocker", "not a folder\n");
        std::fs::create_dir_all(dir.join("empty-folder")).unwrap();
        Fixtures { dir }
    }

    /// A path in the fixture folder, as an argument.
    fn p(&self, name: &str) -> String {
        self.dir.join(name).display().to_string()
    }
}

fn sphere() -> String {
    root().join("assets/models/sphere_r33.toml").display().to_string()
}

fn s(p: &Path) -> String {
    p.display().to_string()
}

#[test]
fn simulate_exits_2_naming_the_file_or_flag_on_each_bad_input() {
    let f = Fixtures::new("simulate");
    let (sph, out) = (sphere(), f.p("out"));
    let sim = |extra: &[&str]| -> Vec<String> {
        let mut v: Vec<String> = ["simulate", "--model", &sph, "--out", &out].iter().map(|s| s.to_string()).collect();
        v.extend(extra.iter().map(|s| s.to_string()));
        v
    };
    let with = |what, extra: &[&str], needles: &[&str]| Case { args: sim(extra), ..case(what, &[], needles) };
    assert_each_exits_2(vec![
        case("missing model", &["simulate", "--model", &f.p("missing.toml"), "--out", &out], &["missing.toml", "no such file"]),
        case("broken model", &["simulate", "--model", &f.p("broken.toml"), "--out", &out], &["broken.toml", "not valid TOML"]),
        case("unknown family", &["simulate", "--model", &f.p("blob.toml"), "--out", &out], &["blob.toml", "unknown family `blob`"]),
        case("not a model file", &["simulate", "--model", &f.p("touch.json"), "--out", &out], &["touch.json", "not a model file"]),
        case(
            "the output is the model",
            &["simulate", "--model", &f.p("tetra.obj"), "--out", &f.p("tetra.obj")],
            &["tetra.obj: the output is the input file"],
        ),
        case("bad mesh", &["simulate", "--model", &f.p("empty.obj"), "--out", &out], &["empty.obj", "no faces"]),
        with("even point count", &["--points", "4"], &["points per curve must be odd", "got 4"]),
        with("zero spacing", &["--spacing", "0"], &["spacing must be positive", "got 0"]),
        with("negative noise", &["--noise=-0.5"], &["noise must be zero or positive", "-0.5"]),
        with("plane angle of 90°", &["--angle", "90"], &["plane angle must be in [3°, 88.5°]", "90"]),
        with("plane angle of 1°", &["--angle", "1"], &["plane angle must be in [3°, 88.5°]", "got 1°"]),
        with("zero count", &["--count", "0"], &["--count must be from 1 to 100000", "got 0"]),
        with("both --uv and --near", &["--uv", "1,1", "--near", "0,0,0"], &["give --uv or --near, not both"]),
        with("unparsable --uv", &["--uv", "1,abc"], &["--uv", "abc"]),
        with("--uv with one number", &["--uv", "1"], &["--uv", "expected two finite numbers"]),
        with("--near with a NaN", &["--near", "0,NaN,0"], &["--near", "expected three finite numbers"]),
        with("--near on a closed form", &["--near", "0,0,33"], &["sphere_r33.toml: --near is for meshes", "--uv u,v"]),
        case(
            "--uv on a mesh",
            &["simulate", "--model", &f.p("tetra.obj"), "--uv", "0.1,0.2", "--out", &out],
            &["tetra.obj: --uv is for closed forms", "--near x,y,z"],
        ),
        case(
            "single .json output with --count 2",
            &["simulate", "--model", &sph, "--count", "2", "--out", &f.p("one.json")],
            &["one.json", "a single .json output takes --count 1"],
        ),
        case(
            "output below a regular file",
            &["simulate", "--model", &sph, "--out", &f.p("blocker/sub")],
            &["blocker/sub", "blocker is there and is not a folder"],
        ),
        required("no --out", &["simulate", "--model", &sph], "--out <OUT>"),
    ]);
}

#[test]
fn estimate_exits_2_naming_the_file_or_flag_on_each_bad_input() {
    let f = Fixtures::new("estimate");
    let t = f.p("touch.json");
    assert_each_exits_2(vec![
        case("missing touch", &["estimate", "--touch", &f.p("missing.json")], &["missing.json", "no such file"]),
        case("broken touch", &["estimate", "--touch", &f.p("broken.json")], &["broken.json", "not valid JSON"]),
        case("a model given as touch", &["estimate", "--touch", &sphere()], &["sphere_r33.toml", "not valid JSON"]),
        case("degree out of range", &["estimate", "--touch", &t, "--degree", "9"], &["--degree must be from 2 to 6", "got 9"]),
        case("unparsable degree", &["estimate", "--touch", &t, "--degree", "two"], &["--degree", "two"]),
        case(
            "window too small for the degree",
            &["estimate", "--touch", &t, "--half-window", "1", "--degree", "4"],
            &["touch.json", "fitting window"],
        ),
        required("no --touch", &["estimate"], "--touch <TOUCH>"),
    ]);
}

#[test]
fn recognize_exits_2_naming_the_file_or_flag_on_each_bad_input() {
    let f = Fixtures::new("recognize");
    let (t, sph) = (f.p("touch.json"), sphere());
    // Two files whose models share a name.
    let twin_dir = f.dir.join("twin");
    std::fs::create_dir_all(&twin_dir).unwrap();
    let twin = write(&twin_dir, "sphere_r33.toml", "family = \"sphere\"\nradius = 20.0\n");
    let rec = |extra: &[&str]| -> Vec<String> {
        let mut v: Vec<String> = ["recognize", "--models", &sph, "--touch", &t].iter().map(|s| s.to_string()).collect();
        v.extend(extra.iter().map(|s| s.to_string()));
        v
    };
    let with = |what, extra: &[&str], needles: &[&str]| Case { args: rec(extra), ..case(what, &[], needles) };
    assert_each_exits_2(vec![
        case("missing touch", &["recognize", "--models", &sph, "--touch", &f.p("missing.json")], &["missing.json", "no such file"]),
        case("broken touch", &["recognize", "--models", &sph, "--touch", &f.p("broken.json")], &["broken.json", "not valid JSON"]),
        case(
            "second touch broken",
            &["recognize", "--models", &sph, "--touch", &t, &f.p("broken.json")],
            &["broken.json", "not valid JSON"],
        ),
        case(
            "one touch twice, of one object",
            &["recognize", "--models", &sph, "--same-object", "--touch", &t, &t],
            &["touch.json: touch 2 repeats the samples of touch 1", "must be separate contacts"],
        ),
        case(
            "one touch again, its curves reordered and reversed, moved by a hair",
            &["recognize", "--models", &sph, "--same-object", "--touch", &t, &f.p("copied.json")],
            &["copied.json: touch 2 repeats the samples of touch 1", "within 0.001 mm"],
        ),
        case(
            "one touch twice, to propose from",
            &["propose", "--models", &sph, "--touch", &t, &t],
            &["touch.json: touch 2 repeats the samples of touch 1"],
        ),
        case(
            "missing model",
            &["recognize", "--models", &f.p("missing.toml"), "--touch", &t],
            &["missing.toml", "no such model file or folder"],
        ),
        case("broken model", &["recognize", "--models", &f.p("broken.toml"), "--touch", &t], &["broken.toml", "not valid TOML"]),
        case(
            "a closed form kilometres long",
            &["recognize", "--models", &f.p("endless.toml"), "--touch", &t],
            &["endless.toml", "mm across; a model must be between", "check its parameters"],
        ),
        case(
            "a closed form over a domain one meridian wide",
            &["recognize", "--models", &f.p("meridian.toml"), "--touch", &t],
            &["meridian.toml", "mm wide along u; a model must span an area", "check its `[domain]`"],
        ),
        case("bad mesh", &["recognize", "--models", &f.p("empty.obj"), "--touch", &t], &["empty.obj", "no faces"]),
        case("empty model folder", &["recognize", "--models", &f.p("empty-folder"), "--touch", &t], &["empty-folder", "no model files"]),
        case("not a model file", &["recognize", "--models", &t, "--touch", &t], &["touch.json", "not a model file"]),
        case(
            "two models of one name",
            &["recognize", "--models", &sph, &s(&twin), "--touch", &t],
            &["two models are both named `sphere_r33`"],
        ),
        with("zero tolerance", &["--tolerance", "0"], &["--tolerance must be positive", "got 0"]),
        with("negative sigma scale", &["--sigma-scale=-1"], &["--sigma-scale must be zero or positive", "-1"]),
        with("negative separation", &["--min-separation=-2"], &["--min-separation must be zero or positive", "-2"]),
        with("degree out of range", &["--degree", "1"], &["--degree must be from 2 to 6", "got 1"]),
        with("zero theta step", &["--theta-step", "0"], &["--theta-step must be in [0.001, 90] degrees", "got 0"]),
        with("theta step above 90°", &["--theta-step", "120"], &["--theta-step must be in [0.001, 90] degrees", "120"]),
        // Once an allocation of 5.76 TB and an abort (exit 134).
        with("a nanodegree theta step", &["--theta-step", "1e-9"], &["--theta-step must be in [0.001, 90] degrees", "got 0.000000001"]),
        with("negative widen ratio", &["--widen-ratio=-1"], &["--widen-ratio must be zero or positive", "-1"]),
        with("ring box of NaN", &["--ring-box-scale", "NaN"], &["--ring-box-scale must be from 0 to 100", "got NaN"]),
        with("whiteness of 3", &["--white-min", "3"], &["--white-min must be from 0 to 2", "got 3"]),
        with("white confidence above 1", &["--white-confidence", "1.5"], &["--white-confidence must be from 0 to 1", "got 1.5"]),
        with("a lift bound below 1", &["--lift-bound", "0.5"], &["--lift-bound must be 0 (no bound) or from 1 to 1000", "got 0.5"]),
        with(
            "seed offsets past a half-turn",
            &["--seed-half-width", "200"],
            &["--seed-half-width must be from 0 to 180 degrees", "got 200"],
        ),
        with("a seed step of zero", &["--seed-step", "0"], &["--seed-step must be from 0.1 to 180 degrees", "got 0"]),
        with("a screen stride of zero", &["--screen-stride", "0"], &["--screen-stride must be from 1 to 1000", "got 0"]),
        with(
            "too many screening refinement steps",
            &["--screen-refine-steps", "10001"],
            &["--screen-refine-steps must be at most 10000", "got 10001"],
        ),
        with("a scan bound of infinity", &["--scan-bound", "inf"], &["--scan-bound must be 0 (no bound) or from 1 to 1000", "got inf"]),
        with("too many ring candidates", &["--ring-candidates", "10001"], &["--ring-candidates must be at most 10000", "got 10001"]),
        with("unknown mesh distance", &["--mesh-distance", "bogus"], &["--mesh-distance", "bogus"]),
        with("unknown sides", &["--sides", "left"], &["--sides", "left"]),
        with(
            "rrd below a regular file",
            &["--rrd", &f.p("blocker/run.rrd")],
            &["blocker/run.rrd", "cannot create the Rerun recording file"],
        ),
        with("rrd is a folder", &["--rrd", &f.p("empty-folder")], &["empty-folder", "it is a folder; give a file path"]),
        with("bad viewer address", &["--connect", "not a url"], &["not a url", "not a Rerun viewer address"]),
        with("touch that cannot be estimated", &["--half-window", "1", "--degree", "4"], &["touch.json", "fitting window"]),
        required("no --touch", &["recognize", "--models", &sph], "--touch <TOUCH>..."),
    ]);
    // A touch 0.01 mm from another is a separate contact.
    let o = tactus(&["recognize", "--models", &sph, "--same-object", "--touch", &t, &f.p("separate.json")]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
}

#[test]
fn touch_import_exits_2_naming_the_file_on_each_bad_input() {
    let f = Fixtures::new("touch-import");
    let v: serde_json::Value = serde_json::from_str(&good_touch_json()).unwrap();
    let csv: Vec<String> = (0..3)
        .map(|c| {
            let rows: Vec<String> = v["curves"][c].as_array().unwrap().iter().map(|p| format!("{},{},{}", p[0], p[1], p[2])).collect();
            s(&write(&f.dir, &format!("c{c}.csv"), &format!("x,y,z\n{}\n", rows.join("\n"))))
        })
        .collect();
    write(&f.dir, "short-row.csv", "1,2,3\n4,5\n");
    write(&f.dir, "nan.csv", "0,0,0\nnan,1,1\n");
    write(&f.dir, "word.csv", "0,0,0\n1,one,1\n");
    let far: Vec<String> =
        v["curves"][1].as_array().unwrap().iter().map(|p| format!("{},{},{}", p[0], p[1], p[2].as_f64().unwrap() + 50.0)).collect();
    write(&f.dir, "far.csv", &far.join("\n"));
    let mut stray: Vec<String> = v["curves"][1].as_array().unwrap().iter().map(|p| format!("{},{},{}", p[0], p[1], p[2])).collect();
    stray.insert(5, "40,40,40".into());
    write(&f.dir, "stray.csv", &stray.join("\n"));
    let out = f.p("t.json");
    let import = |c1: &str, out: &str| -> Vec<String> {
        ["touch", "import", &csv[0], c1, &csv[2], "--out", out].iter().map(|s| s.to_string()).collect()
    };
    let with = |what, c1: &str, out: &str, needles: &[&str]| Case { args: import(c1, out), ..case(what, &[], needles) };
    assert_each_exits_2(vec![
        with("missing curve file", &f.p("missing.csv"), &out, &["missing.csv", "no such file"]),
        with("a row of two numbers", &f.p("short-row.csv"), &out, &["short-row.csv: line 2: expected 3 numbers"]),
        with("a NaN coordinate", &f.p("nan.csv"), &out, &["nan.csv: line 2", "finite"]),
        with("a word for a number", &f.p("word.csv"), &out, &["word.csv: line 2: not a number"]),
        with("curves that do not cross", &f.p("far.csv"), &out, &["the curves do not cross"]),
        // A stray row in the middle file is said of that file and line, not of the first file.
        with("a stray row in the second curve", &f.p("stray.csv"), &out, &["stray.csv: line 6: curve 1, points 4 to 5: a step"]),
        with("output below a regular file", &csv[1], &f.p("blocker/t.json"), &["blocker/t.json", "blocker is there and is not a folder"]),
        with("the output is a curve file", &csv[1], &csv[2], &["c2.csv: the output is the input file"]),
        case("two curve files", &["touch", "import", &csv[0], &csv[1], "--out", &out], &["3 values required"]),
    ]);
    assert!(!f.dir.join("t.json").exists(), "a touch was written for bad input");
}

#[test]
fn curvature_and_tables_exit_2_naming_the_file_on_each_bad_input() {
    let f = Fixtures::new("curvature-tables");
    let k = f.p("k.csv");
    assert_each_exits_2(vec![
        case("curvature: missing mesh", &["curvature", "--mesh", &f.p("missing.obj"), "--out", &k], &["missing.obj", "no such file"]),
        case("curvature: empty mesh", &["curvature", "--mesh", &f.p("empty.obj"), "--out", &k], &["empty.obj", "no faces"]),
        case(
            "curvature: the output is the input mesh",
            &["curvature", "--mesh", &f.p("tetra.obj"), "--out", &f.p("tetra.obj")],
            &["tetra.obj: the output is the input file"],
        ),
        case(
            "curvature: output below a regular file",
            &["curvature", "--mesh", &f.p("tetra.obj"), "--out", &f.p("blocker/k.csv")],
            &["blocker/k.csv"],
        ),
        required("curvature: no --mesh", &["curvature", "--out", &k], "--mesh <MESH>"),
        case("tables: missing model", &["tables", "--models", &f.p("missing.toml")], &["missing.toml", "no such model file or folder"]),
        case("tables: broken model", &["tables", "--models", &f.p("broken.toml")], &["broken.toml", "not valid TOML"]),
        case("tables: unknown family", &["tables", "--models", &f.p("blob.toml")], &["blob.toml", "unknown family `blob`"]),
        case("tables: empty folder", &["tables", "--models", &f.p("empty-folder")], &["empty-folder", "no model files"]),
        case("tables: not a model file", &["tables", "--models", &f.p("touch.json")], &["touch.json", "not a model file"]),
    ]);
    assert!(!f.dir.join("k.csv").exists(), "a curvature file was written for bad input");
}

#[test]
fn experiment_and_bench_exit_2_naming_the_file_or_flag_on_each_bad_input() {
    let f = Fixtures::new("experiment-bench");
    let sph = sphere();
    // Touch folders: one without truth files, one with a broken truth, one with a broken touch.
    let no_truth = f.dir.join("no-truth");
    std::fs::create_dir_all(&no_truth).unwrap();
    write(&no_truth, "a.json", &good_touch_json());
    let bad_truth = f.dir.join("bad-truth");
    std::fs::create_dir_all(&bad_truth).unwrap();
    write(&bad_truth, "a.json", &good_touch_json());
    write(&bad_truth, "a.truth.json", "{\"model\": ");
    let bad_touch = f.dir.join("bad-touch");
    std::fs::create_dir_all(&bad_touch).unwrap();
    write(&bad_touch, "a.json", "[1, 2");
    // Truths that are no pose: a rotation that scales, one that mirrors.
    let truth = |rotation: &str| {
        format!("{{\"model\": \"sphere_r33\", \"contact_model\": [0, 0, 33], \"rotation\": {rotation}, \"translation\": [1, 2, 3]}}")
    };
    // A folder holding these files (name, text).
    let folder = |name: &str, files: &[(&str, &str)]| -> std::path::PathBuf {
        let dir = f.dir.join(name);
        std::fs::create_dir_all(&dir).unwrap();
        for (file, text) in files {
            write(&dir, file, text);
        }
        dir
    };
    let touch = good_touch_json();
    let scaled = folder("scaled-truth", &[("a.json", &touch), ("a.truth.json", &truth("[[2, 0, 0], [0, 2, 0], [0, 0, 2]]"))]);
    let mirrored = folder("mirrored-truth", &[("a.json", &touch), ("a.truth.json", &truth("[[-1, 0, 0], [0, 1, 0], [0, 0, 1]]"))]);
    let elsewhere = truth("[[1, 0, 0], [0, 1, 0], [0, 0, 1]]").replace("sphere_r33", "sphere_r34");
    let absent = folder("absent-model", &[("a.json", &touch), ("a.truth.json", &elsewhere)]);
    // Sets: one with t0 and t2 but no t1, one with two true contacts for one touch.
    let set_truth = |contacts: &str| {
        format!(
            "{{\"model\": \"sphere_r33\", \"rotation\": [[1, 0, 0], [0, 1, 0], [0, 0, 1]], \"translation\": [0, 0, 0], \"contacts_model\": {contacts}}}"
        )
    };
    let two = set_truth("[[0, 0, 33], [0, 0, 33]]");
    folder("gap-sets/s", &[("t0.json", &touch), ("t2.json", &touch), ("truth.json", &two)]);
    folder("extra-sets/s", &[("t0.json", &touch), ("truth.json", &two)]);
    let sets = |dir: &str| vec!["bench".to_string(), "--models".into(), sph.clone(), "--sets".into(), f.p(dir)];
    let bench = |touches: &Path, extra: &[&str]| -> Vec<String> {
        let mut v: Vec<String> = vec!["bench".into(), "--models".into(), sph.clone(), "--touches".into(), s(touches)];
        v.extend(extra.iter().map(|s| s.to_string()));
        v
    };
    let with = |what, touches: &Path, extra: &[&str], needles: &[&str]| Case { args: bench(touches, extra), ..case(what, &[], needles) };
    let md = f.p("E.md");
    assert_each_exits_2(vec![
        case(
            "experiment closed-form: zero tolerance",
            &["experiment", "closed-form", "--out", &md, "--tolerance", "0"],
            &["--tolerance must be positive"],
        ),
        case(
            "experiment mesh: bad degree",
            &["experiment", "mesh", "--models", &sph, "--out", &md, "--degree", "7"],
            &["--degree must be from 2 to 6"],
        ),
        case(
            "experiment mesh: missing model",
            &["experiment", "mesh", "--models", &f.p("missing.obj"), "--out", &md],
            &["missing.obj", "no such model file or folder"],
        ),
        case(
            "experiment mesh: broken model",
            &["experiment", "mesh", "--models", &f.p("broken.toml"), "--out", &md],
            &["broken.toml", "not valid TOML"],
        ),
        case("experiment: unknown study", &["experiment", "closed-forms"], &["closed-forms"]),
        case(
            "experiment noise: even points per curve",
            &["experiment", "noise", "--models", &sph, "--out", &md, "--points", "21,8"],
            &["points per curve = 8", "must be odd"],
        ),
        case(
            "experiment noise: negative noise",
            &["experiment", "noise", "--models", &sph, "--out", &md, "--noise", "0.1,-1"],
            &["noise half-width, mm = -1", "noise must be zero or positive"],
        ),
        case(
            "experiment noise: no touches",
            &["experiment", "noise", "--models", &sph, "--out", &md, "--touches", "0"],
            &["--touches must be from 1"],
        ),
        with("bench: missing touch folder", &f.dir.join("missing-folder"), &[], &["missing-folder", "cannot list the folder"]),
        with(
            "bench: a warm-up the ablation would not report",
            &no_truth,
            &["--ablate", "--warm"],
            &["'--ablate' cannot be used with '--warm'"],
        ),
        with("bench: no touch files", &f.dir.join("empty-folder"), &[], &["empty-folder", "no touch files"]),
        with("bench: a touch without truth", &no_truth, &[], &["a.json", "no truth file"]),
        with("bench: a broken truth file", &bad_truth, &[], &["a.truth.json", "not valid JSON"]),
        with("bench: a broken touch file", &bad_touch, &[], &["a.json", "not valid JSON"]),
        with("bench: a truth whose rotation scales", &scaled, &[], &["a.truth.json", "`rotation` is not a rotation"]),
        with("bench: a truth whose rotation mirrors", &mirrored, &[], &["a.truth.json", "`rotation` is a reflection"]),
        with(
            "bench: a truth naming a model the database lacks",
            &absent,
            &[],
            &["a.truth.json: the truth names model `sphere_r34`, which the database does not hold", "--leave-one-out"],
        ),
        Case { args: sets("gap-sets"), ..case("bench --sets: a gap in the touches", &[], &["t2.json follows no t1.json"]) },
        Case {
            args: sets("extra-sets"),
            ..case("bench --sets: more true contacts than touches", &[], &["truth.json", "1 touches but 2 true contacts"])
        },
        with("bench: zero tolerance", &no_truth, &["--tolerance", "0"], &["--tolerance must be positive"]),
        with("bench: rrd below a regular file", &no_truth, &["--rrd", &f.p("blocker/b.rrd")], &["blocker/b.rrd", "cannot create"]),
        case(
            "bench: missing model",
            &["bench", "--models", &f.p("missing.toml"), "--touches", &s(&no_truth)],
            &["missing.toml", "no such model file or folder"],
        ),
        required("bench: no --models", &["bench", "--touches", &s(&no_truth)], "--models <MODELS>..."),
    ]);
    assert!(!f.dir.join("E.md").exists(), "an experiment file was written for bad input");
}

#[test]
fn gui_and_screenshot_exit_2_naming_the_file_or_flag_on_each_bad_input() {
    let f = Fixtures::new("gui-screenshot");
    let sph = sphere();
    // A small valid session: the sphere and a touch on it, not yet recognized.
    let session = f.dir.join("session.json");
    {
        let mut wb = tactus::app::state::Workbench::new(vec![root().join("assets/models/sphere_r33.toml")]);
        wb.wait_idle();
        wb.seed = 2;
        wb.place_random_touch().unwrap();
        wb.save_session(&session).unwrap();
    }
    write(&f.dir, "corrupt-session.json", "{\"format\": \"tactus.session\", \"version\": 1, \"models\": [");
    // The same session over a database that does not load: a missing model, a broken one.
    let mut v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&session).unwrap()).unwrap();
    v["models"] = serde_json::json!([f.p("gone.toml")]);
    write(&f.dir, "session-missing-model.json", &v.to_string());
    v["models"] = serde_json::json!([f.p("broken.toml")]);
    write(&f.dir, "session-broken-model.json", &v.to_string());
    let shot = f.p("shot.png");
    let ses = s(&session);
    assert_each_exits_2(vec![
        case(
            "gui: missing model",
            &["gui", "--headless", "--models", &f.p("missing.toml"), "--screenshot", &shot],
            &["missing.toml", "no such model file or folder"],
        ),
        case(
            "gui: broken model",
            &["gui", "--headless", "--models", &f.p("broken.toml"), "--screenshot", &shot],
            &["broken.toml", "not valid TOML"],
        ),
        case(
            "gui: unknown example model",
            &["gui", "--headless", "--models", &sph, "--example-model", "teapot", "--screenshot", &shot],
            &["no model named `teapot`"],
        ),
        case(
            "gui: missing session",
            &["gui", "--headless", "--session", &f.p("missing-session.json"), "--screenshot", &shot],
            &["missing-session.json", "no such file"],
        ),
        case(
            "gui: corrupt session",
            &["gui", "--headless", "--session", &f.p("corrupt-session.json"), "--screenshot", &shot],
            &["corrupt-session.json", "not a tactus session"],
        ),
        case(
            "gui: session saved below a regular file",
            &["gui", "--headless", "--models", &sph, "--save", &f.p("blocker/s.json"), "--screenshot", &shot],
            &["blocker/s.json"],
        ),
        case(
            "screenshot: bad size",
            &["screenshot", "--session", &ses, "--size", "10x10", "--out", &shot],
            &["--size must be WxH", "10x10"],
        ),
        case("screenshot: unparsable size", &["screenshot", "--session", &ses, "--size", "wide", "--out", &shot], &["--size", "wide"]),
        case(
            "screenshot: missing session",
            &["screenshot", "--session", &f.p("missing-session.json"), "--out", &shot],
            &["missing-session.json", "no such file"],
        ),
        case(
            "screenshot: corrupt session",
            &["screenshot", "--session", &f.p("corrupt-session.json"), "--out", &shot],
            &["corrupt-session.json", "not a tactus session"],
        ),
        case(
            "screenshot: a session whose model is missing",
            &["screenshot", "--session", &f.p("session-missing-model.json"), "--out", &shot],
            &["session-missing-model.json", "its database does not load", "gone.toml", "no such model file or folder"],
        ),
        case(
            "screenshot: a session whose model is broken",
            &["screenshot", "--session", &f.p("session-broken-model.json"), "--out", &shot],
            &["session-broken-model.json", "its database does not load", "broken.toml", "not valid TOML"],
        ),
        case(
            "gui: a session whose model is missing",
            &["gui", "--headless", "--session", &f.p("session-missing-model.json"), "--screenshot", &shot],
            &["session-missing-model.json", "its database does not load", "gone.toml"],
        ),
        case(
            "screenshot: unknown view",
            &["screenshot", "--session", &ses, "--view", "sideways", "--out", &shot],
            &["unknown view `sideways`"],
        ),
        case(
            "screenshot: unknown model",
            &["screenshot", "--session", &ses, "--model", "teapot", "--out", &shot],
            &["session.json", "no model named `teapot`"],
        ),
        case(
            "screenshot: step past the search",
            &["screenshot", "--session", &ses, "--step", "99", "--out", &shot],
            &["--step 99", "steps"],
        ),
        required("screenshot: no --out", &["screenshot", "--session", &ses], "--out <OUT>"),
        case("assets: unknown subcommand", &["assets", "regenerate"], &["regenerate"]),
    ]);
    assert!(!f.dir.join("shot.png").exists(), "a screenshot was written for bad input");
}
