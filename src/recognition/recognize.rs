//! Recognition over a database (method §3): estimate the touch, look up candidates in every
//! model's table, run a local search from each, and rank the models by registration error.
//! A model whose table yields no candidate is rejected ("NC"). On meshes (ours, default) a wider
//! lookup is screened cheaply first and only the best few candidates get the full search
//! ([`ScreenParams`]); [`RecognizeParams::method`] is the method's recognition.

use std::borrow::Borrow;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::Instant;

use nalgebra::{Isometry3, Point3, UnitQuaternion};
use serde::{Deserialize, Serialize};

use super::confidence::{ConfidenceParams, model_precision_mm};
use super::model::{Model, ModelGeometry, SiteFrame};
use super::rings::{RING_ANGLES, RING_MU, RING_RADII_MM, SideRings};
use super::search::{LocalSearch, SearchParams, refine_pose_subset};
use super::superposition::{ClosedFormDistance, MeshDistance, Placement, far_order_of, rotation_of_frames, subset_error_below};
use super::table::{LookupParams, LookupSpeed, LookupTable, SideQuery, lookup_nearest_first};
use crate::touch::{ContactEstimate, EstimateError, EstimateParams, Touch, estimate_coarsened, noise_sigma};
use crate::trace::{Candidate, Registration, SearchStep, SearchTrace, Site};

/// Every knob of a recognition, with the method's defaults (see each field's type).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, Default)]
pub struct RecognizeParams {
    /// Estimation at the contact.
    pub estimate: EstimateParams,
    /// Candidate selection.
    pub lookup: LookupParams,
    /// Local search.
    pub search: SearchParams,
    /// Which normal orientations to try.
    pub sides: Sides,
    /// Cheap screening of the candidates before the local searches (ours).
    pub screen: ScreenParams,
    /// A second, wider pass when no model fits the touch to its noise (ours).
    #[serde(default)]
    pub widen: WidenParams,
    /// The open-set rule and the confidence's error model (ours).
    #[serde(default)]
    pub confidence: ConfidenceParams,
    /// Read every table entry in the lookups instead of only those whose `k1` is inside the
    /// box ([`crate::recognition::table::LookupTable::lookup_with`]: the same candidates; to
    /// measure the saving).
    #[serde(default)]
    pub lookup_every_entry: bool,
    /// Thin the lookups by comparing each candidate with every one kept before it instead of
    /// through a hash grid (the same candidates; to measure the saving).
    #[serde(default)]
    pub pairwise_thinning: bool,
    /// Sort every hit of a lookup's box before thinning it instead of growing prefixes as far
    /// as the thinning and the cap read (the same candidates; to measure the saving).
    #[serde(default)]
    pub full_sort_lookups: bool,
    /// Under a screening budget, look up every model on its own and cut the lookups to the
    /// budget instead of reading the tables nearest first across the models
    /// ([`crate::recognition::table::lookup_nearest_first`]: the same candidates; to measure
    /// the saving, and to count every candidate the budget leaves out).
    #[serde(default)]
    pub lookup_per_model: bool,
    /// Screen the candidates of one model one after the other instead of spreading them over
    /// the cores with the models (the same answers; to measure the saving).
    #[serde(default)]
    pub models_in_parallel_only: bool,
    /// Do not share the scan's stage-1 bound across a model's candidates ([`screen`]: the
    /// same answers; to measure the saving).
    #[serde(default)]
    pub unshared_scan_bound: bool,
    /// When the screening budget is lifted, run the first pass again over every model from
    /// the start instead of screening only the candidates the budget left out, in the models
    /// that lost some, and reusing the searches already run (the same answers; to measure the
    /// saving).
    #[serde(default)]
    pub lift_from_scratch: bool,
    /// Read a screened placement's rotation with nalgebra's iterative extraction of the nearest
    /// rotation instead of in closed form
    /// ([`crate::recognition::superposition::rotation_of_frames`]: the same rotation to
    /// rounding; to measure the saving).
    #[serde(default)]
    pub iterative_rotations: bool,
    /// Sort the touch's points farthest first again for every screened candidate instead of
    /// once per side of the screening (the same order; to measure the saving).
    #[serde(default)]
    pub far_order_per_candidate: bool,
}

/// The wider second pass (ours). The first pass looks up candidates near the touch's estimated
/// curvature; where the curves cross a feature smaller than they are long (a rim, a foot ring,
/// a flute), that estimate can miss every true location. The touch's own noise
/// ([`noise_floor_mm`]) says what error a right registration should reach: when even the best
/// model's error is above `ratio` times that floor, every model is searched again from a lookup
/// with the box widened to `tolerance`, and each model keeps the better of its two results.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct WidenParams {
    /// Widen when the best error exceeds this multiple of the noise floor (`0` = never).
    pub ratio: f64,
    /// Half-width of the widened curvature box, mm⁻¹.
    pub tolerance: f64,
    /// Lookup cap per side in the widened pass.
    pub candidates: usize,
    /// Lookup thinning in the widened pass, mm.
    pub separation_mm: f64,
    /// The last resort (ours): when even after widening the best error exceeds this multiple
    /// of the floor, every model's whole table is scanned regardless of curvature, thinned to
    /// `scan_separation_mm`, each entry screened over a full sweep of rotations (the touch's
    /// curvature and principal directions are not trusted: its curves may cross a crease or
    /// be too noisy). `0` = never.
    #[serde(default = "default_scan_ratio")]
    pub scan_ratio: f64,
    /// Table thinning of the scan, mm.
    #[serde(default = "default_scan_separation_mm")]
    pub scan_separation_mm: f64,
    /// Screened entries of the scan that get the rigid refinement before the final choice.
    #[serde(default = "default_scan_prefilter")]
    pub scan_prefilter: usize,
    /// Rotation step of the scan's screening sweep, degrees.
    #[serde(default = "default_scan_sweep_deg")]
    pub scan_sweep_deg: f64,
    /// Candidates per model that get the full search after the scan's screening.
    #[serde(default = "default_scan_keep")]
    pub scan_keep: usize,
    /// Place the scan's candidates with patch normals (the touch's and the model's, over the
    /// touch's span) instead of the normals at the contact and at the site.
    #[serde(default = "default_true")]
    pub scan_patch_normals: bool,
    /// The scan's best screened entries per model that are refined again on every data point
    /// before the `scan_keep` are chosen ([`ScreenParams::rescore`]).
    #[serde(default = "default_scan_rescore")]
    pub scan_rescore: usize,
    /// Scan only the models whose fit ratio before the scan is within this factor of the
    /// best one's, and those with no registration yet (`0` = scan every model).
    #[serde(default)]
    pub scan_within: f64,
    /// The scan's candidates are placed against a bound across the database: this many times
    /// the best error before the scan ([`ScreenParams::lift_bound`] is the lift's). A candidate
    /// none of whose swept rotations places the touch's screened points within it is neither
    /// refined nor searched. `0` (what sessions saved before it read back): no bound.
    #[serde(default)]
    pub scan_bound: f64,
    /// A best fit above a pass's trigger (the lift's and the scan's `scan_ratio`, the widened
    /// pass's `ratio`) but at most this multiple of its floor counts as at the floor when its
    /// residuals look like the sensor's noise (whiteness at least `white_min`,
    /// [`super::residuals`]): the floor and the error are estimated from the same few dozen
    /// points, so a right fit's ratio spreads by a tenth, while a wrong model's misfit changes
    /// slowly along the curves. `0` = the ratio alone (what sessions saved before it read
    /// back: their answers were computed so). The default, [`WHITE_RATIO`], is the threshold
    /// of "unknown" ([`ConfidenceParams::unknown_ratio`]): any fit that would be named.
    #[serde(default)]
    pub white_ratio: f64,
    /// The whiteness at which a fit's residuals count as the sensor's noise.
    #[serde(default = "default_white_min")]
    pub white_min: f64,
    /// ... and the probability its model must have ([`ConfidenceParams`]), by default the
    /// budget's [`ScreenParams::budget_confidence`], a clear answer: where the noise hides a
    /// wrong model's misfit, its residuals look white too, but other models then fit nearly as
    /// well.
    #[serde(default = "default_white_confidence")]
    pub white_confidence: f64,
}

/// The scan's bound across the database ([`WidenParams::scan_bound`]), times the best error
/// before the scan: off. The scan is there to find what the cheaper passes miss and its bound
/// has no undo; 10 moved a public touch's placement and gained little at 1,000 models
/// (EXPERIMENTS.md, "A bound across the database").
pub const DEFAULT_SCAN_BOUND: f64 = 0.0;

/// The default [`WidenParams::white_ratio`] (EXPERIMENTS.md, "A fit that looks like noise").
pub const WHITE_RATIO: f64 = 1.3;

fn default_white_min() -> f64 {
    0.85
}
fn default_white_confidence() -> f64 {
    default_budget_confidence()
}

fn is_zero(n: &usize) -> bool {
    *n == 0
}

fn default_true() -> bool {
    true
}

fn default_first_patch_side() -> u8 {
    2
}

fn default_scan_sweep_deg() -> f64 {
    15.0
}
fn default_scan_rescore() -> usize {
    64
}
fn default_scan_keep() -> usize {
    8
}

fn default_scan_ratio() -> f64 {
    1.12
}
fn default_scan_separation_mm() -> f64 {
    3.0
}
fn default_scan_prefilter() -> usize {
    800
}

impl Default for WidenParams {
    fn default() -> Self {
        WidenParams {
            ratio: 1.3,
            tolerance: 0.05,
            candidates: 400,
            separation_mm: 3.0,
            scan_ratio: default_scan_ratio(),
            scan_separation_mm: default_scan_separation_mm(),
            scan_prefilter: default_scan_prefilter(),
            scan_sweep_deg: default_scan_sweep_deg(),
            scan_keep: default_scan_keep(),
            scan_patch_normals: true,
            scan_rescore: default_scan_rescore(),
            scan_within: 0.0,
            scan_bound: DEFAULT_SCAN_BOUND,
            white_ratio: WHITE_RATIO,
            white_min: default_white_min(),
            white_confidence: default_white_confidence(),
        }
    }
}

impl WidenParams {
    /// Never widen (the method).
    pub fn off() -> WidenParams {
        WidenParams { ratio: 0.0, scan_ratio: 0.0, ..WidenParams::default() }
    }
}

/// The registration error a right model should reach on `touch`, mm: the mean distance to
/// the surface of noise of standard deviation `σ` ([`noise_sigma`]) per coordinate,
/// `√(2/π) σ` for Gaussian noise, less the share of the six pose parameters fitted to it,
/// `√(1 − 6/n)` for `n` points. `None` for a touch too short to tell.
pub fn noise_floor_mm(touch: &Touch) -> Option<f64> {
    let n = touch.n_points() as f64;
    let sigma = noise_sigma(touch)?;
    Some((2.0 / std::f64::consts::PI).sqrt() * sigma * (1.0 - 6.0 / n.max(7.0)).sqrt())
}

/// Screening of mesh candidates (ours): the lookup takes up to `candidates` entries per side,
/// spread at least `lookup_separation_mm` apart; each is scored by the error of a subset of the
/// data points at the seeded (or, where umbilic, a coarse sweep of) rotation after a short rigid
/// refinement, and only the best `keep` per model get the full local search. `keep = 0`
/// searches every candidate of the plain lookup (the method). Closed forms are never screened.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ScreenParams {
    /// Candidates per model that get the full local search (`0` = all, the method).
    pub keep: usize,
    /// Lookup cap per side when screening (replaces `LookupParams::max_candidates` on meshes).
    pub candidates: usize,
    /// Lookup thinning when screening, mm, capped at the estimate's radius of curvature
    /// `1 / max(|k1|, |k2|)` (replaces `LookupParams::min_separation_mm` on meshes).
    pub lookup_separation_mm: f64,
    /// Every `stride`-th data point enters the screening score.
    pub stride: usize,
    /// Screening rotations: offsets `0, ±step, …, ±half_width` around each seed, degrees.
    pub seed_step_deg: f64,
    /// Half-width of those offsets, degrees.
    pub seed_half_width_deg: f64,
    /// Rotation step of the screening sweep where the seed is not trusted (umbilic), degrees.
    pub sweep_step_deg: f64,
    /// A kept candidate closer than this (mm) to a better-screened kept one of the same side is
    /// skipped (`0` = keep all).
    pub min_separation_mm: f64,
    /// Rigid refinement iterations (on the screened points) from the best screening rotation
    /// before scoring (`0` = score the placement as is).
    pub refine_iterations: usize,
    /// Only the best `prefilter` candidates by the unrefined score get that refinement (`0` =
    /// all); the others keep their unrefined score.
    pub prefilter: usize,
    /// Sweep the rotations of every candidate instead of seeding them from the principal
    /// directions (the last-resort scan sets it).
    #[serde(default)]
    pub always_sweep: bool,
    /// Candidates of the patch-normal estimates (sides from `first_patch_side` on, the scan's)
    /// are placed with the model's patch normal over this radius, mm, instead of the site's own
    /// normal ([`Model::patch_frame_at`]; the scan sets it).
    #[serde(default)]
    pub patch_radius_mm: f64,
    /// The first side whose estimate has the touch's patch normal: the scan appends one such
    /// estimate per side, so 2 with both sides and 1 with the convex side alone.
    #[serde(default = "default_first_patch_side")]
    pub first_patch_side: u8,
    /// Start each full search from its candidate's best screened pose instead of a new rotation
    /// search at the site (the scan sets it: its placements are swept, not seeded).
    #[serde(default)]
    pub start_from_screened: bool,
    /// Searches by contention (ours, issue 11): every chosen candidate of a pass is searched
    /// from its best screened pose first (the rigid refinement alone, without the rotation
    /// search at its site), and the models whose best fit is then within `contention` times
    /// the best model's have their candidates searched from the site too, both searches kept
    /// ([`SearchTrace::contended`]). A model farther off keeps its
    /// searches from the screened pose: it cannot be named, and those searches cost about a
    /// third. `0` (what sessions saved before it read back): every search from the site, as
    /// `start_from_screened` leaves it (EXPERIMENTS.md, "Searches by contention").
    #[serde(default)]
    pub contention: f64,
    /// The best `rescore` candidates after the subset refinement are refined again on every
    /// data point and chosen by that full score (`0` = choose by the subset score). A subset of
    /// a noisy touch can be fitted by a wrong placement: at ±0.3 mm a 16-point score ranks
    /// placements 15 mm off above the true one (EXPERIMENTS.md, the scan).
    #[serde(default)]
    pub rescore: usize,
    /// Screened candidates over the whole database in the first pass (ours, the method's
    /// geometric hashing across models): the nearest to the touch's curvature first, whichever
    /// model they belong to, so each model keeps a prefix of its lookup (`0` = every model
    /// keeps its own lookup). When that pass fits nothing to the floor it runs again without
    /// the budget, and so does one whose answer is not clear (`budget_confidence`); the widened
    /// pass and the last-resort scan have none.
    #[serde(default)]
    pub budget: usize,
    /// The budgeted first pass is also run again when its most probable model has less than
    /// this probability ([`ConfidenceParams`]).
    #[serde(default = "default_budget_confidence")]
    pub budget_confidence: f64,
    /// A budget that is lifted grows by this factor at a time, each step screening only the
    /// candidates it adds, and stops at the first step whose answer fits to the floor and is
    /// clear, as the budget's own is judged, or that lowers no model's error below the best
    /// before it while the best fit is at the floor; `0` or
    /// `1` (the default, and what sessions saved before it read back): straight to every
    /// model's whole lookup (EXPERIMENTS.md, "A lifted budget that grows").
    #[serde(default)]
    pub lift_growth: usize,
    /// The winner is searched again from this many of its best-screened candidates that lie
    /// farther than [`LOCATION_DETERMINED_MM`] from its best placement and were not searched
    /// ([`ModelResult::location_spread_mm`] then sees a placement elsewhere that fits as well,
    /// such as the same feature repeated on the part, which the slack of one placement cannot
    /// show). `0`: none, what sessions saved before it read back ([`DEFAULT_ALTERNATIVES`]).
    #[serde(default)]
    pub alternatives: usize,
    /// The budgeted first pass chooses its candidates by height rings ([`super::rings`]): each
    /// screened model's lookup on each side in a box of `ring_box_scale × σ` (wider than the
    /// lookup's own), at most `ring_candidates` per side and thinned as the first pass thins,
    /// every candidate scored by [`SideRings::score`], and the budget's `budget` best scores
    /// across the database kept. `0` (the default, [`DEFAULT_RING_BOX_SCALE`], and what
    /// sessions saved before it read back), or a touch too short to sample the rings: the
    /// budget keeps the candidates nearest in curvature.
    #[serde(default)]
    pub ring_box_scale: f64,
    /// See `ring_box_scale` ([`RING_CANDIDATES_MEASURED`], also what sessions saved before
    /// read back); `0` turns the retrieval by rings off. A lifted budget screens every model's
    /// own lookup in full, not the wider box.
    #[serde(default = "default_ring_candidates")]
    pub ring_candidates: usize,
    /// A lifted budget's candidates are placed against a bound across the database (ours,
    /// issue 11): `lift_bound` times the best error any model has reached before the lift. A
    /// candidate none of whose screened rotations places the touch's screened points within it
    /// (the sums stop as soon as they cannot) is cut: neither refined nor searched. A model
    /// all of whose new candidates are cut keeps its first pass's result. `0` (what sessions
    /// saved before it read back): no bound (EXPERIMENTS.md, "A bound across the database for
    /// the lift and the scan").
    #[serde(default)]
    pub lift_bound: f64,
    /// The bound across the database that this pass places its new candidates against, mm
    /// (`0` = none): set by a lift from [`ScreenParams::lift_bound`] and by the scan from
    /// [`WidenParams::scan_bound`], never stored.
    #[serde(skip)]
    pub bound_mm: f64,
}

fn default_ring_candidates() -> usize {
    RING_CANDIDATES_MEASURED
}

fn default_budget_confidence() -> f64 {
    0.9
}

/// The first pass's screening budget over the whole database ([`ScreenParams::budget`]):
/// about a quarter of what 18 models' lookups hold (EXPERIMENTS.md, "The screening budget").
pub const DEFAULT_SCREEN_BUDGET: usize = 800;

/// How fast a lifted budget grows ([`ScreenParams::lift_growth`]): not at all, straight to
/// every lookup in full. A growth of 2 halves the lifted touches' time on 18 models and more
/// on 1,000, but at the cost of some answers (EXPERIMENTS.md, "A lifted budget that grows").
pub const DEFAULT_LIFT_GROWTH: usize = 0;

/// The lift's bound across the database ([`ScreenParams::lift_bound`]), times the best error
/// before the lift: 3, chosen on our own touches (2 lost right answers; EXPERIMENTS.md, "A
/// bound across the database").
pub const DEFAULT_LIFT_BOUND: f64 = 3.0;

/// The contention of the searches ([`ScreenParams::contention`]): the models within twice the
/// best fit are searched from their candidates' sites too.
pub const DEFAULT_CONTENTION: f64 = 2.0;

/// The winner's alternative searches ([`ScreenParams::alternatives`]): two, chosen on our own
/// touches (they find every placement as good elsewhere that four and eight find, and flag no
/// located answer that those do; EXPERIMENTS.md, "A placement elsewhere that fits as well").
pub const DEFAULT_ALTERNATIVES: usize = 2;

/// The box of the first pass's retrieval by height rings, in the touch's curvature uncertainty
/// σ ([`ScreenParams::ring_box_scale`]): off. Ten (against the lookup's three, with
/// [`RING_CANDIDATES_MEASURED`] per side) brings more true sites into the budget, but on our own
/// touches it lifted as many budgets as the curvature's order and made the touches that do
/// not lift slower (EXPERIMENTS.md, "The first pass by height rings").
pub const DEFAULT_RING_BOX_SCALE: f64 = 0.0;

/// The box a retrieval by rings was measured with (`--ring-box-scale`).
pub const RING_BOX_SCALE_MEASURED: f64 = 10.0;

/// Candidates per side and model the retrieval by rings scores ([`ScreenParams::ring_candidates`]).
pub const RING_CANDIDATES_MEASURED: usize = 1000;

impl Default for ScreenParams {
    fn default() -> Self {
        ScreenParams {
            keep: 4,
            candidates: 250,
            lookup_separation_mm: 2.5,
            stride: 4,
            seed_step_deg: 10.0,
            seed_half_width_deg: 0.0,
            sweep_step_deg: 30.0,
            min_separation_mm: 1.0,
            refine_iterations: 3,
            prefilter: 0,
            always_sweep: false,
            patch_radius_mm: 0.0,
            first_patch_side: default_first_patch_side(),
            start_from_screened: false,
            contention: DEFAULT_CONTENTION,
            rescore: 0,
            budget: DEFAULT_SCREEN_BUDGET,
            budget_confidence: default_budget_confidence(),
            lift_growth: DEFAULT_LIFT_GROWTH,
            alternatives: DEFAULT_ALTERNATIVES,
            ring_box_scale: DEFAULT_RING_BOX_SCALE,
            ring_candidates: RING_CANDIDATES_MEASURED,
            lift_bound: DEFAULT_LIFT_BOUND,
            bound_mm: 0.0,
        }
    }
}

impl ScreenParams {
    /// No screening: every candidate is searched (the method).
    pub fn off() -> ScreenParams {
        ScreenParams { keep: 0, ..ScreenParams::default() }
    }

    /// Whether a pass's searches start from their candidates' screened poses: the scan's
    /// (`start_from_screened`), or by contention.
    fn searches_from_screened(&self) -> bool {
        self.start_from_screened || self.contention > 0.0
    }
}

impl RecognizeParams {
    /// The method's recognition (method §3–§6): every lookup candidate (τ box, capped) gets
    /// the full rotation sweep and the greedy descent, no screening, no rigid refinement.
    pub fn method() -> RecognizeParams {
        RecognizeParams {
            estimate: EstimateParams::method(),
            search: SearchParams::method(),
            screen: ScreenParams::off(),
            widen: WidenParams::off(),
            confidence: ConfidenceParams::always_name(),
            ..RecognizeParams::default()
        }
    }
}

/// Which orientation(s) of the data normal recognition tries.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
pub enum Sides {
    /// Only the convex-side orientation (method §2 default).
    Convex,
    /// Both: the touch alone cannot tell the side on saddles and concave patches (ours).
    #[default]
    Both,
}

/// Outcome for one model.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum ModelStatus {
    /// Registered.
    Ok,
    /// The lookup found nothing ("NC").
    NoCandidates,
    /// Stopped before every search finished.
    Cancelled,
}

/// Recognition of a touch against one model.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct ModelResult {
    /// The model's name.
    pub name: String,
    /// What happened.
    pub status: ModelStatus,
    /// The lookup's candidates, both sides, ranked.
    pub candidates: Vec<Candidate>,
    /// One local search per searched candidate (all of them, or those kept by the screening),
    /// in candidate order, then the winner's alternative searches ([`ScreenParams::alternatives`]);
    /// `candidate_rank` indexes `candidates`.
    pub searches: Vec<SearchTrace>,
    /// The screening score of each candidate (mean distance of the screened points, mm), in
    /// candidate order; empty when screening is off. ∞ where a candidate was not scored to the
    /// end (no frame at its site, or cut by the scan's shared bound); a session stores it as
    /// `null`, since JSON has no infinity.
    #[serde(with = "crate::io::infinite_as_null_seq")]
    pub screening: Vec<f64>,
    /// Distance queries spent on the screening.
    pub screening_evaluations: u64,
    /// Distance queries spent on this model's screening by the recognition's other passes
    /// (a budgeted pass before its lift, a pass whose result was not kept).
    #[serde(default)]
    pub other_screening_evaluations: u64,
    /// The same for its local searches (a reused search counted once), the queries that
    /// measured a closed form's registrations again by the closest point, and those of the
    /// winner's [`ModelResult::slack_mm`].
    #[serde(default)]
    pub other_search_evaluations: u64,
    /// Index into `searches` of the best one.
    pub best_search: Option<usize>,
    /// Seconds spent in the lookup.
    pub lookup_secs: f64,
    /// Seconds spent screening the candidates (meshes; 0 when not screened).
    #[serde(default)]
    pub screening_secs: f64,
    /// Seconds spent in the local searches.
    pub search_secs: f64,
    /// Whether this result comes from the widened pass ([`WidenParams`]).
    #[serde(default)]
    pub widened: bool,
    /// Whether the last-resort scan searched this model ([`WidenParams::scan_within`]).
    #[serde(default)]
    pub scanned: bool,
    /// Lookup candidates left out because nearer ones of the whole database filled the
    /// screening budget ([`ScreenParams::budget`]; 0 without one), or fewer: a lower bound.
    /// The lookup nearest first across the models ranks no further than the budget's cut and
    /// counts one for each side that would have kept more; the lookups per model
    /// ([`RecognizeParams::lookup_per_model`]) count them all. Either way it is 0 exactly when
    /// the budget cut nothing of this model.
    #[serde(default)]
    pub over_budget: usize,
    /// The error a right registration onto this model should reach on this touch, mm: the
    /// touch's noise floor, at least the model's own precision
    /// ([`super::confidence::model_precision_mm`]).
    #[serde(default)]
    pub floor_mm: Option<f64>,
    /// Probability that this model is the touched object ([`ConfidenceParams`]).
    #[serde(default)]
    pub confidence: f64,
    /// How far the best registration's contact can move, mm, along the rigid motion the touch
    /// constrains least before the fit worsens by the tie margin
    /// ([`crate::recognition::joint::slack_mm`] at [`INDISTINGUISHABLE_FRACTION`] of the floor,
    /// at most the model's size): large where the touch leaves a motion free (a sphere, a
    /// cylinder, a surface of revolution turning on its axis), which the searches, ending
    /// where they started, cannot show. Measured for the winner only; `None` for the others
    /// and in sessions saved before it.
    #[serde(default)]
    pub slack_mm: Option<f64>,
    /// The whiteness of the best registration's residuals along the curves
    /// ([`super::residuals::residual_whiteness`]: about 1 when they look like the sensor's
    /// noise, below it when a smooth misfit dominates them). Measured for the winner only;
    /// `None` for the others and in sessions saved before it.
    #[serde(default)]
    pub whiteness: Option<f64>,
    /// Candidates of a lift or the scan cut by its bound across the database
    /// ([`ScreenParams::lift_bound`], [`WidenParams::scan_bound`]): looked up, placed at their
    /// screened rotations, and neither refined nor searched.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub cut_by_bound: usize,
    /// Each candidate's best screened pose (data → model), in candidate order; empty when the
    /// screening was off. Not kept in sessions: joint recognition of several touches
    /// ([`crate::recognition::joint`]) draws its hypotheses from them.
    #[serde(skip)]
    pub screened_poses: ScreenedPoses,
}

/// Each candidate's best screened pose, where it has one ([`ModelResult::screened_poses`]):
/// only those poses are stored, with their candidates' indices. The last-resort scan screens
/// to the end only the best few hundred of a model's thousands of candidates, so most have
/// none, and a pose of every candidate (`Option<Isometry3<f64>>`, 64 bytes) made the largest
/// part of a scanned touch's results.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ScreenedPoses {
    /// How many candidates (with a pose or not).
    len: usize,
    /// The candidates with a pose, ascending.
    at: Vec<u32>,
    /// Their poses, in the same order.
    poses: Vec<Isometry3<f64>>,
}

impl ScreenedPoses {
    /// The poses of `dense`, one per candidate in candidate order.
    pub fn of(dense: &[Option<Isometry3<f64>>]) -> ScreenedPoses {
        let n = dense.iter().filter(|p| p.is_some()).count();
        let (mut at, mut poses) = (Vec::with_capacity(n), Vec::with_capacity(n));
        for (i, p) in dense.iter().enumerate() {
            if let Some(p) = p {
                at.push(i as u32);
                poses.push(*p);
            }
        }
        ScreenedPoses { len: dense.len(), at, poses }
    }

    /// Candidate `i`'s pose: `None` where it has none or there is no candidate `i`.
    pub fn get(&self, i: usize) -> Option<Isometry3<f64>> {
        let k = self.at.binary_search(&u32::try_from(i).ok()?).ok()?;
        Some(self.poses[k])
    }

    /// How many candidates there are, with a pose or not (0 when the screening was off).
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether there is no candidate (the screening was off).
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// One entry per candidate, in candidate order.
    pub fn dense(&self) -> Vec<Option<Isometry3<f64>>> {
        let mut v = vec![None; self.len];
        for (&i, p) in self.at.iter().zip(&self.poses) {
            v[i as usize] = Some(*p);
        }
        v
    }

    /// The bytes it holds on the heap.
    pub fn heap_bytes(&self) -> usize {
        self.at.capacity() * std::mem::size_of::<u32>() + self.poses.capacity() * std::mem::size_of::<Isometry3<f64>>()
    }
}

impl ModelResult {
    /// This model's error over its floor ([`ModelResult::floor_mm`]): near 1 when it fits the
    /// touch as well as the noise allows.
    pub fn fit_ratio(&self) -> Option<f64> {
        Some(self.error()? / self.floor_mm?.max(1e-300))
    }

    /// The best registration, if any.
    pub fn best(&self) -> Option<&Registration> {
        self.best_search.map(|i| &self.searches[i].registration)
    }

    /// The registration error, mm, if registered.
    pub fn error(&self) -> Option<f64> {
        self.best().map(|r| r.error)
    }

    /// How far apart the placements are that fit as well as the best one (ours, METHOD §7: a
    /// result should say when the location is not determined): the largest distance, mm, from
    /// the best registration's contact to that of any other search whose error is within
    /// `tolerance_mm` of the best. `0` with a single such search; `None` when unregistered.
    pub fn location_spread_mm(&self, tolerance_mm: f64) -> Option<f64> {
        let best = self.best()?;
        Some(
            self.searches
                .iter()
                .map(|s| &s.registration)
                .filter(|r| r.error.is_finite() && r.error <= best.error + tolerance_mm)
                .map(|r| (r.contact_model - best.contact_model).norm())
                .fold(0.0, f64::max),
        )
    }

    /// Whether this model has no candidate only because the screening budget went to nearer
    /// ones of other models ([`ScreenParams::budget`]), not because its table lacks the
    /// touch's curvature.
    pub fn left_out_by_budget(&self) -> bool {
        self.status == ModelStatus::NoCandidates && self.over_budget > 0
    }

    /// The candidates screened, whether the budget cut some and how many the bound across the
    /// database cut: `"12"`, `"12 of more"` or `"12 of more, 7 cut"`.
    pub fn candidates_text(&self) -> String {
        let n = if self.over_budget > 0 { format!("{} of more", self.candidates.len()) } else { self.candidates.len().to_string() };
        if self.cut_by_bound > 0 { format!("{n}, {} cut", self.cut_by_bound) } else { n }
    }

    /// Distance queries spent on this model, by every pass of the recognition.
    pub fn evaluations(&self) -> u64 {
        self.screening_evaluations
            + self.other_screening_evaluations
            + self.other_search_evaluations
            + self.searches.iter().map(SearchTrace::evaluations).sum::<u64>()
    }

    /// Distance queries spent on this model's screening, by every pass.
    pub fn all_screening_evaluations(&self) -> u64 {
        self.screening_evaluations + self.other_screening_evaluations
    }

    /// The bytes this result holds on the heap, by what holds them (the lists' capacities).
    pub fn memory(&self) -> ResultMemory {
        use std::mem::size_of;
        let steps = |t: &SearchTrace| {
            t.steps.capacity() * size_of::<SearchStep>()
                + t.steps.iter().map(|s| s.theta_profile.capacity() * size_of::<(f64, f64)>()).sum::<usize>()
        };
        ResultMemory {
            candidates: self.candidates.capacity() * size_of::<Candidate>() + self.name.capacity(),
            screening: self.screening.capacity() * size_of::<f64>() + self.screened_poses.heap_bytes(),
            searches: self.searches.capacity() * size_of::<SearchTrace>() + self.searches.iter().map(steps).sum::<usize>(),
        }
    }
}

/// What a recognition's results hold on the heap ([`ModelResult::memory`],
/// [`Recognition::memory`]), bytes: what a touch costs in memory beyond the models.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ResultMemory {
    /// The lookup's candidates (and the model's name).
    pub candidates: usize,
    /// The screening's scores and screened poses, one of each per candidate.
    pub screening: usize,
    /// The local searches' traces: their steps and rotation profiles.
    pub searches: usize,
}

impl ResultMemory {
    /// Every part together.
    pub fn total(&self) -> usize {
        self.candidates + self.screening + self.searches
    }
}

impl std::ops::Add for ResultMemory {
    type Output = ResultMemory;
    fn add(self, o: ResultMemory) -> ResultMemory {
        ResultMemory {
            candidates: self.candidates + o.candidates,
            screening: self.screening + o.screening,
            searches: self.searches + o.searches,
        }
    }
}

/// Recognition of one touch against a database.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Recognition {
    /// The touch's local geometry, convex side, and the flipped one when both were tried; when
    /// the scan ran, the same again re-framed on the touch's patch normal (candidates' sides
    /// index this list).
    pub estimates: Vec<ContactEstimate>,
    /// Per model, ranked best first (NC last).
    pub models: Vec<ModelResult>,
    /// The recognized model's name, `None` when every model was rejected.
    pub recognized: Option<String>,
    /// Wall-clock seconds.
    pub seconds: f64,
    /// The error a right model should reach on this touch ([`noise_floor_mm`]), mm.
    #[serde(default)]
    pub noise_floor_mm: Option<f64>,
    /// Whether the widened pass ran ([`WidenParams`]).
    #[serde(default)]
    pub widened: bool,
    /// Whether the last-resort scan of every table ran ([`WidenParams::scan_ratio`]).
    #[serde(default)]
    pub scanned: bool,
    /// Whether a budgeted first pass ([`ScreenParams::budget`]) fitted nothing to the floor,
    /// or named no model clearly, and was run again over every model's whole lookup.
    #[serde(default)]
    pub budget_lifted: bool,
    /// The budget the lift stopped at ([`ScreenParams::lift_growth`]): `0` when every lookup
    /// was screened in full (or nothing was lifted).
    #[serde(default)]
    pub lift_budget: usize,
    /// Whether the lift stopped short of the full lookups because its last step found no
    /// better fit (rather than because the answer was clear).
    #[serde(default)]
    pub lift_unchanged: bool,
    /// Whether the budgeted first pass chose its candidates by height rings
    /// ([`ScreenParams::ring_box_scale`]) rather than nearest in curvature.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub budget_by_rings: bool,
    /// Whether the best fit stood above the wider passes' trigger but counted as at the floor
    /// because its residuals look like the sensor's noise ([`WidenParams::white_ratio`]), so
    /// that the passes it would have set off did not run.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub spared_by_whiteness: bool,
    /// The lift's bound across the database, mm ([`ScreenParams::lift_bound`] times the best
    /// error before the lift), when it had one; the candidates it cut are each model's
    /// [`ModelResult::cut_by_bound`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lift_bound_mm: Option<f64>,
    /// How many candidates the lift's bound cut, over every model.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub lift_cut_by_bound: usize,
    /// Whether the lift with its bound ended above the floor, so that the candidates the bound
    /// cut were screened after all (and searched where chosen) before the wider passes.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub lift_bound_undone: bool,
    /// The scan's bound across the database, mm ([`WidenParams::scan_bound`] times the best
    /// error before the scan), when it had one; it cut the rest of [`Recognition::cut_by_bound`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scan_bound_mm: Option<f64>,
    /// Why no model is named, in words, when the answer is unknown (nothing fits the touch
    /// within its noise, every lookup came back empty, or the recognition was cancelled).
    #[serde(default)]
    pub unknown: Option<String>,
    /// Probability that the answer is right: that the named model was touched, or, for an
    /// unknown answer, that the touched object is not in the database ([`ConfidenceParams`]).
    #[serde(default)]
    pub confidence: f64,
    /// Probability that the touched object is none of the models.
    #[serde(default)]
    pub p_unknown: f64,
    /// How many samples of the touch's curves each point it was recognized on stands for, the
    /// most over its curves (the stride of [`Touch::coarsened`], each point a local fit over
    /// that many): `1` for a touch within
    /// [`crate::touch::EstimateParams::max_points_per_curve`] (`0` in sessions from before).
    #[serde(default)]
    pub averaged: usize,
}

impl Recognition {
    /// What the results of every model hold on the heap ([`ModelResult::memory`]).
    pub fn memory(&self) -> ResultMemory {
        self.models.iter().map(ModelResult::memory).fold(ResultMemory::default(), |a, b| a + b)
    }

    /// The result for a model by name.
    pub fn model(&self, name: &str) -> Option<&ModelResult> {
        self.models.iter().find(|m| m.name == name)
    }

    /// The winning registration.
    pub fn best(&self) -> Option<&Registration> {
        self.models.first().and_then(ModelResult::best)
    }

    /// The best-fitting model's error over its floor ([`ModelResult::fit_ratio`]): near 1 when
    /// the touch fits the model as well as its noise allows, well above 1 when no model
    /// explains it.
    pub fn fit_ratio(&self) -> Option<f64> {
        self.models.first()?.fit_ratio()
    }

    /// The best-fitting model's floor, mm ([`ModelResult::floor_mm`]).
    pub fn floor_mm(&self) -> Option<f64> {
        self.models.first()?.floor_mm.or(self.noise_floor_mm)
    }

    /// Errors closer than this to the best one cannot be told apart on this touch, mm: a
    /// fraction [`INDISTINGUISHABLE_FRACTION`] of the floor (of the best error when the
    /// touch is too short to estimate its noise). `None` when nothing registered.
    pub fn indistinguishable_mm(&self) -> Option<f64> {
        let scale = self.floor_mm().or_else(|| self.models.first()?.error())?;
        Some(INDISTINGUISHABLE_FRACTION * scale)
    }

    /// The other models whose error is within [`Recognition::indistinguishable_mm`] of the
    /// winner's: the touch fits them as well, so the decision between them is a coin toss.
    pub fn tied_with(&self) -> Vec<&str> {
        tied_with_first(self.models.iter().map(|m| (m.name.as_str(), m.error())), self.indistinguishable_mm())
    }

    /// How far apart the winner's equally good placements are, mm: its
    /// [`ModelResult::location_spread_mm`] at [`Recognition::indistinguishable_mm`] (other
    /// searches that fit as well), or its [`ModelResult::slack_mm`] (a motion the touch leaves
    /// free), whichever is larger.
    pub fn location_spread_mm(&self) -> Option<f64> {
        let winner = self.models.first()?;
        Some(winner.location_spread_mm(self.indistinguishable_mm()?)?.max(winner.slack_mm.unwrap_or(0.0)))
    }

    /// Whether the winner's contact is determined: no placement as good lies farther than
    /// [`LOCATION_DETERMINED_MM`] from it (a sphere, a cylinder or a surface of revolution
    /// leaves it undetermined). `None` when nothing registered.
    pub fn location_determined(&self) -> Option<bool> {
        Some(self.location_spread_mm()? <= LOCATION_DETERMINED_MM)
    }

    /// Candidates the lift's and the scan's bounds across the database cut, over every model.
    pub fn cut_by_bound(&self) -> usize {
        // Saturating: a session's counts are only checked to be numbers.
        self.models.iter().fold(0, |n, m| n.saturating_add(m.cut_by_bound))
    }

    /// The lift's bound, as the verdict's lift line ends: how many candidates it cut.
    fn lift_bound_text(&self) -> String {
        match self.lift_bound_mm {
            Some(_) if self.lift_bound_undone => {
                "; the lift under its bound across the database ended above the floor, so the candidates the bound cut were screened after all".to_string()
            }
            Some(b) => bound_text(b, self.lift_cut_by_bound),
            None => String::new(),
        }
    }

    /// What the ranking means, one sentence per line: how well the winner fits against the
    /// touch's noise, which models it cannot be told apart from, whether the contact is
    /// determined. Shared by the command line, the workbench and the Rerun log.
    pub fn verdict(&self) -> Vec<String> {
        let mut out = Vec::new();
        match (&self.recognized, &self.unknown) {
            (Some(name), _) => out.push(format!("answer: {name}, confidence {:.3}", self.confidence)),
            (None, Some(why)) => out.push(format!("answer: unknown, {why} (confidence {:.3})", self.confidence)),
            (None, None) => {}
        }
        if let (Some(floor), Some(ratio)) = (self.floor_mm(), self.fit_ratio()) {
            // Sessions from before the scan chose its models mark none of them.
            let scanned = self.models.iter().filter(|m| m.scanned).count();
            let pass = if self.scanned && (scanned == 0 || scanned == self.models.len()) {
                " (every table scanned: the curvature lookups fitted nothing to the noise)".to_string()
            } else if self.scanned {
                format!(
                    " (the tables of {scanned} of {} models scanned: the curvature lookups fitted nothing to the noise, and the others fitted much worse than the best)",
                    self.models.len()
                )
            } else if self.widened {
                " (lookup widened: the first pass fitted nothing to the noise)".to_string()
            } else {
                String::new()
            };
            let pass = match self.scan_bound_mm {
                Some(b) if self.scanned => format!("{pass}{}", bound_text(b, self.cut_by_bound().saturating_sub(self.lift_cut_by_bound))),
                _ => pass,
            };
            let white = match self.models.first().and_then(|m| m.whiteness) {
                Some(x) if self.spared_by_whiteness => {
                    format!(
                        "; above the trigger, but its residuals look like the sensor's noise (whiteness {x:.2}), so the passes its ratio sets off did not run"
                    )
                }
                _ => String::new(),
            };
            out.push(format!(
                "fit: error {ratio:.2} × the noise floor {floor:.4} mm{}{pass}{white}",
                self.models.first().map_or(String::new(), |m| format!(" ({})", m.name)),
            ));
        }
        let over: Vec<&ModelResult> = self.models.iter().filter(|m| m.over_budget > 0).collect();
        let (chosen, better) = if self.budget_by_rings {
            ("candidates best matched by their height rings", "better-matching ones")
        } else {
            ("nearest candidates", "nearer ones")
        };
        if self.budget_lifted && self.lift_budget > 0 {
            out.push(format!(
                "budget: the {chosen} over the database fitted nothing to the floor or named no model clearly, so the budget grew to the {} {}, {}{}",
                if self.budget_by_rings { "best-matching" } else { "nearest" },
                self.lift_budget,
                if self.lift_unchanged { "whose step found no better fit" } else { "where the answer was clear" },
                self.lift_bound_text()
            ));
        } else if self.budget_lifted {
            out.push(format!(
                "budget: the {chosen} over the database fitted nothing to the floor or named no model clearly, so every lookup was screened in full{}",
                self.lift_bound_text()
            ));
        } else if !over.is_empty() {
            let none = match over.iter().filter(|m| m.candidates.is_empty()).count() {
                0 => "every model kept some".to_string(),
                1 => "1 model kept none".to_string(),
                k => format!("{k} models kept none"),
            };
            out.push(format!(
                "budget: {} of {} models left candidates unscreened for {better} elsewhere in the database; {none}",
                over.len(),
                self.models.len()
            ));
        }
        let tied = self.tied_with();
        if !tied.is_empty() {
            out.push(format!("tied: {} fit as well within the noise; one touch cannot tell them apart", tied.join(", ")));
        }
        let slack = self.models.first().and_then(|m| m.slack_mm).unwrap_or(0.0);
        match (self.location_determined(), self.location_spread_mm()) {
            (Some(false), Some(spread)) if slack >= spread => out.push(format!(
                "location: not determined, the touch fits as well with its contact moved {spread:.1} mm along a motion it leaves nearly free"
            )),
            (Some(false), Some(spread)) => out.push(format!("location: not determined, equally good placements {spread:.1} mm apart")),
            (Some(true), _) => out.push("location: no equally good placement found elsewhere".to_string()),
            _ => {}
        }
        if self.averaged > 1 {
            out.push(format!(
                "touch: densely sampled, averaged {} samples to a point before the estimate and the registration",
                self.averaged
            ));
        }
        out
    }

    /// Ratio of the runner-up's error over the winner's (≥ 1), a margin of the decision.
    pub fn margin(&self) -> Option<f64> {
        let a = self.models.first()?.error()?;
        let b = self.models.get(1)?.error()?;
        Some(b / a.max(1e-300))
    }
}

/// The order of a ranking: registered models by error, best first, then the others by name.
pub(crate) fn best_first(a: (Option<f64>, &str), b: (Option<f64>, &str)) -> std::cmp::Ordering {
    match (a.0, b.0) {
        (Some(x), Some(y)) => x.total_cmp(&y),
        (Some(_), None) => std::cmp::Ordering::Less,
        (None, Some(_)) => std::cmp::Ordering::Greater,
        (None, None) => a.1.cmp(b.1),
    }
}

/// The names after the first of a ranking (name, error) whose error is within `tolerance_mm`
/// of the first's: the ties of the winner.
pub(crate) fn tied_with_first<'a>(mut ranked: impl Iterator<Item = (&'a str, Option<f64>)>, tolerance_mm: Option<f64>) -> Vec<&'a str> {
    let (Some((_, Some(best))), Some(tol)) = (ranked.next(), tolerance_mm) else { return Vec::new() };
    ranked.filter(|(_, e)| e.is_some_and(|e| e <= best + tol)).map(|(n, _)| n).collect()
}

/// Share of the noise floor within which two registration errors are called equal: the
/// standard error of a mean of `n ≈ 63` absolute residuals is about `0.6 / √n ≈ 0.075` of the
/// floor, so 0.15 is two standard errors.
pub const INDISTINGUISHABLE_FRACTION: f64 = 0.15;

/// Placements farther apart than this, mm, with errors that cannot be told apart, leave the
/// location undetermined.
pub const LOCATION_DETERMINED_MM: f64 = 5.0;

/// Progress reported while recognizing.
#[derive(Debug, Default)]
pub struct Progress {
    /// Searches finished.
    pub done: AtomicUsize,
    /// Searches planned (known once every lookup ran).
    pub total: AtomicUsize,
    /// Set to stop early; unfinished models come back `Cancelled`.
    pub cancel: AtomicBool,
}

/// Holds a database and recognizes touches against it (the stateful sibling of [`recognize`]).
pub struct Recognizer {
    /// The models.
    pub models: Vec<Model>,
    /// The parameters.
    pub params: RecognizeParams,
}

/// One-off recognition of a touch against models.
pub fn recognize<M: Borrow<Model> + Sync>(models: &[M], touch: &Touch, params: &RecognizeParams) -> Result<Recognition, EstimateError> {
    recognize_with(models, touch, params, &Progress::default())
}

/// Recognition with progress and cancellation. `models` may be the models themselves or
/// references to them (a database with one model left out, say).
pub fn recognize_with<M: Borrow<Model> + Sync>(
    models: &[M],
    touch: &Touch,
    params: &RecognizeParams,
    progress: &Progress,
) -> Result<Recognition, EstimateError> {
    let start = Instant::now();
    // A densely sampled touch is estimated, registered and given its floor averaged down.
    let (touch, averaged) = params.estimate.coarsened(touch);
    let touch = &*touch;
    let est = estimate_coarsened(touch, &params.estimate)?;
    let mut estimates = vec![est.clone()];
    if params.sides == Sides::Both {
        estimates.push(est.flipped());
    }
    let noise_floor_mm = noise_floor_mm(touch);
    // Each model's floor: the touch's noise, never below what the model itself can resolve.
    let floors: Vec<f64> =
        models.iter().map(|m| noise_floor_mm.unwrap_or(0.0).max(model_precision_mm(m.borrow(), &params.confidence))).collect();
    let first = |m: &Model, e: &ContactEstimate| {
        if screened(m, params) {
            // Thinning never wider than the radius of curvature: small features need
            // candidates closer together to fall into the refinement's basin.
            let radius = 1.0 / e.k1.abs().max(e.k2.abs()).max(1e-9);
            LookupParams {
                max_candidates: params.screen.candidates,
                min_separation_mm: params.screen.lookup_separation_mm.min(radius),
                ..params.lookup
            }
        } else {
            params.lookup
        }
    };
    let budget_by_rings = budget_ring_sides(&estimates, params).is_some() && models.iter().any(|m| screened(m.borrow(), params));
    let mut results = search_pass(models, &estimates, params, &first, progress);
    contend(models, &estimates, &mut results, params, progress);
    let w = &params.widen;
    // A budgeted first pass that fitted nothing to the floor is run again over more of every
    // model's lookup before any wider pass, and so is one whose answer is not clear: a wrong
    // model can fit to the floor where the budget left out the touched one's candidates, but
    // then it rarely stands alone. The budget grows by `lift_growth` until the answer is
    // clear, a step finds no better fit, or every lookup is screened in full (straight there
    // without a growth: the budget then costs no fit the full pass finds).
    let lift_ratio = if w.scan_ratio > 0.0 { w.scan_ratio } else { w.ratio };
    let best_ratio_of = |results: &[ModelResult]| fit_ratios(results, &floors).into_iter().flatten().fold(f64::INFINITY, f64::min);
    let most_probable =
        |results: &[ModelResult]| params.confidence.posterior(&fit_ratios(results, &floors)).0.into_iter().fold(0.0, f64::max);
    // Whether the best fit is at its floor for a trigger at `ratio` times it: below it, or
    // below `white_ratio` with a model at least `white_confidence` probable (`top`, computed
    // when `None`) and residuals that look like the sensor's noise.
    let at_floor_with = |results: &[ModelResult], ratio: f64, top: Option<f64>| {
        let best = best_ratio_of(results);
        best <= ratio
            || (best <= w.white_ratio
                && top.unwrap_or_else(|| most_probable(results)) >= w.white_confidence
                && best_whiteness(models, results, &floors, &estimates).is_some_and(|x| x >= w.white_min))
    };
    let at_floor = |results: &[ModelResult], ratio: f64| at_floor_with(results, ratio, None);
    let unclear = |results: &[ModelResult]| {
        let top = most_probable(results);
        !at_floor_with(results, lift_ratio, Some(top)) || top < params.screen.budget_confidence
    };
    let lift = |results: &[ModelResult]| {
        params.screen.budget > 0
            && results.iter().any(|m| m.over_budget > 0)
            && lift_ratio > 0.0
            && !progress.cancel.load(Ordering::Relaxed)
            && unclear(results)
    };
    let budget_lifted = lift(&results);
    let mut lift_budget = params.screen.budget;
    let mut lift_unchanged = false;
    // Each model's last screening, from which the next step goes on (the first pass's to
    // begin with).
    let mut last: Vec<Option<ModelResult>> = vec![None; models.len()];
    let mut lift_bound_mm = None;
    // A straight lift with a bound: should it end above the floor, what it cut is screened
    // after all.
    let straight_bound = budget_lifted && params.screen.lift_bound > 0.0 && params.screen.lift_growth < 2 && !params.lift_from_scratch;
    while budget_lifted && lift_budget > 0 {
        // A budget at least as large as every lookup together cuts nothing: no model is then
        // over it, and the loop ends.
        let growth = params.screen.lift_growth;
        lift_budget = if growth >= 2 { lift_budget.saturating_mul(growth) } else { 0 };
        let best_before = best_error(&results);
        let mut step = *params;
        step.screen.budget = lift_budget;
        if params.lift_from_scratch {
            let again = search_pass(models, &estimates, &step, &first, progress);
            let over: Vec<usize> = again.iter().map(|m| m.over_budget).collect();
            keep_better(&mut results, again, false);
            for (r, o) in results.iter_mut().zip(over) {
                r.over_budget = o;
            }
        } else {
            let bound = lift_pass(models, &estimates, &step, &first, progress, (&mut results, &mut last), false);
            lift_bound_mm = bound.is_finite().then_some(bound);
        }
        contend(models, &estimates, &mut results, params, progress);
        if lift_budget == 0 {
            // Every candidate has now been screened.
            for r in &mut results {
                r.over_budget = 0;
            }
        } else if !lift(&results) {
            break;
        } else if best_error(&results) >= best_before && at_floor(&results, lift_ratio) {
            // At the floor but unclear, and growing found no better fit: another step would
            // screen more of the same ambiguity. Above the floor the growth goes on, since a
            // better fit there can spare the wider passes.
            lift_unchanged = true;
            break;
        }
    }
    // The bound is kept only where the lift ends at the floor: before a wider pass, which costs
    // far more than the lift, the candidates it cut are screened and searched after all.
    let lift_bound_undone = straight_bound
        && lift_bound_mm.is_some()
        && results.iter().any(|m| m.cut_by_bound > 0)
        && !at_floor(&results, lift_ratio)
        && !progress.cancel.load(Ordering::Relaxed);
    if lift_bound_undone {
        // Only the candidates the bound cut are screened, as the lift without it would have
        // (the others' scores are those it would have given them), and the searches the lift
        // ran are reused: each model then fits at least as well as after the lift without it.
        let mut step = *params;
        step.screen.budget = 0;
        lift_pass(models, &estimates, &step, &first, progress, (&mut results, &mut last), true);
    }
    if budget_lifted {
        contend(models, &estimates, &mut results, params, progress);
    }
    if results.iter().all(|m| m.over_budget == 0) {
        // Grown past every lookup: screened in full.
        lift_budget = 0;
        lift_unchanged = false;
    }
    let widened = w.ratio > 0.0 && !progress.cancel.load(Ordering::Relaxed) && !at_floor(&results, w.ratio);
    if widened {
        let wide = |m: &Model, _: &ContactEstimate| LookupParams {
            tolerance: w.tolerance.max(params.lookup.tolerance),
            sigma_scale: 0.0,
            max_candidates: if screened(m, params) { w.candidates } else { params.lookup.max_candidates },
            min_separation_mm: w.separation_mm,
        };
        // The widened box looks for what is far in curvature: no budget, which keeps the nearest.
        let mut wide_params = *params;
        wide_params.screen.budget = 0;
        let second = search_pass(models, &estimates, &wide_params, &wide, progress);
        keep_better(&mut results, second, true);
        contend(models, &estimates, &mut results, params, progress);
    }
    let lift_cut_by_bound = results.iter().fold(0usize, |n, m| n.saturating_add(m.cut_by_bound));
    let mut scan_bound_mm = None;
    let best_ratio = best_ratio_of(&results);
    let scanned = w.scan_ratio > 0.0 && !progress.cancel.load(Ordering::Relaxed) && !at_floor(&results, w.scan_ratio);
    let spared_by_whiteness = lift_ratio > 0.0 && best_ratio > lift_ratio && at_floor(&results, lift_ratio);
    if scanned {
        let scan = |m: &Model, _: &ContactEstimate| LookupParams {
            tolerance: f64::INFINITY,
            sigma_scale: 0.0,
            max_candidates: if screened(m, params) { 0 } else { params.lookup.max_candidates.max(100) },
            min_separation_mm: if screened(m, params) { w.scan_separation_mm } else { 0.0 },
        };
        // The touch's normal at the contact is not trusted either: each side is also tried
        // with the normal of the touch's whole patch against each site's patch normal over the
        // touch's span (the sides from `first_patch_side` on).
        let radius = estimates.first().map_or(0.0, ContactEstimate::span_radius_mm);
        let first_patch_side = estimates.len() as u8;
        if w.scan_patch_normals {
            let patched: Vec<ContactEstimate> = estimates.iter().filter_map(|e| e.patch_normal().and_then(|n| e.with_normal(n))).collect();
            if patched.len() == estimates.len() {
                estimates.extend(patched);
            }
        }
        let mut scan_params = *params;
        scan_params.screen.always_sweep = true;
        scan_params.screen.prefilter = w.scan_prefilter;
        scan_params.screen.patch_radius_mm = radius;
        scan_params.screen.first_patch_side = first_patch_side;
        scan_params.screen.sweep_step_deg = w.scan_sweep_deg;
        scan_params.screen.keep = w.scan_keep.max(1);
        scan_params.screen.start_from_screened = true;
        scan_params.screen.rescore = w.scan_rescore;
        scan_params.screen.budget = 0;
        scan_params.screen.bound_mm =
            if w.scan_bound > 0.0 && best_error(&results).is_finite() { w.scan_bound * best_error(&results) } else { 0.0 };
        scan_bound_mm = (scan_params.screen.bound_mm > 0.0).then_some(scan_params.screen.bound_mm);
        scan_params.search.theta_seed = false;
        let ratios = fit_ratios(&results, &floors);
        let selected: Vec<usize> =
            (0..models.len()).filter(|&i| w.scan_within <= 0.0 || ratios[i].is_none_or(|z| z <= w.scan_within * best_ratio)).collect();
        let subset: Vec<&Model> = selected.iter().map(|&i| models[i].borrow()).collect();
        let third = search_pass(&subset, &estimates, &scan_params, &scan, progress);
        for (&i, s) in selected.iter().zip(third) {
            keep_better_of(&mut results[i], s, true, 0);
            results[i].scanned = true;
        }
    }
    for (r, f) in results.iter_mut().zip(&floors) {
        r.floor_mm = Some(*f);
    }
    results.sort_by(|a, b| best_first((a.error(), &a.name), (b.error(), &b.name)));
    if let Some(winner) = results.first_mut().filter(|_| !progress.cancel.load(Ordering::Relaxed)) {
        winner_alternatives(models, winner, &estimates, params, progress);
        if winner.status != ModelStatus::Cancelled {
            winner_slack(models, winner, &estimates, touch, params);
            winner.whiteness = winner_whiteness(models, winner, &estimates);
        }
    }
    let mut r = Recognition {
        estimates,
        models: results,
        recognized: None,
        seconds: 0.0,
        noise_floor_mm,
        widened,
        scanned,
        budget_lifted,
        lift_budget: if budget_lifted { lift_budget } else { 0 },
        lift_unchanged,
        budget_by_rings,
        spared_by_whiteness,
        lift_bound_mm,
        lift_cut_by_bound,
        lift_bound_undone,
        scan_bound_mm,
        unknown: None,
        confidence: 0.0,
        p_unknown: 0.0,
        averaged,
    };
    r.assess(&params.confidence);
    r.seconds = start.elapsed().as_secs_f64();
    Ok(r)
}

impl Recognition {
    /// Decides the answer from the ranked results and states its confidence (see
    /// [`ConfidenceParams`]): every model's probability, that of "not in the database", the
    /// named model or why none is named. The ranking must be sorted best first.
    pub fn assess(&mut self, params: &ConfidenceParams) {
        let cancelled = self.models.iter().any(|m| m.status == ModelStatus::Cancelled);
        let ratios: Vec<Option<f64>> = self.models.iter().map(|m| if cancelled { None } else { m.fit_ratio() }).collect();
        let (posterior, p_unknown) = params.posterior(&ratios);
        for (m, p) in self.models.iter_mut().zip(&posterior) {
            m.confidence = *p;
        }
        self.p_unknown = p_unknown;
        let best = self.models.first().filter(|m| m.status == ModelStatus::Ok && m.error().is_some());
        // A touch no wider than a few of its floors fits anything (one 24 nm across fitted every
        // model at 0.00 × its floor, and the model named had a probability of 0.000).
        let span = self.estimates.first().map_or(f64::INFINITY, ContactEstimate::span_radius_mm);
        // The finest floor of the models registered: a coarse mesh's chord error on top of the
        // ranking does not make a touch too small for the others.
        let finest = self.models.iter().filter(|m| m.error().is_some()).filter_map(|m| m.floor_mm).fold(f64::INFINITY, f64::min);
        let too_small = best.and(Some(finest)).filter(|&f| f.is_finite() && params.unknown_ratio > 0.0 && span < MIN_SPAN_FLOORS * f);
        let (recognized, unknown) = match best {
            _ if cancelled => (None, Some("cancelled before every model was searched".to_string())),
            Some(_) if let Some(floor) = too_small => (
                None,
                Some(format!(
                    "the touch spans {}, less than {MIN_SPAN_FLOORS} times the finest of its floors ({floor:.4} mm): too small to tell the models apart",
                    if span < 0.01 { format!("{:.4} µm", 1e3 * span) } else { format!("{span:.3} mm") }
                )),
            ),
            None => (None, Some("no model's table has the touch's curvature (every lookup came back empty)".to_string())),
            Some(m) => match m.fit_ratio() {
                Some(z) if params.unknown_ratio > 0.0 && z > params.unknown_ratio => (
                    None,
                    Some(format!(
                        "no model fits the touch within its noise: the best, {}, is at {z:.2} × its floor (the limit is {:.2})",
                        m.name, params.unknown_ratio
                    )),
                ),
                _ => (Some(m.name.clone()), None),
            },
        };
        self.confidence = if recognized.is_some() { posterior.first().copied().unwrap_or(0.0) } else { p_unknown };
        self.recognized = recognized;
        self.unknown = unknown;
    }
}

/// How many of its floors a touch must span (its span radius, [`ContactEstimate::span_radius_mm`])
/// to be answered: narrower, every model fits it ([`Recognition::assess`]). The method's touches
/// span hundreds of floors (12 mm against 0.05 mm); one whose samples all lie within ten floors
/// of the contact cannot show a shape.
pub const MIN_SPAN_FLOORS: f64 = 10.0;

/// The winner's alternative searches ([`ScreenParams::alternatives`]): full local searches
/// from its best-screened candidates farther than [`LOCATION_DETERMINED_MM`] from its best
/// placement that no search started from, appended to its searches (so the spread of its
/// placements, the workbench and the Rerun log see them) with their queries and time. A better
/// fit among them becomes the best. Meshes only (closed forms search every candidate). The
/// candidates are taken by their screening scores as they stand; after the last-resort scan
/// those mix full and subset scores, and the searches start afresh at the site, not from the
/// scan's screened pose.
fn winner_alternatives<M: Borrow<Model> + Sync>(
    models: &[M],
    winner: &mut ModelResult,
    estimates: &[ContactEstimate],
    params: &RecognizeParams,
    progress: &Progress,
) {
    let k = params.screen.alternatives;
    let Some(best) = winner.best().map(|b| b.contact_model) else { return };
    let Some(model) = models.iter().map(Borrow::borrow).find(|m: &&Model| m.name == winner.name) else { return };
    if k == 0 || !screened(model, params) {
        return;
    }
    let t = Instant::now();
    let searched: std::collections::HashSet<usize> = winner.searches.iter().map(|s| s.candidate_rank).collect();
    let mut far: Vec<usize> = (0..winner.candidates.len())
        .filter(|i| !searched.contains(i))
        .filter(|&i| winner.screening.get(i).is_some_and(|s| s.is_finite()))
        .filter(|&i| (winner.candidates[i].point_model - best).norm() > LOCATION_DETERMINED_MM)
        .collect();
    far.sort_by(|&a, &b| winner.screening[a].total_cmp(&winner.screening[b]).then(a.cmp(&b)));
    far.truncate(k);
    let cancel = || progress.cancel.load(Ordering::Relaxed);
    progress.total.fetch_add(far.len(), Ordering::Relaxed);
    let found: Vec<SearchTrace> = map_cores(&far, !params.models_in_parallel_only, |&rank| {
        let c = winner.candidates[rank];
        let search = LocalSearch::new(model, &estimates[c.side as usize], c, rank, &params.search);
        progress.done.fetch_add(1, Ordering::Relaxed);
        Some(search?.run(&cancel))
    })
    .into_iter()
    .flatten()
    .collect();
    winner.search_secs += t.elapsed().as_secs_f64();
    if cancel() {
        // Cut short: the recognition is cancelled (no answer is named, and the location is not
        // judged on half its searches); the queries spent still count.
        winner.other_search_evaluations += found.iter().map(SearchTrace::evaluations).sum::<u64>();
        winner.status = ModelStatus::Cancelled;
        return;
    }
    winner.searches.extend(found);
    winner.best_search = best_of(&winner.searches);
}

/// The winner's [`ModelResult::slack_mm`]: the point-to-plane stability of its best
/// registration over every data point of the (coarsened) touch, one distance query each (only
/// the model's closest points are asked, so any of the touch's estimates serves).
fn winner_slack<M: Borrow<Model>>(
    models: &[M],
    winner: &mut ModelResult,
    estimates: &[ContactEstimate],
    touch: &Touch,
    params: &RecognizeParams,
) {
    let (Some(best), Some(floor), Some(estimate)) = (winner.best(), winner.floor_mm, estimates.first()) else { return };
    let Some(model) = models.iter().map(Borrow::borrow).find(|m: &&Model| m.name == winner.name) else { return };
    let data: Vec<Point3<f64>> = touch.curves.iter().flatten().copied().collect();
    let mut sp = params.search.superposer(model, estimate);
    let slack = crate::recognition::joint::slack_mm(
        &mut sp,
        &best.model_from_data,
        &data,
        &[best.contact_model],
        INDISTINGUISHABLE_FRACTION * floor,
    );
    winner.slack_mm = slack.is_finite().then_some(slack);
    winner.other_search_evaluations += sp.evaluations;
}

/// The whiteness of `result`'s best registration onto `model`
/// ([`super::residuals::residual_whiteness`]).
fn result_whiteness(model: &Model, result: &ModelResult, estimates: &[ContactEstimate]) -> Option<f64> {
    super::residuals::residual_whiteness(model, estimates.first()?, &result.best()?.model_from_data)
}

/// The winner's [`result_whiteness`] (`models` in any order).
fn winner_whiteness<M: Borrow<Model>>(models: &[M], winner: &ModelResult, estimates: &[ContactEstimate]) -> Option<f64> {
    let model = models.iter().map(Borrow::borrow).find(|m: &&Model| m.name == winner.name)?;
    result_whiteness(model, winner, estimates)
}

/// The [`result_whiteness`] of the best-fitting model, by fit ratio as the triggers rank them
/// (`results` in model order, `floors` theirs).
fn best_whiteness<M: Borrow<Model>>(models: &[M], results: &[ModelResult], floors: &[f64], estimates: &[ContactEstimate]) -> Option<f64> {
    let ratios = fit_ratios(results, floors);
    let (i, _) = ratios.iter().enumerate().filter_map(|(i, z)| Some((i, (*z)?))).min_by(|a, b| a.1.total_cmp(&b.1))?;
    result_whiteness(models[i].borrow(), &results[i], estimates)
}

/// How a bound across the database ends a verdict's line: what it cut.
fn bound_text(bound_mm: f64, cut: usize) -> String {
    format!("; {cut} candidates placed nowhere within {bound_mm:.4} mm (the bound across the database) were neither refined nor searched")
}

/// Each model keeps the better of its result so far and that of a later pass (marked widened
/// when `widened`).
fn keep_better(results: &mut [ModelResult], later: Vec<ModelResult>, widened: bool) {
    for (r, s) in results.iter_mut().zip(later) {
        keep_better_of(r, s, widened, 0);
    }
}

/// [`keep_better`] for one model. The one kept also counts the other's time and distance
/// queries, less `shared` queries of searches both hold (a lift's reused searches).
fn keep_better_of(r: &mut ModelResult, mut s: ModelResult, widened: bool, shared: u64) {
    let better = match (r.error(), s.error()) {
        (Some(a), Some(b)) => b < a,
        (None, Some(_)) => true,
        _ => false,
    };
    let add = |kept: &mut ModelResult, other: &ModelResult| {
        kept.lookup_secs += other.lookup_secs;
        kept.screening_secs += other.screening_secs;
        kept.search_secs += other.search_secs;
        kept.other_screening_evaluations += other.screening_evaluations + other.other_screening_evaluations;
        let other_search = other.evaluations() - other.screening_evaluations - other.other_screening_evaluations;
        kept.other_search_evaluations += other_search.saturating_sub(shared);
        kept.cut_by_bound = kept.cut_by_bound.saturating_add(other.cut_by_bound);
    };
    if better || (r.status == ModelStatus::NoCandidates && s.status != ModelStatus::NoCandidates) {
        s.widened |= widened;
        add(&mut s, r);
        *r = s;
    } else {
        add(r, &s);
        if s.status == ModelStatus::Cancelled {
            r.status = ModelStatus::Cancelled;
        }
    }
}

/// The lowest error of any model so far, mm (∞ with none).
fn best_error(results: &[ModelResult]) -> f64 {
    results.iter().filter_map(ModelResult::error).fold(f64::INFINITY, f64::min)
}

/// Each model's error over its floor so far (`None` where it has no registration).
fn fit_ratios(results: &[ModelResult], floors: &[f64]) -> Vec<Option<f64>> {
    results.iter().zip(floors).map(|(r, f)| Some(r.error()? / f.max(1e-300))).collect()
}

/// One pass over every model: the lookup per side with `lookup_for`, the screening, and the
/// local searches; results in model order. Adds its planned searches to `progress.total`.
fn search_pass<M: Borrow<Model> + Sync>(
    models: &[M],
    estimates: &[ContactEstimate],
    params: &RecognizeParams,
    lookup_for: &(dyn Fn(&Model, &ContactEstimate) -> LookupParams + Sync),
    progress: &Progress,
) -> Vec<ModelResult> {
    use rayon::prelude::*;
    let (lookups, over_budget) = pass_lookups(models, estimates, params, lookup_for);
    let planned = |m: &Model, n: usize| if screened(m, params) { n.min(params.screen.keep) } else { n };
    progress.total.fetch_add(models.iter().zip(&lookups).map(|(m, l)| planned(m.borrow(), l.0.len())).sum(), Ordering::Relaxed);
    let grid_distances = params.search.mesh_distance != MeshDistance::LocalKdTree;
    models
        .par_iter()
        .zip(lookups.into_par_iter().zip(over_budget))
        .map(|(model, ((candidates, lookup_secs), over_budget))| {
            let model: &Model = model.borrow();
            // A k-d tree this pass builds for a mesh whose distances go through its grid serves
            // only the scan's patch normals: it is let go of once the model is done (not when
            // the distances ask the tree, as the grid's ablation has them do).
            let mesh = match &model.geometry {
                ModelGeometry::Mesh(m) if grid_distances && m.near_grid().is_some() && !m.has_kd_tree() => Some(m),
                _ => None,
            };
            let t = Instant::now();
            let screening = screen(model, estimates, &candidates, params);
            let screening_secs = t.elapsed().as_secs_f64();
            let t = Instant::now();
            let searched = run_searches(model, estimates, &candidates, &screening, &[], params, progress);
            let secs = [lookup_secs, screening_secs, t.elapsed().as_secs_f64()];
            if let Some(m) = mesh {
                m.release_kd_tree();
            }
            pass_result(model, candidates, screening, searched, secs, over_budget)
        })
        .collect()
}

/// The lookups of a pass, cut to its budget, and how many sides each model lost to it.
fn pass_lookups<M: Borrow<Model> + Sync>(
    models: &[M],
    estimates: &[ContactEstimate],
    params: &RecognizeParams,
    lookup_for: &(dyn Fn(&Model, &ContactEstimate) -> LookupParams + Sync),
) -> (Lookups, Vec<usize>) {
    use rayon::prelude::*;
    match budgeted_lookups(models, estimates, params, lookup_for) {
        Some(cut) => cut,
        None => {
            let lookups: Vec<(Vec<Candidate>, f64)> =
                models.par_iter().map(|m| lookup_candidates(m.borrow(), estimates, params, lookup_for)).collect();
            within_budget(models, lookups, params)
        }
    }
}

/// A model's result after one pass: its candidates, their screening and the searches run,
/// with the seconds of the lookup, the screening and the searches.
fn pass_result(
    model: &Model,
    candidates: Vec<Candidate>,
    sc: Screening,
    searched: Searched,
    secs: [f64; 3],
    over_budget: usize,
) -> ModelResult {
    ModelResult {
        name: model.name.clone(),
        status: status_of(searched.cancelled, &candidates),
        best_search: best_of(&searched.searches),
        candidates,
        searches: searched.searches,
        screening: sc.scores,
        screening_evaluations: sc.evaluations,
        other_screening_evaluations: 0,
        other_search_evaluations: searched.verify_evaluations,
        lookup_secs: secs[0],
        screening_secs: secs[1],
        search_secs: secs[2],
        widened: false,
        scanned: false,
        over_budget,
        floor_mm: None,
        confidence: 0.0,
        slack_mm: None,
        whiteness: None,
        cut_by_bound: sc.cut_by_bound,
        screened_poses: ScreenedPoses::of(&sc.poses),
    }
}

/// The searches of a model's chosen candidates ([`run_searches`]).
struct Searched {
    /// In the order of the chosen ranks.
    searches: Vec<SearchTrace>,
    /// Whether the recognition was cancelled meanwhile.
    cancelled: bool,
    /// Distance queries of the searches taken from earlier ones rather than run.
    reused_evaluations: u64,
    /// Distance queries spent measuring closed-form registrations again
    /// ([`verify_closed_form_errors`]).
    verify_evaluations: u64,
}

/// A model's candidates for every side, ranked by their distance to the touch's curvature,
/// and the seconds the lookup took.
fn lookup_candidates(
    m: &Model,
    estimates: &[ContactEstimate],
    params: &RecognizeParams,
    lookup_for: &(dyn Fn(&Model, &ContactEstimate) -> LookupParams + Sync),
) -> (Vec<Candidate>, f64) {
    let t = Instant::now();
    let mut c: Vec<Candidate> = Vec::new();
    for (side, e) in estimates.iter().enumerate() {
        c.extend(m.table.lookup_with(e.k1, e.k2, e.curvature_sigma, &lookup_for(m, e), side as u8, lookup_speed(params)));
    }
    c.sort_by(|a, b| a.curvature_distance.total_cmp(&b.curvature_distance));
    (c, t.elapsed().as_secs_f64())
}

/// The lookup's speed-ups as `params` switch them.
fn lookup_speed(params: &RecognizeParams) -> LookupSpeed {
    LookupSpeed { ordered: !params.lookup_every_entry, grid_thinning: !params.pairwise_thinning, partial_order: !params.full_sort_lookups }
}

/// The local searches of the candidate ranks the screening chose, in order, each taken from
/// `done` when a search of that rank was run to its end before (the same search: it depends
/// on its candidate, and on its screened pose where it starts from there).
fn run_searches(
    model: &Model,
    estimates: &[ContactEstimate],
    candidates: &[Candidate],
    screening: &Screening,
    done: &[SearchTrace],
    params: &RecognizeParams,
    progress: &Progress,
) -> Searched {
    let cancel = || progress.cancel.load(Ordering::Relaxed);
    let mut searches = Vec::with_capacity(screening.chosen.len());
    let mut cancelled = false;
    let mut reused_evaluations = 0;
    for &rank in &screening.chosen {
        // Every search run from this candidate is reused: one, or two where its model was in
        // contention ([`contend`]).
        let reused: Vec<&SearchTrace> = done.iter().filter(|t| t.candidate_rank == rank && !t.interrupted).collect();
        if !reused.is_empty() {
            for trace in reused {
                reused_evaluations += trace.evaluations();
                searches.push(trace.clone());
            }
            progress.done.fetch_add(1, Ordering::Relaxed);
            continue;
        }
        let c = &candidates[rank];
        if cancel() {
            cancelled = true;
            break;
        }
        let e = &estimates[c.side as usize];
        let start = if params.screen.searches_from_screened() { screening.poses.get(rank).copied().flatten() } else { None };
        let search = match start {
            Some(pose) => LocalSearch::from_pose(model, e, *c, rank, pose, &params.search),
            None => LocalSearch::new(model, e, *c, rank, &params.search),
        };
        if let Some(s) = search {
            let trace = s.run(&cancel);
            cancelled |= trace.interrupted;
            searches.push(trace);
        }
        progress.done.fetch_add(1, Ordering::Relaxed);
    }
    let verify_evaluations = verify_closed_form_errors(model, estimates, &mut searches, &params.search, &cancel);
    Searched { searches, cancelled, reused_evaluations, verify_evaluations }
}

/// The searches of the models in contention ([`ScreenParams::contention`]): of every model
/// whose best fit is within `contention` times the best one's, each search that started from
/// its candidate's screened pose and was not yet searched from the site is run again from
/// there ([`LocalSearch::new`]), and both are kept, the one from the site right after the
/// other (so the location's spread sees every placement a search from the site would have
/// found). The scan's results are left as they are: its placements are swept, so its searches
/// start from them by design.
fn contend<M: Borrow<Model> + Sync>(
    models: &[M],
    estimates: &[ContactEstimate],
    results: &mut [ModelResult],
    params: &RecognizeParams,
    progress: &Progress,
) {
    use rayon::prelude::*;
    let factor = params.screen.contention;
    let best = best_error(results);
    if factor.is_nan() || factor <= 0.0 || params.screen.start_from_screened || !best.is_finite() {
        return;
    }
    let cancel = || progress.cancel.load(Ordering::Relaxed);
    let in_contention = |m: &Model, r: &ModelResult| {
        !r.scanned && r.status != ModelStatus::Cancelled && screened(m, params) && r.error().is_some_and(|e| e <= factor * best)
    };
    let open = |s: &SearchTrace| s.from_screened && !s.contended && !s.interrupted;
    let todo = |r: &ModelResult| r.searches.iter().filter(|s| open(s)).count();
    progress.total.fetch_add(
        models.iter().zip(results.iter()).filter(|(m, r)| in_contention((*m).borrow(), r)).map(|(_, r)| todo(r)).sum(),
        Ordering::Relaxed,
    );
    models.par_iter().zip(results.par_iter_mut()).for_each(|(m, r)| {
        let model: &Model = m.borrow();
        if !in_contention(model, r) || todo(r) == 0 {
            return;
        }
        let t = Instant::now();
        let mut searches = Vec::with_capacity(2 * r.searches.len());
        for mut s in std::mem::take(&mut r.searches) {
            if !open(&s) || cancel() {
                searches.push(s);
                continue;
            }
            progress.done.fetch_add(1, Ordering::Relaxed);
            let site = estimates
                .get(s.candidate.side as usize)
                .and_then(|e| LocalSearch::new(model, e, s.candidate, s.candidate_rank, &params.search))
                .map(|search| search.run(&cancel));
            match site {
                // Cut short by a cancellation: its queries still count.
                Some(site) if site.interrupted => {
                    r.other_search_evaluations += site.evaluations();
                    searches.push(s);
                }
                Some(mut site) => {
                    (s.contended, site.contended) = (true, true);
                    searches.push(s);
                    searches.push(site);
                }
                None => {
                    s.contended = true;
                    searches.push(s);
                }
            }
        }
        r.searches = searches;
        r.best_search = best_of(&r.searches);
        r.search_secs += t.elapsed().as_secs_f64();
    });
}

/// On a closed form searched with the Taylor distance `|f| / ‖∇f‖` (the method's, and ours by
/// default; [`SearchParams::verify_closed_forms`]), every registration is measured again by the
/// numerical closest point on the model's domain, widened by the touch's reach
/// ([`exact_error`]), and that mean distance is its error. The Taylor distance is to the whole
/// implicit surface, which goes on past the domain the model is: sphere touches of 24 mm
/// curves were registered onto the unitless monkey saddle `z = x³ − 3xy²` (domain `[−1, 1]²`)
/// twelve times its size out, fitted there below their floor, and the saddle was named at
/// 0.77–0.97. Of the registrations that the closest point finds farther off than the Taylor
/// distance did (part of them past the widened domain), the one of lowest Taylor error is
/// searched again from its candidate with that distance ([`SEARCHED_AGAIN`]), and the new
/// search replaces it when it fits better: on a cylinder, whose location along the axis is not
/// determined, the Taylor search slides anywhere along it, past its ends too, where the cylinder
/// does fit inside its domain. Returns the distance queries of the search run again when it is
/// not kept (the measurements are steps of the traces, one query per point).
fn verify_closed_form_errors(
    model: &Model,
    estimates: &[ContactEstimate],
    searches: &mut [SearchTrace],
    params: &SearchParams,
    cancel: &dyn Fn() -> bool,
) -> u64 {
    let ModelGeometry::ClosedForm(spec) = &model.geometry else { return 0 };
    if params.closed_form_distance != ClosedFormDistance::Taylor || !params.verify_closed_forms {
        return 0;
    }
    let mut again_params = *params;
    again_params.closed_form_distance = ClosedFormDistance::ClosestPoint;
    // Every registration measured (a few dozen closest points each, against the thousands of
    // distances of its search): the location's spread and the joint recognition's hypotheses
    // read them all. The one that rose with the lowest Taylor error is then searched again.
    let mut rose: Option<(f64, usize)> = None;
    for (i, s) in searches.iter_mut().enumerate() {
        let taylor = s.registration.error;
        let Some(e) = estimates.get(s.candidate.side as usize).filter(|_| taylor.is_finite()) else { continue };
        let exact = exact_error(spec, e, &s.registration.model_from_data, s.registration.site);
        measure_step(s, exact, e.local_points.len() as u64);
        // Farther off than the Taylor distance said (beyond a relative 1e-3 and 1e-6 mm, far
        // above what the two distances differ by near the surface).
        if exact > taylor * (1.0 + 1e-3) + 1e-6 && rose.is_none_or(|(t, _)| taylor < t) {
            rose = Some((taylor, i));
        }
    }
    let mut spent = 0;
    let Some((_, i)) = rose.filter(|_| SEARCHED_AGAIN > 0 && !cancel()) else { return 0 };
    let s = &mut searches[i];
    let Some(e) = estimates.get(s.candidate.side as usize) else { return 0 };
    let Some(again) = LocalSearch::new(model, e, s.candidate, s.candidate_rank, &again_params) else { return 0 };
    let mut again = again.run(cancel);
    // Its own closest-point distance is on the domain itself: measured the same way.
    let remeasured = exact_error(spec, e, &again.registration.model_from_data, again.registration.site);
    measure_step(&mut again, remeasured, e.local_points.len() as u64);
    if again.registration.error < s.registration.error {
        spent += s.evaluations();
        *s = again;
    } else {
        spent += again.evaluations();
    }
    spent
}

/// Ends `s` with a step of [`StepKind::Measured`](crate::trace::StepKind::Measured) at its
/// registration's pose and site: `error`, measured with `queries` more distance queries,
/// becomes the registration's.
fn measure_step(s: &mut SearchTrace, error: f64, queries: u64) {
    let last = s.steps.last().cloned();
    let evaluations = last.as_ref().map_or(0, |st| st.evaluations) + queries;
    s.steps.push(SearchStep {
        kind: crate::trace::StepKind::Measured,
        site: s.registration.site,
        point_model: last.as_ref().map_or(s.registration.contact_model, |st| st.point_model),
        theta: last.as_ref().map_or(0.0, |st| st.theta),
        error,
        model_from_data: s.registration.model_from_data,
        theta_profile: Vec::new(),
        evaluations,
    });
    s.registration.error = error;
}

/// Closed-form registrations searched again with the closest point per model and pass, at most
/// ([`verify_closed_form_errors`], which takes 0 or 1): such a search costs tens of Taylor ones,
/// and on a model that fits nowhere every registration would be.
const SEARCHED_AGAIN: usize = 1;

/// The mean distance of the touch's points, placed by `pose`, to the closed form: each the
/// numerical closest point on its parametrization from the registration's `site`
/// ([`crate::geometry::surface::closest_point`]), over the model's domain widened on each side
/// of every bounded parameter by the touch's reach (its span radius over the parametrization's
/// speed at the site, at most the parameter's extent): a touch whose contact lies inside the
/// domain runs past an edge by up to that
/// much (the simulated touches of the unitless families do, and a cylinder touched near an
/// end), but a touch twelve times a model's size does not lie on it.
pub fn exact_error(spec: &crate::geometry::surfaces::ClosedFormSpec, estimate: &ContactEstimate, pose: &Isometry3<f64>, site: Site) -> f64 {
    exact_mean_distance(spec, &super::search::data_points(estimate, 1), pose, site, estimate.span_radius_mm(), false)
}

/// The mean distance of `points` (data frame), placed by `pose`, to the closed form: each the
/// numerical closest point from `site`, over the domain widened by `reach_mm` as
/// [`exact_error`] widens it (the joint recognition measures each touch of a placement so);
/// with `grid_starts`, each point's search also starts from the nearest point of a grid over
/// that domain and keeps the nearer answer (for a touch that wraps around a small closed form,
/// whose points one start does not all reach).
pub fn exact_mean_distance(
    spec: &crate::geometry::surfaces::ClosedFormSpec,
    points: &[Point3<f64>],
    pose: &Isometry3<f64>,
    site: Site,
    reach_mm: f64,
    grid_starts: bool,
) -> f64 {
    let d = spec.domain;
    let (u0, v0) = match site {
        Site::Uv { u, v } => (u, v),
        Site::Vertex(_) => ((d.u.0 + d.u.1) / 2.0, (d.v.0 + d.v.1) / 2.0),
    };
    // The reach in each parameter's own units: millimetres over the parametrization's speed at
    // the site (a parameter that is an angle moves the point by a radius per radian).
    let at = spec.surface.derivatives(u0, v0);
    let widen = |(lo, hi): (f64, f64), periodic: bool, speed: f64| {
        let w = if speed > 1e-12 { (reach_mm / speed).min(hi - lo) } else { hi - lo };
        if periodic { (lo, hi) } else { (lo - w, hi + w) }
    };
    let widened =
        crate::geometry::surface::Domain { u: widen(d.u, d.u_periodic, at.su.norm()), v: widen(d.v, d.v_periodic, at.sv.norm()), ..d };
    let surface = spec.surface.as_ref();
    let sum: f64 = points
        .iter()
        .map(|p| {
            let q = pose * p;
            let d = crate::geometry::surface::closest_point(surface, &widened, &q, u0, v0).2;
            if grid_starts { d.min(crate::geometry::surface::closest_point_from_grid(surface, &widened, &q).2) } else { d }
        })
        .sum();
    sum / points.len().max(1) as f64
}

/// The index of the search with the lowest finite error.
fn best_of(searches: &[SearchTrace]) -> Option<usize> {
    searches
        .iter()
        .enumerate()
        .filter(|(_, s)| s.registration.error.is_finite())
        .min_by(|a, b| a.1.registration.error.total_cmp(&b.1.registration.error))
        .map(|(i, _)| i)
}

/// A model's status after a pass.
fn status_of(cancelled: bool, candidates: &[Candidate]) -> ModelStatus {
    if cancelled {
        ModelStatus::Cancelled
    } else if candidates.is_empty() {
        ModelStatus::NoCandidates
    } else {
        ModelStatus::Ok
    }
}

/// One step of a lifted budget ([`ScreenParams::lift_growth`]), `params` being those of the
/// step (its budget larger, or `0` for every lookup in full): only the models that lost
/// candidates to the budget so far are looked up again; the candidates their last screening
/// (`last`, else the first pass's result) already scored keep their scores and only the ones
/// added are screened ([`screen_with`]); of the searches this step chooses, those run already
/// are reused. Each model then keeps the better of its two results, as after a pass from
/// scratch ([`keep_better`]), with the same registrations, and is over the new budget or not;
/// `last` takes this step's screening. The new candidates are placed against the bound across
/// the database ([`ScreenParams::lift_bound`]), which is returned (∞ without one). With `undo`,
/// the step undoes a bounded one: of the models whose `last` screening the bound cut, only the
/// cut candidates are screened, with no bound.
fn lift_pass<M: Borrow<Model> + Sync>(
    models: &[M],
    estimates: &[ContactEstimate],
    params: &RecognizeParams,
    lookup_for: &(dyn Fn(&Model, &ContactEstimate) -> LookupParams + Sync),
    progress: &Progress,
    (results, last): (&mut [ModelResult], &mut [Option<ModelResult>]),
    undo: bool,
) -> f64 {
    use rayon::prelude::*;
    // A step under a budget needs the lookup across the models, which cuts it; the last step,
    // in full, looks up only the models it lifts, each on its own. Undoing a bounded step
    // screens again only what its bound cut, of the models it cut something of, with no bound.
    let final_step = params.screen.budget == 0 || undo;
    // The bound across the database: `lift_bound` times the best fit before this step.
    let best = best_error(results);
    let mut bounded = *params;
    if params.screen.lift_bound > 0.0 && best.is_finite() && !undo {
        bounded.screen.bound_mm = params.screen.lift_bound * best;
    }
    let params = &bounded;
    let cut: Vec<Option<CutLookup>> = if final_step {
        vec![None; models.len()]
    } else {
        let (lookups, over_budget) = pass_lookups(models, estimates, params, lookup_for);
        lookups.into_iter().zip(over_budget).map(Some).collect()
    };
    let lifted: Vec<Option<(ModelResult, u64)>> = models
        .par_iter()
        .zip(results.par_iter().zip(last.par_iter()))
        .zip(cut.into_par_iter())
        .map(|((model, (r, prior)), cut)| {
            let model: &Model = model.borrow();
            if r.status == ModelStatus::Cancelled {
                return None;
            }
            let ((candidates, lookup_secs), over_budget) = if undo {
                match prior {
                    Some(p) if p.cut_by_bound > 0 => ((p.candidates.clone(), 0.0), 0),
                    _ => return None,
                }
            } else if r.over_budget == 0 {
                return None;
            } else {
                cut.unwrap_or_else(|| (lookup_candidates(model, estimates, params, lookup_for), 0))
            };
            let prior = prior.as_ref().unwrap_or(r);
            let prefix_holds =
                candidates.len() >= prior.candidates.len() && candidates.iter().zip(&prior.candidates).all(|(a, b)| a.same_as(b));
            let known = (prefix_holds && prior.screening.len() == prior.candidates.len()).then_some(Known {
                scores: &prior.screening,
                poses: &prior.screened_poses,
                redo_cut: undo,
            });
            let t = Instant::now();
            progress.total.fetch_add(
                if screened(model, params) { candidates.len().min(params.screen.keep) } else { candidates.len() },
                Ordering::Relaxed,
            );
            let sc = screen_with(model, estimates, &candidates, params, false, known);
            let screening_secs = t.elapsed().as_secs_f64();
            let t = Instant::now();
            // A search depends on its candidate alone, or on its screened pose too when it
            // starts from there (the same pose only when the prefix's screening was kept).
            let reusable = prefix_holds && (!params.screen.searches_from_screened() || known.is_some());
            let done: &[SearchTrace] = if reusable { &prior.searches } else { &[] };
            let searched = run_searches(model, estimates, &candidates, &sc, done, params, progress);
            // Each query counted once: those of reused searches are the earlier result's.
            let reused = searched.reused_evaluations;
            let secs = [lookup_secs, screening_secs, t.elapsed().as_secs_f64()];
            Some((pass_result(model, candidates, sc, searched, secs, over_budget), reused))
        })
        .collect();
    for ((r, prior), s) in results.iter_mut().zip(last.iter_mut()).zip(lifted) {
        if let Some((s, reused)) = s {
            let over_budget = s.over_budget;
            // A next step goes on from this one's screening, whichever result is kept, and so
            // does the undoing of a bounded step.
            if !final_step || params.screen.bound_mm > 0.0 {
                *prior = Some(s.clone());
            }
            keep_better_of(r, s, false, reused);
            r.over_budget = over_budget;
        }
    }
    if params.screen.bound_mm > 0.0 { params.screen.bound_mm } else { f64::INFINITY }
}

/// What the screening of one model's candidates found.
pub struct Screening {
    /// Each candidate's score (mean distance of the screened points, mm); empty when off. In
    /// the scan, ∞ for a candidate whose stage-1 score could not be among the best
    /// `prefilter` ([`screen`]'s shared bound): it was not evaluated to the end; in a lift,
    /// ∞ too for one cut by its bound across the database ([`ScreenParams::lift_bound`]).
    pub scores: Vec<f64>,
    /// The ranks chosen for the full search, in candidate order.
    pub chosen: Vec<usize>,
    /// Each candidate's best screened pose (data → model); empty when off.
    pub poses: Vec<Option<Isometry3<f64>>>,
    /// Distance queries spent.
    pub evaluations: u64,
    /// Candidates cut by the lift's bound across the database.
    pub cut_by_bound: usize,
}

/// `f` of every item, in order: spread over the cores by rayon when `par`, else one after the
/// other.
fn map_cores<T: Sync, R: Send>(items: &[T], par: bool, f: impl Fn(&T) -> R + Sync + Send) -> Vec<R> {
    use rayon::prelude::*;
    if par { items.par_iter().map(f).collect() } else { items.iter().map(f).collect() }
}

/// An `f64` ordered by `total_cmp` (for a heap of scores).
#[derive(Clone, Copy, PartialEq)]
struct TotalF64(f64);

impl Eq for TotalF64 {}

impl PartialOrd for TotalF64 {
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}

impl Ord for TotalF64 {
    fn cmp(&self, other: &Self) -> std::cmp::Ordering {
        self.0.total_cmp(&other.0)
    }
}

/// The lookups cut to the screening budget ([`ScreenParams::budget`]): the `budget` candidates
/// of the screened models nearest the touch's curvature, ties by model and rank. Each model's
/// lookup is ranked by that distance, so it keeps a prefix. Also how many each model lost.
fn within_budget<M: Borrow<Model>>(
    models: &[M],
    mut lookups: Vec<(Vec<Candidate>, f64)>,
    params: &RecognizeParams,
) -> (Vec<(Vec<Candidate>, f64)>, Vec<usize>) {
    let budget = params.screen.budget;
    let mut dropped = vec![0usize; lookups.len()];
    if budget == 0 {
        return (lookups, dropped);
    }
    let screened_model = |i: usize| screened(models[i].borrow(), params);
    let mut all: Vec<(f64, usize, usize)> = lookups
        .iter()
        .enumerate()
        .filter(|&(i, _)| screened_model(i))
        .flat_map(|(i, (c, _))| c.iter().enumerate().map(move |(r, c)| (c.curvature_distance, i, r)))
        .collect();
    if all.len() <= budget {
        return (lookups, dropped);
    }
    let order = |a: &(f64, usize, usize), b: &(f64, usize, usize)| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)).then(a.2.cmp(&b.2));
    all.select_nth_unstable_by(budget - 1, order);
    let mut kept = vec![0usize; lookups.len()];
    for &(_, i, _) in &all[..budget] {
        kept[i] += 1;
    }
    for (i, (c, _)) in lookups.iter_mut().enumerate() {
        if screened_model(i) {
            dropped[i] = c.len() - kept[i];
            c.truncate(kept[i]);
        }
    }
    (lookups, dropped)
}

/// Each model's candidates and the seconds its lookup took.
type Lookups = Vec<(Vec<Candidate>, f64)>;

/// One model's candidates cut to a budget, the seconds of its lookup, and the sides it lost.
type CutLookup = ((Vec<Candidate>, f64), usize);

/// The lookups of a pass under a screening budget, read nearest first across the screened
/// models ([`lookup_nearest_first`]): the candidates [`within_budget`] keeps of every model's
/// own lookup, with `over_budget` at least 1 where it cuts some. Each screened model is
/// charged an equal share of the one lookup's time. `None` without a budget, with
/// `lookup_per_model` or `lookup_every_entry`, or where the estimate is not finite.
fn budgeted_lookups<M: Borrow<Model> + Sync>(
    models: &[M],
    estimates: &[ContactEstimate],
    params: &RecognizeParams,
    lookup_for: &(dyn Fn(&Model, &ContactEstimate) -> LookupParams + Sync),
) -> Option<(Lookups, Vec<usize>)> {
    if params.screen.budget == 0 || params.lookup_per_model || params.lookup_every_entry {
        return None;
    }
    if let Some(by_rings) = ring_budgeted_lookups(models, estimates, params, lookup_for) {
        return Some(by_rings);
    }
    let t = Instant::now();
    let chosen: Vec<usize> = (0..models.len()).filter(|&i| screened(models[i].borrow(), params)).collect();
    let tables: Vec<&LookupTable> = chosen.iter().map(|&i| &models[i].borrow().table).collect();
    let queries: Vec<Vec<SideQuery>> = chosen
        .iter()
        .map(|&i| {
            let m: &Model = models[i].borrow();
            estimates
                .iter()
                .enumerate()
                .map(|(side, e)| SideQuery { k1: e.k1, k2: e.k2, sigma: e.curvature_sigma, params: lookup_for(m, e), side: side as u8 })
                .collect()
        })
        .collect();
    let cut = lookup_nearest_first(&tables, &queries, params.screen.budget, lookup_speed(params))?;
    let share = t.elapsed().as_secs_f64() / chosen.len().max(1) as f64;
    let mut lookups: Vec<Option<(Vec<Candidate>, f64)>> = vec![None; models.len()];
    let mut over_budget = vec![0usize; models.len()];
    for (&i, b) in chosen.iter().zip(cut) {
        over_budget[i] = b.sides_cut;
        lookups[i] = Some((b.candidates, share));
    }
    Some((with_own_lookups(models, lookups, estimates, params, lookup_for), over_budget))
}

/// The lookups of a budgeted pass chosen by height rings ([`ScreenParams::ring_box_scale`]):
/// each screened model's wider lookup per side, every candidate scored by
/// [`SideRings::score`], and the `budget` best (by score, then curvature distance, model, side
/// and entry) kept, each model's in that order; `over_budget` counts the sides that lost some.
/// Each screened model is charged an equal share of the time, its rings' first build included.
/// `None` when off, or when no side of the touch samples the rings (the budget by curvature
/// then).
fn ring_budgeted_lookups<M: Borrow<Model> + Sync>(
    models: &[M],
    estimates: &[ContactEstimate],
    params: &RecognizeParams,
    lookup_for: &(dyn Fn(&Model, &ContactEstimate) -> LookupParams + Sync),
) -> Option<(Lookups, Vec<usize>)> {
    use rayon::prelude::*;
    let sc = &params.screen;
    let sides = budget_ring_sides(estimates, params)?;
    let t = Instant::now();
    let per = RING_RADII_MM.len() * RING_ANGLES;
    let chosen: Vec<usize> = (0..models.len()).filter(|&i| screened(models[i].borrow(), params)).collect();
    let scored: Vec<Vec<(Candidate, f64)>> = chosen
        .par_iter()
        .map(|&i| {
            let m: &Model = models[i].borrow();
            let Some(rings) = m.rings() else { return Vec::new() };
            let mut out = Vec::new();
            for (side, e) in estimates.iter().enumerate() {
                let mut lp = lookup_for(m, e);
                lp.sigma_scale = lp.sigma_scale.max(sc.ring_box_scale);
                lp.max_candidates = sc.ring_candidates;
                for c in m.table.lookup_with(e.k1, e.k2, e.curvature_sigma, &lp, side as u8, lookup_speed(params)) {
                    let score = rings
                        .get(c.entry * per..(c.entry + 1) * per)
                        .map_or(f64::INFINITY, |ring| sides[side].score(ring, c.curvature_distance, RING_MU));
                    out.push((c, score));
                }
            }
            out
        })
        .collect();
    // (score, curvature distance, chosen model, place in its list)
    let mut all: Vec<(f64, f64, usize, usize)> = scored
        .iter()
        .enumerate()
        .flat_map(|(k, l)| l.iter().enumerate().map(move |(j, (c, s))| (*s, c.curvature_distance, k, j)))
        .collect();
    let order = |a: &(f64, f64, usize, usize), b: &(f64, f64, usize, usize)| {
        a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)).then(a.2.cmp(&b.2)).then(a.3.cmp(&b.3))
    };
    if all.len() > sc.budget {
        all.select_nth_unstable_by(sc.budget - 1, order);
        all.truncate(sc.budget);
    }
    all.sort_unstable_by(order);
    let mut kept: Vec<Vec<Candidate>> = vec![Vec::new(); chosen.len()];
    let mut kept_per_side: Vec<Vec<usize>> = vec![vec![0; estimates.len()]; chosen.len()];
    for &(_, _, k, j) in &all {
        let c = scored[k][j].0;
        kept_per_side[k][c.side as usize] += 1;
        kept[k].push(c);
    }
    let share = t.elapsed().as_secs_f64() / chosen.len().max(1) as f64;
    let mut lookups: Vec<Option<(Vec<Candidate>, f64)>> = vec![None; models.len()];
    let mut over_budget = vec![0usize; models.len()];
    for (k, (&i, candidates)) in chosen.iter().zip(kept).enumerate() {
        let mut offered = vec![0usize; estimates.len()];
        for (c, _) in &scored[k] {
            offered[c.side as usize] += 1;
        }
        over_budget[i] = offered.iter().zip(&kept_per_side[k]).filter(|(o, k)| o > k).count();
        lookups[i] = Some((candidates, share));
    }
    Some((with_own_lookups(models, lookups, estimates, params, lookup_for), over_budget))
}

/// The touch's rings on each side where a budgeted first pass chooses its candidates by them
/// ([`ScreenParams::ring_box_scale`]): `None` when it does not (off, no budget, an ablation's
/// lookup, or a touch whose curves sample no side's rings).
fn budget_ring_sides(estimates: &[ContactEstimate], params: &RecognizeParams) -> Option<Vec<SideRings>> {
    let sc = &params.screen;
    if sc.ring_box_scale <= 0.0 || sc.ring_candidates == 0 || sc.budget == 0 || params.lookup_per_model || params.lookup_every_entry {
        return None;
    }
    let sides: Vec<SideRings> = estimates.iter().map(|e| SideRings::of(e, &RING_RADII_MM)).collect();
    sides.iter().any(SideRings::scores).then_some(sides)
}

/// The budgeted `lookups` (`None` for the models the budget does not cover) with the models not
/// screened given their own lookups: the budget is not theirs.
fn with_own_lookups<M: Borrow<Model>>(
    models: &[M],
    lookups: Vec<Option<(Vec<Candidate>, f64)>>,
    estimates: &[ContactEstimate],
    params: &RecognizeParams,
    lookup_for: &(dyn Fn(&Model, &ContactEstimate) -> LookupParams + Sync),
) -> Lookups {
    lookups
        .into_iter()
        .zip(models)
        .map(|(l, m)| l.unwrap_or_else(|| lookup_candidates(m.borrow(), estimates, params, lookup_for)))
        .collect()
}

/// Whether `model`'s candidates are screened (meshes, with `screen.keep > 0`).
fn screened(model: &Model, params: &RecognizeParams) -> bool {
    params.screen.keep > 0 && matches!(model.geometry, ModelGeometry::Mesh(_))
}

/// Screens a model's candidates (see [`ScreenParams`]): their scores in candidate order (empty
/// when off), the ranks chosen for the full search, in candidate order, and the distance
/// queries spent.
pub fn screen(model: &Model, estimates: &[ContactEstimate], candidates: &[Candidate], params: &RecognizeParams) -> Screening {
    let sc = &params.screen;
    // Only the best `prefilter` stage-1 scores go on (the scan's case): a candidate that cannot
    // be among them may stop early, against the `prefilter`-th best score so far.
    let shared = sc.refine_iterations > 0
        && sc.prefilter > 0
        && sc.rescore <= sc.prefilter
        && sc.keep <= sc.prefilter
        && candidates.len() > sc.prefilter
        && params.search.bounded_sums
        && !params.unshared_scan_bound;
    screen_with(model, estimates, candidates, params, shared, None)
}

/// The screening of a prefix of the candidates done before ([`screen_with`]): its scores and
/// poses, in candidate order. With `redo_cut`, the candidates of the prefix that a bound across
/// the database cut (no score, no pose) are screened again.
#[derive(Clone, Copy)]
struct Known<'a> {
    scores: &'a [f64],
    poses: &'a ScreenedPoses,
    redo_cut: bool,
}

/// Candidates screened at a time when stage 1 shares a bound across them: the bound for a
/// chunk comes from the chunks before it, so the result does not depend on the schedule.
const SHARED_BOUND_CHUNK: usize = 128;

/// [`screen`], with or without stage 1's bound shared across the candidates. With it, a
/// candidate whose stage-1 score cannot be among the best `prefilter` gets an infinite score
/// instead of its own; the prefiltered candidates, their scores and poses, and the first
/// `prefilter` of the final order are those of the screening without it. When the choice
/// reaches past them (many candidates too close to better ones), the screening runs again
/// without the shared bound.
fn screen_with(
    model: &Model,
    estimates: &[ContactEstimate],
    candidates: &[Candidate],
    params: &RecognizeParams,
    shared: bool,
    known: Option<Known<'_>>,
) -> Screening {
    let sc = &params.screen;
    if !screened(model, params) || candidates.len() <= sc.keep {
        return Screening {
            scores: Vec::new(),
            chosen: (0..candidates.len()).collect(),
            poses: Vec::new(),
            evaluations: 0,
            cut_by_bound: 0,
        };
    }
    // The scores and poses of a prefix screened before are taken as they are: only the rest
    // is placed and refined. Exact where every candidate is screened on its own (no shared
    // bound, no prefilter, no rescoring: the first pass's settings).
    let known = known.filter(|k| {
        !shared && sc.prefilter == 0 && sc.rescore == 0 && k.scores.len() == k.poses.len() && k.scores.len() <= candidates.len()
    });
    let skip = known.map_or(0, |k| k.scores.len());
    // The candidates screened here: those after the known prefix, and those of the prefix a
    // bound cut when they are to be screened again.
    let redo: Vec<usize> = known
        .filter(|k| k.redo_cut)
        .map_or_else(Vec::new, |k| (0..skip).filter(|&i| !k.scores[i].is_finite() && k.poses.get(i).is_none()).collect());
    let fresh_at: Vec<usize> = redo.iter().copied().chain(skip..candidates.len()).collect();
    let fresh_owned: Vec<Candidate> = if redo.is_empty() { Vec::new() } else { fresh_at.iter().map(|&i| candidates[i]).collect() };
    let fresh: &[Candidate] = if redo.is_empty() { &candidates[skip..] } else { &fresh_owned };
    let par = !params.models_in_parallel_only;
    let database_bound = if sc.bound_mm > 0.0 { sc.bound_mm } else { f64::INFINITY };
    let mut evaluations = 0u64;
    let sp_params = &params.search;
    // Every candidate of a side sums its rotations' distances farthest point first in the same
    // order: computed once per side, not once per candidate.
    let far_orders: Vec<Option<Vec<usize>>> =
        estimates.iter().map(|e| (sp_params.far_first && !params.far_order_per_candidate).then(|| far_order_of(e, sc.stride))).collect();
    let rotation = if params.iterative_rotations { UnitQuaternion::from_matrix } else { rotation_of_frames };
    let superposer = |e| sp_params.superposer(model, e);
    // Stage 1: the placement at the seeded (or swept) rotations, no refinement, each rotation
    // stopped once it cannot beat the candidate's best so far or `bound`. Candidates are
    // independent: rayon spreads them (and the models) over the cores; the results come back
    // in candidate order, the same whatever the schedule.
    // The swept rotations: a full turn in steps of about `sweep_step_deg`.
    let sweep = || {
        let k = ((std::f64::consts::TAU / sc.sweep_step_deg.max(1.0).to_radians()).round() as usize).max(3);
        (0..k).map(move |i| i as f64 * std::f64::consts::TAU / k as f64)
    };
    // The patch frames of the patch sides' sites, each computed once: the scan's two patch
    // sides look up many of the same vertices, and a patch frame (a radius query and a plane
    // fit over the touch's span) costs far more than a site's own frame.
    let patch_frames = patch_frames_of(model, fresh, sc, par);
    let place = |c: &Candidate, bound: f64| -> (f64, Option<Placement>, u64) {
        let e = &estimates[c.side as usize];
        let frame = if c.side >= sc.first_patch_side {
            match c.site {
                Site::Vertex(v) => patch_frames.get(&v).copied().flatten(),
                Site::Uv { .. } => model.patch_frame_at(c.site, sc.patch_radius_mm),
            }
        } else {
            model.frame_at(c.site)
        };
        let Some(frame) = frame else { return (f64::INFINITY, None, 0) };
        let mut sp = superposer(e).with_far_order(sc.stride, far_orders.get(c.side as usize).and_then(|o| o.as_deref()));
        if let Site::Uv { u, v } = c.site {
            sp.uv_hint = (u, v);
        }
        let base = Placement::at(&frame, 0.0);
        let dir1 = model.table.entries.get(c.entry).map(|t| t.dir1);
        let mut thetas: Vec<f64> = Vec::new();
        let seeded = dir1.and_then(|d| (d - base.normal * base.normal.dot(&d)).try_normalize(1e-9));
        if sc.always_sweep {
            thetas.extend(sweep());
        }
        // The nearest-vertex lower bounds pay on swept rotations, most of them far from
        // fitting; around a trusted seed most placements nearly fit and their bounds rarely stop
        // a sum (the budgeted touches ran 4% slower with them: BENCHMARKS.md, twelfth round).
        let trusted = seeded.is_some() && sp_params.seed_trusted(c.k1, c.k2, e.k1, e.k2, e.curvature_sigma);
        sp.local_floors &= sc.always_sweep || !trusted;
        match seeded {
            Some(d) if trusted => {
                let t2 = base.normal.cross(&base.t1);
                let theta0 = d.dot(&t2).atan2(d.dot(&base.t1));
                let step = sc.seed_step_deg.max(0.1).to_radians();
                let n = (sc.seed_half_width_deg.max(0.0).to_radians() / step).floor() as i32;
                for seed in [theta0, theta0 + std::f64::consts::PI] {
                    thetas.extend((-n..=n).map(|k| seed + k as f64 * step));
                }
            }
            _ if sc.always_sweep => {}
            _ => thetas.extend(sweep()),
        }
        let (mut best, mut best_theta) = (f64::INFINITY, 0.0);
        for &t in &thetas {
            // Only the best rotation counts: the others stop once they cannot be it.
            let e = subset_error_below(&mut sp, &base.rotated(t), sc.stride, best.min(bound));
            if e < best {
                (best, best_theta) = (e, t);
            }
        }
        (best, Some(base.rotated(best_theta)), sp.evaluations)
    };
    let mut cut_at: Vec<usize> = Vec::new();
    // Those the database's bound cut (a frame, and every rotation stopped against it).
    let mut by_bound: Vec<usize> = Vec::new();
    let placed: Vec<(f64, Option<Placement>, u64)> = if shared {
        // The `prefilter` best finite scores so far (a max-heap): its top is the bound.
        let mut best_scores: std::collections::BinaryHeap<TotalF64> = std::collections::BinaryHeap::with_capacity(sc.prefilter + 1);
        let mut placed = Vec::with_capacity(fresh.len());
        for chunk in fresh.chunks(SHARED_BOUND_CHUNK) {
            let bound = if best_scores.len() == sc.prefilter { best_scores.peek().map_or(f64::INFINITY, |b| b.0) } else { f64::INFINITY };
            let done: Vec<(f64, Option<Placement>, u64)> = map_cores(chunk, par, |c| place(c, bound.min(database_bound)));
            for (k, d) in done.iter().enumerate() {
                if d.0.is_finite() {
                    best_scores.push(TotalF64(d.0));
                    if best_scores.len() > sc.prefilter {
                        best_scores.pop();
                    }
                } else if database_bound <= bound && d.1.is_some() {
                    by_bound.push(placed.len() + k);
                } else if bound.is_finite() && d.1.is_some() {
                    // A candidate with a frame whose every rotation stopped: cut by the bound.
                    cut_at.push(placed.len() + k);
                }
            }
            placed.extend(done);
        }
        placed
    } else {
        let placed = map_cores(fresh, par, |c| place(c, database_bound));
        if database_bound.is_finite() {
            by_bound.extend(placed.iter().enumerate().filter(|(_, p)| !p.0.is_finite() && p.1.is_some()).map(|(i, _)| i));
        }
        placed
    };
    evaluations += placed.iter().map(|p| p.2).sum::<u64>();
    // Stage 2: a short rigid refinement of the best `prefilter` placements (all when 0).
    let mut scores: Vec<f64> = placed.iter().map(|p| p.0).collect();
    let mut poses: Vec<Option<Isometry3<f64>>> =
        placed.iter().zip(fresh).map(|(p, c)| p.1.map(|pl| pl.model_from_data_by(&estimates[c.side as usize], rotation))).collect();
    // A cut candidate has no best rotation, so no screened pose; one the database's bound
    // cut is never searched, so it does not send the choice past the shared bound's exact
    // prefix either.
    for &i in cut_at.iter().chain(&by_bound) {
        poses[i] = None;
    }
    let cut = !cut_at.is_empty();
    let cut_by_bound = by_bound.len();
    if sc.refine_iterations > 0 {
        let mut order: Vec<usize> = (0..fresh.len()).collect();
        order.sort_by(|&a, &b| scores[a].total_cmp(&scores[b]).then(a.cmp(&b)));
        if sc.prefilter > 0 {
            order.truncate(sc.prefilter);
        }
        let refined: Vec<(usize, Isometry3<f64>, f64, u64)> = map_cores(&order, par, |&i| {
            let (score, Some(pl), _) = placed[i] else { return None };
            if !score.is_finite() {
                return None;
            }
            let e = &estimates[fresh[i].side as usize];
            let mut sp = superposer(e);
            let (refined, e_refined) = refine_pose_subset(&mut sp, pl.model_from_data_by(e, rotation), sc.refine_iterations, sc.stride);
            Some((i, refined, e_refined, sp.evaluations))
        })
        .into_iter()
        .flatten()
        .collect();
        for (i, refined, e_refined, spent) in refined {
            if e_refined < scores[i] {
                scores[i] = e_refined;
                poses[i] = Some(refined);
            }
            evaluations += spent;
        }
    }
    if let Some(k) = known {
        let mut all_scores = k.scores.to_vec();
        all_scores.resize(candidates.len(), f64::INFINITY);
        let mut all_poses = k.poses.dense();
        all_poses.resize(candidates.len(), None);
        for (j, &i) in fresh_at.iter().enumerate() {
            all_scores[i] = scores[j];
            all_poses[i] = poses[j];
        }
        (scores, poses) = (all_scores, all_poses);
    }
    let mut order: Vec<usize> = (0..candidates.len()).collect();
    order.sort_by(|&a, &b| scores[a].total_cmp(&scores[b]).then(a.cmp(&b)));
    // Stage 3: the best `rescore` refined again on every data point; they are chosen first, by
    // that score (subset and full scores are not compared with each other).
    if sc.rescore > 0 {
        let n = sc.rescore.min(order.len());
        let rescored: Vec<(usize, Isometry3<f64>, f64, u64)> = map_cores(&order[..n], par, |&i| {
            let pose = poses[i]?;
            if !scores[i].is_finite() {
                return None;
            }
            let mut sp = superposer(&estimates[candidates[i].side as usize]);
            let (refined, e_full) = refine_pose_subset(&mut sp, pose, sc.refine_iterations.max(1), 1);
            Some((i, refined, e_full, sp.evaluations))
        })
        .into_iter()
        .flatten()
        .collect();
        let mut full: Vec<(f64, usize)> = Vec::with_capacity(n);
        for (i, refined, e_full, spent) in rescored {
            evaluations += spent;
            scores[i] = e_full;
            poses[i] = Some(refined);
            full.push((e_full, i));
        }
        full.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        let rescored: Vec<usize> = full.iter().map(|x| x.1).collect();
        let rest = order.iter().copied().filter(|i| !rescored.contains(i));
        order = rescored.iter().copied().chain(rest).collect();
    }
    let mut chosen: Vec<usize> = Vec::new();
    for (position, i) in order.into_iter().enumerate() {
        if chosen.len() >= sc.keep {
            break;
        }
        if cut && position >= sc.prefilter {
            // Past the candidates whose scores the shared bound kept exact: again without it
            // (the queries of both runs counted).
            let mut again = screen_with(model, estimates, candidates, params, false, None);
            again.evaluations += evaluations;
            return again;
        }
        let c = &candidates[i];
        let close = sc.min_separation_mm > 0.0
            && chosen
                .iter()
                .any(|&j| candidates[j].side == c.side && (candidates[j].point_model - c.point_model).norm() < sc.min_separation_mm);
        if !close && scores[i].is_finite() {
            chosen.push(i);
        }
    }
    chosen.sort_unstable();
    Screening { scores, chosen, poses, evaluations, cut_by_bound }
}

/// [`Model::patch_frame_at`] of every mesh vertex that a candidate of a patch side (from
/// `first_patch_side` on) sits at, once per vertex, spread over the cores when `par`.
fn patch_frames_of(
    model: &Model,
    candidates: &[Candidate],
    sc: &ScreenParams,
    par: bool,
) -> std::collections::HashMap<u32, Option<SiteFrame>> {
    let mut sites: Vec<u32> = candidates
        .iter()
        .filter(|c| c.side >= sc.first_patch_side)
        .filter_map(|c| match c.site {
            Site::Vertex(v) => Some(v),
            Site::Uv { .. } => None,
        })
        .collect();
    sites.sort_unstable();
    sites.dedup();
    let frames = map_cores(&sites, par, |&v| model.patch_frame_at(Site::Vertex(v), sc.patch_radius_mm));
    sites.into_iter().zip(frames).collect()
}

impl Recognizer {
    /// Loads nothing: wraps already-loaded models.
    pub fn new(models: Vec<Model>, params: RecognizeParams) -> Recognizer {
        Recognizer { models, params }
    }

    /// Recognizes one touch.
    pub fn recognize(&self, touch: &Touch, progress: &Progress) -> Result<Recognition, EstimateError> {
        recognize_with(&self.models, touch, &self.params, progress)
    }
}

/// The pose data → model as a 3×3 rotation (row-major) and a translation, for JSON output.
pub fn pose_rows(pose: &Isometry3<f64>) -> ([[f64; 3]; 3], [f64; 3]) {
    let r = pose.rotation.to_rotation_matrix();
    let m = r.matrix();
    let rows = [[m[(0, 0)], m[(0, 1)], m[(0, 2)]], [m[(1, 0)], m[(1, 1)], m[(1, 2)]], [m[(2, 0)], m[(2, 1)], m[(2, 2)]]];
    let t = pose.translation.vector;
    (rows, [t.x, t.y, t.z])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::mesh::test_shapes::torus;
    use crate::recognition::model::TableParams;
    use crate::recognition::search::pose_error_subset;
    use crate::recognition::simulate_on_model;
    use crate::touch::estimate_contact;
    use crate::touch::simulate::{ContactSpec, SimulateParams};
    use nalgebra::Point3;
    use rand::SeedableRng;

    /// The sparse screened poses give back every candidate's pose as the dense list had it,
    /// `None` past the end, and hold only the poses there are.
    #[test]
    fn screened_poses_keep_each_candidates_pose_and_only_those_there_are() {
        let pose = |k: f64| Some(Isometry3::new(nalgebra::Vector3::new(k, -k, 0.5), nalgebra::Vector3::new(0.0, 0.1 * k, 0.0)));
        let dense: Vec<Option<Isometry3<f64>>> = (0..1000).map(|i| if i % 7 == 3 { pose(i as f64) } else { None }).collect();
        let sparse = ScreenedPoses::of(&dense);
        assert_eq!((sparse.len(), sparse.is_empty()), (1000, false));
        for (i, p) in dense.iter().enumerate() {
            assert_eq!(sparse.get(i), *p, "candidate {i}");
        }
        assert_eq!(sparse.get(1000), None);
        assert_eq!(sparse.get(usize::MAX), None);
        assert_eq!(sparse.dense(), dense);
        // 143 poses and their indices, against 64 bytes per candidate densely.
        assert_eq!(sparse.heap_bytes(), 143 * (std::mem::size_of::<Isometry3<f64>>() + 4));
        assert!(sparse.heap_bytes() < dense.len() * std::mem::size_of::<Option<Isometry3<f64>>>() / 7);
        let empty = ScreenedPoses::of(&[]);
        assert!(empty.is_empty() && empty.get(0).is_none() && empty == ScreenedPoses::default());
        let full: Vec<Option<Isometry3<f64>>> = (0..5).map(|i| pose(i as f64)).collect();
        assert_eq!(ScreenedPoses::of(&full).dense(), full);
    }

    /// Screens a noisy torus touch the way the scan does (every table entry, swept rotations)
    /// with `rescore` candidates refined again on every point; returns the screening, the
    /// candidates, the estimate and the model.
    fn scan_screening(rescore: usize) -> (Screening, Vec<Candidate>, ContactEstimate, Model) {
        let model = Model::from_mesh("torus", torus(40.0, 15.0, 180, 70), &TableParams::default());
        let sim = SimulateParams { noise_mm: 0.3, ..SimulateParams::default() };
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(21);
        let (touch, _) = simulate_on_model(&model, ContactSpec::Near(Point3::new(0.0, 55.0, 0.0)), &sim, 21, &mut rng).unwrap();
        let est = estimate_contact(&touch, &EstimateParams::default()).unwrap();
        let scan = LookupParams { tolerance: f64::INFINITY, sigma_scale: 0.0, max_candidates: 0, min_separation_mm: 6.0 };
        let candidates = model.table.lookup(est.k1, est.k2, est.curvature_sigma, &scan, 0);
        let s = screen_with(&model, std::slice::from_ref(&est), &candidates, &scan_params(rescore), false, None);
        (s, candidates, est, model)
    }

    /// The scan's screening, small: swept rotations, 60 prefiltered, 4 kept, `rescore` rescored.
    fn scan_params(rescore: usize) -> RecognizeParams {
        let mut params = RecognizeParams::default();
        params.screen.always_sweep = true;
        params.screen.sweep_step_deg = 30.0;
        params.screen.prefilter = 60;
        params.screen.keep = 4;
        params.screen.min_separation_mm = 0.0;
        params.screen.rescore = rescore;
        params
    }

    /// The speed-ups (the nearest-vertex grid, the bounded distance sums, the k1-ordered
    /// lookup and its grid thinning, the refinement's reused projections, the farthest-first
    /// bounded sums, the scan's shared
    /// bound, the candidates spread over the cores) change what a recognition costs, not what it answers: on touches of two of three
    /// shapes, the same model with the same error and contact as with all of them off, for fewer
    /// distance queries.
    #[test]
    fn the_speed_ups_name_the_same_model_with_the_same_error_as_the_exhaustive_search() {
        use crate::geometry::mesh::test_shapes::{ellipsoid, icosphere};
        use crate::recognition::superposition::MeshDistance;
        let table = TableParams::default();
        let models = vec![
            Model::from_mesh("torus", torus(40.0, 15.0, 180, 70), &table),
            Model::from_mesh("ellipsoid", ellipsoid(45.0, 30.0, 20.0, 5), &table),
            Model::from_mesh("sphere", icosphere(30.0, 40), &table),
        ];
        let fast = RecognizeParams::default();
        let mut slow = fast;
        slow.search.mesh_distance = MeshDistance::LocalKdTree;
        slow.search.bounded_sums = false;
        slow.lookup_every_entry = true;
        slow.pairwise_thinning = true;
        slow.full_sort_lookups = true;
        slow.lookup_per_model = true;
        slow.search.reuse_projections = false;
        slow.search.far_first = false;
        slow.search.capped_queries = false;
        slow.search.local_floors = false;
        slow.unshared_scan_bound = true;
        slow.models_in_parallel_only = true;
        let sim = SimulateParams::default();
        let mut compared = 0;
        for (k, model) in models.iter().take(2).enumerate() {
            for seed in [3u64, 4] {
                let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
                let contact = if k == 0 { ContactSpec::Near(Point3::new(0.0, 55.0, 0.0)) } else { ContactSpec::Random };
                let (touch, _) = simulate_on_model(model, contact, &sim, seed, &mut rng).unwrap();
                let a = recognize(&models, &touch, &fast).unwrap();
                let b = recognize(&models, &touch, &slow).unwrap();
                assert_eq!(a.recognized, b.recognized, "{} seed {seed}", model.name);
                let (x, y) = (a.best().unwrap(), b.best().unwrap());
                assert!((x.error - y.error).abs() <= 1e-9, "{} seed {seed}: error {} against {}", model.name, x.error, y.error);
                assert!((x.contact_model - y.contact_model).norm() <= 1e-6, "{} seed {seed}: contacts apart", model.name);
                let queries = |r: &Recognition| r.models.iter().map(ModelResult::evaluations).sum::<u64>();
                assert!(queries(&a) < queries(&b), "{} seed {seed}: {} queries against {}", model.name, queries(&a), queries(&b));
                compared += 1;
            }
        }
        assert_eq!(compared, 4);
    }

    /// A touch on an ellipsoid fits as well at its images under the ellipsoid's half-turns.
    /// With one search kept, the winner's alternative searches start from its best-screened
    /// candidates more than 5 mm away and reach one of those images, so the searches alone say
    /// the location is not determined; their queries count, and the answer only gets better.
    #[test]
    fn the_winners_alternative_searches_find_a_placement_as_good_elsewhere() {
        use crate::geometry::mesh::test_shapes::ellipsoid;
        let model = Model::from_mesh("ellipsoid", ellipsoid(45.0, 30.0, 20.0, 5), &TableParams::default());
        let mut with = RecognizeParams::default();
        with.screen.keep = 1;
        with.screen.contention = 0.0;
        with.widen.ratio = 0.0;
        with.widen.scan_ratio = 0.0;
        assert_eq!(with.screen.alternatives, DEFAULT_ALTERNATIVES);
        let without = RecognizeParams { screen: ScreenParams { alternatives: 0, ..with.screen }, ..with };
        for seed in [0u64, 5, 10] {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
            let (touch, _) = simulate_on_model(&model, ContactSpec::Random, &SimulateParams::default(), seed, &mut rng).unwrap();
            let a = recognize(std::slice::from_ref(&model), &touch, &without).unwrap();
            let b = recognize(std::slice::from_ref(&model), &touch, &with).unwrap();
            let (wa, wb) = (&a.models[0], &b.models[0]);
            assert_eq!(wa.searches.len(), 1, "seed {seed}: {:?} {} candidates, {:?}", wa.status, wa.candidates.len(), a.unknown);
            let extra = &wb.searches[1..];
            assert!(!extra.is_empty() && extra.len() <= DEFAULT_ALTERNATIVES, "seed {seed}: {} searches", wb.searches.len());
            let first = wa.best().unwrap().contact_model;
            for s in extra {
                assert!((s.candidate.point_model - first).norm() > LOCATION_DETERMINED_MM, "seed {seed}");
            }
            assert!(wb.error().unwrap() <= wa.error().unwrap(), "seed {seed}");
            assert_eq!(
                wb.evaluations(),
                wa.evaluations() + extra.iter().map(SearchTrace::evaluations).sum::<u64>() + wb.other_search_evaluations
                    - wa.other_search_evaluations
            );
            // One search spreads nowhere; with the alternatives the searches themselves end
            // tens of millimetres apart, as well fitted (the slack of one placement says the
            // same on this coarse ellipsoid, but only as a linear bound).
            assert_eq!(wa.location_spread_mm(a.indistinguishable_mm().unwrap()), Some(0.0), "seed {seed}");
            assert!(wb.location_spread_mm(b.indistinguishable_mm().unwrap()).unwrap() > 20.0, "seed {seed}");
            assert_eq!(b.location_determined(), Some(false), "seed {seed}");
        }
    }

    /// A bounded sum gives the full sum's value whenever that value is below the bound, even
    /// when the bound is the value itself (rounding never stops it early), and stops early,
    /// with fewer distance queries, when the bound is lower.
    #[test]
    fn a_bounded_sum_stops_only_once_its_mean_cannot_be_below_the_bound() {
        use crate::recognition::superposition::{Placement, subset_error};
        let (_, candidates, est, model) = scan_screening(0);
        let params = RecognizeParams::default().search;
        let mut checked = 0;
        for c in candidates.iter().take(40) {
            let Some(frame) = model.frame_at(c.site) else { continue };
            let pl = Placement::at(&frame, 0.7);
            let mut sp = params.superposer(&model, &est);
            let full = subset_error(&mut sp, &pl, 1);
            let full_queries = std::mem::take(&mut sp.evaluations);
            assert!(full.is_finite() && full > 0.0);
            assert_eq!(subset_error_below(&mut sp, &pl, 1, full), full);
            assert_eq!(subset_error_below(&mut sp, &pl, 1, full * (1.0 + 1e-9)), full);
            sp.evaluations = 0;
            assert_eq!(subset_error_below(&mut sp, &pl, 1, 0.5 * full), f64::INFINITY);
            assert!(sp.evaluations < full_queries, "{} queries against {full_queries}", sp.evaluations);
            sp.bounded_sums = false;
            assert_eq!(subset_error_below(&mut sp, &pl, 1, 0.5 * full), full);
            checked += 1;
        }
        assert!(checked >= 20, "{checked} candidates checked");
    }

    /// The scan's stage 1 with its bound shared across the candidates (a candidate stops once
    /// it cannot be among the best `prefilter`) chooses the same candidates with the same
    /// scores and poses as without, and its first `prefilter` candidates in score order are
    /// the same, for fewer distance queries; the candidates it cut carry an infinite score.
    /// The screening's nearest-vertex lower bounds change what a sum costs, not what it gives:
    /// every swept placement of the scan's candidates on a noisy torus touch has bit for bit
    /// the same bounded subset error with them as without, against bounds from the best
    /// placements' scores to far above them; some sums stop on the bounds alone, and the whole
    /// screening keeps the same scores, poses and choice.
    #[test]
    fn the_local_floors_keep_every_bounded_sum_and_the_screening_bit_for_bit() {
        use crate::recognition::superposition::{Placement, subset_error};
        let (exact, candidates, est, model) = scan_screening(16);
        let mut off = RecognizeParams::default().search;
        off.local_floors = false;
        let on = RecognizeParams::default().search;
        let (mut compared, mut floored) = (0, 0);
        for c in candidates.iter().step_by(7).take(60) {
            let Some(frame) = model.frame_at(c.site) else { continue };
            for k in 0..8 {
                let pl = Placement::at(&frame, k as f64 * std::f64::consts::TAU / 8.0);
                let full = subset_error(&mut off.superposer(&model, &est), &pl, 4);
                for bound in [0.05, 0.3, 1.0, full, full.next_up(), 2.0 * full, f64::INFINITY] {
                    let mut a = on.superposer(&model, &est);
                    let mut b = off.superposer(&model, &est);
                    assert_eq!(subset_error_below(&mut a, &pl, 4, bound).to_bits(), subset_error_below(&mut b, &pl, 4, bound).to_bits());
                    floored += a.floored;
                    compared += 1;
                }
            }
        }
        assert!(compared > 2000 && floored > 100, "{compared} sums, {floored} stopped on the bounds");
        let mut params = scan_params(16);
        params.search.local_floors = false;
        let without = screen_with(&model, std::slice::from_ref(&est), &candidates, &params, false, None);
        assert_eq!(without.chosen, exact.chosen);
        assert_eq!(without.poses, exact.poses);
        assert_eq!(
            without.scores.iter().map(|s| s.to_bits()).collect::<Vec<_>>(),
            exact.scores.iter().map(|s| s.to_bits()).collect::<Vec<_>>()
        );
    }

    #[test]
    fn the_shared_bound_keeps_the_prefiltered_candidates_and_the_choice_exact() {
        let (exact, candidates, est, model) = scan_screening(16);
        let params = scan_params(16);
        let fast = screen_with(&model, std::slice::from_ref(&est), &candidates, &params, true, None);
        assert!(candidates.len() > 4 * params.screen.prefilter, "{} candidates", candidates.len());
        assert_eq!(fast.chosen, exact.chosen);
        let ranked = |s: &Screening| {
            let mut order: Vec<usize> = (0..s.scores.len()).collect();
            order.sort_by(|&a, &b| s.scores[a].total_cmp(&s.scores[b]).then(a.cmp(&b)));
            order.truncate(params.screen.prefilter);
            order
        };
        assert_eq!(ranked(&fast), ranked(&exact));
        for i in ranked(&exact) {
            assert_eq!(fast.scores[i], exact.scores[i], "candidate {i}");
            assert_eq!(fast.poses[i], exact.poses[i], "candidate {i}");
        }
        let cut = fast.scores.iter().zip(&exact.scores).filter(|(f, e)| f.is_infinite() && e.is_finite()).count();
        assert!(cut > candidates.len() / 2, "{cut} of {} candidates cut", candidates.len());
        assert!(fast.evaluations < exact.evaluations, "{} queries against {}", fast.evaluations, exact.evaluations);
        // Every cut candidate's own score is above the prefilter's last.
        let last = exact.scores[*ranked(&exact).last().unwrap()];
        for (i, (f, e)) in fast.scores.iter().zip(&exact.scores).enumerate() {
            if f.is_infinite() && e.is_finite() {
                assert!(*e >= last, "a cut candidate scored {e}, below the prefilter's last {last}");
                assert_eq!(fast.poses[i], None, "cut candidate {i} has no screened pose");
            }
        }
    }

    /// A bounded sum that asks for its terms in another order (farthest point first) returns
    /// bit for bit what the index-order sum with its early stop returns, for limits below,
    /// at and just around the sum, and stops early when the limit is low.
    #[test]
    fn a_reordered_bounded_sum_is_the_index_order_sum_bit_for_bit() {
        use crate::recognition::superposition::bounded_sum;
        use rand::Rng;
        use rand::seq::SliceRandom;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(31);
        let (mut asked_low, mut offered_low) = (0usize, 0usize);
        for n in [1usize, 7, 16, 63, 64, 65, 200] {
            for trial in 0..40 {
                let terms: Vec<f64> = (0..n).map(|_| rng.random_range(0.0..3.0) * if rng.random_bool(0.2) { 1e-8 } else { 1.0 }).collect();
                let exact = terms.iter().fold(0.0, |a, &t| a + t);
                let mut order: Vec<usize> = (0..n).collect();
                order.shuffle(&mut rng);
                // A prefix's sum as the limit puts the stop exactly at a term.
                let prefix = terms[..n / 2].iter().fold(0.0, |a, &t| a + t);
                for limit in [0.3 * exact, exact * (1.0 - 1e-15), exact, exact * (1.0 + 1e-15), 2.0 * exact, f64::INFINITY, prefix] {
                    let canonical = bounded_sum(n, &[], limit, |i, _| terms[i]);
                    let mut asked = 0;
                    let reordered = bounded_sum(n, &order, limit, |i, _| {
                        asked += 1;
                        terms[i]
                    });
                    assert_eq!(reordered.to_bits(), canonical.to_bits(), "{n} terms, trial {trial}, limit {limit} of {exact}");
                    // A term at or above its cap may come back as ∞ (a capped query): the same
                    // answer in either order, and the cap is never below a term the sum needs.
                    let capped = |i: usize, cap: f64| if terms[i] >= cap { f64::INFINITY } else { terms[i] };
                    let (mut needed_at_cap, mut t_sum) = (false, 0.0);
                    let in_index_order = bounded_sum(n, &[], limit, |i, cap| {
                        // Below the cap, the sum with this term must still be below the limit
                        // or the term is one the index-order sum stops at anyway.
                        needed_at_cap |= terms[i] >= cap && t_sum + terms[i] < limit;
                        t_sum += terms[i];
                        capped(i, cap)
                    });
                    assert!(!needed_at_cap, "a cap below a term the sum needed: limit {limit} of {exact}");
                    assert_eq!(in_index_order.to_bits(), canonical.to_bits(), "capped, {n} terms, trial {trial}, limit {limit} of {exact}");
                    let reordered_capped = bounded_sum(n, &order, limit, capped);
                    assert_eq!(
                        reordered_capped.to_bits(),
                        canonical.to_bits(),
                        "capped, reordered, {n} terms, trial {trial}, limit {limit}"
                    );
                    if limit < 0.5 * exact {
                        (asked_low, offered_low) = (asked_low + asked, offered_low + n);
                    }
                }
            }
        }
        assert!(asked_low * 10 < offered_low * 8, "{asked_low} of {offered_low} terms asked for under low limits");
    }

    /// With the convex side alone the scan's patch-normal estimate is side 1: its candidates
    /// are placed on the model's patch frame (the touch's patch normal onto the site's patch
    /// normal), not on the site's own normal.
    #[test]
    fn with_the_convex_side_alone_the_patch_normal_estimate_is_placed_on_the_patch_frame() {
        let (_, candidates, est, model) = scan_screening(0);
        let patched = est.patch_normal().and_then(|n| est.with_normal(n)).expect("the torus touch has a patch normal");
        let cands: Vec<Candidate> = candidates.iter().take(40).map(|c| Candidate { side: 1, ..*c }).collect();
        let mut params = scan_params(0);
        params.screen.refine_iterations = 0;
        params.screen.patch_radius_mm = est.span_radius_mm();
        params.screen.first_patch_side = 1;
        let s = screen_with(&model, &[est.clone(), patched.clone()], &cands, &params, false, None);
        let mut apart = 0;
        for (i, c) in cands.iter().enumerate() {
            let pose = s.poses[i].expect("a screened pose");
            let frame = model.patch_frame_at(c.site, params.screen.patch_radius_mm).unwrap();
            let placed = pose.rotation * patched.normal;
            assert!((placed - frame.normal).norm() < 1e-9, "candidate {i}: the patch normal lands off the patch frame");
            apart += usize::from((placed - model.frame_at(c.site).unwrap().normal).norm() > 1e-6);
        }
        assert!(apart > 0, "every site's patch normal is its own normal: the test shows nothing");
    }

    /// The patch frames are computed once per site for every patch side: the two patch sides
    /// of the same sites get, bit for bit, the scores and poses each gets screened alone, and
    /// each frame is the site's own [`Model::patch_frame_at`].
    #[test]
    fn patch_sides_at_the_same_sites_share_one_patch_frame_each_and_screen_as_alone() {
        let (_, candidates, est, model) = scan_screening(0);
        let patched = est.patch_normal().and_then(|n| est.with_normal(n)).expect("the torus touch has a patch normal");
        let estimates = [est.clone(), est.flipped(), patched.clone(), patched.flipped()];
        let mut params = scan_params(0);
        params.screen.patch_radius_mm = est.span_radius_mm();
        let on = |side: u8| -> Vec<Candidate> { candidates.iter().take(30).map(|c| Candidate { side, ..*c }).collect() };
        let both: Vec<Candidate> = on(2).into_iter().chain(on(3)).collect();
        let frames = patch_frames_of(&model, &both, &params.screen, false);
        assert_eq!(frames.len(), 30, "one frame per site");
        for c in &both {
            let Site::Vertex(v) = c.site else { panic!("a mesh site") };
            let (memo, own) = (frames[&v].unwrap(), model.patch_frame_at(c.site, params.screen.patch_radius_mm).unwrap());
            assert_eq!((memo.point, memo.normal, memo.t1, memo.t2), (own.point, own.normal, own.t1, own.t2));
        }
        let together = screen_with(&model, &estimates, &both, &params, false, None);
        for (side, half) in [(2u8, 0..30), (3, 30..60)] {
            let alone = screen_with(&model, &estimates, &on(side), &params, false, None);
            let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&together.scores[half.clone()]), bits(&alone.scores), "side {side}");
            assert_eq!(together.poses[half], alone.poses[..], "side {side}");
        }
    }

    /// A session saved after a scan holds scores cut by the shared bound (∞): they are written
    /// as `null` and read back as ∞, where plain JSON numbers would make the file unreadable.
    #[test]
    fn screening_scores_not_scored_to_the_end_survive_a_json_round_trip() {
        #[derive(Serialize, Deserialize)]
        struct Scores {
            #[serde(with = "crate::io::infinite_as_null_seq")]
            v: Vec<f64>,
        }
        let text = serde_json::to_string(&Scores { v: vec![0.5, f64::INFINITY, 2.25] }).unwrap();
        assert_eq!(text, r#"{"v":[0.5,null,2.25]}"#);
        let back: Scores = serde_json::from_str(&text).unwrap();
        assert_eq!(back.v, vec![0.5, f64::INFINITY, 2.25]);
    }

    #[test]
    fn rescoring_chooses_the_scan_candidates_by_their_error_over_every_data_point() {
        let stride = ScreenParams::default().stride;
        for (rescore, scored_with) in [(0usize, stride), (16, 1)] {
            let (s, candidates, est, model) = scan_screening(rescore);
            assert!(candidates.len() > 40, "{} candidates", candidates.len());
            assert_eq!(s.chosen.len(), 4);
            for &i in &s.chosen {
                let pose = s.poses[i].expect("a chosen candidate has its screened pose");
                let mut sp = SearchParams::default().superposer(&model, &est);
                let at_pose = pose_error_subset(&mut sp, &pose, scored_with);
                assert!(
                    (s.scores[i] - at_pose).abs() < 1e-9,
                    "rescore {rescore}: candidate {i} scored {} but its pose has error {at_pose} over every {scored_with}. point",
                    s.scores[i]
                );
            }
            if rescore > 0 {
                // The chosen four are the best four full scores: every other finite full score
                // is at least as high. The rescored ones are those whose score is the full
                // error at their pose.
                let worst_chosen = s.chosen.iter().map(|&i| s.scores[i]).fold(f64::NEG_INFINITY, f64::max);
                let mut sp = SearchParams::default().superposer(&model, &est);
                let mut rescored = 0;
                for i in 0..candidates.len() {
                    let Some(pose) = s.poses[i] else { continue };
                    if !s.chosen.contains(&i) && (s.scores[i] - pose_error_subset(&mut sp, &pose, 1)).abs() < 1e-9 {
                        rescored += 1;
                        assert!(s.scores[i] >= worst_chosen, "candidate {i} scored {} below a chosen one ({worst_chosen})", s.scores[i]);
                    }
                }
                assert!(rescored >= 11, "only {rescored} others were rescored");
            }
        }
    }
}
