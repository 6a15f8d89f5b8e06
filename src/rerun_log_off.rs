//! The Rerun logger of a build without the `rerun` feature: the same interface, and a clear
//! error when a recording is asked for (`--rrd`, `--connect`, "Record to Rerun"). Everything
//! else (recognition, experiments, benchmarks) runs unchanged.

use std::path::Path;

use crate::recognition::joint::JointRecognition;
use crate::recognition::propose::Proposal;
use crate::recognition::{Model, Recognition};
use crate::touch::Touch;

/// The address `--connect` uses when given without one.
pub const DEFAULT_CONNECT_URL: &str = "rerun+http://127.0.0.1:9876/proxy";

/// A logger that records nothing (this build has no Rerun support).
pub struct Logger {
    _private: (),
}

impl Logger {
    /// A logger that does nothing.
    pub fn disabled() -> Logger {
        Logger { _private: () }
    }

    /// Disabled when neither a file nor a viewer is asked for; otherwise an error saying that
    /// this build cannot record.
    pub fn from_args(rrd: Option<&Path>, connect: Option<&str>, _app_id: &str) -> anyhow::Result<Logger> {
        let what = match (rrd, connect) {
            (None, None) => return Ok(Logger::disabled()),
            (Some(p), _) => format!("{}: cannot write a Rerun recording", p.display()),
            (None, Some(_)) => "--connect: cannot stream to a Rerun viewer".to_string(),
        };
        anyhow::bail!("{what}: this tactus was built without the `rerun` feature (rebuild with default features)")
    }

    /// Always false.
    pub fn is_enabled(&self) -> bool {
        false
    }

    /// Does nothing.
    pub fn log_models(&mut self, _models: &[Model]) {}

    /// Does nothing.
    pub fn log_recognition(&mut self, _touch_index: usize, _touch: &Touch, _models: &[Model], _r: &Recognition) {}

    /// Does nothing.
    pub fn log_joint(&mut self, _touch_index: usize, _touches: &[Touch], _j: &JointRecognition) {}

    /// Does nothing.
    pub fn log_proposal(&mut self, _touch_index: usize, _p: &Proposal) {}

    /// Nothing to flush.
    pub fn finish(self) -> anyhow::Result<()> {
        Ok(())
    }
}
