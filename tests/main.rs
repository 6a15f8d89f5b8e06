//! The one integration-test binary: each module proves one capability.

mod bad_inputs;
mod closed_form;
mod experiment;
mod hostile;
mod mesh;
mod rerun_log;
mod support;
mod workbench;
