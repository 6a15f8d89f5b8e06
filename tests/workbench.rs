//! The workbench driven headless through egui_kittest (wgpu on Mesa's lavapipe): open a
//! database, place a touch by clicking on the mesh, recognize, step through a search, save and
//! reopen a session, and check what the viewport shows.

use egui_kittest::kittest::Queryable;
use tactus::app::TactusApp;
use tactus::app::state::Workbench;
use tactus::app::viewport::{REGISTERED_COLOR, Viewport, curves_in_model};

use crate::support::{root, scratch};

fn small_database() -> Vec<std::path::PathBuf> {
    vec![root().join("assets/meshes/apple.obj"), root().join("assets/meshes/mug.obj")]
}

fn click(h: &mut egui_kittest::Harness<'_, TactusApp>, pos: egui::Pos2) {
    h.event(egui::Event::PointerMoved(pos));
    h.event(egui::Event::PointerButton { pos, button: egui::PointerButton::Primary, pressed: true, modifiers: Default::default() });
    h.event(egui::Event::PointerButton { pos, button: egui::PointerButton::Primary, pressed: false, modifiers: Default::default() });
    h.run_steps(2);
}

/// Runs harness frames (the app polls its jobs each frame) until `done` holds. Bounded: panics
/// after 6000 frames of at least 10 ms, far beyond any job here.
fn run_until(h: &mut egui_kittest::Harness<'_, TactusApp>, done: impl Fn(&TactusApp) -> bool) {
    for _ in 0..6000 {
        if done(h.state()) {
            return;
        }
        std::thread::sleep(std::time::Duration::from_millis(10));
        h.run_steps(1);
    }
    panic!("the job did not finish within 6000 frames: {}", h.state().wb.status);
}

#[test]
fn the_workbench_places_a_touch_recognizes_steps_and_round_trips_a_session() {
    let mut app = TactusApp::new(small_database(), None).unwrap();
    app.wb.wait_idle();
    assert_eq!(app.wb.models.len(), 2, "{}", app.wb.status);
    let mut h = tactus::app::harness(app, [1400, 860]);
    h.run_steps(3);
    // The viewport is the central panel: click in its middle, where the fitted model is.
    let centre = egui::Pos2::new(700.0, 440.0);
    click(&mut h, centre);
    let touched = h.state().wb.truth.clone().expect("a click on the mesh places a touch");
    assert_eq!(touched.model, h.state().wb.shown_model().unwrap().name);
    assert_eq!(h.state().wb.touch.as_ref().unwrap().n_points(), 63);

    assert!(h.state().wb.recognition.is_none());
    h.get_by_label("Recognize").click();
    // The frames go on while the job runs; one of them collects its result.
    run_until(&mut h, |app| app.wb.recognition.is_some());
    assert!(!h.state().wb.busy(), "{}", h.state().wb.status);
    let r = h.state().wb.recognition.clone().unwrap();
    assert_eq!(r.models.len(), 2);
    assert_eq!(
        r.recognized.as_deref(),
        Some(touched.model.as_str()),
        "{:?}",
        r.models.iter().map(|m| (&m.name, m.error())).collect::<Vec<_>>()
    );

    // Step-through: to the first step, then one forward.
    h.get_by_label("|<").click();
    h.run_steps(1);
    assert_eq!(h.state().wb.step, 0);
    h.get_by_label("Step >").click();
    h.run_steps(1);
    let n_steps = h.state().wb.current_search().unwrap().steps.len();
    assert_eq!(h.state().wb.step, 1.min(n_steps - 1));
    h.key_press(egui::Key::ArrowLeft);
    h.run_steps(1);
    assert_eq!(h.state().wb.step, 0);
    // The last step is the rigid refinement, which searches no rotation: the rotation plot
    // says so rather than showing an empty plot.
    h.get_by_label(">|").click();
    h.run_steps(1);
    assert_eq!(h.state().wb.step, n_steps - 1);
    let last = h.state().wb.current_step().unwrap().clone();
    assert_eq!(last.kind, tactus::trace::StepKind::Refine);
    assert!(last.theta_profile.is_empty());
    h.get_by_label(tactus::app::panels_ui::no_rotation_search(last.kind, false));
    h.get_by_label("|<").click();
    h.run_steps(1);

    // Save the session, reopen it in a fresh app.
    let dir = scratch("session");
    let path = dir.join("s.json");
    h.state_mut().panels.session_path = path.display().to_string();
    h.get_by_label("Save session").click();
    h.run_steps(1);
    assert!(path.exists(), "{}", h.state().wb.status);
    let mut wb2 = Workbench::new(Vec::new());
    wb2.open_session_blocking(&path).unwrap();
    assert_eq!(wb2.models.len(), 2);
    assert_eq!(wb2.touch, h.state().wb.touch);
    assert_eq!(wb2.recognition.as_ref().unwrap().recognized, r.recognized);
    assert_eq!(wb2.step, 0);
    assert_eq!(wb2.shown_model().unwrap().name, h.state().wb.shown_model().unwrap().name);
}

#[test]
fn a_corrupt_or_newer_session_is_refused_and_changes_nothing() {
    let dir = scratch("bad-session");
    let corrupt = dir.join("corrupt.json");
    std::fs::write(&corrupt, "{\"format\": \"tactus.session\", \"version\": 1, \"models\": [").unwrap();
    let newer = dir.join("newer.json");
    std::fs::write(&newer, "{\"format\": \"tactus.session\", \"version\": 99}").unwrap();
    let mut wb = Workbench::new(Vec::new());
    let before = wb.to_session(&dir.join("x.json"));
    let e1 = wb.open_session(&corrupt).unwrap_err().to_string();
    assert!(e1.contains("corrupt.json") && e1.contains("not a tactus session"), "{e1}");
    let e2 = wb.open_session(&newer).unwrap_err().to_string();
    assert!(e2.contains("version 99 is newer"), "{e2}");
    let after = wb.to_session(&dir.join("x.json"));
    assert_eq!(serde_json::to_string(&before).unwrap(), serde_json::to_string(&after).unwrap());
    assert_eq!(std::fs::read_to_string(&newer).unwrap(), "{\"format\": \"tactus.session\", \"version\": 99}");
}

#[test]
fn the_viewport_draws_the_registered_curves_where_they_project() {
    let mut wb = Workbench::new(vec![root().join("assets/meshes/apple.obj")]);
    wb.wait_idle();
    wb.seed = 3;
    wb.place_random_touch().unwrap();
    wb.start_recognition().unwrap();
    wb.wait_idle();
    wb.layers = tactus::app::state::Layers {
        model: true,
        table: false,
        candidates: false,
        touched: false,
        registered: true,
        path: false,
        contact: false,
        axes: false,
    };
    let mut vp = Viewport::default();
    let size = [640, 480];
    let (lo, hi) = vp.mesh_for(wb.shown_model().unwrap(), wb.colour_by).0.aabb().unwrap();
    wb.camera.fit(lo, hi).unwrap();
    let frame = vp.render_frame(&wb, size);
    // Not blank: the model covers a good part of the frame.
    let bg = tactus::app::viewport::BACKGROUND;
    let covered = frame.color.iter().filter(|c| [c[0], c[1], c[2]] != bg).count();
    assert!(covered > size[0] * size[1] / 20, "only {covered} pixels differ from the background");
    // The registered curves' samples project onto pixels of the curve colour (when visible).
    let step = wb.current_step().unwrap();
    let curves = curves_in_model(wb.touch.as_ref().unwrap(), &step.model_from_data);
    let (mut hits, mut tried) = (0, 0);
    for p in curves.iter().flatten() {
        let Some(q) = wb.camera.project(*p, size) else { continue };
        let (x, y) = (q.x as usize, q.y as usize);
        if x >= size[0] || y >= size[1] || !tactus::app::raster::is_visible(&frame, &wb.camera, *p, 0.1) {
            continue;
        }
        tried += 1;
        let c = frame.color[y * size[0] + x];
        let d = (c[0] as i32 - REGISTERED_COLOR[0] as i32).abs()
            + (c[1] as i32 - REGISTERED_COLOR[1] as i32).abs()
            + (c[2] as i32 - REGISTERED_COLOR[2] as i32).abs();
        if d < 90 {
            hits += 1;
        }
    }
    assert!(tried >= 20, "only {tried} visible curve samples");
    assert!(hits * 10 >= tried * 8, "{hits} of {tried} curve samples land on curve-coloured pixels");
}

#[test]
fn the_screenshot_command_renders_the_example_session() {
    let dir = scratch("shot");
    let out = dir.join("shot.png");
    let o = crate::support::tactus(&[
        "screenshot",
        "--session",
        root().join("sessions/example.json").to_str().unwrap(),
        "--size",
        "1200x800",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", crate::support::stderr(&o));
    let img = image::open(&out).unwrap().to_rgba8();
    assert_eq!((img.width(), img.height()), (1200, 800));
    let count = |target: [u8; 3], tol: i32| {
        img.pixels().filter(|p| (0..3).map(|k| (p[k] as i32 - target[k] as i32).abs()).sum::<i32>() < tol).count()
    };
    let registered = count(REGISTERED_COLOR, 60);
    let path = count(tactus::app::viewport::PATH_COLOR, 60);
    let distinct: std::collections::HashSet<[u8; 4]> = img.pixels().map(|p| p.0).collect();
    assert!(distinct.len() > 500, "the image looks blank ({} colours)", distinct.len());
    assert!(registered > 30, "registered curves not visible ({registered} pixels)");
    assert!(path > 5, "descent path not visible ({path} pixels)");
}

#[test]
fn snapshot_of_the_example_session_matches_within_a_software_tolerance() {
    let mut app = TactusApp::new(Vec::new(), None).unwrap();
    app.wb.open_session_blocking(&root().join("sessions/example.json")).unwrap();
    let mut h = tactus::app::harness(app, [1200, 800]);
    h.run_steps(3);
    let opts = egui_kittest::SnapshotOptions::new().threshold(2.0).max_failed_pixels(6000);
    h.snapshot_options("example_session", &opts);
}

#[test]
fn the_error_matrix_runs_off_the_ui_thread_and_has_its_minimum_on_the_diagonal() {
    let mut wb = Workbench::new(vec![root().join("assets/meshes/hammer.obj"), root().join("assets/meshes/teddy_bear.obj")]);
    wb.wait_idle();
    wb.seed = 5;
    wb.params = tactus::recognition::RecognizeParams::default();
    wb.start_error_matrix().unwrap();
    // The result comes back through `poll`, the call the UI makes once per frame.
    let mut polls = 0;
    while wb.matrix.is_none() {
        assert!(wb.matrix_job.is_some() && polls < 6000, "no matrix: {}", wb.status);
        std::thread::sleep(std::time::Duration::from_millis(10));
        wb.poll();
        polls += 1;
    }
    assert!(!wb.busy());
    let trials = wb.matrix.clone().unwrap();
    // One touch per model, each recognized against the whole database: its row's minimum is
    // the touched model (the diagonal), and by a margin.
    let touched: Vec<&str> = trials.iter().map(|t| t.truth.model.as_str()).collect();
    assert_eq!(touched, ["hammer", "teddy_bear"]);
    for t in trials.iter() {
        assert!(t.correct(), "touch on {} recognized as {:?}", t.truth.model, t.recognition.recognized);
        assert_eq!(t.recognition.models.len(), 2);
        let own = t.recognition.model(&t.truth.model).unwrap().error().unwrap();
        let other = t.recognition.models.iter().find(|m| m.name != t.truth.model).unwrap();
        assert!(other.error().is_none_or(|e| e > own), "{}: {own} vs {:?} on {}", t.truth.model, other.error(), other.name);
    }
}

#[test]
fn the_touch_sequence_panel_adds_touches_shows_the_joint_answer_and_the_session_keeps_it() {
    let mut app = TactusApp::new(small_database(), None).unwrap();
    app.wb.wait_idle();
    let mut h = tactus::app::harness(app, [1280, 800]);
    h.run_steps(3);
    h.get_by_label("Add random touch").click();
    run_until(&mut h, |app| app.wb.sequence.prefixes.len() == 1 && app.wb.sequence.job.is_none());
    // Clicks on the model add to the sequence when asked to.
    h.state_mut().wb.click_adds_to_sequence = true;
    h.run_steps(2);
    click(&mut h, egui::Pos2::new(640.0, 420.0));
    run_until(&mut h, |app| app.wb.sequence.job.is_none() && app.wb.sequence.prefixes.len() == 2);
    let wb = &h.state().wb;
    assert_eq!(wb.sequence.touches.len(), 2, "{}", wb.status);
    assert!(wb.touch.is_none(), "a click in sequence mode places no single touch");
    let truth = wb.sequence.truth.clone().unwrap();
    assert_eq!(truth.contacts_model.len(), 2);
    let last = wb.sequence.latest().unwrap();
    assert_eq!(last.touches, 2);
    assert_eq!(last.models.first().unwrap().best().unwrap().contacts_model.len(), 2);
    assert_eq!(last.recognized.as_deref(), Some(truth.model.as_str()), "{:?}", last.verdict());
    let proposal = wb.sequence.proposal.clone().unwrap();
    h.run_steps(2);
    // The answer and the proposal are on screen.
    assert!(h.query_all_by_label_contains("after 2 touches").next().is_some());
    let summary = proposal.summary();
    assert!(h.query_by_label(&summary).is_some(), "{summary}");
    if proposal.next.is_some() {
        h.get_by_label("Take proposed touch").click();
        run_until(&mut h, |app| app.wb.sequence.job.is_none() && app.wb.sequence.prefixes.len() == 3);
    }
    let n = h.state().wb.sequence.touches.len();
    // The session keeps the sequence; reopening recognizes it again.
    let path = scratch("sequence-session").join("s.json");
    h.state_mut().wb.save_session(&path).unwrap();
    let mut wb2 = Workbench::new(Vec::new());
    wb2.open_session_blocking(&path).unwrap();
    assert_eq!(wb2.sequence.touches, h.state().wb.sequence.touches);
    assert_eq!(wb2.sequence.truth, h.state().wb.sequence.truth);
    assert_eq!(wb2.sequence.prefixes.len(), n);
    assert_eq!(wb2.sequence.latest().unwrap().recognized, h.state().wb.sequence.latest().unwrap().recognized);
    // A sequence is on one object: touching the other model is refused.
    let other = wb2.models.iter().position(|m| m.name != truth.model).unwrap();
    wb2.select_model(other);
    let e = wb2.add_sequence_touch_at(None).unwrap_err();
    assert!(e.contains("one object does not move"), "{e}");
    // A touch that repeats the samples of one in the sequence is refused: from a file, and in
    // a session's sequence.
    let dir = scratch("sequence-repeat");
    let file = dir.join("t1.json");
    wb2.sequence.touches[0].write(&file).unwrap();
    wb2.clear_sequence();
    wb2.add_sequence_touch_file(&file).unwrap();
    let e = wb2.add_sequence_touch_file(&file).unwrap_err();
    assert!(e.contains("repeats the samples of touch 1 of the sequence"), "{e}");
    assert_eq!(wb2.sequence.touches.len(), 1);
    let mut v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    let first = v["sequence"]["touches"][0].clone();
    v["sequence"]["touches"][1] = first;
    let twice = dir.join("twice.json");
    std::fs::write(&twice, v.to_string()).unwrap();
    let e = Workbench::new(Vec::new()).open_session_blocking(&twice).unwrap_err();
    assert!(e.to_string().contains("sequence.touches[1] repeats the samples of sequence.touches[0]"), "{e}");
}
