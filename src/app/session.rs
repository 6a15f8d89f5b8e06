//! The workbench session file: everything needed to reopen the same view (database, touch,
//! parameters, results, camera, layers), versioned and written atomically.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::camera::OrbitCamera;
use super::state::{ColourBy, Layers};
use crate::recognition::{Recognition, RecognizeParams};
use crate::touch::simulate::SimulateParams;
use crate::touch::{Touch, Truth};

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
    /// Reads a session, checking format and version before anything else.
    pub fn read(path: &Path) -> Result<Session, SessionError> {
        let text = std::fs::read_to_string(path).map_err(|source| SessionError::Io { path: path.to_owned(), source })?;
        let v: serde_json::Value =
            serde_json::from_str(&text).map_err(|e| SessionError::Invalid { path: path.to_owned(), reason: e.to_string() })?;
        if v.get("format").and_then(|f| f.as_str()) != Some(SESSION_FORMAT) {
            return Err(SessionError::Invalid { path: path.to_owned(), reason: format!("missing `\"format\": \"{SESSION_FORMAT}\"`") });
        }
        let version = v.get("version").and_then(|x| x.as_u64()).unwrap_or(0) as u32;
        if version > SESSION_VERSION {
            return Err(SessionError::Newer { path: path.to_owned(), found: version });
        }
        let s: Session = serde_json::from_value(v).map_err(|e| SessionError::Invalid { path: path.to_owned(), reason: e.to_string() })?;
        if let Some(t) = &s.touch {
            t.to_touch(path)?;
        }
        Ok(s)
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
