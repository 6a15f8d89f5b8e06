//! Cancellation of a recognition through `Progress::cancel`: set before it starts, from another
//! thread during the first pass, and during the widened second pass. Unfinished models come
//! back `Cancelled` and no winner is claimed from a ranking that did not finish.

use std::sync::atomic::{AtomicBool, Ordering};

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use tactus::recognition::simulate_on_model;
use tactus::recognition::{Model, ModelStatus, Progress, Recognition, RecognizeParams, recognize_with};
use tactus::touch::Touch;
use tactus::touch::simulate::ContactSpec;

use crate::support::{closed_form, scratch, write};

/// Three closed forms the sphere touch finds many candidates on (a wide box, up to 200 per
/// side) and a marble (curvature 0.2 mm⁻¹) it finds none on.
fn database() -> Vec<Model> {
    let dir = scratch("cancel");
    let marble = write(&dir, "marble.toml", "family = \"sphere\"\nradius = 5.0\n");
    let mut db: Vec<Model> = ["sphere_r33", "cylinder_d94", "torus"].map(closed_form).into_iter().collect();
    db.push(Model::load(&marble, &tactus::recognition::TableParams::default()).unwrap());
    db
}

fn sphere_touch(db: &[Model]) -> Touch {
    let mut rng = ChaCha8Rng::seed_from_u64(21);
    simulate_on_model(&db[0], ContactSpec::Random, &tactus::experiment::real_object_sampling(), 21, &mut rng).unwrap().0
}

/// Many searches per model: long enough that a cancel from another thread lands mid-pass.
fn many_searches() -> RecognizeParams {
    let mut p = RecognizeParams::method();
    p.lookup.tolerance = 0.04;
    p.lookup.max_candidates = 200;
    p
}

/// Runs `recognize_with` while another thread sets `cancel` once `when(progress)` holds.
fn cancelled_from_another_thread(
    db: &[Model],
    touch: &Touch,
    params: &RecognizeParams,
    when: impl Fn(&Progress) -> bool + Sync,
) -> (Recognition, bool) {
    let progress = Progress::default();
    let finished = AtomicBool::new(false);
    let mut set = false;
    let r = std::thread::scope(|scope| {
        let watcher = scope.spawn(|| {
            while !finished.load(Ordering::Relaxed) {
                if when(&progress) {
                    progress.cancel.store(true, Ordering::Relaxed);
                    return true;
                }
                std::thread::sleep(std::time::Duration::from_millis(1));
            }
            false
        });
        let r = recognize_with(db, touch, params, &progress).unwrap();
        finished.store(true, Ordering::Relaxed);
        set = watcher.join().unwrap();
        r
    });
    (r, set)
}

fn statuses(r: &Recognition) -> Vec<(&str, ModelStatus, usize, usize)> {
    r.models.iter().map(|m| (m.name.as_str(), m.status, m.candidates.len(), m.searches.len())).collect()
}

#[test]
fn a_recognition_cancelled_before_it_starts_searches_nothing_and_names_no_winner() {
    let db = database();
    let touch = sphere_touch(&db);
    let progress = Progress::default();
    progress.cancel.store(true, Ordering::Relaxed);
    let r = recognize_with(&db, &touch, &many_searches(), &progress).unwrap();
    assert_eq!(r.recognized, None, "{:?}", statuses(&r));
    assert!(!r.widened, "a cancelled recognition widened its lookup");
    assert_eq!(progress.done.load(Ordering::Relaxed), 0, "searches ran after the cancel");
    for m in &r.models {
        let expected = if m.name == "marble" { ModelStatus::NoCandidates } else { ModelStatus::Cancelled };
        assert_eq!(m.status, expected, "{}: {:?}", m.name, statuses(&r));
        assert!(m.searches.is_empty() && m.best().is_none(), "{} searched after the cancel", m.name);
        if m.name != "marble" {
            assert!(m.candidates.len() >= 100, "{}: only {} candidates, the lookup still runs", m.name, m.candidates.len());
        }
    }
    assert_eq!(r.fit_ratio(), None);
    // The JSON line says so.
    let json = tactus::cli::recognize::recognition_json("t.json", &r);
    assert!(json["recognized"].is_null());
    let mut status: Vec<&str> = json["models"].as_array().unwrap().iter().map(|m| m["status"].as_str().unwrap()).collect();
    status.sort_unstable();
    assert_eq!(status, ["cancelled", "cancelled", "cancelled", "no_candidates"]);
}

#[test]
fn a_recognition_cancelled_from_another_thread_mid_pass_stops_every_model_and_names_no_winner() {
    let db = database();
    let touch = sphere_touch(&db);
    let params = many_searches();
    let (r, set) = cancelled_from_another_thread(&db, &touch, &params, |p| p.done.load(Ordering::Relaxed) >= 1);
    assert!(set, "the recognition finished before the first search did");
    assert!(!r.widened, "the widened pass ran after the cancel");
    assert_eq!(r.recognized, None, "a winner claimed from an unfinished ranking: {:?}", statuses(&r));
    let mut searched = 0;
    for m in &r.models {
        if m.name == "marble" {
            assert_eq!(m.status, ModelStatus::NoCandidates);
            continue;
        }
        assert_eq!(m.status, ModelStatus::Cancelled, "{}: {:?}", m.name, statuses(&r));
        assert!(m.searches.len() < m.candidates.len(), "{}: every one of {} candidates searched", m.name, m.candidates.len());
        searched += m.searches.len();
    }
    assert!(searched >= 1, "the search that finished before the cancel is kept");
}

#[test]
fn a_cancel_during_the_widened_pass_stops_it_and_names_no_winner() {
    let db = database();
    let touch = sphere_touch(&db);
    let mut params = many_searches();
    params.lookup.tolerance = 0.01;
    // 200 candidates per side, not 4: each pass then runs hundreds of searches (about 0.2 s),
    // so the watcher's cancel lands inside the widened pass even when the other tests' threads
    // keep it off the cores for a while (with 4, the pass could end within a few ms, before it).
    params.lookup.max_candidates = 200;
    params.widen.ratio = 1e-9; // always widen
    params.widen.tolerance = 0.04;
    // Closed forms are not screened: the first pass plans one search per candidate, and the
    // widened pass adds its own to `total`. Cancel once it has.
    let unwidened = RecognizeParams { widen: tactus::recognition::recognize::WidenParams::off(), ..params };
    let first_pass: usize =
        recognize_with(&db, &touch, &unwidened, &Progress::default()).unwrap().models.iter().map(|m| m.candidates.len()).sum();
    assert!(first_pass > 0);
    let (r, set) = cancelled_from_another_thread(&db, &touch, &params, |p| p.total.load(Ordering::Relaxed) > first_pass);
    assert!(set, "the widened pass never started");
    assert!(r.widened);
    assert_eq!(r.recognized, None, "a winner claimed while the widened pass was cut short: {:?}", statuses(&r));
    assert!(!r.scanned, "the scan ran after the cancel");
    assert!(r.unknown.as_deref().is_some_and(|u| u.contains("cancelled")), "{:?}", r.unknown);
    // A model whose wider searches all finished before the cancel was seen keeps them; every
    // other one says it was cut short.
    let mut cut = 0;
    for m in r.models.iter().filter(|m| m.name != "marble") {
        if m.status == ModelStatus::Cancelled {
            cut += 1;
        } else {
            assert_eq!(m.searches.len(), m.candidates.len(), "{}: not cancelled but unfinished: {:?}", m.name, statuses(&r));
        }
    }
    assert!(cut >= 1, "no model was cut short: {:?}", statuses(&r));
}
