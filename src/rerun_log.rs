//! The Rerun logger: writes the models, their lookup tables and every stage of a recognition
//! (the touch, the lookup's candidates, each local search step by step, the final registrations
//! and the ranking) to a Rerun recording, a `.rrd` file or a live viewer.
//!
//! It writes the same [`SearchTrace`]s the workbench plays back, never a second computation:
//! everything below is read from a [`Recognition`] after the fact.
//!
//! # Entity paths
//!
//! | Entity path                              | Archetype        | Frame | Timelines    | What                                                                      |
//! |------------------------------------------|------------------|-------|--------------|---------------------------------------------------------------------------|
//! | `models/{name}/mesh`                     | `Mesh3D`         | model | static       | the surface (closed forms tessellated), vertex normals, colour = mean curvature of the nearest table entry |
//! | `models/{name}/table`                    | `Points3D`       | model | static       | the lookup table's sites, labels `k1`, `k2`, same colours                 |
//! | `models/{name}/info`                     | `TextDocument`   | –     | static       | kind, file, table size and time, colour scale, load warnings              |
//! | `touch/curves/{i}`                       | `LineStrips3D` + `Points3D` | data | touch, step | data curve `i` (0, 1, 2) and its samples                        |
//! | `touch/contact`                          | `Points3D`       | data  | touch, step  | the contact point                                                         |
//! | `touch/frame`                            | `Arrows3D`       | data  | touch, step  | data normal `n`, principal directions `u1`, `u2` (labels carry `k1`, `k2`)|
//! | `touch/estimate`                         | `TextDocument`   | –     | touch, step  | `k1`, `k2`, `σ` and the three curve fits                                  |
//! | `models/{name}/candidates`               | `Points3D`       | model | touch, step  | candidate sites, labels `#rank Δk side`                                   |
//! | `models/{name}/search/{rank}/current`    | `Points3D`       | model | touch, step  | the contact's position at this step                                       |
//! | `models/{name}/search/{rank}/path`       | `LineStrips3D`   | model | touch, step  | the path of the search so far                                             |
//! | `models/{name}/search/{rank}/registered` | `LineStrips3D`   | model | touch, step  | the data curves mapped by this step's `model_from_data`                   |
//! | `models/{name}/search/{rank}/error`      | `Scalars`        | –     | touch, step  | the superposition error `ε` of this step, mm                              |
//! | `models/{name}/registered`               | `LineStrips3D`   | model | touch, step  | the data curves under the model's best registration                      |
//! | `models/{name}/contact`                  | `Points3D` + `Arrows3D` | model | touch, step | the registered contact point and the model normal there          |
//! | `models/{name}/error`                    | `Scalars`        | –     | touch, step  | the model's registration error, mm (absent when rejected)                 |
//! | `models/{name}/timing`                   | `TextDocument`   | –     | touch, step  | status, candidates, searches, distance queries, lookup and search seconds, the bytes its results hold |
//! | `ranking`                                | `TextDocument`   | –     | touch, step  | the ranking of the models as a Markdown table                             |
//! | `log`                                    | `TextLog`        | –     | touch, step  | one line per touch (the decision), and the models' load warnings          |
//!
//! Timelines: `touch` is the index of the touch. `step` plays the searches back: step `s` of every
//! search of touch `k` sits at `step = base(k) + s`, where `base(0) = 0` and each touch starts one
//! past the longest search of the previous one, so the `step` timeline plays touch after touch.
//! Everything else of a touch sits at `step = base(k)` (the touch itself, the candidates) or at
//! the last step of that touch (the final registrations, errors, timings and the ranking). At
//! `base(k)` the per-touch entities are cleared, so nothing of an earlier touch lingers.
//!
//! Colours: Rerun has no colormaps for meshes, so the mean curvature `(k1 + k2) / 2` is baked into
//! the vertex colours with the workbench's diverging map (`crate::colour`): blue concave, white
//! flat, red convex, saturating at the 95th percentile of `|H|` over the table, as in the
//! workbench's "mean" colouring. `{rank}` is the candidate's rank
//! in the lookup (0 = closest curvature), as in [`SearchTrace::candidate_rank`]; a model in
//! contention ([`crate::recognition::ScreenParams::contention`]) searched its candidates twice,
//! and the search from the site is `{rank}-site` ([`SearchTrace::contended`]).
//!
//! Layout: `log_models` sends a blueprint with the touch view (origin `touch`), the ranking, one
//! 3D view per model (origin `models/{name}`, i.e. the model frame) and a time series of the
//! errors. A live viewer (`--connect`) is checked when the logger is made: the gRPC sink would
//! otherwise block the run once its queue fills with nobody listening.

use std::cell::OnceCell;
use std::path::{Path, PathBuf};
use std::time::Duration;

use nalgebra::{Isometry3, Point3, Vector3};
use rerun::blueprint::{Blueprint, BlueprintActivation, Horizontal, Spatial3DView, Tabs, TextDocumentView, TimeSeriesView, Vertical};
use rerun::sink::MemorySinkStorage;
use rerun::{RecordingStream, RecordingStreamBuilder, entity_path};

use crate::geometry::tessellate::tessellate;
use crate::recognition::joint::JointRecognition;
use crate::recognition::propose::Proposal;
use crate::recognition::{Model, ModelGeometry, ModelResult, ModelStatus, Recognition};
use crate::touch::{ContactEstimate, Touch};
use crate::trace::SearchTrace;

/// The address `--connect` uses when given without one.
pub const DEFAULT_CONNECT_URL: &str = "rerun+http://127.0.0.1:9876/proxy";

/// How long `finish` waits for a live viewer to take the data.
const GRPC_FLUSH_TIMEOUT: Duration = Duration::from_secs(30);

/// Data-curve colours (Okabe–Ito orange, sky blue, bluish green).
const CURVE_COLORS: [[u8; 3]; 3] = [[230, 159, 0], [86, 180, 233], [0, 158, 115]];

/// What can go wrong setting up or finishing a recording.
#[derive(Debug, thiserror::Error)]
pub enum RerunLogError {
    /// The `.rrd` file could not be created.
    #[error("{path}: cannot create the Rerun recording file: {reason}")]
    CreateFile { path: PathBuf, reason: String },
    /// The viewer address is not a Rerun proxy address.
    #[error("`--connect {url}`: not a Rerun viewer address ({reason}); expected e.g. {DEFAULT_CONNECT_URL}")]
    BadUrl { url: String, reason: String },
    /// Nobody listens at the viewer address.
    #[error("no Rerun viewer answers at {url} ({reason}); start one with `rerun` or write a file with --rrd")]
    NoViewer { url: String, reason: String },
    /// The recording stream could not be started.
    #[error("cannot start the Rerun recording: {reason}")]
    Start { reason: String },
    /// The data did not reach its destination.
    #[error("{target}: the Rerun recording could not be written: {reason}")]
    Write { target: String, reason: String },
}

/// Writes models and recognitions to a Rerun recording; a disabled logger costs nothing.
pub struct Logger {
    rec: RecordingStream,
    enabled: bool,
    /// The `.rrd` file, written under a temporary name beside it and renamed by `finish`.
    rrd: Option<crate::io::PendingFile>,
    /// Whether a live viewer is among the sinks (bounded flush wait).
    live: bool,
    /// Where the recording goes, for error messages.
    target: String,
    /// `step` value at which the next touch starts.
    next_step_base: i64,
    /// The first archetype that could not be logged, reported by `finish`.
    first_error: OnceCell<String>,
    /// The models' names, in the order their tabs were laid out.
    model_names: Vec<String>,
}

impl Logger {
    /// A logger that does nothing: every method returns at once.
    pub fn disabled() -> Logger {
        Logger {
            rec: RecordingStream::disabled(),
            enabled: false,
            rrd: None,
            live: false,
            target: String::new(),
            next_step_base: 0,
            first_error: OnceCell::new(),
            model_names: Vec::new(),
        }
    }

    /// The logger the command line asks for: a file (`rrd`), a live viewer (`connect`, `""` for
    /// [`DEFAULT_CONNECT_URL`]), both, or neither (disabled).
    pub fn from_args(rrd: Option<&Path>, connect: Option<&str>, app_id: &str) -> anyhow::Result<Logger> {
        let url = connect.map(|c| if c.trim().is_empty() { DEFAULT_CONNECT_URL.to_string() } else { c.trim().to_string() });
        let builder = RecordingStreamBuilder::new(application_id(app_id));
        let file_error = |path: &Path, reason: String| RerunLogError::CreateFile { path: path.to_owned(), reason };
        let check_url = |url: &str| -> Result<rerun::external::re_uri::ProxyUri, RerunLogError> {
            url.parse().map_err(|e: rerun::external::re_uri::Error| RerunLogError::BadUrl { url: url.to_string(), reason: e.to_string() })
        };
        // A folder can never be renamed over: say so before the work, not after it.
        if let Some(path) = rrd
            && path.is_dir()
        {
            return Err(file_error(path, "it is a folder; give a file path such as run.rrd".into()).into());
        }
        // Nor a device or a pipe: the recording is renamed over its target, which would remove
        // it (and /dev/full became a 7 MB file). A live viewer is `--connect`.
        if let Some(path) = rrd
            && std::fs::metadata(path).is_ok_and(|m| !m.is_file() && !m.is_dir())
        {
            return Err(file_error(path, "it is not a regular file (a device or a pipe); give a file path such as run.rrd".into()).into());
        }
        // The recording goes to a temporary file beside the target until `finish` renames it.
        let mut pending: Option<crate::io::PendingFile> = None;
        let (rec, target) = match (rrd, url.as_deref()) {
            (None, None) => return Ok(Logger::disabled()),
            (Some(path), None) => {
                pending = Some(crate::io::PendingFile::new(path));
                let tmp = pending.as_ref().map_or(path, |p| p.temp_path());
                (builder.save(tmp).map_err(|e| file_error(path, e.to_string()))?, path.display().to_string())
            }
            (None, Some(url)) => {
                check_url(url)?;
                let rec = builder.connect_grpc_opts(url).map_err(|e| RerunLogError::Start { reason: e.to_string() })?;
                (rec, url.to_string())
            }
            (Some(path), Some(url)) => {
                let grpc = rerun::sink::GrpcSink::new(check_url(url)?);
                pending = Some(crate::io::PendingFile::new(path));
                let tmp = pending.as_ref().map_or(path, |p| p.temp_path());
                let file = rerun::sink::FileSink::new(tmp).map_err(|e| file_error(path, e.to_string()))?;
                let rec = builder.set_sinks((file, grpc)).map_err(|e| RerunLogError::Start { reason: e.to_string() })?;
                (rec, format!("{} and {url}", path.display()))
            }
        };
        if let Some(url) = url.as_deref() {
            // The gRPC sink retries forever and, once its queue is full, blocks the logging calls:
            // without a viewer the run would hang. An empty flush fails within the sink's connect
            // timeout (5 s) when nobody listens, so check before any work is done.
            if let Err(e) = rec.flush_with_timeout(GRPC_FLUSH_TIMEOUT) {
                return Err(RerunLogError::NoViewer { url: url.to_string(), reason: e.to_string() }.into());
            }
        }
        let enabled = rec.is_enabled();
        Ok(Logger {
            rec,
            enabled,
            rrd: pending,
            live: url.is_some(),
            target,
            next_step_base: 0,
            first_error: OnceCell::new(),
            model_names: Vec::new(),
        })
    }

    /// A logger into memory, for tests: read the messages back from the storage.
    pub fn memory(app_id: &str) -> (Logger, MemorySinkStorage) {
        match RecordingStreamBuilder::new(application_id(app_id)).memory() {
            Ok((rec, storage)) => {
                let enabled = rec.is_enabled();
                (
                    Logger {
                        rec,
                        enabled,
                        rrd: None,
                        live: false,
                        target: "memory".into(),
                        next_step_base: 0,
                        first_error: OnceCell::new(),
                        model_names: Vec::new(),
                    },
                    storage,
                )
            }
            Err(_) => {
                // Building a memory sink cannot fail short of thread exhaustion; fall back to a
                // disabled stream whose storage simply stays empty.
                let rec = RecordingStream::disabled();
                let storage = rec.memory();
                (Logger::disabled(), storage)
            }
        }
    }

    /// Whether anything is recorded.
    pub fn is_enabled(&self) -> bool {
        self.enabled
    }

    /// Keeps the first logging error for `finish`; logging goes on regardless.
    fn check(&self, result: rerun::RecordingStreamResult<()>) {
        if let Err(e) = result {
            let _ = self.first_error.set(e.to_string());
        }
    }

    /// Logs every model (static): its mesh with baked curvature colours, its table sites, an info
    /// document; then sends a layout with one 3D view per model.
    pub fn log_models(&mut self, models: &[Model]) {
        if !self.enabled {
            return;
        }
        self.rec.set_time_sequence("touch", 0);
        self.rec.set_time_sequence("step", 0);
        for model in models {
            self.log_model(model);
        }
        self.model_names = models.iter().map(|m| m.name.clone()).collect();
        self.send_blueprint(None);
    }

    fn log_model(&self, model: &Model) {
        let rec = &self.rec;
        let name = model.name.as_str();
        let entries = &model.table.entries;
        let scale = crate::colour::robust_range(entries.iter().map(|e| 0.5 * (e.k1 + e.k2)));
        let entry_colors: Vec<[u8; 3]> = entries.iter().map(|e| crate::colour::signed_colour(0.5 * (e.k1 + e.k2), scale)).collect();
        let (vertices, triangles, normals) = surface_mesh(model);
        let vertex_colors: Vec<[u8; 3]> = match model.table.nearest_entries(vertices.as_slice()) {
            Some(nearest) => nearest.iter().map(|&i| entry_colors[i]).collect(),
            None => vec![[200, 200, 200]; vertices.len()],
        };
        let mesh = rerun::Mesh3D::new(vertices.iter().map(p3))
            .with_triangle_indices(triangles.iter().copied())
            .with_vertex_normals(normals.iter().map(v3))
            .with_vertex_colors(vertex_colors);
        self.check(rec.log_static(entity_path!("models", name, "mesh"), &mesh));
        let table = rerun::Points3D::new(entries.iter().map(|e| p3(&e.point)))
            .with_colors(entry_colors)
            .with_radii([rerun::Radius::new_ui_points(2.0)])
            .with_labels(entries.iter().map(|e| format!("k1 = {:.5}, k2 = {:.5}", e.k1, e.k2)));
        self.check(rec.log_static(entity_path!("models", name, "table"), &table));
        let mut info = format!(
            "# {name}\n\n- kind: {}\n- file: `{}`\n- table: {} entries, {:.3} s{}\n- colour: mean curvature, blue −{scale:.4} … white 0 … red +{scale:.4} mm⁻¹\n",
            model.kind(),
            model.path.display(),
            entries.len(),
            model.table_secs,
            if model.table_from_cache { " (from cache)" } else { "" },
        );
        if !model.warnings.is_empty() {
            info += "\n## Warnings\n\n";
            for w in &model.warnings {
                info += &format!("- {w}\n");
                self.check(rec.log("log", &rerun::TextLog::new(format!("{name}: {w}")).with_level(rerun::TextLogLevel::WARN)));
            }
        }
        self.check(rec.log_static(entity_path!("models", name, "info"), &rerun::TextDocument::from_markdown(info)));
    }

    /// The layout: the touch and the answers on the left, one 3D view per model on the right,
    /// the model `first` (the recognized one) in the first, open tab.
    fn send_blueprint(&self, first: Option<&str>) {
        let mut names: Vec<&str> = self.model_names.iter().map(String::as_str).collect();
        if let Some(f) = first
            && let Some(i) = names.iter().position(|n| *n == f)
        {
            let n = names.remove(i);
            names.insert(0, n);
        }
        let model_views: Vec<rerun::blueprint::ContainerLike> =
            names.iter().map(|m| Spatial3DView::new(m.to_string()).with_origin(entity_path!("models", *m)).into()).collect();
        let left = Vertical::new([
            TextDocumentView::new("ranking").with_origin("ranking").into(),
            TextDocumentView::new("after each touch (joint)").with_origin("joint").into(),
            Spatial3DView::new("touch (data frame)").with_origin("touch").into(),
        ])
        .with_row_shares([2.0, 1.0, 2.0]);
        let right = Vertical::new([Tabs::new(model_views).into(), TimeSeriesView::new("search error ε, mm").with_origin("models").into()])
            .with_row_shares([3.0, 1.0]);
        let root = Horizontal::new([left.into(), right.into()]).with_column_shares([1.0, 2.0]);
        self.check(Blueprint::new(root).send(&self.rec, BlueprintActivation { make_active: true, make_default: true }));
    }

    /// Logs one recognition of touch number `touch_index`: the touch in the data frame, then per
    /// model the candidates, every step of every local search, the final registration and the
    /// timings, and the ranking.
    pub fn log_recognition(&mut self, touch_index: usize, touch: &Touch, models: &[Model], r: &Recognition) {
        if !self.enabled {
            return;
        }
        let longest = r.models.iter().flat_map(|m| m.searches.iter()).map(|s| s.steps.len() as i64).max().unwrap_or(1).max(1);
        let base = self.next_step_base;
        self.next_step_base = base + longest + 1;
        let rec = &self.rec;
        rec.set_time_sequence("touch", touch_index as i64);
        rec.set_time_sequence("step", base);
        self.check(rec.log("touch", &rerun::Clear::recursive()));
        for m in &r.models {
            for part in ["candidates", "search", "registered", "contact"] {
                self.check(rec.log(entity_path!("models", m.name.as_str(), part), &rerun::Clear::recursive()));
            }
        }
        self.log_touch(touch, r.estimates.first());
        for m in &r.models {
            self.log_candidates(m);
            for s in &m.searches {
                self.log_search(&m.name, s, touch, base);
            }
        }
        let rec = &self.rec;
        rec.set_time_sequence("step", base + longest - 1);
        for m in &r.models {
            let model = models.iter().find(|x| x.name == m.name);
            self.log_result(m, model, touch);
        }
        self.check(rec.log("ranking", &rerun::TextDocument::from_markdown(ranking_markdown(touch_index, r))));
        // The recording opens on the answer: the recognized (or best-fitting) model's tab first.
        self.send_blueprint(r.recognized.as_deref().or(r.models.first().map(|m| m.name.as_str())));
        let line = match (&r.recognized, r.best()) {
            (Some(name), Some(b)) => format!(
                "touch {touch_index}: recognized {name} (confidence {:.3}), error {:.4} mm{}{}, {:.3} s",
                r.confidence,
                b.error,
                r.fit_ratio().map_or(String::new(), |x| format!(" ({x:.2} × noise floor)")),
                r.margin().map_or(String::new(), |x| format!(", runner-up ×{x:.2}")),
                r.seconds
            ),
            _ => format!(
                "touch {touch_index}: unknown, {} (confidence {:.3}, {:.3} s)",
                r.unknown.as_deref().unwrap_or("no model registered"),
                r.confidence,
                r.seconds
            ),
        };
        self.check(rec.log("log", &rerun::TextLog::new(line).with_level(rerun::TextLogLevel::INFO)));
    }

    /// Logs the joint recognition of the first `touches.len()` touches of a sequence on the
    /// `touch` timeline: the ranking with the stop rule's verdict (`joint`), and on every model
    /// the touches so far under its one joint pose (`models/NAME/joint`) with their contacts.
    pub fn log_joint(&mut self, touch_index: usize, touches: &[Touch], j: &JointRecognition) {
        if !self.enabled {
            return;
        }
        let rec = &self.rec;
        rec.set_time_sequence("touch", touch_index as i64);
        for m in &j.models {
            let path = entity_path!("models", m.name.as_str(), "joint");
            match m.best() {
                Some(b) => {
                    let strips: Vec<Vec<[f32; 3]>> = touches
                        .iter()
                        .flat_map(|t| t.curves.iter().map(|c| c.iter().map(|q| p3(&(b.model_from_data * q))).collect::<Vec<_>>()))
                        .collect();
                    self.check(rec.log(
                        path.clone(),
                        &rerun::LineStrips3D::new(strips).with_colors([[255, 200, 40]]).with_radii([rerun::Radius::new_ui_points(1.5)]),
                    ));
                    self.check(
                        rec.log(
                            entity_path!("models", m.name.as_str(), "joint", "contacts"),
                            &rerun::Points3D::new(b.contacts_model.iter().map(p3))
                                .with_colors([[255, 255, 255]])
                                .with_radii([rerun::Radius::new_ui_points(6.0)])
                                .with_labels((1..=b.contacts_model.len()).map(|k| format!("touch {k}"))),
                        ),
                    );
                }
                None => self.check(rec.log(path, &rerun::Clear::recursive())),
            }
        }
        self.check(rec.log("joint", &rerun::TextDocument::from_markdown(joint_markdown(j))));
        self.send_blueprint(j.recognized.as_deref().or(j.models.first().map(|m| m.name.as_str())));
        let line = format!("after {} touch{}: {}", j.touches, if j.touches == 1 { "" } else { "es" }, j.verdict().join("; "));
        self.check(rec.log("log", &rerun::TextLog::new(line).with_level(rerun::TextLogLevel::INFO)));
    }

    /// Logs the proposed next touch on the `touch` timeline (`proposal`, sensor frame, and on
    /// the leading model under its joint pose).
    pub fn log_proposal(&mut self, touch_index: usize, p: &Proposal) {
        if !self.enabled {
            return;
        }
        let rec = &self.rec;
        rec.set_time_sequence("touch", touch_index as i64);
        match &p.next {
            Some(n) => {
                let len = 15.0;
                let label = format!("next touch: separates {}, gain {:.2} bits", n.separates.join(", "), n.expected_gain_bits);
                self.check(
                    rec.log(
                        entity_path!("models", p.leading.as_str(), "proposal"),
                        &rerun::Arrows3D::from_vectors([v3(&(-n.normal_model * len))])
                            .with_origins([p3(&(n.point_model + n.normal_model * len))])
                            .with_colors([[255, 60, 200]])
                            .with_labels([label]),
                    ),
                );
            }
            None => self.check(rec.log(entity_path!("models", p.leading.as_str(), "proposal"), &rerun::Clear::recursive())),
        }
        self.check(rec.log("proposal", &rerun::TextDocument::from_markdown(format!("# Next touch\n\n{}\n", p.summary()))));
    }

    fn log_touch(&self, touch: &Touch, estimate: Option<&ContactEstimate>) {
        let rec = &self.rec;
        for (i, curve) in touch.curves.iter().enumerate() {
            let path = entity_path!("touch", "curves", i);
            let pts: Vec<[f32; 3]> = curve.iter().map(p3).collect();
            self.check(rec.log(
                path.clone(),
                &rerun::LineStrips3D::new([pts.clone()]).with_colors([CURVE_COLORS[i]]).with_radii([rerun::Radius::new_ui_points(1.0)]),
            ));
            self.check(
                rec.log(path, &rerun::Points3D::new(pts).with_colors([CURVE_COLORS[i]]).with_radii([rerun::Radius::new_ui_points(2.5)])),
            );
        }
        let contact = estimate.map_or_else(|| touch.contact_point(), |e| e.contact);
        self.check(
            rec.log(
                "touch/contact",
                &rerun::Points3D::new([p3(&contact)])
                    .with_colors([[255, 255, 255]])
                    .with_radii([rerun::Radius::new_ui_points(5.0)])
                    .with_labels(["contact"]),
            ),
        );
        let Some(e) = estimate else { return };
        let reach = touch.curves.iter().flatten().map(|q| (q - contact).norm()).fold(0.0f64, f64::max);
        let len = (0.5 * reach).max(1e-3) as f32;
        let arrows = rerun::Arrows3D::from_vectors([e.normal, e.dir1, e.dir2].map(|v| v3(&v).map(|x| x * len)))
            .with_origins([p3(&contact); 3])
            .with_colors([[80, 80, 255], [255, 80, 80], [80, 200, 80]])
            .with_labels(["n".to_string(), format!("u1 (k1 = {:.5})", e.k1), format!("u2 (k2 = {:.5})", e.k2)]);
        self.check(rec.log("touch/frame", &arrows));
        let mut doc = format!(
            "# Estimate at the contact\n\n- k1 = {:.6} mm⁻¹, k2 = {:.6} mm⁻¹, σ = {:.6} mm⁻¹\n- contact (data frame) = [{:.4}, {:.4}, {:.4}] mm\n\n| curve | normal curvature mm⁻¹ | σ mm⁻¹ | residual RMS mm |\n|---|---|---|---|\n",
            e.k1, e.k2, e.curvature_sigma, contact.x, contact.y, contact.z
        );
        for (i, f) in e.fits.iter().enumerate() {
            doc += &format!("| {i} | {:.6} | {:.6} | {:.5} |\n", f.normal_curvature, f.curvature_sigma, f.residual_rms);
        }
        self.check(rec.log("touch/estimate", &rerun::TextDocument::from_markdown(doc)));
    }

    fn log_candidates(&self, m: &ModelResult) {
        if m.candidates.is_empty() {
            return;
        }
        let pts = rerun::Points3D::new(m.candidates.iter().map(|c| p3(&c.point_model)))
            .with_colors(m.candidates.iter().map(|c| if c.side == 0 { [255, 170, 0] } else { [190, 90, 255] }))
            .with_radii([rerun::Radius::new_ui_points(4.0)])
            .with_labels(
                m.candidates.iter().enumerate().map(|(rank, c)| format!("#{rank} Δk = {:.5} side {}", c.curvature_distance, c.side)),
            );
        self.check(self.rec.log(entity_path!("models", m.name.as_str(), "candidates"), &pts));
    }

    fn log_search(&self, name: &str, s: &SearchTrace, touch: &Touch, base: i64) {
        let rec = &self.rec;
        let rank = s.candidate_rank;
        // A model in contention searched its candidate twice: the search from the site has its
        // own entity beside the one from the screened pose.
        let key = if s.contended && !s.from_screened { format!("{rank}-site") } else { rank.to_string() };
        let current = entity_path!("models", name, "search", key.as_str(), "current");
        let path = entity_path!("models", name, "search", key.as_str(), "path");
        let registered = entity_path!("models", name, "search", key.as_str(), "registered");
        let error = entity_path!("models", name, "search", key.as_str(), "error");
        let color = rank_color(rank);
        let mut so_far: Vec<[f32; 3]> = Vec::with_capacity(s.steps.len());
        for (i, step) in s.steps.iter().enumerate() {
            rec.set_time_sequence("step", base + i as i64);
            so_far.push(p3(&step.point_model));
            let label = format!("#{rank} step {i} {:?} ε = {:.5} θ = {:.2}°", step.kind, step.error, step.theta.to_degrees());
            self.check(
                rec.log(
                    current.clone(),
                    &rerun::Points3D::new([p3(&step.point_model)])
                        .with_colors([color])
                        .with_radii([rerun::Radius::new_ui_points(6.0)])
                        .with_labels([label]),
                ),
            );
            self.check(rec.log(
                path.clone(),
                &rerun::LineStrips3D::new([so_far.clone()]).with_colors([color]).with_radii([rerun::Radius::new_ui_points(1.5)]),
            ));
            self.check(rec.log(registered.clone(), &registered_curves(touch, &step.model_from_data)));
            self.check(rec.log(error.clone(), &rerun::Scalars::single(step.error)));
        }
    }

    fn log_result(&self, m: &ModelResult, model: Option<&Model>, touch: &Touch) {
        let rec = &self.rec;
        let name = m.name.as_str();
        if let Some(b) = m.best() {
            self.check(rec.log(entity_path!("models", name, "registered"), &registered_curves(touch, &b.model_from_data)));
            let contact = entity_path!("models", name, "contact");
            self.check(
                rec.log(
                    contact.clone(),
                    &rerun::Points3D::new([p3(&b.contact_model)])
                        .with_colors([[255, 255, 255]])
                        .with_radii([rerun::Radius::new_ui_points(7.0)])
                        .with_labels([format!("{name}: ε = {:.5} mm", b.error)]),
                ),
            );
            if let Some(md) = model
                && let Some((_, n)) = md.closest_point(&b.contact_model)
            {
                let len = (0.1 * md.size_mm()).max(1e-3);
                self.check(rec.log(
                    contact,
                    &rerun::Arrows3D::from_vectors([v3(&(n * len))]).with_origins([p3(&b.contact_model)]).with_colors([[80, 80, 255]]),
                ));
            }
            self.check(rec.log(entity_path!("models", name, "error"), &rerun::Scalars::single(b.error)));
        }
        let status = status_text(m.status);
        let best = m.best_search.and_then(|i| m.searches.get(i));
        let doc = format!(
            "# {name}\n\n| | |\n|---|---|\n| status | {status} |\n| candidates | {} |\n| searches | {} |\n| best search | {} |\n| distance queries | {} |\n| lookup | {:.4} s |\n| screening | {:.4} s |\n| local searches | {:.4} s |\n| results held | {:.1} kB |\n",
            m.candidates.len(),
            m.searches.len(),
            best.map_or("–".into(), |s| format!("#{} ({} steps)", s.candidate_rank, s.steps.len())),
            m.evaluations(),
            m.lookup_secs,
            m.screening_secs,
            m.search_secs,
            m.memory().total() as f64 / 1024.0,
        );
        self.check(rec.log(entity_path!("models", name, "timing"), &rerun::TextDocument::from_markdown(doc)));
    }

    /// Flushes everything to its destination and closes the recording; fails when the file or the
    /// viewer did not get the data.
    pub fn finish(self) -> anyhow::Result<()> {
        if !self.enabled {
            return Ok(());
        }
        let write_error = |reason: String| RerunLogError::Write { target: self.target.clone(), reason };
        let flushed = if self.live { self.rec.flush_with_timeout(GRPC_FLUSH_TIMEOUT) } else { self.rec.flush_blocking() };
        flushed.map_err(|e| write_error(e.to_string()))?;
        if let Some(reason) = self.first_error.get() {
            return Err(write_error(format!("some data could not be logged: {reason}")).into());
        }
        let Logger { rec, rrd, .. } = self;
        // Dropping the last handle shuts the pipeline down and lets the file sink write its footer.
        drop(rec);
        if let Some(pending) = rrd {
            let target = pending.target().display().to_string();
            match std::fs::metadata(pending.temp_path()) {
                Ok(meta) if meta.len() > 0 => {}
                Ok(_) => return Err(RerunLogError::Write { target, reason: "the file is empty".into() }.into()),
                Err(e) => return Err(RerunLogError::Write { target, reason: e.to_string() }.into()),
            }
            pending.commit().map_err(|e| RerunLogError::Write { target, reason: format!("renaming the finished recording: {e}") })?;
        }
        Ok(())
    }
}

/// A Rerun application id from any text: characters Rerun does not allow become `-`.
fn application_id(app_id: &str) -> rerun::ApplicationId {
    let clean: String = app_id.trim().chars().map(|c| if c.is_ascii_alphanumeric() || c == '_' || c == '-' { c } else { '-' }).collect();
    rerun::ApplicationId::try_new(clean).unwrap_or_else(|_| rerun::ApplicationId::from("tactus"))
}

/// Vertices, triangles and vertex normals of a surface.
type SurfaceMesh = (Vec<Point3<f64>>, Vec<[u32; 3]>, Vec<Vector3<f64>>);

/// The surface of a model as a triangle mesh: vertices, triangles and outward unit normals, model
/// frame. Closed forms are tessellated over their domain.
fn surface_mesh(model: &Model) -> SurfaceMesh {
    match &model.geometry {
        ModelGeometry::ClosedForm(spec) => {
            let (nu, nv) = (spec.grid.0.clamp(16, 160), spec.grid.1.clamp(16, 160));
            let (vertices, triangles) = tessellate(spec.surface.as_ref(), &spec.domain, nu, nv);
            let normals = vertices.iter().map(|p| spec.surface.normal_at(p).unwrap_or_else(Vector3::z)).collect();
            (vertices, triangles, normals)
        }
        ModelGeometry::Mesh(mesh) => {
            let normals = mesh.vertex_normals().map(|n| n.try_normalize(1e-12).unwrap_or_else(Vector3::z)).collect();
            (mesh.vertices().to_vec(), mesh.triangles().to_vec(), normals)
        }
    }
}

/// The three data curves mapped into the model frame by `model_from_data`, coloured per curve.
fn registered_curves(touch: &Touch, model_from_data: &Isometry3<f64>) -> rerun::LineStrips3D {
    rerun::LineStrips3D::new(touch.curves.iter().map(|c| c.iter().map(|q| p3(&(model_from_data * q))).collect::<Vec<_>>()))
        .with_colors(CURVE_COLORS)
        .with_radii([rerun::Radius::new_ui_points(1.5)])
}

/// The joint ranking of a touch sequence as a Markdown document.
fn joint_markdown(j: &JointRecognition) -> String {
    let mut out = format!("# After {} touch{}\n\n", j.touches, if j.touches == 1 { "" } else { "es" });
    for line in j.verdict() {
        out += &format!("- {line}\n");
    }
    out += "\n| rank | model | error mm | × floor | P(model) | placements | poses scored |\n|---:|---|---:|---:|---:|---:|---:|\n";
    for (i, m) in j.models.iter().enumerate() {
        out += &format!(
            "| {} | {} | {} | {} | {:.3} | {} | {} |\n",
            i + 1,
            m.name,
            m.error().map_or("–".to_string(), |e| format!("{e:.4}")),
            m.fit_ratio().map_or("–".to_string(), |z| format!("{z:.2}")),
            m.confidence,
            m.placements.len(),
            m.hypotheses
        );
    }
    out
}

/// The ranking of a recognition as a Markdown document.
fn ranking_markdown(touch_index: usize, r: &Recognition) -> String {
    let mut out = format!(
        "# Touch {touch_index}: {}\n\n",
        match (&r.recognized, &r.unknown) {
            (Some(n), _) => format!("recognized **{n}** (confidence {:.3})", r.confidence),
            (None, Some(_)) => format!("**unknown** (confidence {:.3})", r.confidence),
            (None, None) => "no model registered".to_string(),
        }
    );
    if let Some(e) = r.estimates.first() {
        out += &format!("k1 = {:.5} mm⁻¹, k2 = {:.5} mm⁻¹, σ = {:.5} mm⁻¹; {:.3} s\n\n", e.k1, e.k2, e.curvature_sigma, r.seconds);
    }
    out += "| rank | model | status | error mm | × floor | P(model) | candidates | searches | distance queries | search s |\n|---:|---|---|---:|---:|---:|---:|---:|---:|---:|\n";
    for (i, m) in r.models.iter().enumerate() {
        let err = m.error().map_or_else(
            || {
                if m.left_out_by_budget() {
                    "budget".to_string()
                } else if m.status == ModelStatus::NoCandidates {
                    "NC".to_string()
                } else {
                    "–".to_string()
                }
            },
            |e| format!("{e:.5}"),
        );
        out += &format!(
            "| {} | {} | {} | {err} | {} | {:.3} | {} | {} | {} | {:.4} |\n",
            i + 1,
            m.name,
            status_text(m.status),
            m.fit_ratio().map_or("–".to_string(), |z| format!("{z:.2}")),
            m.confidence,
            m.candidates_text(),
            m.searches.len(),
            m.evaluations(),
            m.search_secs
        );
    }
    if let Some(x) = r.margin() {
        out += &format!("\nrunner-up / winner error ratio: {x:.3}\n");
    }
    if let Some(w) = r.models.first().and_then(|m| m.whiteness) {
        out += &format!("\nwinner's residuals along the curves: whiteness {w:.2} (1 = independent noise, lower = a smooth misfit)\n");
    }
    for line in r.verdict() {
        out += &format!("\n{line}\n");
    }
    out
}

fn status_text(status: ModelStatus) -> &'static str {
    match status {
        ModelStatus::Ok => "ok",
        ModelStatus::NoCandidates => "no candidates",
        ModelStatus::Cancelled => "cancelled",
    }
}

/// A colour per candidate rank (a 10-colour categorical palette, repeating).
fn rank_color(rank: usize) -> [u8; 3] {
    const PALETTE: [[u8; 3]; 10] = [
        [31, 119, 180],
        [255, 127, 14],
        [44, 160, 44],
        [214, 39, 40],
        [148, 103, 189],
        [140, 86, 75],
        [227, 119, 194],
        [127, 127, 127],
        [188, 189, 34],
        [23, 190, 207],
    ];
    PALETTE[rank % PALETTE.len()]
}

fn p3(p: &Point3<f64>) -> [f32; 3] {
    [p.x as f32, p.y as f32, p.z as f32]
}

fn v3(v: &Vector3<f64>) -> [f32; 3] {
    [v.x as f32, v.y as f32, v.z as f32]
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A sphere and a simulated, recognized touch on it: something worth logging.
    fn sphere_recognition() -> (Vec<Model>, Touch, Recognition) {
        use rand::SeedableRng;
        let path = Path::new("sphere.toml");
        let spec =
            crate::geometry::surfaces::parse_model_text(path, "family = \"sphere\"\nradius = 33.0\n[table]\nnu = 30\nnv = 20\n").unwrap();
        let table = crate::recognition::model::closed_form_table(&spec);
        let model = Model {
            name: "sphere".into(),
            path: path.into(),
            geometry: ModelGeometry::ClosedForm(spec),
            table,
            table_secs: 0.0,
            table_from_cache: false,
            mesh_from_cache: false,
            warnings: vec![],
        };
        let sim = crate::touch::simulate::SimulateParams { noise_mm: 0.0, ..Default::default() };
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
        let (touch, _) =
            crate::recognition::simulate_on_model(&model, crate::touch::simulate::ContactSpec::Random, &sim, 4, &mut rng).unwrap();
        let mut params = crate::recognition::RecognizeParams::default();
        params.lookup.max_candidates = 2;
        let r = crate::recognition::recognize(std::slice::from_ref(&model), &touch, &params).unwrap();
        (vec![model], touch, r)
    }

    /// The recording's data messages in a memory sink.
    fn data_messages(storage: &MemorySinkStorage) -> usize {
        storage.take().iter().filter(|m| matches!(m, rerun::log::LogMsg::ArrowMsg(..))).count()
    }

    #[test]
    fn a_disabled_logger_records_nothing_of_what_an_enabled_one_records() {
        let (models, touch, r) = sphere_recognition();
        // What a memory stream holds before anything is logged (its recording properties).
        let (_idle, idle_storage) = Logger::memory("tactus-test");
        let baseline = data_messages(&idle_storage);
        let (mut on, on_storage) = Logger::memory("tactus-test");
        on.log_models(&models);
        on.log_recognition(0, &touch, &models, &r);
        assert!(data_messages(&on_storage) > baseline + 10, "the enabled logger recorded nothing");
        // The same memory stream behind the disabled flag: nothing at all gets through.
        let (mut off, off_storage) = Logger::memory("tactus-test");
        off.enabled = false;
        off.log_models(&models);
        off.log_recognition(0, &touch, &models, &r);
        assert_eq!(off.next_step_base, 0, "a disabled logger advanced its step timeline");
        assert!(off.finish().is_ok());
        assert_eq!(data_messages(&off_storage), baseline, "a disabled logger wrote to its stream");
        // `disabled()` and `from_args(None, None)` are that flag over a stream that drops everything.
        for logger in [Logger::disabled(), Logger::from_args(None, None, "tactus-test").unwrap()] {
            assert!(!logger.is_enabled() && !logger.rec.is_enabled() && logger.rrd.is_none() && !logger.live);
        }
    }

    #[test]
    fn an_unwritable_rrd_path_is_an_error_naming_the_file() {
        let path = Path::new("/nonexistent-tactus-dir/sub/out.rrd");
        let err = Logger::from_args(Some(path), None, "tactus-test").err().map(|e| e.to_string()).unwrap_or_default();
        assert!(err.contains("/nonexistent-tactus-dir/sub/out.rrd"), "{err}");
    }

    /// A pipe (or a device) as the `.rrd` path is refused before any work, and left as it is:
    /// the recording's rename over it would have replaced it with a file.
    #[test]
    fn an_rrd_path_that_is_a_pipe_is_refused_and_left_a_pipe() {
        use std::os::unix::fs::FileTypeExt;
        let dir = crate::io::test_scratch_in("tactus-unit", "rrd-fifo");
        let fifo = dir.join("out.rrd");
        let made = std::process::Command::new("mkfifo").arg(&fifo).status().map(|s| s.success()).unwrap_or(false);
        assert!(made, "mkfifo is there on every Debian");
        let err = Logger::from_args(Some(&fifo), None, "tactus-test").err().map(|e| e.to_string()).unwrap_or_default();
        assert!(err.contains("out.rrd") && err.contains("not a regular file"), "{err}");
        assert!(std::fs::symlink_metadata(&fifo).unwrap().file_type().is_fifo());
    }

    #[test]
    fn a_bad_viewer_address_is_an_error() {
        let err = Logger::from_args(None, Some("not a url"), "tactus-test").err().map(|e| e.to_string()).unwrap_or_default();
        assert!(err.contains("not a url"), "{err}");
    }
}
