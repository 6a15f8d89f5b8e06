//! The workbench's state, apart from any drawing: the database, the touch, the recognition, the
//! stepping position, and the background jobs that do the heavy work off the UI thread.
//! No egui types here, so tests can drive it directly.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::thread::JoinHandle;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::camera::OrbitCamera;
use super::session::{SESSION_FORMAT, SESSION_VERSION, Session, SessionError, SessionTouch};
use crate::recognition::model::load_models;
use crate::recognition::simulate_on_model;
use crate::recognition::{Model, ModelGeometry, Progress, Recognition, RecognizeParams, TableParams, recognize_with};
use crate::touch::simulate::{ContactSpec, SimulateParams};
use crate::touch::{Touch, Truth};
use crate::trace::{SearchStep, SearchTrace};

pub use super::view::{ColourBy, Layers};

/// A computation running on another thread; its result comes back as a value.
pub struct Job<T> {
    handle: Option<JoinHandle<T>>,
    /// Shared progress and cancel flag.
    pub progress: Arc<Progress>,
    /// What it is doing, for the status line.
    pub label: String,
}

impl<T: Send + 'static> Job<T> {
    /// Starts `work` on a new thread.
    pub fn spawn(label: impl Into<String>, work: impl FnOnce(Arc<Progress>) -> T + Send + 'static) -> Job<T> {
        let progress = Arc::new(Progress::default());
        let p = progress.clone();
        Job { handle: Some(std::thread::spawn(move || work(p))), progress, label: label.into() }
    }

    /// The result if finished, without blocking.
    pub fn poll(&mut self) -> Option<std::thread::Result<T>> {
        if self.handle.as_ref().is_some_and(JoinHandle::is_finished) { self.handle.take().map(JoinHandle::join) } else { None }
    }

    /// Blocks until finished.
    pub fn wait(&mut self) -> Option<std::thread::Result<T>> {
        self.handle.take().map(JoinHandle::join)
    }

    /// Fraction done in `[0, 1]`.
    pub fn fraction(&self) -> f32 {
        use std::sync::atomic::Ordering;
        let total = self.progress.total.load(Ordering::Relaxed);
        if total == 0 { 0.0 } else { self.progress.done.load(Ordering::Relaxed) as f32 / total as f32 }
    }
}

/// Everything the workbench knows.
pub struct Workbench {
    /// Model files or folders of the database.
    pub model_paths: Vec<PathBuf>,
    /// The loaded database.
    pub models: Arc<Vec<Model>>,
    /// Loading in progress.
    pub loading: Option<Job<Result<Vec<Model>, String>>>,
    /// The touch.
    pub touch: Option<Touch>,
    /// Its truth when simulated.
    pub truth: Option<Truth>,
    /// Touch-panel simulation settings.
    pub simulate: SimulateParams,
    /// Touch-panel seed.
    pub seed: u64,
    /// Recognition parameters.
    pub params: RecognizeParams,
    /// The last recognition.
    pub recognition: Option<Arc<Recognition>>,
    /// A recognition in progress.
    pub recognizing: Option<Job<Result<Recognition, String>>>,
    /// The camera.
    pub camera: OrbitCamera,
    /// Visible layers.
    pub layers: Layers,
    /// Surface colouring.
    pub colour_by: ColourBy,
    /// Index of the model shown.
    pub model: usize,
    /// Index of the search stepped through, in the shown model's result.
    pub search: usize,
    /// Step shown.
    pub step: usize,
    /// Whether the step-through plays by itself.
    pub playing: bool,
    /// Last message for the status line.
    pub status: String,
    /// Why the last database load failed, until a load succeeds (the headless screenshot of
    /// a session refuses to render without its database).
    pub load_error: Option<String>,
    /// Set when the camera should frame the shown model on the next frame.
    pub fit_pending: bool,
    /// Where the session was last loaded from or saved to.
    pub session_path: Option<PathBuf>,
    /// Whether recognitions are recorded to Rerun.
    pub record_rerun: bool,
    /// The Rerun recorder when recording.
    pub recorder: Option<crate::rerun_log::Logger>,
    /// Model to select once the database has loaded (from a session).
    pending_model: Option<String>,
    /// The last error matrix: one simulated touch per model, recognized against all.
    pub matrix: Option<Arc<Vec<crate::experiment::Trial>>>,
    /// An error matrix being computed.
    pub matrix_job: Option<Job<Result<Vec<crate::experiment::Trial>, String>>>,
    /// Touches on one still object, recognized jointly ([`super::sequence`]).
    pub sequence: super::sequence::TouchSequence,
    /// A sequence waits for the models to load before it is recognized.
    pub(super) pending_sequence: bool,
    /// Clicks on the model add a touch to the sequence instead of placing a single touch.
    pub click_adds_to_sequence: bool,
}

impl Workbench {
    /// A workbench that starts loading `model_paths` in the background.
    pub fn new(model_paths: Vec<PathBuf>) -> Workbench {
        let mut wb = Workbench {
            model_paths: Vec::new(),
            models: Arc::new(Vec::new()),
            loading: None,
            touch: None,
            truth: None,
            simulate: SimulateParams::default(),
            seed: 1,
            params: workbench_params(),
            recognition: None,
            recognizing: None,
            camera: OrbitCamera::default(),
            layers: Layers::default(),
            colour_by: ColourBy::None,
            model: 0,
            search: 0,
            step: 0,
            playing: false,
            status: String::new(),
            load_error: None,
            fit_pending: true,
            session_path: None,
            record_rerun: false,
            recorder: None,
            pending_model: None,
            matrix: None,
            matrix_job: None,
            sequence: Default::default(),
            pending_sequence: false,
            click_adds_to_sequence: false,
        };
        wb.load_database(model_paths);
        wb
    }

    /// Starts loading a database (tables are built or read from cache off the UI thread).
    pub fn load_database(&mut self, paths: Vec<PathBuf>) {
        self.model_paths = paths.clone();
        self.loading =
            Some(Job::spawn("loading models", move |_| load_models(&paths, &TableParams::default(), &|_| {}).map_err(|e| e.to_string())));
        self.status = "loading models...".into();
    }

    /// Collects finished background work; call once per frame. Returns whether anything changed.
    pub fn poll(&mut self) -> bool {
        let mut changed = false;
        if let Some(job) = &mut self.loading
            && let Some(r) = job.poll()
        {
            self.finish_loading(r);
            changed = true;
        }
        if let Some(job) = &mut self.matrix_job
            && let Some(r) = job.poll()
        {
            self.matrix_job = None;
            match r {
                Ok(Ok(trials)) => {
                    self.status = format!("error matrix of {} touches done", trials.len());
                    self.matrix = Some(Arc::new(trials));
                }
                Ok(Err(e)) => self.status = format!("error: {e}"),
                Err(_) => self.status = "error: the error matrix failed unexpectedly".into(),
            }
            changed = true;
        }
        if let Some(job) = &mut self.recognizing
            && let Some(r) = job.poll()
        {
            self.finish_recognition(r);
            changed = true;
        }
        if let Some(job) = &mut self.sequence.job
            && let Some(r) = job.poll()
        {
            self.finish_sequence(r);
            changed = true;
        }
        changed
    }

    /// Blocks until every background job has finished (for tests and screenshots).
    pub fn wait_idle(&mut self) {
        if let Some(mut job) = self.loading.take()
            && let Some(r) = job.wait()
        {
            self.finish_loading(r);
        }
        if let Some(mut job) = self.recognizing.take()
            && let Some(r) = job.wait()
        {
            self.finish_recognition(r);
        }
        if let Some(mut job) = self.matrix_job.take() {
            match job.wait() {
                Some(Ok(Ok(trials))) => self.matrix = Some(Arc::new(trials)),
                Some(Ok(Err(e))) => self.status = format!("error: {e}"),
                _ => self.status = "error: the error matrix failed unexpectedly".into(),
            }
        }
        if let Some(mut job) = self.sequence.job.take()
            && let Some(r) = job.wait()
        {
            self.finish_sequence(r);
        }
    }

    fn finish_loading(&mut self, r: std::thread::Result<Result<Vec<Model>, String>>) {
        self.loading = None;
        match r {
            Ok(Ok(models)) => {
                self.load_error = None;
                self.status = format!("{} models loaded", models.len());
                for m in &models {
                    for w in &m.warnings {
                        self.status = format!("warning: {w}");
                    }
                }
                self.models = Arc::new(models);
                // A session's own camera is kept; a fresh database is framed.
                let from_session = self.pending_model.is_some();
                if let Some(name) = self.pending_model.take() {
                    self.select_model_by_name(&name);
                } else {
                    self.model = 0;
                }
                self.fit_pending = !from_session;
                if std::mem::take(&mut self.pending_sequence)
                    && let Err(e) = self.start_sequence_update()
                {
                    self.status = format!("error: {e}");
                }
            }
            Ok(Err(e)) => {
                self.status = format!("error: {e}");
                self.load_error = Some(e);
            }
            Err(_) => {
                self.status = "error: loading the models failed unexpectedly".into();
                self.load_error = Some("loading the models failed unexpectedly".into());
            }
        }
    }

    fn finish_recognition(&mut self, r: std::thread::Result<Result<Recognition, String>>) {
        self.recognizing = None;
        match r {
            Ok(Ok(rec)) => {
                self.status = format!("recognized {} in {:.2} s", rec.recognized.as_deref().unwrap_or("unknown"), rec.seconds);
                if let (Some(logger), Some(touch)) = (&mut self.recorder, &self.touch) {
                    logger.log_recognition(0, touch, &self.models, &rec);
                }
                // An unknown answer still shows its best fit, to see why it was refused.
                let winner = rec.recognized.clone().or_else(|| rec.models.first().filter(|m| m.error().is_some()).map(|m| m.name.clone()));
                self.recognition = Some(Arc::new(rec));
                if let Some(w) = winner {
                    self.select_model_by_name(&w);
                }
                self.select_best_search();
                self.focus_contact();
            }
            Ok(Err(e)) => self.status = format!("error: {e}"),
            Err(_) => self.status = "error: recognition failed unexpectedly".into(),
        }
    }

    /// Points the camera at the touch on the shown model: the best registration's contact (or
    /// the true one of a simulated touch), seen along the surface normal from half the model's
    /// size away.
    pub fn focus_contact(&mut self) {
        let Some(model) = self.shown_model() else { return };
        let contact = self
            .model_result()
            .and_then(|r| r.best())
            .map(|b| b.contact_model)
            .or_else(|| self.truth.as_ref().filter(|t| t.model == model.name).map(|t| t.contact()));
        let Some(c) = contact else { return };
        let normal = model.closest_point(&c).map_or(nalgebra::Vector3::z(), |(_, n)| n);
        let distance = (0.6 * model.size_mm()).max(1.0) as f32;
        self.camera.target = [c.x as f32, c.y as f32, c.z as f32];
        self.camera.distance = distance;
        self.camera.yaw = normal.y.atan2(normal.x) as f32;
        self.camera.pitch = (normal.z.clamp(-1.0, 1.0).asin() as f32).clamp(-1.45, 1.45);
        self.fit_pending = false;
    }

    /// Shows a model by name; returns whether it exists.
    pub fn select_model_by_name(&mut self, name: &str) -> bool {
        match self.models.iter().position(|m| m.name == name) {
            Some(i) => {
                self.select_model(i);
                true
            }
            None => false,
        }
    }

    /// Shows model `i`.
    pub fn select_model(&mut self, i: usize) {
        if i < self.models.len() && i != self.model {
            self.model = i;
            self.fit_pending = true;
        }
        self.select_best_search();
    }

    /// Selects the shown model's best search and its last step.
    pub fn select_best_search(&mut self) {
        let best = self.model_result().and_then(|m| m.best_search);
        self.search = best.unwrap_or(0);
        self.step = self.current_search().map_or(0, |s| s.steps.len().saturating_sub(1));
    }

    /// The shown model.
    pub fn shown_model(&self) -> Option<&Model> {
        self.models.get(self.model)
    }

    /// The recognition result of the shown model.
    pub fn model_result(&self) -> Option<&crate::recognition::ModelResult> {
        let name = &self.shown_model()?.name;
        self.recognition.as_ref()?.model(name)
    }

    /// The search being stepped through.
    pub fn current_search(&self) -> Option<&SearchTrace> {
        self.model_result()?.searches.get(self.search)
    }

    /// The step shown.
    pub fn current_step(&self) -> Option<&SearchStep> {
        let s = self.current_search()?;
        s.steps.get(self.step.min(s.steps.len().saturating_sub(1)))
    }

    /// Steps forward (clamped); returns whether it moved.
    pub fn step_forward(&mut self) -> bool {
        let n = self.current_search().map_or(0, |s| s.steps.len());
        if self.step + 1 < n {
            self.step += 1;
            true
        } else {
            self.playing = false;
            false
        }
    }

    /// Steps back (clamped); returns whether it moved.
    pub fn step_back(&mut self) -> bool {
        if self.step > 0 {
            self.step -= 1;
            true
        } else {
            false
        }
    }

    /// Chooses search `i` of the shown model and goes to its first step.
    pub fn select_search(&mut self, i: usize) {
        let n = self.model_result().map_or(0, |m| m.searches.len());
        if i < n {
            self.search = i;
            self.step = 0;
        }
    }

    /// Simulates a touch at the surface point of the shown model nearest `p_model` with the
    /// touch panel's settings, and clears the last recognition.
    pub fn place_touch_at(&mut self, p_model: nalgebra::Point3<f64>) -> Result<(), String> {
        let model = self.shown_model().ok_or("no model loaded")?;
        let spec = match &model.geometry {
            ModelGeometry::Mesh(_) => ContactSpec::Near(p_model),
            ModelGeometry::ClosedForm(spec) => {
                let e = model
                    .table
                    .entries
                    .iter()
                    .min_by(|a, b| (a.point - p_model).norm().total_cmp(&(b.point - p_model).norm()))
                    .ok_or("the model has an empty table")?;
                let crate::trace::Site::Uv { u, v } = e.site else { return Err("unexpected site".into()) };
                let (u, v, _) = crate::geometry::surface::closest_point(spec.surface.as_ref(), &spec.domain, &p_model, u, v);
                ContactSpec::Uv(u, v)
            }
        };
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed);
        let (touch, truth) = simulate_on_model(model, spec, &self.simulate, self.seed, &mut rng).map_err(|e| e.to_string())?;
        self.status = format!(
            "touch placed on {} at [{:.1}, {:.1}, {:.1}]",
            model.name, truth.contact_model[0], truth.contact_model[1], truth.contact_model[2]
        );
        self.touch = Some(touch);
        self.truth = Some(truth);
        self.recognition = None;
        Ok(())
    }

    /// Simulates a touch at a random point of the shown model.
    pub fn place_random_touch(&mut self) -> Result<(), String> {
        let model = self.shown_model().ok_or("no model loaded")?;
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed);
        let (touch, truth) =
            simulate_on_model(model, ContactSpec::Random, &self.simulate, self.seed, &mut rng).map_err(|e| e.to_string())?;
        self.status = format!("random touch on {}", model.name);
        self.touch = Some(touch);
        self.truth = Some(truth);
        self.recognition = None;
        Ok(())
    }

    /// Loads a touch file (and its truth when one lies beside it).
    pub fn load_touch(&mut self, path: &Path) -> Result<(), String> {
        let touch = Touch::read(path).map_err(|e| e.to_string())?;
        self.truth = Truth::path_for(path).into_iter().find(|p| p.exists()).and_then(|p| Truth::read(&p).ok());
        self.touch = Some(touch);
        self.recognition = None;
        self.status = format!("loaded {}", path.display());
        Ok(())
    }

    /// Starts recognition of the touch over the database on another thread.
    pub fn start_recognition(&mut self) -> Result<(), String> {
        let touch = self.touch.clone().ok_or("no touch: place or load one first")?;
        if self.models.is_empty() {
            return Err("no models loaded".into());
        }
        let models = self.models.clone();
        let params = self.params;
        self.recognizing =
            Some(Job::spawn("recognizing", move |progress| recognize_with(&models, &touch, &params, &progress).map_err(|e| e.to_string())));
        self.status = "recognizing...".into();
        Ok(())
    }

    /// Starts the error matrix of an experiment on another thread: one touch simulated on each
    /// model with the touch panel's settings, each recognized against the whole database.
    pub fn start_error_matrix(&mut self) -> Result<(), String> {
        if self.models.is_empty() {
            return Err("no models loaded".into());
        }
        let models = self.models.clone();
        let (sim, params, seed) = (self.simulate, self.params, self.seed);
        self.matrix_job = Some(Job::spawn("error matrix", move |progress| {
            progress.total.store(models.len(), std::sync::atomic::Ordering::Relaxed);
            let mut trials = Vec::with_capacity(models.len());
            for (i, m) in models.iter().enumerate() {
                if progress.cancel.load(std::sync::atomic::Ordering::Relaxed) {
                    return Err("error matrix cancelled".into());
                }
                let mut t =
                    crate::experiment::run_trials(m, &models, &sim, &params, 1, seed.wrapping_add(i as u64)).map_err(|e| e.to_string())?;
                trials.append(&mut t);
                progress.done.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            }
            Ok(trials)
        }));
        self.status = "computing the error matrix...".into();
        Ok(())
    }

    /// Asks the running recognition to stop.
    pub fn cancel_recognition(&mut self) {
        if let Some(job) = &self.recognizing {
            job.progress.cancel.store(true, std::sync::atomic::Ordering::Relaxed);
            self.status = "cancelling...".into();
        }
    }

    /// Whether a background job is running.
    pub fn busy(&self) -> bool {
        self.loading.is_some() || self.recognizing.is_some() || self.matrix_job.is_some() || self.sequence.job.is_some()
    }

    /// The session describing this state.
    pub fn to_session(&self, session_path: &Path) -> Session {
        let base = session_path.parent().map(|p| p.to_path_buf()).unwrap_or_default();
        let models = self.model_paths.iter().map(|m| relative_to(m, &base)).collect();
        Session {
            format: SESSION_FORMAT.into(),
            version: SESSION_VERSION,
            models,
            touch: self.touch.as_ref().map(SessionTouch::from_touch),
            truth: self.truth.clone(),
            simulate: self.simulate,
            seed: self.seed,
            params: self.params,
            recognition: self.recognition.as_deref().cloned(),
            camera: self.camera,
            layers: self.layers,
            colour_by: self.colour_by,
            model: self.shown_model().map(|m| m.name.clone()),
            search: self.search,
            step: self.step,
            sequence: super::session::SessionSequence {
                touches: self.sequence.touches.iter().map(SessionTouch::from_touch).collect(),
                truth: self.sequence.truth.clone(),
            },
        }
    }

    /// Saves the session atomically.
    pub fn save_session(&mut self, path: &Path) -> Result<(), SessionError> {
        self.to_session(path).write(path)?;
        self.session_path = Some(path.to_owned());
        self.status = format!("saved {}", path.display());
        Ok(())
    }

    /// Opens a session: reads and validates it fully before changing anything.
    pub fn open_session(&mut self, path: &Path) -> Result<(), SessionError> {
        let s = Session::read(path)?;
        self.apply_session(path, s)
    }

    /// Applies a session already read and validated.
    fn apply_session(&mut self, path: &Path, s: Session) -> Result<(), SessionError> {
        let touch = match &s.touch {
            Some(t) => Some(t.to_touch(path)?),
            None => None,
        };
        let sequence: Vec<Touch> = s.sequence.touches.iter().map(|t| t.to_touch(path)).collect::<Result<_, _>>()?;
        let paths = s.resolved_models(path);
        let reload = paths != self.model_paths || self.models.is_empty();
        self.clear_sequence();
        self.sequence.touches = sequence;
        self.sequence.truth = s.sequence.truth.clone();
        self.touch = touch;
        self.truth = s.truth;
        self.simulate = s.simulate;
        self.seed = s.seed;
        self.params = s.params;
        self.recognition = s.recognition.map(Arc::new);
        self.camera = s.camera;
        self.layers = s.layers;
        self.colour_by = s.colour_by;
        self.fit_pending = false;
        self.session_path = Some(path.to_owned());
        if reload {
            self.pending_model = s.model;
            self.load_database(paths);
        } else if let Some(name) = &s.model {
            self.select_model_by_name(name);
        }
        self.search = s.search;
        self.step = s.step;
        self.status = format!("opened {}", path.display());
        if !self.sequence.touches.is_empty() {
            if reload {
                self.pending_sequence = true;
            } else {
                self.start_sequence_update().map_err(|reason| SessionError::Invalid { path: path.to_owned(), reason })?;
            }
        }
        Ok(())
    }

    /// Opens a session and waits until its models are loaded; restores its stepping position.
    /// The session is checked against the loaded database as well
    /// ([`Session::validate_against`]).
    pub fn open_session_blocking(&mut self, path: &Path) -> Result<(), SessionError> {
        let session = Session::read(path)?;
        self.apply_session(path, session.clone())?;
        let (search, step) = (self.search, self.step);
        self.wait_idle();
        if let Some(e) = &self.load_error {
            return Err(SessionError::Invalid { path: path.to_owned(), reason: format!("its database does not load: {e}") });
        }
        if !self.models.is_empty() {
            session.validate_against(path, &self.models)?;
        }
        self.search = search;
        self.step = step;
        Ok(())
    }
}

/// The workbench's recognition parameters: the library defaults with the method's greedy descent
/// on meshes switched on, so every search has a descent path to step through.
pub fn workbench_params() -> RecognizeParams {
    let mut p = RecognizeParams::default();
    p.search.mesh_descent = true;
    p
}

fn relative_to(p: &Path, base: &Path) -> PathBuf {
    let (Ok(p_abs), Ok(b_abs)) = (std::fs::canonicalize(p), std::fs::canonicalize(base)) else { return p.to_owned() };
    let pc: Vec<_> = p_abs.components().collect();
    let bc: Vec<_> = b_abs.components().collect();
    let common = pc.iter().zip(&bc).take_while(|(a, b)| a == b).count();
    let mut out = PathBuf::new();
    for _ in common..bc.len() {
        out.push("..");
    }
    for c in &pc[common..] {
        out.push(c);
    }
    out
}
