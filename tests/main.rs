//! The one integration-test binary: each module proves one capability.

mod bad_inputs;
mod closed_form;
mod experiment;
mod mesh;
mod mesh_formats;
mod open_set;
mod rerun_log;
mod support;
mod workbench;
