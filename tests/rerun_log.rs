//! The Rerun logger writes what the pipeline computed: a recognition of a simulated touch against
//! two closed forms, logged to memory and read back chunk by chunk.

use std::collections::BTreeMap;
use std::path::Path;

use rand::SeedableRng;
use rerun::log::{Chunk, LogMsg};
use tactus::geometry::surfaces::parse_model_text;
use tactus::recognition::model::closed_form_table;
use tactus::recognition::{Model, ModelGeometry, Recognition, RecognizeParams, recognize};
use tactus::rerun_log::Logger;
use tactus::touch::Touch;
use tactus::touch::simulate::{SimulateParams, closed_form_sections, finish_touch};

fn closed_form(name: &str, text: &str) -> Model {
    let path = format!("{name}.toml");
    let spec = parse_model_text(Path::new(&path), text).unwrap();
    let table = closed_form_table(&spec);
    Model {
        name: name.into(),
        path: path.into(),
        geometry: ModelGeometry::ClosedForm(spec),
        table,
        table_secs: 0.0,
        table_from_cache: false,
        mesh_from_cache: false,
        warnings: vec![],
    }
}

fn two_models() -> Vec<Model> {
    vec![
        closed_form("sphere", "family = \"sphere\"\nradius = 33.0\n[table]\nnu = 40\nnv = 30\n"),
        closed_form("ellipsoid", "family = \"ellipsoid\"\na = 40.0\nb = 33.0\nc = 28.0\n[table]\nnu = 40\nnv = 30\n"),
    ]
}

fn sphere_touch(models: &[Model]) -> Touch {
    let ModelGeometry::ClosedForm(spec) = &models[0].geometry else { unreachable!() };
    let p = spec.surface.point(0.3, 0.2);
    let params = SimulateParams { n_points: 21, spacing_mm: 1.2, noise_mm: 0.0, ..Default::default() };
    let curves = closed_form_sections(spec.surface.as_ref(), &p, &nalgebra::Vector3::z(), &params).unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let n = spec.surface.normal_at(&p).unwrap();
    finish_touch("sphere", &curves, &p, &n, &params, 1, &mut rng).0
}

fn recognition(models: &[Model], touch: &Touch) -> Recognition {
    let mut params = RecognizeParams::default();
    params.lookup.max_candidates = 3;
    recognize(models, touch, &params).unwrap()
}

/// Every recording chunk of the logger's store, by entity path.
fn chunks_by_entity(storage: &rerun::sink::MemorySinkStorage) -> BTreeMap<String, Vec<Chunk>> {
    let store = storage.store_id();
    let mut out: BTreeMap<String, Vec<Chunk>> = BTreeMap::new();
    for msg in storage.take() {
        if let LogMsg::ArrowMsg(id, arrow) = msg
            && Some(&id) == store.as_ref()
        {
            let chunk = Chunk::from_arrow_msg(&arrow).unwrap();
            let path = chunk.entity_path().to_string();
            out.entry(path.trim_start_matches('/').to_string()).or_default().push(chunk);
        }
    }
    out
}

/// The `(step, value)` pairs of a scalar entity, in logging order.
fn scalars(chunks: &[Chunk]) -> Vec<(i64, f64)> {
    let step = rerun::TimelineName::from_static_str("step");
    let component = rerun::Scalars::descriptor_scalars().component;
    let mut rows = Vec::new();
    for c in chunks {
        for ((t, row), values) in c.iter_component_indices(step, component).zip(c.iter_component::<rerun::components::Scalar>(component)) {
            for v in values.iter() {
                rows.push((t.as_i64(), row, v.0.0));
            }
        }
    }
    rows.sort_by_key(|r| (r.0, r.1));
    rows.into_iter().map(|(t, _, v)| (t, v)).collect()
}

/// The texts of a text-document entity, in logging order.
fn texts(chunks: &[Chunk]) -> Vec<String> {
    let component = rerun::TextDocument::descriptor_text().component;
    chunks
        .iter()
        .flat_map(|c| c.iter_component::<rerun::components::Text>(component))
        .flat_map(|v| v.iter().map(|t| t.as_str().to_string()).collect::<Vec<_>>())
        .collect()
}

fn rows(chunks: &[Chunk]) -> usize {
    chunks.iter().map(Chunk::num_rows).sum()
}

#[test]
fn rerun_recording_holds_every_search_step_and_the_pipelines_errors() {
    let models = two_models();
    let touch = sphere_touch(&models);
    let r = recognition(&models, &touch);
    assert_eq!(r.recognized.as_deref(), Some("sphere"));

    let (mut logger, storage) = Logger::memory("tactus-test");
    assert!(logger.is_enabled());
    logger.log_models(&models);
    logger.log_recognition(0, &touch, &models, &r);
    let chunks = chunks_by_entity(&storage);
    logger.finish().unwrap();

    for path in ["touch/curves/0", "touch/curves/1", "touch/curves/2", "touch/contact", "touch/frame", "touch/estimate", "ranking", "log"] {
        assert!(chunks.contains_key(path), "missing {path}; have {:?}", chunks.keys().collect::<Vec<_>>());
    }
    let mut n_searches = 0;
    for m in &r.models {
        let name = &m.name;
        for part in ["mesh", "table", "info", "candidates", "timing", "registered", "contact", "error"] {
            let path = format!("models/{name}/{part}");
            assert!(chunks.contains_key(&path), "missing {path}");
        }
        assert!(!m.searches.is_empty(), "{name} has no search");
        for s in &m.searches {
            n_searches += 1;
            let base = format!("models/{name}/search/{}", s.candidate_rank);
            for part in ["current", "path", "registered"] {
                let path = format!("{base}/{part}");
                assert_eq!(rows(&chunks[&path]), s.steps.len(), "{path}: one row per step of the trace");
            }
            let errors = scalars(&chunks[&format!("{base}/error")]);
            let logged: Vec<f64> = errors.iter().map(|e| e.1).collect();
            let traced: Vec<f64> = s.steps.iter().map(|st| st.error).collect();
            assert_eq!(logged, traced, "{base}/error");
            // One touch: the step timeline is the step index itself.
            assert_eq!(errors.iter().map(|e| e.0).collect::<Vec<_>>(), (0..s.steps.len() as i64).collect::<Vec<_>>());
            assert_eq!(*logged.last().unwrap(), s.registration.error);
        }
        // The costs beside the traces: the queries and the bytes the results hold, as the
        // recognition counted them.
        let timing = texts(&chunks[&format!("models/{name}/timing")]);
        assert_eq!(timing.len(), 1);
        assert!(timing[0].contains(&format!("| distance queries | {} |", m.evaluations())), "{}", timing[0]);
        assert!(m.memory().total() > 0);
        assert!(timing[0].contains(&format!("| results held | {:.1} kB |", m.memory().total() as f64 / 1024.0)), "{}", timing[0]);
        let final_error = scalars(&chunks[&format!("models/{name}/error")]);
        assert_eq!(final_error.len(), 1);
        assert_eq!(Some(final_error[0].1), m.error(), "models/{name}/error is the pipeline's");
    }
    assert!(n_searches >= 2);
    // The mesh is static: no timeline at all.
    assert!(chunks["models/sphere/mesh"].iter().all(Chunk::is_static));
}

#[test]
fn rerun_second_touch_plays_after_the_first_on_the_step_timeline() {
    let models = two_models();
    let touch = sphere_touch(&models);
    let r = recognition(&models, &touch);
    let (mut logger, storage) = Logger::memory("tactus-test");
    logger.log_recognition(0, &touch, &models, &r);
    logger.log_recognition(1, &touch, &models, &r);
    let chunks = chunks_by_entity(&storage);
    let longest = r.models.iter().flat_map(|m| m.searches.iter()).map(|s| s.steps.len()).max().unwrap() as i64;
    let m = &r.models[0];
    let s = &m.searches[0];
    let errors = scalars(&chunks[&format!("models/{}/search/{}/error", m.name, s.candidate_rank)]);
    assert_eq!(errors.len(), 2 * s.steps.len());
    assert_eq!(errors[s.steps.len()].0, longest + 1, "touch 1 starts one past touch 0's longest search");
}

#[test]
fn rerun_rrd_file_holds_the_same_entities_as_the_recording_in_memory() {
    let models = two_models();
    let touch = sphere_touch(&models);
    let r = recognition(&models, &touch);
    let dir = crate::support::scratch("rerun-rrd");
    let path = dir.join("out.rrd");
    let mut logger = Logger::from_args(Some(&path), None, "tactus-test").unwrap();
    assert!(logger.is_enabled());
    logger.log_models(&models);
    logger.log_recognition(0, &touch, &models, &r);
    logger.finish().unwrap();
    // Decode the file's recording chunks, and compare with the same calls logged to memory.
    let bytes = std::fs::read(&path).unwrap();
    let mut from_file: BTreeMap<String, usize> = BTreeMap::new();
    let mut store = None;
    for msg in rerun::external::re_log_encoding::DecoderApp::decode_lazy(bytes.as_slice()) {
        let msg = msg.expect("the .rrd file decodes");
        if let LogMsg::ArrowMsg(id, arrow) = msg {
            if id.kind() != rerun::StoreKind::Recording {
                continue;
            }
            store.get_or_insert(id.clone());
            let chunk = Chunk::from_arrow_msg(&arrow).unwrap();
            *from_file.entry(chunk.entity_path().to_string().trim_start_matches('/').to_string()).or_default() += chunk.num_rows();
        }
    }
    let (mut mem, storage) = Logger::memory("tactus-test");
    mem.log_models(&models);
    mem.log_recognition(0, &touch, &models, &r);
    let from_memory: BTreeMap<String, usize> = chunks_by_entity(&storage).into_iter().map(|(k, v)| (k, rows(&v))).collect();
    assert!(store.is_some(), "no recording chunk in the file");
    assert!(from_memory.contains_key("models/sphere/search/0/error") && from_memory.contains_key("ranking"));
    assert_eq!(from_file, from_memory, "the file and the memory recording hold different entities or row counts");
}

#[test]
fn rerun_latest_at_shows_only_the_current_touch() {
    use rerun::external::re_chunk_store::LatestAtQuery;
    use rerun::external::re_entity_db::EntityDb;
    let models = two_models();
    let touch = sphere_touch(&models);
    let r0 = recognition(&models, &touch);
    assert!(r0.models[0].searches.len() >= 2);
    // A second touch whose first model ran a single search: search 1 of touch 0 must vanish.
    let mut r1 = r0.clone();
    r1.models[0].searches.truncate(1);
    r1.models[0].best_search = Some(0);
    let (mut logger, storage) = Logger::memory("tactus-test");
    logger.log_recognition(0, &touch, &models, &r0);
    logger.log_recognition(1, &touch, &models, &r1);
    let store = storage.store_id().unwrap();
    let mut db = EntityDb::new(store.clone());
    for msg in storage.take() {
        if msg.store_id() == &store {
            db.add_log_msg(&msg).unwrap();
        }
    }
    let scalar = rerun::Scalars::descriptor_scalars().component;
    let error_at = |timeline: &'static str, t: i64, path: &str| {
        let query = LatestAtQuery::new(rerun::TimelineName::from_static_str(timeline), t);
        db.latest_at(&query, &rerun::EntityPath::from(path), [scalar]).component_mono::<rerun::components::Scalar>(scalar).map(|s| s.0.0)
    };
    let m = &r0.models[0];
    let (s0, s1) = (&m.searches[0], &m.searches[1]);
    let p0 = format!("models/{}/search/{}/error", m.name, s0.candidate_rank);
    let p1 = format!("models/{}/search/{}/error", m.name, s1.candidate_rank);
    // Touch timeline: each touch shows its searches' final errors, nothing of the other touch.
    assert_eq!(error_at("touch", 0, &p1), Some(s1.registration.error));
    assert_eq!(error_at("touch", 1, &p0), Some(s0.registration.error));
    assert_eq!(error_at("touch", 1, &p1), None, "cleared at the start of touch 1");
    // Step timeline: touch 1 starts one past touch 0's longest search.
    let base1 = r0.models.iter().flat_map(|m| m.searches.iter()).map(|s| s.steps.len()).max().unwrap() as i64 + 1;
    assert_eq!(error_at("step", base1 - 1, &p1), Some(s1.registration.error));
    assert_eq!(error_at("step", base1, &p0), Some(s0.steps[0].error));
    assert_eq!(error_at("step", base1, &p1), None);
    // The same-time clear does not hide what touch 1 logs right after it.
    let strips = rerun::LineStrips3D::descriptor_strips().component;
    let curves = db.latest_at(
        &LatestAtQuery::new(rerun::TimelineName::from_static_str("touch"), 1),
        &rerun::EntityPath::from("touch/curves/0"),
        [strips],
    );
    assert_eq!(curves.component_batch::<rerun::components::LineStrip3D>(strips).map(|b| b.len()), Some(1));
}

#[test]
fn rerun_joint_answers_and_the_proposal_are_logged_on_the_touch_timeline() {
    use tactus::recognition::propose::{ProposeParams, propose};
    use tactus::recognition::{JointParams, Progress, combine};
    let models = two_models();
    let touch = sphere_touch(&models);
    let params = RecognizeParams::default();
    let r = recognize(&models, &touch, &params).unwrap();
    let touches = vec![touch.clone(), touch.clone()];
    let singles = vec![r.clone(), r];
    let joint = JointParams::default();
    let j = combine(&models, &touches, &singles, &params, &joint, &Progress::default());
    let p = propose(&models, &j, &params.confidence, &joint, &ProposeParams::default());
    let (mut logger, storage) = Logger::memory("tactus-test");
    logger.log_models(&models);
    logger.log_joint(1, &touches, &j);
    logger.log_proposal(1, &p);
    let chunks = chunks_by_entity(&storage);
    assert!(chunks.contains_key("joint"), "{:?}", chunks.keys().collect::<Vec<_>>());
    assert!(chunks.contains_key("proposal"));
    let best = j.models.first().unwrap();
    assert!(best.best().is_some(), "{:?}", j.verdict());
    let path = format!("models/{}/joint", best.name);
    assert!(rows(&chunks[&path]) >= 1, "the touches under the joint pose are logged on {path}");
    assert!(chunks.contains_key(&format!("{path}/contacts")));
    // On the touch timeline, at the sequence's index.
    let on_touch = chunks["joint"].iter().any(|c| c.timelines().keys().any(|t| t.as_str() == "touch"));
    assert!(on_touch, "the joint document is on the `touch` timeline");
}
