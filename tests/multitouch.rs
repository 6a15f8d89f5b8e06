//! Several touches on one still object: one pose must explain them all, touches from two
//! poses come back unknown, the stop rule, and the proposed next touch.

use nalgebra::Point3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde_json::Value;
use tactus::experiment::multitouch::{Pose, touch_at};
use tactus::recognition::joint::{JointRecognition, rigid_fit, slack_mm};
use tactus::recognition::model::load_models;
use tactus::recognition::propose::{ProposeParams, propose};
use tactus::recognition::{JointParams, Model, Progress, RecognizeParams, TableParams, combine, recognize_sequence};
use tactus::touch::Touch;
use tactus::touch::simulate::SimulateParams;

use crate::support::{meshes, root, scratch, stderr, stdout, tactus};

/// Three touches on `model` at one random pose (random contacts), with their true contacts.
fn three_touches(model: &Model, seed: u64) -> (Vec<Touch>, Vec<Point3<f64>>, Pose) {
    let pose = Pose::random(&mut ChaCha8Rng::seed_from_u64(seed));
    let (mut touches, mut contacts) = (Vec::new(), Vec::new());
    for k in 0..3 {
        let (t, c) = touch_at(model, None, &pose, &SimulateParams::default(), seed * 10 + k).unwrap();
        touches.push(t);
        contacts.push(c);
    }
    (touches, contacts, pose)
}

fn sequence(db: &[Model], touches: &[Touch]) -> Vec<JointRecognition> {
    recognize_sequence(db, touches, &RecognizeParams::default(), &JointParams::default(), &Progress::default()).unwrap().1
}

#[test]
fn one_pose_explains_three_touches_and_puts_every_contact_in_place() {
    let db = meshes(&["toy_turtle", "teddy_bear", "hammer"]);
    let (touches, contacts, pose) = three_touches(&db[0], 41);
    let prefixes = sequence(&db, &touches);
    assert_eq!(prefixes.len(), 3);
    let last = &prefixes[2];
    assert_eq!(last.recognized.as_deref(), Some("toy_turtle"), "{:?}", last.verdict());
    let best = last.best().unwrap();
    assert_eq!(best.contacts_model.len(), 3);
    for (k, (c, t)) in best.contacts_model.iter().zip(&contacts).enumerate() {
        assert!((c - t).norm() < 1.0, "touch {k}: contact {c} is {:.2} mm from the truth {t}", (c - t).norm());
    }
    // The pose is the inverse of the sensor's: data → model.
    let truth = nalgebra::Isometry3::from_parts(
        nalgebra::Translation3::from(-(pose.rotation.transpose() * pose.translation)),
        nalgebra::UnitQuaternion::from_matrix(&pose.rotation.transpose()),
    );
    assert!(best.model_from_data.rotation.angle_to(&truth.rotation).to_degrees() < 2.0);
    // Every touch fits near its noise under the one pose; every other model is far worse.
    let floor = last.floor_mm().unwrap();
    assert!(last.fit_ratio().unwrap() < 1.6, "joint fit {:?} × floor {floor}", last.fit_ratio());
    for m in &last.models[1..] {
        assert!(m.error().is_none_or(|e| e > 3.0 * best.error), "{} fits all three at {:?} mm", m.name, m.error());
    }
    assert!(last.confidence > 0.9, "confidence {}", last.confidence);
    // The first prefix is the first touch's own recognition.
    let single = tactus::recognition::recognize(&db, &touches[0], &RecognizeParams::default()).unwrap();
    assert_eq!(prefixes[0].recognized, single.recognized);
    assert!((prefixes[0].confidence - single.confidence).abs() < 1e-12);
    assert_eq!(prefixes[0].touches, 1);
}

#[test]
fn touches_taken_at_two_poses_come_back_unknown_with_the_reason() {
    let db = meshes(&["toy_turtle", "teddy_bear", "hammer"]);
    let (mut touches, _, _) = three_touches(&db[0], 42);
    // The object moved before the third touch.
    let moved = Pose::random(&mut ChaCha8Rng::seed_from_u64(4242));
    touches[2] = touch_at(&db[0], None, &moved, &SimulateParams::default(), 4243).unwrap().0;
    let prefixes = sequence(&db, &touches);
    assert_eq!(prefixes[1].recognized.as_deref(), Some("toy_turtle"), "two touches at one pose: {:?}", prefixes[1].verdict());
    let last = &prefixes[2];
    assert!(last.single_answers.iter().all(Option::is_some), "each touch alone is named: {:?}", last.single_answers);
    assert_eq!(last.recognized, None, "{:?}", last.verdict());
    let why = last.unknown.as_deref().unwrap();
    assert!(why.contains("no single pose of any model explains all 3 touches"), "{why}");
    assert!(why.contains("the object moved"), "{why}");
    assert!(last.fit_ratio().is_none_or(|z| z > JointParams::default().confidence.unknown_ratio), "{:?}", last.fit_ratio());
    assert!(!last.decided || last.confidence >= JointParams::default().decide);
}

#[test]
fn the_stop_rule_decides_only_on_confident_determined_answers() {
    let db = meshes(&["toy_turtle", "teddy_bear", "hammer"]);
    let (touches, _, _) = three_touches(&db[1], 43);
    let joint = JointParams::default();
    for j in sequence(&db, &touches) {
        let settled = match &j.recognized {
            Some(_) => j.location_determined() == Some(true),
            None => j.touches >= 2,
        };
        assert_eq!(j.decided, j.confidence >= joint.decide && settled, "after {}: {:?}", j.touches, j.verdict());
        assert!(j.verdict().iter().any(|l| l.starts_with("decided") || l.starts_with("not decided")));
    }
}

#[test]
fn a_proposal_is_a_reachable_surface_point_that_separates_hypotheses_and_none_once_decided() {
    let db = meshes(&["toy_turtle", "teddy_bear", "hammer"]);
    let (touches, _, pose) = three_touches(&db[1], 44);
    let params = RecognizeParams::default();
    let joint = JointParams::default();
    let progress = Progress::default();
    let first = tactus::recognition::recognize(&db, &touches[0], &params).unwrap();
    let j1 = combine(&db, &touches[..1], std::slice::from_ref(&first), &params, &joint, &progress);
    // An undecided answer gets a proposal (force it undecided: the proposal must not depend
    // on this touch happening to be ambiguous).
    let mut open = j1.clone();
    open.decided = false;
    let strict = JointParams { decide: 1.0 + 1e-9, ..joint };
    let p = propose(&db, &open, &params.confidence, &strict, &ProposeParams::default());
    let n = p.next.as_ref().unwrap_or_else(|| panic!("no proposal: {:?}", p.reason));
    assert!(!p.decided);
    assert!((n.normal.norm() - 1.0).abs() < 1e-9);
    // On the leading model's surface, in the sensor frame of the touches.
    let lead = db.iter().find(|m| m.name == p.leading).unwrap();
    let (c, _) = lead.closest_point(&n.point_model).unwrap();
    assert!((c - n.point_model).norm() < 0.5, "{} mm off the surface", (c - n.point_model).norm());
    let placed = j1.model(&p.leading).unwrap().best().unwrap().model_from_data.inverse() * n.point_model;
    assert!((placed - n.point).norm() < 1e-6);
    // Away from the touch so far; the gain is a share of the hypotheses' entropy.
    let contact = touches[0].contact_point();
    assert!((n.point - contact).norm() >= ProposeParams::default().min_distance_mm - 1e-9);
    assert!(n.expected_gain_bits >= 0.0 && n.expected_gain_bits <= p.entropy_bits + 1e-9);
    let weights: f64 = p.hypotheses.iter().map(|h| h.weight).sum();
    assert!((weights - 1.0).abs() < 1e-9);
    // Where the truth says the proposed point is, a touch can be simulated.
    assert!(touch_at(&db[1], Some(pose.to_model(&n.point)), &pose, &SimulateParams::default(), 9).is_ok());
    // Once decided, nothing is proposed.
    let mut done = j1.clone();
    done.decided = true;
    let q = propose(&db, &done, &params.confidence, &joint, &ProposeParams::default());
    assert!(q.decided && q.next.is_none() && q.reason.as_deref().is_some_and(|r| r.starts_with("decided")), "{q:?}");
}

#[test]
fn rigid_fit_recovers_a_motion_and_slack_is_free_on_a_sphere() {
    let pose = Pose::random(&mut ChaCha8Rng::seed_from_u64(7));
    let src: Vec<Point3<f64>> =
        [[0.0, 0.0, 0.0], [10.0, 0.0, 0.0], [0.0, 5.0, 0.0], [1.0, 2.0, 7.0]].iter().map(|p| Point3::from(*p)).collect();
    let dst: Vec<Point3<f64>> = src.iter().map(|p| Point3::from(pose.rotation * p.coords + pose.translation)).collect();
    let fit = rigid_fit(&src, &dst).unwrap();
    for (s, d) in src.iter().zip(&dst) {
        assert!((fit * s - d).norm() < 1e-9);
    }
    // Points on a sphere can turn about its centre: the slack is its cap, the model's size (no
    // two placements on the sphere put a contact farther apart). On the bear, three
    // touches pin the pose to a fraction of a millimetre.
    let sphere = load_models(&[root().join("assets/models/sphere_r33.toml")], &TableParams::default(), &|_| {}).unwrap();
    let data: Vec<Point3<f64>> = (0..60)
        .map(|i| {
            let (a, b) = (i as f64 * 0.1, 0.3 + (i % 7) as f64 * 0.05);
            Point3::new(33.0 * b.sin() * a.cos(), 33.0 * b.sin() * a.sin(), 33.0 * b.cos())
        })
        .collect();
    let est = tactus::touch::estimate_contact(&sphere_touch(), &Default::default()).unwrap();
    let mut sp = RecognizeParams::default().search.superposer(&sphere[0], &est);
    let free = slack_mm(&mut sp, &nalgebra::Isometry3::identity(), &data, &[data[0], data[30]], 0.01);
    assert_eq!(free, sphere[0].size_mm());
    assert!(free < tactus::recognition::joint::MAX_SLACK_MM);
    let db = meshes(&["teddy_bear", "hammer"]);
    let (touches, _, _) = three_touches(&db[0], 45);
    let last = sequence(&db, &touches).pop().unwrap();
    let bear = last.model("teddy_bear").unwrap();
    assert!(bear.slack_mm.unwrap() < 2.0, "slack {:?} mm", bear.slack_mm);
}

/// Any valid touch, for a superposer's estimate.
fn sphere_touch() -> Touch {
    let text = crate::support::good_touch_json();
    Touch::parse(std::path::Path::new("t.json"), &text).unwrap()
}

#[test]
fn recognize_same_object_prints_one_json_line_per_prefix_and_propose_answers_in_the_sensor_frame() {
    let dir = scratch("multitouch-cli");
    let db = meshes(&["toy_turtle"]);
    let (touches, _, _) = three_touches(&db[0], 46);
    let files: Vec<String> = touches
        .iter()
        .enumerate()
        .map(|(k, t)| {
            let p = dir.join(format!("t{k}.json"));
            t.write(&p).unwrap();
            p.display().to_string()
        })
        .collect();
    let models =
        [root().join("assets/meshes/toy_turtle.obj").display().to_string(), root().join("assets/meshes/hammer.obj").display().to_string()];
    let mut args = vec!["recognize", "--models", &models[0], &models[1], "--same-object", "--json", "--touch"];
    args.extend(files.iter().map(String::as_str));
    let o = tactus(&args);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let lines: Vec<Value> = stdout(&o).lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(lines.len(), 3);
    for (k, v) in lines.iter().enumerate() {
        assert_eq!(v["touches"].as_array().unwrap().len(), k + 1);
        assert!(v["decided"].is_boolean() && v["confidence"].is_f64() && v["tied_with"].is_array());
        assert!(v["location_determined"].is_boolean() || v["location_determined"].is_null());
        let m = &v["models"][0];
        for field in ["name", "error", "confidence", "rotation", "translation", "contacts"] {
            assert!(!m[field].is_null(), "prefix {k}: models[0].{field} missing in {m}");
        }
        assert_eq!(m["contacts"].as_array().unwrap().len(), k + 1);
    }
    assert_eq!(lines[2]["recognized"], "toy_turtle");
    let mut args = vec!["propose", "--models", &models[0], &models[1], "--json", "--touch"];
    args.push(&files[0]);
    let o = tactus(&args);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let v: Value = serde_json::from_str(stdout(&o).trim()).unwrap();
    assert_eq!(v["frame"], "sensor");
    assert!(v["decided"].is_boolean() && v["separates"].is_array());
    if v["decided"] == false {
        assert_eq!(v["point"].as_array().unwrap().len(), 3);
        assert_eq!(v["normal"].as_array().unwrap().len(), 3);
        assert!(v["expected_gain"].as_f64().unwrap() >= 0.0);
    } else {
        assert!(v["point"].is_null() && v["reason"].as_str().unwrap().starts_with("decided"));
    }
    // A bad touch file gets the same error as in recognize.
    let bad = crate::support::write(&dir, "bad.json", "{\"format\": \"tactus.touch.v1\", \"curves\": [[[0,0,0]]]}");
    let o = tactus(&["propose", "--models", &models[0], "--touch", bad.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("bad.json"), "{}", stderr(&o));
}

#[test]
fn bench_sets_json_reports_every_prefix_of_a_set_its_proposed_touches_and_the_machine() {
    // One set folder as `../shared/bench/sets` holds them: t0.json, t1.json, t2.json and
    // truth.json (the model, its pose model → sensor, the true contacts in the model frame).
    let dir = scratch("bench-sets-json");
    let db = meshes(&["toy_turtle"]);
    let (touches, contacts, pose) = three_touches(&db[0], 47);
    let set = dir.join("sets/turtle_00");
    std::fs::create_dir_all(&set).unwrap();
    for (k, t) in touches.iter().enumerate() {
        t.write(&set.join(format!("t{k}.json"))).unwrap();
    }
    let r = pose.rotation;
    let truth = serde_json::json!({
        "model": "toy_turtle",
        "rotation": (0..3).map(|i| (0..3).map(|j| r[(i, j)]).collect::<Vec<f64>>()).collect::<Vec<_>>(),
        "translation": [pose.translation.x, pose.translation.y, pose.translation.z],
        "contacts_model": contacts.iter().map(|c| [c.x, c.y, c.z]).collect::<Vec<_>>(),
    });
    std::fs::write(set.join("truth.json"), truth.to_string()).unwrap();
    let models =
        [root().join("assets/meshes/toy_turtle.obj").display().to_string(), root().join("assets/meshes/hammer.obj").display().to_string()];
    let sets = dir.join("sets").display().to_string();
    let o = tactus(&["bench", "--models", &models[0], &models[1], "--sets", &sets, "--json", "--proposed-noise", "0.1"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let v: Value = serde_json::from_str(stdout(&o).trim()).unwrap();
    let outcomes = v["sets"].as_array().unwrap();
    assert_eq!(outcomes.len(), 1);
    let s = &outcomes[0];
    assert_eq!((s["name"].as_str(), s["model"].as_str()), (Some("turtle_00"), Some("toy_turtle")));
    let prefixes = s["prefixes"].as_array().unwrap();
    assert_eq!(prefixes.len(), 3, "one answer after each touch");
    for (k, p) in prefixes.iter().enumerate() {
        assert!(p["confidence"].as_f64().is_some_and(|c| (0.0..=1.0).contains(&c)), "prefix {k}: {p}");
        assert!(p["decided"].is_boolean() && p["right"].is_boolean() && p["seconds"].as_f64().unwrap() > 0.0, "prefix {k}: {p}");
        assert_eq!(p["ratios"].as_array().unwrap().len(), 2, "prefix {k}: a fit ratio per model");
    }
    // The three touches together name the turtle, every contact within a millimetre of the
    // truth, as the library's joint recognition of them names it.
    let last = &prefixes[2];
    assert_eq!((last["recognized"].as_str(), last["right"].as_bool()), (Some("toy_turtle"), Some(true)), "{last}");
    assert!(last["contact_error_mm"].as_f64().unwrap() < 1.0, "{last}");
    let joint = sequence(&meshes(&["toy_turtle", "hammer"]), &touches).pop().unwrap();
    assert_eq!(joint.recognized.as_deref(), Some("toy_turtle"));
    // The same set from its first touch on, each next touch where `propose` says.
    let proposed = v["proposed"].as_array().unwrap();
    assert_eq!(proposed.len(), 1);
    let steps = proposed[0]["prefixes"].as_array().unwrap();
    assert!((1..=3).contains(&steps.len()), "{} prefixes", steps.len());
    let first = &steps[0];
    assert_eq!(first["recognized"], prefixes[0]["recognized"], "both start from the same first touch");
    assert!(v["peak_resident_mb"].as_f64().unwrap() > 5.0);
    let m = &v["machine"];
    assert_eq!(m["cores"].as_u64().unwrap() as usize, std::thread::available_parallelism().map_or(1, |n| n.get()));
    assert_eq!(m["build"]["debug_assertions"].as_bool(), Some(cfg!(debug_assertions)));
}

#[test]
fn a_session_sequence_is_validated_before_use() {
    use tactus::app::session::Session;
    let text = std::fs::read_to_string(root().join("sessions/three_touches.json")).unwrap();
    let good: Value = serde_json::from_str(&text).unwrap();
    assert_eq!(good["sequence"]["touches"].as_array().unwrap().len(), 3);
    Session::parse(std::path::Path::new("s.json"), &text).unwrap();
    let broken = |edit: &dyn Fn(&mut Value)| {
        let mut v = good.clone();
        edit(&mut v);
        Session::parse(std::path::Path::new("s.json"), &v.to_string()).unwrap_err().to_string()
    };
    let e = broken(&|v| {
        v["sequence"]["truth"]["contacts_model"].as_array_mut().unwrap().pop();
    });
    assert!(e.contains("sequence.truth.contacts_model has 2 contacts but the sequence has 3 touches"), "{e}");
    let e = broken(&|v| v["sequence"]["truth"]["rotation"] = serde_json::json!([[2, 0, 0], [0, 1, 0], [0, 0, 1]]));
    assert!(e.contains("sequence.truth: `rotation` is not a rotation"), "{e}");
    let e = broken(&|v| v["sequence"]["truth"]["rotation"] = serde_json::json!([[-1, 0, 0], [0, 1, 0], [0, 0, 1]]));
    assert!(e.contains("sequence.truth: `rotation` is a reflection"), "{e}");
    let e = broken(&|v| {
        v["sequence"]["touches"][1]["curves"].as_array_mut().unwrap().pop();
    });
    assert!(e.contains("sequence.touches[1].curves has 2 curves"), "{e}");
    let e = broken(&|v| {
        let t = v["sequence"]["touches"][0].clone();
        v["sequence"]["touches"] = Value::Array(vec![t; 21]);
        v["sequence"]["truth"] = Value::Null;
    });
    assert!(e.contains("sequence.touches has 21 touches, at most 20"), "{e}");
}

#[test]
fn the_joint_error_model_is_the_fit_of_the_kept_sequences() {
    use tactus::experiment::multitouch::{StudyRecord, joint_records};
    let mut records = Vec::new();
    for f in ["multitouch_shared_meshes.jsonl", "multitouch_bundled_meshes.jsonl"] {
        let text = std::fs::read_to_string(root().join("docs/calibration").join(f)).unwrap();
        for line in text.lines().filter(|l| !l.trim().is_empty()) {
            records.push(StudyRecord::from_json(&serde_json::from_str(line).unwrap()).unwrap());
        }
    }
    assert_eq!(records.len(), 84);
    let cal = joint_records(&records);
    let fit_half: Vec<_> = cal.iter().filter(|r| r.fit).collect();
    let mut fitted = tactus::calibration::fit(&fit_half, &tactus::recognition::ConfidenceParams::default());
    fitted.unknown_ratio = tactus::calibration::choose_unknown_ratio(&fit_half, &fitted).0;
    let shipped = JointParams::default().confidence;
    for (name, a, b) in [
        ("unknown_ratio", fitted.unknown_ratio, shipped.unknown_ratio),
        ("right_log_mean", fitted.right_log_mean, shipped.right_log_mean),
        ("right_log_sd", fitted.right_log_sd, shipped.right_log_sd),
        ("search_miss", fitted.search_miss, shipped.search_miss),
        ("wrong_log_mean", fitted.wrong_log_mean, shipped.wrong_log_mean),
        ("wrong_log_sd", fitted.wrong_log_sd, shipped.wrong_log_sd),
    ] {
        assert!((a - b).abs() < 1e-3, "{name}: fitted {a}, shipped {b}");
    }
    // Under it, no answer of the check half that the stop rule decides is wrong.
    for r in cal.iter().filter(|r| !r.fit) {
        let (_, confidence, right) = r.decide(&shipped);
        assert!(right || confidence < JointParams::default().decide, "{} ({}): decided and wrong", r.truth, r.database);
    }
}
