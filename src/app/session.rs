//! The workbench session file: everything needed to reopen the same view (database, touch,
//! parameters, results, camera, layers), versioned and written atomically. A session is checked
//! completely on reading (every stored index against the length it indexes, every parameter the
//! workbench would act on), so nothing in the file can make the workbench panic or hang.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::camera::OrbitCamera;
use super::view::{ColourBy, Layers};
use crate::recognition::{Model, ModelGeometry, Recognition, RecognizeParams};
use crate::touch::simulate::SimulateParams;
use crate::touch::{Touch, Truth};
use crate::trace::{Registration, SearchTrace, Site};

/// The format tag of session files.
pub const SESSION_FORMAT: &str = "tactus.session";
/// The newest session version this build reads and the one it writes.
pub const SESSION_VERSION: u32 = 1;

/// A touch inside a session: its curves as in a touch file.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct SessionTouch {
    /// The three curves, data frame.
    pub curves: Vec<Vec<[f64; 3]>>,
    /// The contact, if known.
    pub contact: Option<[f64; 3]>,
}

impl SessionTouch {
    /// From a touch.
    pub fn from_touch(t: &Touch) -> SessionTouch {
        SessionTouch {
            curves: t.curves.iter().map(|c| c.iter().map(|p| [p.x, p.y, p.z]).collect()).collect(),
            contact: t.contact.map(|p| [p.x, p.y, p.z]),
        }
    }

    /// Back to a validated touch.
    pub fn to_touch(&self, path: &Path) -> Result<Touch, SessionError> {
        let text = serde_json::json!({"format": crate::touch::format::TOUCH_FORMAT, "units": "mm", "curves": self.curves, "contact": self.contact}).to_string();
        Touch::parse(path, &text).map_err(|e| SessionError::Invalid { path: path.to_owned(), reason: format!("its touch: {e}") })
    }
}

/// The object of a touch sequence simulated in the workbench: its model, its still pose
/// (`sensor = R · model + t`) and each touch's true contact.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SequenceTruth {
    /// The touched model.
    pub model: String,
    /// Rotation model → sensor, row-major.
    pub rotation: [[f64; 3]; 3],
    /// Translation model → sensor.
    pub translation: [f64; 3],
    /// Each touch's true contact, model frame.
    pub contacts_model: Vec<[f64; 3]>,
}

/// The touch sequence of a session (touches on one still object).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct SessionSequence {
    /// The touches, in order, sensor frame.
    pub touches: Vec<SessionTouch>,
    /// Their object, when simulated in the workbench.
    pub truth: Option<SequenceTruth>,
}

/// A saved workbench session.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Session {
    /// Always [`SESSION_FORMAT`].
    pub format: String,
    /// The version it was written with.
    pub version: u32,
    /// Model files or folders, relative to the session's folder when not absolute.
    pub models: Vec<PathBuf>,
    /// The touch.
    pub touch: Option<SessionTouch>,
    /// Its truth, when simulated.
    pub truth: Option<Truth>,
    /// The simulation settings of the touch panel.
    pub simulate: SimulateParams,
    /// The simulation seed.
    pub seed: u64,
    /// Recognition parameters.
    pub params: RecognizeParams,
    /// The last recognition.
    pub recognition: Option<Recognition>,
    /// The camera.
    pub camera: OrbitCamera,
    /// Visible layers.
    pub layers: Layers,
    /// Curvature colouring.
    pub colour_by: ColourBy,
    /// The model shown.
    pub model: Option<String>,
    /// The search stepped through (index into that model's searches).
    pub search: usize,
    /// The step shown.
    pub step: usize,
    /// The touch sequence (absent in sessions without one).
    #[serde(default)]
    pub sequence: SessionSequence,
}

/// What can be wrong with a session file.
#[derive(Debug, thiserror::Error)]
pub enum SessionError {
    /// Unreadable or unwritable.
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    /// Not JSON, or not a session.
    #[error("{path}: not a tactus session: {reason}")]
    Invalid { path: PathBuf, reason: String },
    /// Written by a newer tactus.
    #[error("{path}: session version {found} is newer than this tactus reads ({SESSION_VERSION}); upgrade tactus")]
    Newer { path: PathBuf, found: u32 },
}

impl Session {
    /// Reads a session, checking format and version before anything else, then everything
    /// ([`Session::validate`]).
    pub fn read(path: &Path) -> Result<Session, SessionError> {
        let text = crate::io::read_text_capped(path, crate::io::MAX_SESSION_FILE_BYTES, "session file")
            .map_err(|source| SessionError::Io { path: path.to_owned(), source })?;
        Session::parse(path, &text)
    }

    /// Parses and validates the text of a session file; `path` names it in errors.
    pub fn parse(path: &Path, text: &str) -> Result<Session, SessionError> {
        let v: serde_json::Value =
            serde_json::from_str(text).map_err(|e| SessionError::Invalid { path: path.to_owned(), reason: e.to_string() })?;
        if v.get("format").and_then(|f| f.as_str()) != Some(SESSION_FORMAT) {
            return Err(SessionError::Invalid { path: path.to_owned(), reason: format!("missing `\"format\": \"{SESSION_FORMAT}\"`") });
        }
        let version = v.get("version").and_then(|x| x.as_u64()).unwrap_or(0);
        if version > u64::from(SESSION_VERSION) {
            return Err(SessionError::Newer { path: path.to_owned(), found: u32::try_from(version).unwrap_or(u32::MAX) });
        }
        let s: Session = serde_json::from_value(v).map_err(|e| SessionError::Invalid { path: path.to_owned(), reason: e.to_string() })?;
        s.validate(path)?;
        Ok(s)
    }

    /// Checks everything the workbench relies on, without the database: the touch (as a touch
    /// file is checked), the truth, the parameters, the camera, and in the recognition every
    /// index against what it indexes (`best_search`, `candidate_rank`, `side`, the shown
    /// `search` and `step`). The error names the field, e.g.
    /// `recognition.models[2].best_search is 7 but that model has 4 searches`.
    pub fn validate(&self, path: &Path) -> Result<(), SessionError> {
        self.check().map_err(|reason| SessionError::Invalid { path: path.to_owned(), reason })?;
        if let Some(t) = &self.touch {
            t.to_touch(path)?;
        }
        let mut touches: Vec<Touch> = Vec::with_capacity(self.sequence.touches.len());
        for (k, t) in self.sequence.touches.iter().enumerate() {
            let touch = t.to_touch(path).map_err(|e| match e {
                SessionError::Invalid { path, reason } => {
                    SessionError::Invalid { path, reason: format!("sequence.touches[{k}]: {reason}") }
                }
                other => other,
            })?;
            // The workbench refuses such a touch ([`Touch::repeats`]): a file's is refused too.
            if let Some(i) = touches.iter().position(|u| u.repeats(&touch)) {
                return Err(SessionError::Invalid {
                    path: path.to_owned(),
                    reason: format!(
                        "sequence.touches[{k}] repeats the samples of sequence.touches[{i}] (each within {} mm): the touches of one object must be separate contacts",
                        crate::touch::format::REPEATED_SAMPLE_MM
                    ),
                });
            }
            touches.push(touch);
        }
        Ok(())
    }

    fn check(&self) -> Result<(), String> {
        if let Some(t) = &self.touch {
            if t.curves.len() != 3 {
                return Err(format!("touch.curves has {} curves, a touch has 3", t.curves.len()));
            }
            let max = crate::touch::format::MAX_POINTS_PER_CURVE;
            for (ci, c) in t.curves.iter().enumerate() {
                if c.len() > max {
                    return Err(format!("touch.curves[{ci}] has {} points, at most {max} are allowed", c.len()));
                }
            }
        }
        if let Some(t) = &self.truth {
            t.check().map_err(|e| format!("truth: {e}"))?;
        }
        let max = super::sequence::MAX_SEQUENCE_TOUCHES;
        if self.sequence.touches.len() > max {
            return Err(format!("sequence.touches has {} touches, at most {max} are allowed", self.sequence.touches.len()));
        }
        for (k, t) in self.sequence.touches.iter().enumerate() {
            if t.curves.len() != 3 {
                return Err(format!("sequence.touches[{k}].curves has {} curves, a touch has 3", t.curves.len()));
            }
        }
        if let Some(t) = &self.sequence.truth {
            if t.contacts_model.len() != self.sequence.touches.len() {
                return Err(format!(
                    "sequence.truth.contacts_model has {} contacts but the sequence has {} touches",
                    t.contacts_model.len(),
                    self.sequence.touches.len()
                ));
            }
            crate::touch::format::check_pose(&t.rotation, &t.translation, &t.contacts_model).map_err(|e| format!("sequence.truth: {e}"))?;
        }
        self.simulate.validate().map_err(|e| format!("simulate: {e}"))?;
        check_params(&self.params)?;
        let c = &self.camera;
        if !(c.distance > 0.0 && c.distance.is_finite()) {
            return Err(format!("camera.distance must be positive, got {:?}", c.distance));
        }
        if !(c.fov_y_deg > 1.0 && c.fov_y_deg < 179.0) {
            return Err(format!("camera.fov_y_deg must be between 1 and 179 degrees, got {:?}", c.fov_y_deg));
        }
        if c.target.iter().chain([&c.yaw, &c.pitch]).any(|x| !x.is_finite()) {
            return Err("camera has a non-finite number".into());
        }
        if let Some(r) = &self.recognition {
            check_recognition(r)?;
            let shown = self.model.as_deref().and_then(|m| r.model(m).map(|res| (m, res)));
            if let Some((name, res)) = shown {
                let n = res.searches.len();
                if self.search >= n.max(1) {
                    return Err(format!("search is {} but model `{name}` has {n} searches", self.search));
                }
                let steps = res.searches.get(self.search).map_or(0, |s| s.steps.len());
                if self.step >= steps.max(1) {
                    return Err(format!("step is {} but search {} of model `{name}` has {steps} steps", self.step, self.search));
                }
            }
        }
        Ok(())
    }

    /// Checks the session against the database it names, once loaded: every model of the
    /// recognition and the shown model exist, and every stored table entry and mesh vertex is
    /// in range for its model.
    pub fn validate_against(&self, path: &Path, models: &[Model]) -> Result<(), SessionError> {
        let invalid = |reason: String| SessionError::Invalid { path: path.to_owned(), reason };
        let names = || models.iter().map(|m| m.name.as_str()).collect::<Vec<_>>().join(", ");
        if let Some(m) = &self.model
            && !models.iter().any(|x| &x.name == m)
        {
            return Err(invalid(format!("model `{m}` is not in the session's database ({})", names())));
        }
        if let Some(t) = &self.sequence.truth
            && !models.iter().any(|x| x.name == t.model)
        {
            return Err(invalid(format!("sequence.truth.model `{}` is not in the session's database ({})", t.model, names())));
        }
        let Some(r) = &self.recognition else { return Ok(()) };
        for (mi, res) in r.models.iter().enumerate() {
            let Some(model) = models.iter().find(|x| x.name == res.name) else {
                return Err(invalid(format!(
                    "recognition.models[{mi}].name `{}` is not in the session's database ({})",
                    res.name,
                    names()
                )));
            };
            let n_entries = model.table.entries.len();
            let n_vertices = match &model.geometry {
                ModelGeometry::Mesh(mesh) => Some(mesh.n_vertices()),
                ModelGeometry::ClosedForm(_) => None,
            };
            let site_ok = |site: &Site| match (site, n_vertices) {
                (Site::Vertex(v), Some(n)) => (*v as usize) < n,
                (Site::Vertex(_), None) => false,
                (Site::Uv { .. }, Some(_)) => false,
                (Site::Uv { .. }, None) => true,
            };
            let here = |what: String| format!("recognition.models[{mi}].{what} (model `{}`: {n_entries} table entries)", res.name);
            for (ci, c) in res.candidates.iter().enumerate() {
                if c.entry >= n_entries {
                    return Err(invalid(here(format!("candidates[{ci}].entry is {} but the table has {n_entries} entries", c.entry))));
                }
                if !site_ok(&c.site) {
                    return Err(invalid(here(format!("candidates[{ci}].site {:?} is not a place on this model", c.site))));
                }
            }
            for (si, s) in res.searches.iter().enumerate() {
                let sites = std::iter::once(&s.candidate.site).chain(s.steps.iter().map(|st| &st.site)).chain([&s.registration.site]);
                if let Some(bad) = sites.into_iter().find(|site| !site_ok(site)) {
                    return Err(invalid(here(format!("searches[{si}] has site {bad:?}, not a place on this model"))));
                }
            }
        }
        Ok(())
    }

    /// Writes atomically (temporary file, then rename): a failed save leaves the old file.
    pub fn write(&self, path: &Path) -> Result<(), SessionError> {
        let text = serde_json::to_string(self).map_err(|e| SessionError::Invalid { path: path.to_owned(), reason: e.to_string() })?;
        crate::io::write_atomic(path, text.as_bytes()).map_err(|source| SessionError::Io { path: path.to_owned(), source })
    }

    /// The model paths resolved against the session's folder.
    pub fn resolved_models(&self, session_path: &Path) -> Vec<PathBuf> {
        let base = session_path.parent().unwrap_or(Path::new("."));
        self.models.iter().map(|m| if m.is_absolute() { m.clone() } else { base.join(m) }).collect()
    }
}

/// The parameters a session may carry: the bounds the command line enforces, so a file cannot
/// ask for an endless rotation sweep or a search over every table entry.
fn check_params(p: &RecognizeParams) -> Result<(), String> {
    let positive =
        |name: &str, x: f64| if x > 0.0 && x.is_finite() { Ok(()) } else { Err(format!("params.{name} must be positive, got {x:?}")) };
    let non_negative = |name: &str, x: f64| {
        if x >= 0.0 && x.is_finite() { Ok(()) } else { Err(format!("params.{name} must be zero or positive, got {x:?}")) }
    };
    positive("lookup.tolerance", p.lookup.tolerance)?;
    let ring_max = crate::cli::params::MAX_RING_BOX_SCALE;
    if !(p.screen.ring_box_scale.is_finite() && (0.0..=ring_max).contains(&p.screen.ring_box_scale)) {
        return Err(format!("params.screen.ring_box_scale must be from 0 to {ring_max}, got {:?}", p.screen.ring_box_scale));
    }
    non_negative("lookup.sigma_scale", p.lookup.sigma_scale)?;
    non_negative("lookup.min_separation_mm", p.lookup.min_separation_mm)?;
    let max_c = crate::cli::params::MAX_CANDIDATES;
    for (name, n) in [
        ("lookup.max_candidates", p.lookup.max_candidates),
        ("screen.candidates", p.screen.candidates),
        ("widen.candidates", p.widen.candidates),
        ("screen.alternatives", p.screen.alternatives),
        ("screen.ring_candidates", p.screen.ring_candidates),
    ] {
        if n > max_c {
            return Err(format!("params.{name} is {n}, at most {max_c} are allowed"));
        }
    }
    if !(2..=6).contains(&p.estimate.degree) {
        return Err(format!("params.estimate.degree must be from 2 to 6, got {}", p.estimate.degree));
    }
    let s = &p.search;
    for (name, x) in [("search.theta_step_deg", s.theta_step_deg), ("search.theta_tol_deg", s.theta_tol_deg)] {
        if !(1e-3..=90.0).contains(&x) {
            return Err(format!("params.{name} must be in [0.001, 90] degrees, got {x:?}"));
        }
    }
    non_negative("search.theta_local_deg", s.theta_local_deg)?;
    non_negative("search.theta_seed_half_width_deg", s.theta_seed_half_width_deg)?;
    positive("search.uv_step_fraction", s.uv_step_fraction)?;
    positive("search.uv_tol_fraction", s.uv_tol_fraction)?;
    if s.max_steps > 100_000 || s.refine_iterations > 10_000 {
        return Err(format!(
            "params.search: max_steps {} (at most 100000) or refine_iterations {} (at most 10000) too large",
            s.max_steps, s.refine_iterations
        ));
    }
    let sc = &p.screen;
    let stride_max = crate::cli::params::MAX_SCREEN_STRIDE;
    if !(1..=stride_max).contains(&sc.stride) {
        return Err(format!("params.screen.stride must be from 1 to {stride_max}, got {}", sc.stride));
    }
    for (name, x) in [("screen.seed_step_deg", sc.seed_step_deg), ("screen.sweep_step_deg", sc.sweep_step_deg)] {
        if !(1e-3..=360.0).contains(&x) {
            return Err(format!("params.{name} must be in [0.001, 360] degrees, got {x:?}"));
        }
    }
    // Unbounded, a huge half-width would ask for billions of rotations per candidate.
    let seed_max = crate::cli::params::MAX_SEED_HALF_WIDTH_DEG;
    if !(0.0..=seed_max).contains(&sc.seed_half_width_deg) {
        return Err(format!("params.screen.seed_half_width_deg must be from 0 to {seed_max} degrees, got {:?}", sc.seed_half_width_deg));
    }
    non_negative("screen.lookup_separation_mm", sc.lookup_separation_mm)?;
    non_negative("screen.min_separation_mm", sc.min_separation_mm)?;
    let steps_max = crate::cli::params::MAX_SCREEN_REFINE_STEPS;
    if sc.refine_iterations > steps_max {
        return Err(format!("params.screen.refine_iterations is {}, at most {steps_max}", sc.refine_iterations));
    }
    if !(sc.contention == 0.0 || (1.0..=1000.0).contains(&sc.contention)) {
        return Err(format!("params.screen.contention must be 0 (every search from its site) or from 1 to 1000, got {:?}", sc.contention));
    }
    for (name, b) in [("screen.lift_bound", sc.lift_bound), ("widen.scan_bound", p.widen.scan_bound)] {
        if !(b == 0.0 || (1.0..=1000.0).contains(&b)) {
            return Err(format!("params.{name} must be 0 (no bound) or from 1 to 1000, got {b:?}"));
        }
    }
    non_negative("widen.ratio", p.widen.ratio)?;
    non_negative("widen.white_ratio", p.widen.white_ratio)?;
    for (name, x, max) in [("widen.white_min", p.widen.white_min, 2.0), ("widen.white_confidence", p.widen.white_confidence, 1.0)] {
        if !(0.0..=max).contains(&x) {
            return Err(format!("params.{name} must be from 0 to {max}, got {x:?}"));
        }
    }
    positive("widen.tolerance", p.widen.tolerance)?;
    non_negative("widen.separation_mm", p.widen.separation_mm)?;
    Ok(())
}

/// Every index of a stored recognition against the length it indexes.
fn check_recognition(r: &Recognition) -> Result<(), String> {
    let n_sides = r.estimates.len();
    // Two sides, and after the last-resort scan each side again with the touch's patch normal.
    if n_sides > 4 {
        return Err(format!("recognition.estimates has {n_sides} entries, at most 4 (two sides, each also with its patch normal)"));
    }
    for (ei, e) in r.estimates.iter().enumerate() {
        let at = |what: &str| format!("recognition.estimates[{ei}].{what} is not finite");
        if !e.contact.coords.iter().all(|x| x.is_finite()) {
            return Err(at("contact"));
        }
        if !(e.k1.is_finite() && e.k2.is_finite() && e.curvature_sigma.is_finite()) {
            return Err(at("k1, k2 or curvature_sigma"));
        }
    }
    for (name, b) in [("lift_bound_mm", r.lift_bound_mm), ("scan_bound_mm", r.scan_bound_mm)] {
        if let Some(b) = b
            && !(b.is_finite() && b > 0.0)
        {
            return Err(format!("recognition.{name} must be a positive distance, got {b:?}"));
        }
    }
    if let Some(name) = &r.recognized
        && r.model(name).is_none()
    {
        return Err(format!("recognition.recognized is `{name}` but no result of that name is stored"));
    }
    for (mi, m) in r.models.iter().enumerate() {
        let here = |what: String| format!("recognition.models[{mi}].{what}");
        if let Some(b) = m.best_search
            && b >= m.searches.len()
        {
            return Err(here(format!("best_search is {b} but that model has {} searches", m.searches.len())));
        }
        if !m.screening.is_empty() && m.screening.len() != m.candidates.len() {
            return Err(here(format!("screening has {} scores for {} candidates", m.screening.len(), m.candidates.len())));
        }
        for (ci, c) in m.candidates.iter().enumerate() {
            if usize::from(c.side) >= n_sides.max(1) {
                return Err(here(format!("candidates[{ci}].side is {} but the recognition has {n_sides} estimates", c.side)));
            }
        }
        for (si, s) in m.searches.iter().enumerate() {
            check_search(s, m.candidates.len(), n_sides).map_err(|what| here(format!("searches[{si}].{what}")))?;
        }
    }
    Ok(())
}

fn check_search(s: &SearchTrace, n_candidates: usize, n_sides: usize) -> Result<(), String> {
    if s.candidate_rank >= n_candidates {
        return Err(format!("candidate_rank is {} but that model has {n_candidates} candidates", s.candidate_rank));
    }
    if usize::from(s.candidate.side) >= n_sides.max(1) {
        return Err(format!("candidate.side is {} but the recognition has {n_sides} estimates", s.candidate.side));
    }
    check_pose(&s.registration).map_err(|what| format!("registration.{what}"))?;
    for (k, st) in s.steps.iter().enumerate() {
        let q = st.model_from_data.rotation.quaternion();
        if (q.norm() - 1.0).abs() > 1e-6 {
            return Err(format!("steps[{k}].model_from_data has a rotation that is not a unit quaternion (norm {})", q.norm()));
        }
    }
    Ok(())
}

fn check_pose(r: &Registration) -> Result<(), String> {
    let q = r.model_from_data.rotation.quaternion();
    if (q.norm() - 1.0).abs() > 1e-6 {
        return Err(format!("model_from_data has a rotation that is not a unit quaternion (norm {})", q.norm()));
    }
    if r.error < 0.0 {
        return Err(format!("error is negative ({})", r.error));
    }
    Ok(())
}
