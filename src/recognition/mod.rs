//! Recognition: lookup tables, the superposition error, the local search, and recognition over
//! a database of models (method §3–§6).

pub mod cache;
pub mod confidence;
pub mod joint;
pub mod model;
pub mod propose;
pub mod recognize;
pub mod residuals;
pub mod rings;
pub mod search;
pub mod superposition;
pub mod table;

pub use confidence::ConfidenceParams;
pub use joint::{JointParams, JointRecognition, combine, extend, recognize_sequence};
pub use model::{Model, ModelError, ModelGeometry, TableParams, simulate_on_model};
pub use recognize::{
    ModelResult, ModelStatus, Progress, Recognition, RecognizeParams, Recognizer, ResultMemory, ScreenParams, ScreenedPoses, Sides,
    WidenParams, noise_floor_mm, recognize, recognize_with,
};
pub use search::{LocalSearch, SearchParams};
pub use table::{LookupParams, LookupTable, TableEntry};
