//! The one integration-test binary: each module proves one capability.

mod assets;
mod bad_inputs;
mod cache;
mod cancel;
mod cli_errors;
mod cli_json;
mod closed_form;
mod experiment;
mod hostile;
mod mesh;
mod mesh_formats;
mod multitouch;
mod open_set;
mod rerun_log;
mod scale;
mod support;
mod workbench;
