//! Fuzzing the readers on stable Rust: a small mutational fuzzer (no coverage feedback) seeded
//! from a corpus of valid files, with structure-aware mutations (bit flips, splices, numbers
//! replaced by NaN, huge, negative or off-by-one values, truncation, duplication), each input run
//! under `catch_unwind`. Every reader of a file the program takes has a [`Target`]; a panic is a
//! bug, an `Err` is the expected answer to a bad file.
//!
//! `tactus fuzz --target NAME --inputs N --seed S` runs it; the integration tests replay
//! `tests/fuzz_corpus/` and a short fixed-seed run of every target.

use std::panic::AssertUnwindSafe;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sha2::{Digest, Sha256};

use crate::app::session::{SESSION_FORMAT, SESSION_VERSION, Session, SessionTouch};
use crate::geometry::mesh::Mesh;
use crate::geometry::surfaces::parse_model_text;
use crate::recognition::model::closed_form_table;
use crate::recognition::simulate_on_model;
use crate::recognition::{Model, ModelGeometry, RecognizeParams, cache, recognize};
use crate::touch::simulate::{ContactSpec, SimulateParams};
use crate::touch::{EstimateParams, Touch, estimate_contact};

/// A reader under test.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Target {
    /// `Touch::parse` on a `tactus.touch.v1` file, then the contact estimate of what it accepts.
    Touch,
    /// `Touch::from_csv_texts` on three CSV curves, separated by a `---` line in the input.
    Csv,
    /// `Mesh::load` on an OBJ file (the input is written to a scratch file first).
    Obj,
    /// `parse_model_text` on a closed-form model (TOML), then its curvature mid-domain.
    Model,
    /// `Session::parse` on a session file.
    Session,
    /// `cache::decode` on a table-cache file (the checksum is often fixed up after mutating, so
    /// the payload decoder is reached too).
    Cache,
    /// `cache::decode_mesh` on a stored mesh (checksum fixed up likewise), then the queries a
    /// recognition and a simulation make on what it accepts.
    MeshCache,
}

/// What went wrong running the fuzzer.
#[derive(Debug, thiserror::Error)]
pub enum FuzzError {
    /// An unknown target name.
    #[error("unknown fuzz target `{0}` (touch, csv, obj, model, session, cache, mesh-cache)")]
    UnknownTarget(String),
    /// A seed could not be built.
    #[error("building the seed corpus of `{target}`: {reason}")]
    Seed { target: &'static str, reason: String },
    /// A corpus folder could not be read or a crash could not be saved.
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
}

impl Target {
    /// Every target.
    pub const ALL: [Target; 7] =
        [Target::Touch, Target::Csv, Target::Obj, Target::Model, Target::Session, Target::Cache, Target::MeshCache];

    /// Its name on the command line and in the corpus folder.
    pub fn name(self) -> &'static str {
        match self {
            Target::Touch => "touch",
            Target::Csv => "csv",
            Target::Obj => "obj",
            Target::Model => "model",
            Target::Session => "session",
            Target::Cache => "cache",
            Target::MeshCache => "mesh-cache",
        }
    }

    /// The target of a name.
    pub fn from_name(name: &str) -> Result<Target, FuzzError> {
        Target::ALL.into_iter().find(|t| t.name() == name).ok_or_else(|| FuzzError::UnknownTarget(name.to_string()))
    }

    /// Runs the reader on one input: `Ok` when accepted, `Err` with its message when refused.
    /// Panics only on a bug (the fuzzer catches it).
    pub fn run(self, input: &[u8]) -> Result<(), String> {
        match self {
            Target::Touch => {
                let text = std::str::from_utf8(input).map_err(|e| e.to_string())?;
                let touch = Touch::parse(Path::new("fuzz.json"), text).map_err(|e| e.to_string())?;
                estimate_contact(&touch, &EstimateParams::default()).map(|_| ()).map_err(|e| e.to_string())
            }
            Target::Csv => {
                let text = std::str::from_utf8(input).map_err(|e| e.to_string())?;
                let mut parts = text.splitn(3, "\n---\n").map(str::to_string);
                let texts = [(); 3].map(|_| parts.next().unwrap_or_default());
                let paths = ["c0.csv", "c1.csv", "c2.csv"].map(PathBuf::from);
                Touch::from_csv_texts(&paths, &texts).map(|_| ()).map_err(|e| e.to_string())
            }
            Target::Obj => {
                let path = obj_scratch_path();
                std::fs::write(&path, input).map_err(|e| format!("{}: {e}", path.display()))?;
                Mesh::load(&path).map(|_| ()).map_err(|e| e.to_string())
            }
            Target::Model => {
                let text = std::str::from_utf8(input).map_err(|e| e.to_string())?;
                let spec = parse_model_text(Path::new("fuzz.toml"), text).map_err(|e| e.to_string())?;
                let (u, v) = (0.5 * (spec.domain.u.0 + spec.domain.u.1), 0.5 * (spec.domain.v.0 + spec.domain.v.1));
                let _ = crate::geometry::surface::curvature_at(spec.surface.as_ref(), u, v);
                Ok(())
            }
            Target::Session => {
                let text = std::str::from_utf8(input).map_err(|e| e.to_string())?;
                Session::parse(Path::new("fuzz.session.json"), text).map(|_| ()).map_err(|e| e.to_string())
            }
            Target::Cache => {
                let (table, grid) = cache::decode(input, &CACHE_HASH)?;
                // The load's check of the entries never panics either, whatever they hold.
                table.check(None)?;
                if let Some(g) = grid {
                    g.check(SEED_GRID_VERTICES)?;
                    // A grid that checks answers every query without reading out of bounds.
                    let points = seed_grid_points();
                    for k in 0..40 {
                        let p = nalgebra::Point3::new(0.3 * k as f64 - 1.0, (k % 5) as f64 - 1.0, 0.25 * (k % 3) as f64);
                        let _ = (g.nearest(&points, &p), g.candidates_at(&p));
                    }
                }
                Ok(())
            }
            Target::MeshCache => {
                let (mesh, _) = cache::decode_mesh(input, &CACHE_HASH)?;
                mesh.prepare_near_grid();
                let (lo, hi) = mesh.aabb();
                for t in [0.0, 0.37, 1.0, 3.0] {
                    let p = lo + (hi - lo) * t;
                    let _ = (mesh.local_projection(&p), mesh.project_point(&p), mesh.vertices_within(&p, 5.0));
                }
                let _ = (mesh.vertex_neighbours(0), mesh.ring(0, 2), mesh.face_neighbour(0, 0), mesh.surface_point_frame(0, &lo));
                Ok(())
            }
        }
    }

    /// Valid inputs to start mutating from.
    pub fn seeds(self) -> Result<Vec<Vec<u8>>, FuzzError> {
        let err = |reason: String| FuzzError::Seed { target: self.name(), reason };
        Ok(match self {
            Target::Touch => seed_touches().map_err(err)?.iter().map(|t| t.to_json().into_bytes()).collect(),
            Target::Csv => seed_touches().map_err(err)?.iter().map(|t| csv_of(t).into_bytes()).collect(),
            Target::Obj => SEED_OBJS.iter().map(|s| s.as_bytes().to_vec()).collect(),
            Target::Model => SEED_MODELS.iter().map(|s| s.as_bytes().to_vec()).collect(),
            Target::Session => vec![seed_session().map_err(err)?.into_bytes()],
            Target::Cache => {
                let model = sphere_model().map_err(err)?;
                let mut table = model.table.clone();
                table.entries.truncate(24);
                vec![
                    cache::encode(&CACHE_HASH, &table, None).map_err(err)?,
                    cache::encode(&CACHE_HASH, &table, Some(&seed_grid())).map_err(err)?,
                    cache::encode_format_5(&CACHE_HASH, &table, Some(&seed_grid())).map_err(err)?,
                    cache::encode_format_6(&CACHE_HASH, &table, Some(&seed_grid())).map_err(err)?,
                ]
            }
            Target::MeshCache => SEED_OBJS
                .iter()
                .map(|text| {
                    let (mesh, warnings) = Mesh::from_file_bytes(Path::new("seed.obj"), text.as_bytes()).map_err(|e| err(e.to_string()))?;
                    // This build's format, and format 1 (a SHA-256 checksum) that it upgrades.
                    Ok([cache::encode_mesh(&CACHE_HASH, &mesh, &warnings), cache::encode_mesh_version(1, &CACHE_HASH, &mesh, &warnings)])
                })
                .collect::<Result<Vec<_>, FuzzError>>()?
                .into_iter()
                .flatten()
                .collect(),
        })
    }

    /// Adjusts a mutated input so it gets past integrity checks that would otherwise stop
    /// nearly every input at the door (the cache's checksum, by the version in the header),
    /// half of the time.
    fn fix_up(self, input: &mut [u8], rng: &mut ChaCha8Rng) {
        if matches!(self, Target::Cache | Target::MeshCache) && rng.random_bool(0.5) {
            cache::reseal(input);
        }
    }
}

/// The content hash the cache target's seed is written for.
const CACHE_HASH: [u8; 32] = [0x5a; 32];

fn obj_scratch_path() -> PathBuf {
    thread_local! {
        static PATH: PathBuf = {
            // In memory where there is a tmpfs: one write per input on a disk made the target IO-bound.
            let shm = Path::new("/dev/shm");
            let base = if shm.is_dir() { shm.to_path_buf() } else { std::env::temp_dir() };
            let dir = base.join(format!("tactus-fuzz-{}", std::process::id()));
            let _ = std::fs::create_dir_all(&dir);
            dir.join(format!("input-{:?}.obj", std::thread::current().id()).replace(['(', ')'], ""))
        };
    }
    PATH.with(Clone::clone)
}

const SEED_OBJS: &[&str] = &[
    "# tetrahedron\nv 0 0 0\nv 10 0 0\nv 0 10 0\nv 0 0 10\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n",
    "o cube\nv -5 -5 -5\nv 5 -5 -5\nv 5 5 -5\nv -5 5 -5\nv -5 -5 5\nv 5 -5 5\nv 5 5 5\nv -5 5 5\nvn 0 0 1\nvt 0 0\n\
     f 1/1/1 4/1/1 3/1/1 2/1/1\nf 5/1/1 6/1/1 7/1/1 8/1/1\nf 1//1 2//1 6//1 5//1\nf 2 3 7 6\nf 3 4 8 7\nf -8 -4 -1 -5\n",
    "g octahedron\nv 0 0 7\nv 7 0 0\nv 0 7 0\nv -7 0 0\nv 0 -7 0\nv 0 0 -7\ns 1\n\
     f 1 2 3\nf 1 3 4\nf 1 4 5\nf 1 5 2\nf 6 3 2\nf 6 4 3\nf 6 5 4\nf 6 2 5\nusemtl none\nl 1 2\np 3\n",
];

const SEED_MODELS: &[&str] = &[
    "family = \"sphere\"\nradius = 33.0\n",
    "family = \"ellipsoid\"\na = 3.0\nb = 2.0\nc = 1.5\n[domain]\nu = [0.0, 6.283185307179586]\nv = [-1.4, 1.4]\n[table]\nnu = 40\nnv = 30\n",
    "family = \"torus\"\nmajor = 30.0\nminor = 10.0\n[table]\nnu = 20\nnv = 20\n",
    include_str!("../assets/models/cylinder_d50.toml"),
    include_str!("../assets/models/elliptic_paraboloid.toml"),
    include_str!("../assets/models/monkey_saddle.toml"),
    include_str!("../assets/models/crossed_trough.toml"),
    include_str!("../assets/models/elliptic_cylinder.toml"),
];

fn sphere_model() -> Result<Model, String> {
    sphere("sphere", 33.0)
}

fn sphere(name: &str, radius: f64) -> Result<Model, String> {
    let text = format!("family = \"sphere\"\nradius = {radius:?}\n[table]\nnu = 30\nnv = 30\n");
    let spec = parse_model_text(Path::new("sphere.toml"), &text).map_err(|e| e.to_string())?;
    let table = closed_form_table(&spec);
    Ok(Model {
        name: name.into(),
        path: "sphere.toml".into(),
        geometry: ModelGeometry::ClosedForm(spec),
        table,
        table_secs: 0.0,
        table_from_cache: false,
        mesh_from_cache: false,
        warnings: Vec::new(),
    })
}

fn seed_touches() -> Result<Vec<Touch>, String> {
    let model = sphere_model()?;
    let mut out = Vec::new();
    for (seed, n_points, with_contact) in [(1u64, 11, false), (2, 15, true), (3, 7, false)] {
        let params = SimulateParams { n_points, ..SimulateParams::default() };
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let (mut touch, _) = simulate_on_model(&model, ContactSpec::Random, &params, seed, &mut rng).map_err(|e| e.to_string())?;
        if with_contact {
            touch.contact = Some(touch.crossing().point);
        } else {
            touch.contact = None;
        }
        out.push(touch);
    }
    Ok(out)
}

fn csv_of(t: &Touch) -> String {
    let curves: Vec<String> = t
        .curves
        .iter()
        .map(|c| "x,y,z\n".to_string() + &c.iter().map(|p| format!("{},{};{}\t# sample\n", p.x, p.y, p.z)).collect::<String>())
        .collect();
    curves.join("\n---\n")
}

/// A small but complete session: a touch, its truth, a recognition of it on two sphere models
/// with a few searches, trimmed so one parse stays cheap.
fn seed_session() -> Result<String, String> {
    let models = [sphere("sphere_a", 33.0)?, sphere("sphere_b", 20.0)?];
    let params = SimulateParams { n_points: 11, ..SimulateParams::default() };
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let (touch, truth) = simulate_on_model(&models[0], ContactSpec::Random, &params, 5, &mut rng).map_err(|e| e.to_string())?;
    let mut rp = RecognizeParams::default();
    rp.lookup.max_candidates = 2;
    let mut rec = recognize(&models, &touch, &rp).map_err(|e| e.to_string())?;
    for e in &mut rec.estimates {
        e.local_points.truncate(6);
    }
    for m in &mut rec.models {
        for s in &mut m.searches {
            s.steps.truncate(3);
            for st in &mut s.steps {
                st.theta_profile.truncate(3);
            }
        }
    }
    let session = Session {
        format: SESSION_FORMAT.into(),
        version: SESSION_VERSION,
        models: vec![PathBuf::from("models")],
        touch: Some(SessionTouch::from_touch(&touch)),
        truth: Some(truth),
        simulate: params,
        seed: 5,
        params: rp,
        model: rec.recognized.clone(),
        search: 0,
        step: 0,
        recognition: Some(rec),
        camera: Default::default(),
        layers: Default::default(),
        colour_by: Default::default(),
        sequence: crate::app::session::SessionSequence {
            touches: vec![SessionTouch::from_touch(&touch)],
            truth: Some(crate::app::session::SequenceTruth {
                model: "models".into(),
                rotation: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
                translation: [1.0, 2.0, 3.0],
                contacts_model: vec![[0.0, 0.0, 0.0]],
            }),
        },
    };
    session.validate(Path::new("seed.session.json")).map_err(|e| e.to_string())?;
    serde_json::to_string(&session).map_err(|e| e.to_string())
}

/// Values a number in the input is replaced with: non-finite, huge, negative, zero, and the
/// edges of the integer types.
const NUMBERS: &[&str] = &[
    "NaN",
    "nan",
    "inf",
    "-inf",
    "1e309",
    "-1e309",
    "1e308",
    "-1",
    "0",
    "-0",
    "1",
    "2",
    "3",
    "4",
    "7",
    "255",
    "256",
    "65535",
    "4294967295",
    "4294967296",
    "9223372036854775807",
    "-9223372036854775808",
    "18446744073709551615",
    "18446744073709551616",
    "1e-320",
    "0.0",
    "100000",
    "1e6",
    "99999999999",
    "",
];

const BYTES: &[u8] = b"\0\xff\"[]{},:-.e\n0123456789 #/=";

/// Spans of number-like tokens (digits with sign, point and exponent).
fn number_spans(input: &[u8]) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    let mut i = 0;
    while i < input.len() {
        if input[i].is_ascii_digit() {
            let mut start = i;
            if start > 0 && input[start - 1] == b'-' {
                start -= 1;
            }
            while i < input.len() && (input[i].is_ascii_digit() || matches!(input[i], b'.' | b'e' | b'E' | b'+' | b'-')) {
                i += 1;
            }
            out.push((start, i));
        } else {
            i += 1;
        }
    }
    out
}

/// Applies one to four random mutations to `input`, drawing splices from `corpus`.
pub fn mutate(input: &mut Vec<u8>, corpus: &[Vec<u8>], rng: &mut ChaCha8Rng, max_len: usize) {
    let rounds = rng.random_range(1..=4);
    for _ in 0..rounds {
        let n = input.len();
        match rng.random_range(0..9) {
            0 if n > 0 => {
                let i = rng.random_range(0..n);
                input[i] ^= 1 << rng.random_range(0..8);
            }
            1 if n > 0 => {
                let i = rng.random_range(0..n);
                input[i] = BYTES[rng.random_range(0..BYTES.len())];
            }
            2 if n > 0 => {
                let i = rng.random_range(0..n);
                let len = rng.random_range(1..=16.min(n - i));
                input.drain(i..i + len);
            }
            3 => {
                let i = rng.random_range(0..=n);
                let len = rng.random_range(1..=8);
                let bytes: Vec<u8> = (0..len).map(|_| BYTES[rng.random_range(0..BYTES.len())]).collect();
                input.splice(i..i, bytes);
            }
            4 if !corpus.is_empty() => {
                let other = &corpus[rng.random_range(0..corpus.len())];
                let cut = rng.random_range(0..=n);
                let from = rng.random_range(0..=other.len());
                input.truncate(cut);
                input.extend_from_slice(&other[from..]);
            }
            5 | 6 => {
                let spans = number_spans(input);
                if !spans.is_empty() {
                    let (a, b) = spans[rng.random_range(0..spans.len())];
                    let with = NUMBERS[rng.random_range(0..NUMBERS.len())];
                    input.splice(a..b, with.bytes());
                }
            }
            7 if n > 0 => {
                input.truncate(rng.random_range(0..n));
            }
            8 if n > 0 => {
                // Duplicate a range in place, a few times (longer curves, repeated keys).
                let i = rng.random_range(0..n);
                let len = rng.random_range(1..=(n - i).min(256));
                let copies = rng.random_range(1..=8);
                let chunk = input[i..i + len].to_vec();
                for _ in 0..copies {
                    input.splice(i..i, chunk.iter().copied());
                }
            }
            _ => {}
        }
        input.truncate(max_len);
    }
}

/// What a fuzzing run did.
#[derive(Clone, Debug, Default)]
pub struct FuzzReport {
    /// Inputs run.
    pub inputs: u64,
    /// Inputs the reader accepted.
    pub accepted: u64,
    /// Inputs the reader refused with an error.
    pub refused: u64,
    /// Inputs that panicked: the input's hash and the panic message.
    pub panics: Vec<(String, String)>,
    /// Where the crashing inputs were saved.
    pub saved: Vec<PathBuf>,
    /// Wall-clock seconds.
    pub seconds: f64,
}

/// The first 16 hex digits of the SHA-256 of `bytes`: a crash file's name.
pub fn input_hash(bytes: &[u8]) -> String {
    Sha256::digest(bytes).iter().take(8).map(|b| format!("{b:02x}")).collect()
}

/// Runs one input under `catch_unwind`: `Ok(accepted)` or `Err(panic message)`.
pub fn run_one(target: Target, input: &[u8]) -> Result<bool, String> {
    match std::panic::catch_unwind(AssertUnwindSafe(|| target.run(input))) {
        Ok(r) => Ok(r.is_ok()),
        Err(payload) => Err(payload
            .downcast_ref::<String>()
            .cloned()
            .or_else(|| payload.downcast_ref::<&str>().map(|s| s.to_string()))
            .unwrap_or_else(|| "a panic without a message".into())),
    }
}

/// The files of a corpus folder (`DIR/NAME/*`), sorted; none when the folder does not exist.
pub fn corpus_files(corpus_dir: &Path, target: Target) -> Result<Vec<PathBuf>, FuzzError> {
    let dir = corpus_dir.join(target.name());
    if !dir.is_dir() {
        return Ok(Vec::new());
    }
    let rd = std::fs::read_dir(&dir).map_err(|source| FuzzError::Io { path: dir.clone(), source })?;
    let mut files: Vec<PathBuf> = rd.filter_map(|e| e.ok().map(|e| e.path())).filter(|p| p.is_file()).collect();
    files.sort();
    Ok(files)
}

/// Runs `inputs` mutated inputs against `target`, seeded with `seed`, starting from its seeds and
/// the files of `corpus_dir/NAME/` when given. A panicking input is saved there as
/// `crash-HASH` when `save` is set. `on_progress` gets the inputs done so far every 2^16 inputs.
pub fn fuzz(
    target: Target,
    inputs: u64,
    seed: u64,
    corpus_dir: Option<&Path>,
    save: bool,
    on_progress: &dyn Fn(u64, &FuzzReport),
) -> Result<FuzzReport, FuzzError> {
    let mut corpus = target.seeds()?;
    // Inputs grow to four times the largest built-in seed (regression files do not raise it).
    let max_len = corpus.iter().map(Vec::len).max().unwrap_or(0).saturating_mul(4).max(4 << 10);
    if let Some(dir) = corpus_dir {
        for f in corpus_files(dir, target)? {
            corpus.push(std::fs::read(&f).map_err(|source| FuzzError::Io { path: f.clone(), source })?);
        }
    }
    let n_seeds = corpus.len();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut report = FuzzReport::default();
    let start = Instant::now();
    let _quiet = QuietPanics::install();
    for k in 0..inputs {
        let mut input = corpus[rng.random_range(0..corpus.len())].clone();
        mutate(&mut input, &corpus, &mut rng, max_len);
        target.fix_up(&mut input, &mut rng);
        match run_one(target, &input) {
            Ok(true) => {
                report.accepted += 1;
                // Accepted mutants are new valid starting points (bounded pool, oldest replaced).
                if corpus.len() < n_seeds + 256 {
                    corpus.push(input);
                } else {
                    let i = n_seeds + rng.random_range(0..256);
                    corpus[i] = input;
                }
            }
            Ok(false) => report.refused += 1,
            Err(message) => {
                let hash = input_hash(&input);
                if save && let Some(dir) = corpus_dir {
                    let path = dir.join(target.name()).join(format!("crash-{hash}"));
                    crate::io::write_atomic(&path, &input).map_err(|source| FuzzError::Io { path: path.clone(), source })?;
                    report.saved.push(path);
                }
                report.panics.push((hash, message));
            }
        }
        report.inputs = k + 1;
        if (k + 1).is_multiple_of(1 << 16) {
            report.seconds = start.elapsed().as_secs_f64();
            on_progress(k + 1, &report);
        }
    }
    report.seconds = start.elapsed().as_secs_f64();
    Ok(report)
}

/// Silences the default panic message while fuzzing (the panics are counted and reported), and
/// restores the previous hook when dropped.
struct QuietPanics;

static QUIET: AtomicBool = AtomicBool::new(false);

impl QuietPanics {
    fn install() -> QuietPanics {
        if !QUIET.swap(true, Ordering::SeqCst) {
            let previous = std::panic::take_hook();
            std::panic::set_hook(Box::new(move |info| {
                if !QUIET.load(Ordering::SeqCst) {
                    previous(info);
                }
            }));
        }
        QUIET.store(true, Ordering::SeqCst);
        QuietPanics
    }
}

impl Drop for QuietPanics {
    fn drop(&mut self) {
        QUIET.store(false, Ordering::SeqCst);
    }
}

/// Vertices of the mesh the seed grid indexes (a grid read from a cache is checked against it).
const SEED_GRID_VERTICES: usize = 12;

/// The vertices the seed grid indexes: twelve on a bent line.
fn seed_grid_points() -> Vec<nalgebra::Point3<f64>> {
    (0..SEED_GRID_VERTICES).map(|i| nalgebra::Point3::new(i as f64, (i % 3) as f64, 0.0)).collect()
}

/// A small nearest-vertex grid for the cache seeds, over [`seed_grid_points`].
fn seed_grid() -> crate::geometry::near_grid::NearGrid {
    use crate::geometry::near_grid::{NearGrid, NearGridParams};
    let points = seed_grid_points();
    let coords: Vec<[f64; 3]> = points.iter().map(|p| [p.x, p.y, p.z]).collect();
    let tree = kiddo::ImmutableKdTree::<f64, 3>::new_from_slice(&coords).expect("twelve points make a tree");
    NearGrid::build(&points, &tree, NearGridParams { cell_mm: 1.5, band_mm: 1.5 })
}
