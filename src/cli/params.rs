//! Command-line flags for the recognition parameters, shared by every subcommand that recognizes.

use clap::{Args, ValueEnum};

use crate::recognition::superposition::{ClosedFormDistance, MeshDistance};
use crate::recognition::{RecognizeParams, Sides};

/// Most candidates per model and side `--max-candidates` accepts.
pub const MAX_CANDIDATES: usize = 10_000;

/// Widest box, in the touch's curvature uncertainty, `--ring-box-scale` accepts.
pub const MAX_RING_BOX_SCALE: f64 = 100.0;

/// Widest screening offsets around a seeded rotation, degrees, that `--seed-half-width` and a
/// session accept: a half-turn, past which the offsets around the seed and around its
/// half-turn only repeat one another.
pub const MAX_SEED_HALF_WIDTH_DEG: f64 = 180.0;

/// The largest `--screen-stride`: more than any touch's samples per curve, so one point.
pub const MAX_SCREEN_STRIDE: usize = 1000;

/// The most refinement steps a screened candidate may take (`--screen-refine-steps`, and a
/// session's `screen.refine_iterations`).
pub const MAX_SCREEN_REFINE_STEPS: usize = 10_000;

/// Distance on meshes.
#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum MeshDistanceArg {
    /// Exact point-to-triangle distance (BVH projection).
    Projection,
    /// The method's plane-walk correspondence.
    PlaneWalk,
    /// Exact distance to the triangles around the nearest vertex (default; the nearest vertex
    /// from the nearest-vertex grid, the k-d tree outside it).
    Local,
    /// The same with the nearest vertex from the k-d tree alone (slower; to measure the grid).
    LocalKdTree,
}

/// Distance on closed forms.
#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum ClosedDistanceArg {
    /// First-order Taylor distance to the implicit surface.
    Taylor,
    /// Numerical closest point on the parametric surface.
    ClosestPoint,
}

/// Which normal orientations to try.
#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum SidesArg {
    /// The convex side only (the method).
    Convex,
    /// Both sides (default).
    Both,
}

/// Recognition parameters; each default is the library's (see `RecognizeParams`).
#[derive(Args, Debug, Clone, Default)]
pub struct ParamArgs {
    /// Curvature box half-width τ, mm⁻¹ (method: 0.01).
    #[arg(long)]
    pub tolerance: Option<f64>,
    /// Widen τ to this many σ of the touch's curvature uncertainty (0 = fixed box).
    #[arg(long)]
    pub sigma_scale: Option<f64>,
    /// Most candidates per model and side, from 1 to [`MAX_CANDIDATES`].
    #[arg(long)]
    pub max_candidates: Option<usize>,
    /// Drop candidates closer than this to a better one, mm.
    #[arg(long)]
    pub min_separation: Option<f64>,
    /// Samples each side of the contact in the curve fits (0 = all).
    #[arg(long)]
    pub half_window: Option<usize>,
    /// Degree of the per-curve polynomial fit.
    #[arg(long)]
    pub degree: Option<usize>,
    /// Rotation bracket, degrees.
    #[arg(long)]
    pub theta_step: Option<f64>,
    /// Tolerance of the rotation search's golden section, degrees (ours; default 1, 0.05 before
    /// issue 11's eleventh round).
    #[arg(long)]
    pub theta_tol: Option<f64>,
    /// Distance on meshes.
    #[arg(long, value_enum)]
    pub mesh_distance: Option<MeshDistanceArg>,
    /// Distance on closed forms.
    #[arg(long, value_enum)]
    pub closed_distance: Option<ClosedDistanceArg>,
    /// Skip the final rigid refinement (the method as published).
    #[arg(long)]
    pub no_refine: bool,
    /// Start each mesh candidate's full search from its best screened pose (`true`) instead of
    /// a new rotation search at its site (`false`).
    #[arg(long)]
    pub search_from_screened: Option<bool>,
    /// Search every chosen candidate from its screened pose first, and from its site too only
    /// on the models whose best fit is within this multiple of the best (`0` = every search
    /// from its site).
    #[arg(long)]
    pub contention: Option<f64>,
    /// Screening rotations around each seeded one: offsets up to this many degrees either
    /// side, in steps of `--seed-step` (the default 0: the seed and its half-turn alone).
    #[arg(long)]
    pub seed_half_width: Option<f64>,
    /// The step of those offsets, degrees.
    #[arg(long)]
    pub seed_step: Option<f64>,
    /// Screen each candidate on every this-many-th data point (the default 4).
    #[arg(long)]
    pub screen_stride: Option<usize>,
    /// Gauss–Newton steps of each screened candidate's refinement (the default 3; `0` = the
    /// placement at its seeded rotations alone).
    #[arg(long)]
    pub screen_refine_steps: Option<usize>,
    /// Normal orientations to try.
    #[arg(long, value_enum)]
    pub sides: Option<SidesArg>,
    /// Search again with a widened lookup when the best error exceeds this multiple of the
    /// touch's noise floor (`0` = never).
    #[arg(long)]
    pub widen_ratio: Option<f64>,
    /// Answer unknown when even the best model's error exceeds this multiple of its floor
    /// (`0` = always name the best-fitting model).
    #[arg(long)]
    pub unknown_ratio: Option<f64>,
    /// Prior probability that the touched object is not in the database (for the confidence).
    #[arg(long)]
    pub prior_unknown: Option<f64>,
    /// Refine only the best this many screened candidates per model by their unrefined score
    /// in the first and widened passes (`0` = refine every one).
    #[arg(long)]
    pub screen_prefilter: Option<usize>,
    /// Screen at most this many candidates over the whole database in the first pass, the
    /// nearest to the touch's curvature first, whichever model they belong to; a first pass
    /// that fits nothing to the noise runs again without it (`0` = every model screens its
    /// own lookup).
    #[arg(long)]
    pub screen_budget: Option<usize>,
    /// A lifted budget grows by this factor at a time until the answer fits to the noise and
    /// is clear (`0` = straight to every model's whole lookup).
    #[arg(long)]
    pub lift_growth: Option<usize>,
    /// A lifted budget's new candidates are neither refined nor searched when no screened
    /// rotation places the touch within this multiple of the best fit before the lift (`0` =
    /// no bound).
    #[arg(long)]
    pub lift_bound: Option<f64>,
    /// The scan's candidates are neither refined nor searched when no swept rotation places
    /// the touch within this multiple of the best fit before the scan (`0` = no bound).
    #[arg(long)]
    pub scan_bound: Option<f64>,
    /// Search the winner again from this many of its best-screened candidates farther than
    /// 5 mm from its placement, to find an equally good placement elsewhere (`0` = none).
    #[arg(long)]
    pub alternatives: Option<usize>,
    /// The budgeted first pass chooses its candidates by height rings from a lookup box this
    /// many times the touch's curvature uncertainty wide (`0` = by curvature alone).
    #[arg(long)]
    pub ring_box_scale: Option<f64>,
    /// Candidates per side and model that retrieval by rings scores (`0` = by curvature alone).
    #[arg(long)]
    pub ring_candidates: Option<usize>,
    /// Run the last-resort scan when even the widened pass leaves the best fit above this
    /// multiple of the touch's noise floor (`0` = never).
    #[arg(long)]
    pub scan_ratio: Option<f64>,
    /// Scan only the models whose fit before the scan is within this factor of the best one's
    /// (`0` = every model).
    #[arg(long)]
    pub scan_within: Option<f64>,
    /// A best fit up to this multiple of its floor counts as at the floor (no lift, widening or
    /// scan) when its residuals look like the sensor's noise (`0` = the ratio alone).
    #[arg(long)]
    pub white_ratio: Option<f64>,
    /// The residuals' whiteness (1 = independent noise) from which a fit counts as at the floor
    /// under `--white-ratio`.
    #[arg(long)]
    pub white_min: Option<f64>,
    /// ... and the probability its model must have.
    #[arg(long)]
    pub white_confidence: Option<f64>,
    /// The scan's screened placements per model that get the short rigid refinement, best
    /// first (`0` = every one; at least the 64 rescored otherwise).
    #[arg(long)]
    pub scan_prefilter: Option<usize>,
    /// Start from the method as published (its table sampling, fixed box, full rotation sweep,
    /// greedy descent, no screening or refinement) instead of our defaults; other flags apply
    /// on top.
    #[arg(long)]
    pub method: bool,
}

impl ParamArgs {
    /// The table parameters these flags ask for: the method's with `--method`, else ours.
    pub fn table_params(&self) -> crate::recognition::TableParams {
        if self.method { crate::recognition::TableParams::method() } else { crate::recognition::TableParams::default() }
    }

    /// Applies the flags given on top of `base`.
    pub fn apply(&self, mut p: RecognizeParams) -> anyhow::Result<RecognizeParams> {
        if self.method {
            p = RecognizeParams::method();
        }
        if let Some(t) = self.tolerance {
            anyhow::ensure!(t > 0.0 && t.is_finite(), "--tolerance must be positive, got {t}");
            p.lookup.tolerance = t;
        }
        if let Some(s) = self.sigma_scale {
            anyhow::ensure!(s >= 0.0 && s.is_finite(), "--sigma-scale must be zero or positive, got {s}");
            p.lookup.sigma_scale = s;
        }
        if let Some(m) = self.max_candidates {
            anyhow::ensure!(
                (1..=MAX_CANDIDATES).contains(&m),
                "--max-candidates must be from 1 to {MAX_CANDIDATES}, got {m} (the library's 0, every entry in the box, can mean thousands of full searches per model)"
            );
            p.lookup.max_candidates = m;
        }
        if let Some(m) = self.min_separation {
            anyhow::ensure!(m >= 0.0 && m.is_finite(), "--min-separation must be zero or positive, got {m}");
            p.lookup.min_separation_mm = m;
        }
        if let Some(h) = self.half_window {
            let max = crate::touch::format::MAX_POINTS_PER_CURVE;
            anyhow::ensure!(h <= max, "--half-window must be at most {max} (0 = all samples), got {h}");
            // A window asked for is used as it is, whatever the touch's noise.
            p.estimate.half_window = h;
            p.estimate.noise_ref_mm = 0.0;
        }
        if let Some(d) = self.degree {
            anyhow::ensure!((2..=6).contains(&d), "--degree must be from 2 to 6, got {d}");
            p.estimate.degree = d;
        }
        if let Some(t) = self.theta_step {
            // The sessions' bound: a step of 1e-9° would ask for a sweep of 3.6e11 rotations.
            anyhow::ensure!((1e-3..=90.0).contains(&t), "--theta-step must be in [0.001, 90] degrees, got {t}");
            p.search.theta_step_deg = t;
        }
        if let Some(t) = self.theta_tol {
            anyhow::ensure!((1e-3..=90.0).contains(&t), "--theta-tol must be in [0.001, 90] degrees, got {t}");
            p.search.theta_tol_deg = t;
        }
        if let Some(d) = self.mesh_distance {
            p.search.mesh_distance = match d {
                MeshDistanceArg::Projection => MeshDistance::Projection,
                MeshDistanceArg::PlaneWalk => MeshDistance::PlaneWalk,
                MeshDistanceArg::Local => MeshDistance::Local,
                MeshDistanceArg::LocalKdTree => MeshDistance::LocalKdTree,
            };
        }
        if let Some(d) = self.closed_distance {
            p.search.closed_form_distance = match d {
                ClosedDistanceArg::Taylor => ClosedFormDistance::Taylor,
                ClosedDistanceArg::ClosestPoint => ClosedFormDistance::ClosestPoint,
            };
        }
        if let Some(b) = self.search_from_screened {
            p.screen.start_from_screened = b;
        }
        if let Some(w) = self.seed_half_width {
            anyhow::ensure!(
                (0.0..=MAX_SEED_HALF_WIDTH_DEG).contains(&w),
                "--seed-half-width must be from 0 to {MAX_SEED_HALF_WIDTH_DEG} degrees, got {w}"
            );
            p.screen.seed_half_width_deg = w;
        }
        if let Some(w) = self.seed_step {
            anyhow::ensure!((0.1..=180.0).contains(&w), "--seed-step must be from 0.1 to 180 degrees, got {w}");
            p.screen.seed_step_deg = w;
        }
        if let Some(n) = self.screen_stride {
            anyhow::ensure!((1..=MAX_SCREEN_STRIDE).contains(&n), "--screen-stride must be from 1 to {MAX_SCREEN_STRIDE}, got {n}");
            p.screen.stride = n;
        }
        if let Some(n) = self.screen_refine_steps {
            anyhow::ensure!(n <= MAX_SCREEN_REFINE_STEPS, "--screen-refine-steps must be at most {MAX_SCREEN_REFINE_STEPS}, got {n}");
            p.screen.refine_iterations = n;
        }
        if let Some(c) = self.contention {
            p.screen.contention = times_best_fit("--contention", "every search from its site", c)?;
        }
        if self.no_refine {
            p.search.refine = false;
        }
        if let Some(w) = self.widen_ratio {
            anyhow::ensure!(w >= 0.0 && w.is_finite(), "--widen-ratio must be zero or positive, got {w}");
            p.widen.ratio = w;
        }
        if let Some(u) = self.unknown_ratio {
            anyhow::ensure!(u >= 0.0 && u.is_finite(), "--unknown-ratio must be zero or positive, got {u}");
            p.confidence.unknown_ratio = u;
        }
        if let Some(q) = self.prior_unknown {
            anyhow::ensure!((0.0..1.0).contains(&q), "--prior-unknown must be in [0, 1), got {q}");
            p.confidence.prior_unknown = q;
        }
        if let Some(n) = self.screen_prefilter {
            anyhow::ensure!(
                n <= MAX_CANDIDATES,
                "--screen-prefilter must be at most {MAX_CANDIDATES} (0 = refine every candidate), got {n}"
            );
            p.screen.prefilter = n;
        }
        if let Some(b) = self.screen_budget {
            p.screen.budget = b;
        }
        if let Some(g) = self.lift_growth {
            anyhow::ensure!(g != 1, "--lift-growth must be 0 (straight to every lookup in full) or at least 2, got 1");
            p.screen.lift_growth = g;
        }
        if let Some(b) = self.lift_bound {
            p.screen.lift_bound = times_best_fit("--lift-bound", "no bound", b)?;
        }
        if let Some(b) = self.scan_bound {
            p.widen.scan_bound = times_best_fit("--scan-bound", "no bound", b)?;
        }
        if let Some(n) = self.alternatives {
            anyhow::ensure!(n <= MAX_CANDIDATES, "--alternatives must be at most {MAX_CANDIDATES}, got {n}");
            p.screen.alternatives = n;
        }
        if let Some(x) = self.ring_box_scale {
            anyhow::ensure!(
                x.is_finite() && (0.0..=MAX_RING_BOX_SCALE).contains(&x),
                "--ring-box-scale must be from 0 to {MAX_RING_BOX_SCALE}, got {x}"
            );
            p.screen.ring_box_scale = x;
        }
        if let Some(n) = self.ring_candidates {
            anyhow::ensure!(n <= MAX_CANDIDATES, "--ring-candidates must be at most {MAX_CANDIDATES}, got {n}");
            p.screen.ring_candidates = n;
        }
        if let Some(r) = self.scan_ratio {
            anyhow::ensure!(r >= 0.0 && r.is_finite(), "--scan-ratio must be zero or positive, got {r}");
            p.widen.scan_ratio = r;
        }
        if let Some(r) = self.white_ratio {
            anyhow::ensure!(r >= 0.0 && r.is_finite(), "--white-ratio must be zero or positive, got {r}");
            p.widen.white_ratio = r;
        }
        if let Some(x) = self.white_min {
            anyhow::ensure!(x.is_finite() && (0.0..=2.0).contains(&x), "--white-min must be from 0 to 2, got {x}");
            p.widen.white_min = x;
        }
        if let Some(q) = self.white_confidence {
            anyhow::ensure!((0.0..=1.0).contains(&q), "--white-confidence must be from 0 to 1, got {q}");
            p.widen.white_confidence = q;
        }
        if let Some(n) = self.scan_prefilter {
            let rescored = p.widen.scan_rescore.max(p.widen.scan_keep);
            anyhow::ensure!(
                n == 0 || n >= rescored,
                "--scan-prefilter must be 0 (every placement) or at least the {rescored} rescored, got {n}"
            );
            p.widen.scan_prefilter = n;
        }
        if let Some(f) = self.scan_within {
            anyhow::ensure!(f == 0.0 || (f >= 1.0 && f.is_finite()), "--scan-within must be 0 (every model) or at least 1, got {f}");
            p.widen.scan_within = f;
        }
        if let Some(s) = self.sides {
            p.sides = match s {
                SidesArg::Convex => Sides::Convex,
                SidesArg::Both => Sides::Both,
            };
        }
        Ok(p)
    }
}

/// A multiple of the best fit given to `flag`: 0 (`zero`, what 0 means) or from 1 to 1000.
fn times_best_fit(flag: &str, zero: &str, x: f64) -> anyhow::Result<f64> {
    anyhow::ensure!(
        x == 0.0 || (x.is_finite() && (1.0..=1000.0).contains(&x)),
        "{flag} must be 0 ({zero}) or from 1 to 1000 times the best fit, got {x}"
    );
    Ok(x)
}
