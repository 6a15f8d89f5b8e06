//! What the viewport shows: the layers drawn and how the surface is coloured. Plain data, saved
//! by sessions (`session.rs`) and driven by the workbench (`state.rs`).

use serde::{Deserialize, Serialize};

/// Which layers the viewport draws.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Layers {
    /// The model's surface.
    pub model: bool,
    /// Its lookup-table vertices, coloured by curvature.
    pub table: bool,
    /// The current lookup's candidates, ranked.
    pub candidates: bool,
    /// The data curves where they were touched (needs the truth of a simulated touch).
    pub touched: bool,
    /// The data curves registered at the current step.
    pub registered: bool,
    /// The descent path of the current search.
    pub path: bool,
    /// The estimated and true contact points.
    pub contact: bool,
    /// Axes and scale bar.
    pub axes: bool,
}

impl Default for Layers {
    fn default() -> Self {
        Layers { model: true, table: false, candidates: true, touched: true, registered: true, path: true, contact: true, axes: true }
    }
}

/// How the model surface is coloured.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
pub enum ColourBy {
    /// Plain grey.
    #[default]
    None,
    /// Larger principal curvature.
    K1,
    /// Smaller principal curvature.
    K2,
    /// Mean curvature.
    Mean,
    /// Gaussian curvature.
    Gaussian,
}

impl ColourBy {
    /// All choices, for the UI.
    pub const ALL: [ColourBy; 5] = [ColourBy::None, ColourBy::K1, ColourBy::K2, ColourBy::Mean, ColourBy::Gaussian];

    /// A label for the UI.
    pub fn label(self) -> &'static str {
        match self {
            ColourBy::None => "none",
            ColourBy::K1 => "k1",
            ColourBy::K2 => "k2",
            ColourBy::Mean => "mean",
            ColourBy::Gaussian => "Gaussian",
        }
    }

    /// The value of this measure for `(k1, k2)`.
    pub fn value(self, k1: f64, k2: f64) -> f64 {
        match self {
            ColourBy::None => 0.0,
            ColourBy::K1 => k1,
            ColourBy::K2 => k2,
            ColourBy::Mean => 0.5 * (k1 + k2),
            ColourBy::Gaussian => k1 * k2,
        }
    }
}
