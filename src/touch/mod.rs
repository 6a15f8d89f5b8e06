//! Touches: the data-curve file format, simulated touches, and estimation at the contact point.

pub mod estimate;
pub mod format;
pub mod simulate;

pub use estimate::{ContactEstimate, EstimateError, EstimateParams, estimate_coarsened, estimate_contact, noise_sigma};
pub use format::{Touch, TouchError, Truth};
