//! The local search from one candidate (method §V, §VI): a resumable object that takes one step
//! at a time, so a caller can interrupt it, play it back, or spend a budget on it.
//!
//! Closed forms: steepest descent on `ε(u, v)` with a backtracking step. Meshes: greedy descent
//! over the 1-ring of the current vertex, each neighbour visited once (the method; off by
//! default, see [`SearchParams::mesh_descent`]). Both re-fit the rotation locally at every move.
//! The start fits it over the full circle (the method) or, where the curvature is not umbilic,
//! around the two seeds that put the data's `u1` on the table entry's `dir1` (ours, default).
//! A rigid point-to-plane refinement (ours, default) polishes the final pose off the vertex
//! grid and the normal constraint. [`SearchParams::method`] is the method's search.

use std::collections::HashSet;

use nalgebra::{Isometry3, Matrix6, Point3, Translation3, UnitQuaternion, Vector3, Vector6};
use serde::{Deserialize, Serialize};

use super::model::{Model, ModelGeometry, SiteFrame};
use super::superposition::{
    ClosedFormDistance, MeshDistance, Placement, Superposer, ThetaFit, bounded_sum, farthest_first_from, theta_search_full,
    theta_search_local, theta_search_seeded,
};
use crate::geometry::mesh::MeshProjection;
use crate::touch::ContactEstimate;
use crate::trace::{Candidate, Registration, SearchStep, SearchTrace, Site, StepKind};

/// Tuning of the rotation search and the local search.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct SearchParams {
    /// Bracket width of the full rotation search, degrees (method §V: δ = 10°).
    pub theta_step_deg: f64,
    /// Golden-section tolerance, degrees (ours; the method leaves it open). The default, 1°,
    /// only places the rigid refinement's start, which then moves the rotation freely: 0.05°
    /// (the default before issue 11's eleventh round) spent about 40% more of the full
    /// searches' distance queries and named the same models on our own simulated touches; some
    /// fits and placements move slightly (EXPERIMENTS.md, "The rotation search's tolerance";
    /// BENCHMARKS.md, "Eleventh round").
    pub theta_tol_deg: f64,
    /// Half-width of the local rotation search after each move, degrees.
    pub theta_local_deg: f64,
    /// Most moves per search before it is stopped.
    pub max_steps: usize,
    /// Meshes: run the method's greedy 1-ring descent (method §VI). Default `false` (ours,
    /// measured on the bench): the rigid refinement from the seeded start localizes better at a
    /// fraction of the cost; [`SearchParams::method`] turns it back on.
    pub mesh_descent: bool,
    /// Closed forms: first descent step, as a fraction of the domain's extent.
    pub uv_step_fraction: f64,
    /// Closed forms: the descent stops when its step falls below this fraction of the extent.
    pub uv_tol_fraction: f64,
    /// Distance used on closed forms.
    pub closed_form_distance: ClosedFormDistance,
    /// Distance used on meshes.
    pub mesh_distance: MeshDistance,
    /// Polish the final pose by rigid point-to-plane refinement (ours).
    pub refine: bool,
    /// Iterations of that refinement.
    pub refine_iterations: usize,
    /// Start the rotation search from the table's principal direction (the data's `u1` on the
    /// entry's `dir1`, both signs) with a local golden section of `theta_seed_half_width_deg`,
    /// instead of the method's full sweep, wherever the curvature is not umbilic (ours; `false`
    /// is the method).
    pub theta_seed: bool,
    /// Half-width of the seeded rotation search, degrees.
    pub theta_seed_half_width_deg: f64,
    /// The seed is trusted when both the touch's and the entry's `k1 − k2` exceed this many
    /// times the touch's curvature uncertainty `σ` (and `theta_seed_min_gap`); otherwise the
    /// full sweep runs.
    pub umbilic_sigmas: f64,
    /// Smallest `k1 − k2`, mm⁻¹, for which the seed is trusted.
    pub theta_seed_min_gap: f64,
    /// Stop a sum of distances once it shows that the error cannot beat the one it is compared
    /// with (the screening's rotations, the refinement's line search; ours, exact: the same
    /// answers with fewer distance queries). `false` measures the saving.
    #[serde(default = "default_on")]
    pub bounded_sums: bool,
    /// A refinement step takes its correspondences from the projections of the evaluation
    /// that accepted the pose instead of querying the same points again (ours, exact: bit for
    /// bit the same; `false` measures the saving).
    #[serde(default = "default_on")]
    pub reuse_projections: bool,
    /// A bounded sum asks for the distances of the points farthest from the contact first, so
    /// that a placement that cannot win stops sooner; the terms are added in their own order
    /// all the same (ours, exact: bit for bit the same values; `false` measures the saving).
    #[serde(default = "default_on")]
    pub far_first: bool,
    /// A bounded sum tells each distance query how much of the sum is left, and a point off
    /// the nearest-vertex grid's band gets its exact projection from a BVH search that starts
    /// there ([`Superposer::point_distance_below`]; ours, exact: the same values and the same
    /// query count; `false` measures the saving).
    #[serde(default = "default_on")]
    pub capped_queries: bool,
    /// A screening's bounded sum over swept rotations on a mesh (the scan's, and where the
    /// seed is not trusted) first looks up every point's nearest vertex and a lower bound of
    /// its distance from it alone ([`crate::geometry::mesh::Mesh::local_floor`]), farthest
    /// first: a placement whose bounds already reach the limit stops without a projection, and
    /// the others ask each distance with the bounds of the points still to come taken off its
    /// cap ([`crate::recognition::superposition::subset_error_below`]; ours, exact: bit for bit
    /// the same values; `false` measures the saving).
    #[serde(default = "default_on")]
    pub local_floors: bool,
    /// On a closed form searched with the Taylor distance, measure the registrations again by
    /// the closest point on its domain (ours, [`crate::recognition::recognize`]'s
    /// `verify_closed_form_errors`; off in [`SearchParams::method`]).
    #[serde(default = "default_on")]
    pub verify_closed_forms: bool,
}

fn default_on() -> bool {
    true
}

impl Default for SearchParams {
    fn default() -> Self {
        SearchParams {
            theta_step_deg: 10.0,
            theta_tol_deg: 1.0,
            theta_local_deg: 6.0,
            max_steps: 200,
            mesh_descent: false,
            uv_step_fraction: 0.01,
            uv_tol_fraction: 1e-5,
            closed_form_distance: ClosedFormDistance::Taylor,
            mesh_distance: MeshDistance::Local,
            refine: true,
            refine_iterations: 15,
            theta_seed: true,
            theta_seed_half_width_deg: 5.0,
            umbilic_sigmas: 2.0,
            theta_seed_min_gap: 0.01,
            bounded_sums: true,
            reuse_projections: true,
            far_first: true,
            capped_queries: true,
            local_floors: true,
            verify_closed_forms: true,
        }
    }
}

/// A local search in progress.
pub struct LocalSearch<'a> {
    sp: Superposer<'a>,
    params: SearchParams,
    candidate: Candidate,
    rank: usize,
    site: Site,
    placement: Placement,
    error: f64,
    uv_step: f64,
    visited: HashSet<u32>,
    steps: Vec<SearchStep>,
    converged: bool,
    /// A start off the normal-aligned placements ([`LocalSearch::from_pose`]).
    start_pose: Option<Isometry3<f64>>,
}

impl SearchParams {
    /// The superposition error of `estimate`'s points on `model` with these distances, no
    /// distance query spent yet.
    pub fn superposer<'a>(&self, model: &'a Model, estimate: &'a ContactEstimate) -> Superposer<'a> {
        Superposer {
            model,
            estimate,
            closed_form_distance: self.closed_form_distance,
            mesh_distance: self.mesh_distance,
            evaluations: 0,
            uv_hint: (0.0, 0.0),
            bounded_sums: self.bounded_sums,
            reuse_projections: self.reuse_projections,
            far_first: self.far_first,
            far_order: None,
            capped_queries: self.capped_queries,
            local_floors: self.local_floors,
            floored: 0,
            on_domain: false,
        }
    }

    /// The method's search (method §V–§VI): full rotation sweep at every candidate, greedy
    /// descent, no rigid refinement.
    pub fn method() -> SearchParams {
        SearchParams { theta_seed: false, refine: false, mesh_descent: true, verify_closed_forms: false, ..SearchParams::default() }
    }

    /// Whether the rotation may be seeded from an entry with principal curvatures `(k1, k2)`
    /// for an estimate with `(ek1, ek2)` and uncertainty `sigma`.
    pub fn seed_trusted(&self, k1: f64, k2: f64, ek1: f64, ek2: f64, sigma: f64) -> bool {
        let gap = (k1 - k2).min(ek1 - ek2);
        self.theta_seed && gap > self.theta_seed_min_gap && gap > self.umbilic_sigmas * sigma
    }
}

impl<'a> LocalSearch<'a> {
    /// Starts a search at a candidate: the rotation search there (full sweep, or seeded from the
    /// entry's principal direction, see [`SearchParams::theta_seed`]) is its first step.
    pub fn new(
        model: &'a Model,
        estimate: &'a ContactEstimate,
        candidate: Candidate,
        rank: usize,
        params: &SearchParams,
    ) -> Option<LocalSearch<'a>> {
        let frame = model.frame_at(candidate.site)?;
        let mut sp = superposer_at(model, estimate, candidate.site, params);
        let base = Placement::at(&frame, 0.0);
        let dir1 = model.table.entries.get(candidate.entry).map(|e| e.dir1);
        let fit = match dir1 {
            Some(d) if params.seed_trusted(candidate.k1, candidate.k2, estimate.k1, estimate.k2, estimate.curvature_sigma) => {
                theta_search_seeded(
                    &mut sp,
                    &base,
                    &d,
                    params.theta_seed_half_width_deg.to_radians(),
                    params.theta_tol_deg.to_radians(),
                    params.theta_step_deg.to_radians(),
                )
            }
            _ => theta_search_full(&mut sp, &base, params.theta_step_deg.to_radians(), params.theta_tol_deg.to_radians()),
        };
        let uv_step = model.domain().map_or(0.0, |d| params.uv_step_fraction * d.extent().0.max(d.extent().1));
        let mut search = LocalSearch {
            sp,
            params: *params,
            candidate,
            rank,
            site: candidate.site,
            placement: fit.placement,
            error: fit.error,
            uv_step,
            visited: HashSet::new(),
            steps: Vec::new(),
            converged: false,
            start_pose: None,
        };
        if let Site::Vertex(v) = candidate.site {
            search.visited.insert(v);
        }
        search.record(StepKind::Start, &frame, fit.profile);
        Some(search)
    }

    /// Starts a search at a candidate from a given pose (data → model), such as the best pose
    /// the screening found there: its error is the first step, and the search goes on from it
    /// (only the final rigid refinement moves it: the pose is off the normal-aligned placements
    /// the descent steps between).
    pub fn from_pose(
        model: &'a Model,
        estimate: &'a ContactEstimate,
        candidate: Candidate,
        rank: usize,
        model_from_data: Isometry3<f64>,
        params: &SearchParams,
    ) -> Option<LocalSearch<'a>> {
        let frame = model.frame_at(candidate.site)?;
        let mut sp = superposer_at(model, estimate, candidate.site, params);
        let error = pose_error(&mut sp, &model_from_data);
        let placement = Placement::at(&frame, 0.0);
        let mut search = LocalSearch {
            sp,
            params: *params,
            candidate,
            rank,
            site: candidate.site,
            placement,
            error,
            uv_step: 0.0,
            visited: HashSet::new(),
            steps: Vec::new(),
            converged: true,
            start_pose: Some(model_from_data),
        };
        let t1 = model_from_data.rotation * estimate.dir1;
        search.steps.push(SearchStep {
            kind: StepKind::Start,
            site: candidate.site,
            point_model: model_from_data * estimate.contact,
            theta: t1.dot(&frame.t2).atan2(t1.dot(&frame.t1)).rem_euclid(std::f64::consts::TAU),
            error,
            model_from_data,
            theta_profile: Vec::new(),
            evaluations: search.sp.evaluations,
        });
        Some(search)
    }

    fn record(&mut self, kind: StepKind, frame: &SiteFrame, profile: Vec<(f64, f64)>) {
        let model_from_data = self.placement.model_from_data(self.sp.estimate);
        self.steps.push(SearchStep {
            kind,
            site: self.site,
            point_model: self.placement.point,
            theta: self.placement.theta_in(frame),
            error: self.error,
            model_from_data,
            theta_profile: profile,
            evaluations: self.sp.evaluations,
        });
    }

    /// Whether the search has reached its local minimum.
    pub fn is_converged(&self) -> bool {
        self.converged
    }

    /// The steps so far.
    pub fn steps(&self) -> &[SearchStep] {
        &self.steps
    }

    /// The current error, mm.
    pub fn error(&self) -> f64 {
        self.error
    }

    /// Distance queries spent so far.
    pub fn evaluations(&self) -> u64 {
        self.sp.evaluations
    }

    fn fit_at(&mut self, site: Site) -> Option<(SiteFrame, ThetaFit)> {
        let frame = self.sp.model.frame_at(site)?;
        if let Site::Uv { u, v } = site {
            self.sp.uv_hint = (u, v);
        }
        let base = self.placement.transported_to(&frame);
        let fit = theta_search_local(&mut self.sp, &base, self.params.theta_local_deg.to_radians(), self.params.theta_tol_deg.to_radians());
        Some((frame, fit))
    }

    /// One move of the local search. Returns `false` once converged (no move improves).
    pub fn step(&mut self) -> bool {
        if self.converged {
            return false;
        }
        if self.steps.len() > self.params.max_steps {
            self.converged = true;
            return false;
        }
        let moved = match self.site {
            Site::Uv { u, v } => self.step_uv(u, v),
            Site::Vertex(v) => self.params.mesh_descent && self.step_vertex(v),
        };
        if !moved {
            self.converged = true;
        }
        moved
    }

    fn step_uv(&mut self, u: f64, v: f64) -> bool {
        let Some(domain) = self.sp.model.domain().copied() else { return false };
        let extent = domain.extent().0.max(domain.extent().1);
        // Gradient by central differences at the current rotation (envelope theorem: the
        // rotation's own derivative vanishes at its optimum).
        let h = 1e-4 * extent;
        let eval_at = |sp: &mut Superposer, du: f64, dv: f64, placement: &Placement| -> f64 {
            let (uu, vv) = domain.normalize(u + du, v + dv);
            match sp.model.frame_at(Site::Uv { u: uu, v: vv }) {
                Some(f) => sp.error(&placement.transported_to(&f)),
                None => f64::INFINITY,
            }
        };
        let pl = self.placement;
        let gu = (eval_at(&mut self.sp, h, 0.0, &pl) - eval_at(&mut self.sp, -h, 0.0, &pl)) / (2.0 * h);
        let gv = (eval_at(&mut self.sp, 0.0, h, &pl) - eval_at(&mut self.sp, 0.0, -h, &pl)) / (2.0 * h);
        let g = (gu * gu + gv * gv).sqrt();
        if !g.is_finite() || g < 1e-300 {
            return false;
        }
        let tol = self.params.uv_tol_fraction * extent;
        while self.uv_step > tol {
            let (nu, nv) = domain.normalize(u - self.uv_step * gu / g, v - self.uv_step * gv / g);
            let site = Site::Uv { u: nu, v: nv };
            if let Some((frame, fit)) = self.fit_at(site)
                && fit.error < self.error
            {
                self.site = site;
                self.placement = fit.placement;
                self.error = fit.error;
                self.uv_step *= 1.5;
                self.record(StepKind::Descent, &frame, fit.profile);
                return true;
            }
            self.uv_step *= 0.5;
        }
        false
    }

    fn step_vertex(&mut self, v: u32) -> bool {
        let ModelGeometry::Mesh(mesh) = &self.sp.model.geometry else { return false };
        let ring: Vec<u32> = mesh.vertex_neighbours(v).into_iter().filter(|w| !self.visited.contains(w)).collect();
        let mut best: Option<(u32, SiteFrame, ThetaFit)> = None;
        for w in ring {
            self.visited.insert(w);
            if let Some((frame, fit)) = self.fit_at(Site::Vertex(w))
                && fit.error < self.error
                && best.as_ref().is_none_or(|b| fit.error < b.2.error)
            {
                best = Some((w, frame, fit));
            }
        }
        match best {
            Some((w, frame, fit)) => {
                self.site = Site::Vertex(w);
                self.placement = fit.placement;
                self.error = fit.error;
                self.record(StepKind::Descent, &frame, fit.profile);
                true
            }
            None => false,
        }
    }

    /// Runs to convergence (or until `cancel` says stop) and returns the trace.
    pub fn run(mut self, cancel: &dyn Fn() -> bool) -> SearchTrace {
        let mut interrupted = false;
        while self.step() {
            if cancel() {
                interrupted = true;
                break;
            }
        }
        self.finish(interrupted)
    }

    /// Ends the search where it stands: refines if asked and packs the trace.
    pub fn finish(mut self, interrupted: bool) -> SearchTrace {
        let estimate = self.sp.estimate;
        let mut pose = self.start_pose.unwrap_or_else(|| self.placement.model_from_data(estimate));
        let mut error = self.error;
        if self.params.refine && !interrupted {
            let (refined, e) = refine_pose(&mut self.sp, pose, self.params.refine_iterations);
            if e < error {
                pose = refined;
                error = e;
                let frame = self.sp.model.frame_at(self.site);
                let p_model = pose * estimate.contact;
                self.steps.push(SearchStep {
                    kind: StepKind::Refine,
                    site: self.site,
                    point_model: p_model,
                    // The refined u1 measured in the site's tangent basis; the last step's
                    // angle if the site has no frame.
                    theta: frame.map_or(self.steps.last().map_or(0.0, |s| s.theta), |f| {
                        let t1 = pose.rotation * estimate.dir1;
                        t1.dot(&f.t2).atan2(t1.dot(&f.t1)).rem_euclid(std::f64::consts::TAU)
                    }),
                    error,
                    model_from_data: pose,
                    theta_profile: Vec::new(),
                    evaluations: self.sp.evaluations,
                });
            }
        }
        let p_model = pose * estimate.contact;
        let contact_model = self.sp.model.closest_point(&p_model).map_or(p_model, |(c, _)| c);
        SearchTrace {
            candidate_rank: self.rank,
            candidate: self.candidate,
            steps: self.steps,
            registration: Registration { error, contact_model, model_from_data: pose, site: self.site },
            interrupted,
            from_screened: self.start_pose.is_some(),
            contended: false,
        }
    }
}

/// The superposition error of `estimate` on `model` with the search's distances, its
/// closed-form parameter hint at `site`.
fn superposer_at<'a>(model: &'a Model, estimate: &'a ContactEstimate, site: Site, params: &SearchParams) -> Superposer<'a> {
    let mut sp = params.superposer(model, estimate);
    if let Site::Uv { u, v } = site {
        sp.uv_hint = (u, v);
    }
    sp
}

/// Mean distance of the data points under `pose` to the model.
pub fn pose_error(sp: &mut Superposer, pose: &Isometry3<f64>) -> f64 {
    let est = sp.estimate;
    let r = est.data_from_local();
    let n = est.local_points.len();
    let mut sum = 0.0;
    for q in &est.local_points {
        let p_data = est.contact + r * Vector3::new(q[0], q[1], q[2]);
        sum += sp.point_distance(&(pose * p_data));
    }
    sum / n.max(1) as f64
}

/// Rigid point-to-plane refinement (Gauss–Newton on the six pose parameters) from `pose`, each
/// step halved until the mean distance decreases (at most four halvings); stops when no step
/// helps. Returns the refined pose and its error.
pub fn refine_pose(sp: &mut Superposer, pose: Isometry3<f64>, iterations: usize) -> (Isometry3<f64>, f64) {
    refine_pose_subset(sp, pose, iterations, 1)
}

/// Levenberg damping of the rigid refinement, relative to the mean diagonal of `JᵀJ`.
const REFINE_DAMPING: f64 = 1e-9;

/// Mean distance of every `stride`-th data point under `pose` to the model.
pub fn pose_error_subset(sp: &mut Superposer, pose: &Isometry3<f64>, stride: usize) -> f64 {
    let data = data_points(sp.estimate, stride);
    pose_error_points(sp, pose, &data)
}

/// The estimate's data points (data frame), every `stride`-th.
pub(crate) fn data_points(est: &ContactEstimate, stride: usize) -> Vec<Point3<f64>> {
    let r = est.data_from_local();
    est.local_points.iter().step_by(stride.max(1)).map(|q| est.contact + r * Vector3::new(q[0], q[1], q[2])).collect()
}

/// Mean distance of `data` (data frame) under `pose` to the superposer's model: the error of
/// any set of data points, such as several touches under one pose.
pub fn pose_error_points(sp: &mut Superposer, pose: &Isometry3<f64>, data: &[Point3<f64>]) -> f64 {
    pose_error_points_below(sp, pose, data, f64::INFINITY)
}

/// [`pose_error_points`], or `∞` as soon as the partial sum shows that the error is at least
/// `bound` (exact: a pose whose error is below `bound` is always evaluated in full).
pub fn pose_error_points_below(sp: &mut Superposer, pose: &Isometry3<f64>, data: &[Point3<f64>], bound: f64) -> f64 {
    pose_error_points_kept(sp, pose, data, bound, &[], None)
}

/// [`pose_error_points_below`], asking for the distances in `order` ([`bounded_sum`]; empty:
/// in index order) and, given `kept`, keeping in `kept[i]` the projection of point `i` where the
/// superposer can reuse it ([`Superposer::point_distance_kept`]); `kept` is complete when the
/// sum was.
fn pose_error_points_kept(
    sp: &mut Superposer,
    pose: &Isometry3<f64>,
    data: &[Point3<f64>],
    bound: f64,
    order: &[usize],
    mut kept: Option<&mut Vec<Option<MeshProjection>>>,
) -> f64 {
    let n = data.len().max(1);
    let limit = sp.sum_limit(bound, n);
    if let Some(k) = kept.as_deref_mut() {
        k.clear();
        k.resize(data.len(), None);
    }
    let sum = bounded_sum(data.len(), order, limit, |i, cap| match kept.as_deref_mut() {
        Some(k) => {
            let (d, proj) = sp.point_distance_kept_below(&(pose * data[i]), cap);
            k[i] = proj;
            d
        }
        None => sp.point_distance_below(&(pose * data[i]), cap),
    });
    sum / n as f64
}

/// [`refine_pose`] over every `stride`-th data point only (a cheap screening refinement).
pub fn refine_pose_subset(sp: &mut Superposer, pose: Isometry3<f64>, iterations: usize, stride: usize) -> (Isometry3<f64>, f64) {
    let data = data_points(sp.estimate, stride);
    refine_pose_points(sp, pose, &data, iterations)
}

/// [`refine_pose`] of any set of data points (data frame) onto the superposer's model.
pub fn refine_pose_points(sp: &mut Superposer, mut pose: Isometry3<f64>, data: &[Point3<f64>], iterations: usize) -> (Isometry3<f64>, f64) {
    // The projections of the data under the current pose, from the evaluation that accepted
    // it: the next step's correspondences are those same points (bit for bit: `pose * p`
    // both times), so they are not queried twice. Empty where the superposer cannot reuse them.
    let mut kept: Vec<Option<MeshProjection>> = Vec::with_capacity(data.len());
    let mut trial: Vec<Option<MeshProjection>> = Vec::with_capacity(data.len());
    // A step's error is asked for farthest point first (from the data's centroid): a step that
    // cannot lower the error stops soonest.
    let order = if sp.far_first && sp.bounded_sums {
        let centre = Point3::from(data.iter().fold(Vector3::zeros(), |a, p| a + p.coords) / data.len().max(1) as f64);
        farthest_first_from(data.iter().copied(), &centre)
    } else {
        Vec::new()
    };
    let mut error = pose_error_points_kept(sp, &pose, data, f64::INFINITY, &order, Some(&mut kept));
    for _ in 0..iterations {
        // Rotation about the placed points' centroid, so that both parameter blocks are in mm
        // and a direction the data do not constrain (sliding along a cylinder or sphere) gets
        // no step from the damping rather than an arbitrary one.
        let placed: Vec<Point3<f64>> = data.iter().map(|p| pose * p).collect();
        let centre = Point3::from(placed.iter().fold(Vector3::zeros(), |a, p| a + p.coords) / placed.len().max(1) as f64);
        let mut jtj = Matrix6::zeros();
        let mut jtr = Vector6::zeros();
        let reuse = kept.len() == data.len() && kept.iter().all(Option::is_some);
        for (i, y) in placed.iter().enumerate() {
            let found = if let (true, Some(proj)) = (reuse, &kept[i]) {
                sp.closest_of(proj)
            } else {
                sp.evaluations += 1;
                sp.closest_point(y)
            };
            let Some((c, n)) = found else { continue };
            let res = n.dot(&(y - c));
            let yc = (y - centre).cross(&n);
            let j = Vector6::new(yc.x, yc.y, yc.z, n.x, n.y, n.z);
            jtj += j * j.transpose();
            jtr += j * res;
        }
        jtj += Matrix6::identity() * REFINE_DAMPING * (1e-12 + jtj.trace() / 6.0);
        let Some(delta) = jtj.try_inverse().map(|inv| -(inv * jtr)) else { break };
        let mut scale = 1.0;
        let mut improved = false;
        for _ in 0..5 {
            let w = Vector3::new(delta[0], delta[1], delta[2]) * scale;
            let t = Vector3::new(delta[3], delta[4], delta[5]) * scale;
            let rot = UnitQuaternion::from_scaled_axis(w);
            let step = Isometry3::from_parts(Translation3::from(centre.coords - rot * centre.coords + t), rot);
            let candidate = step * pose;
            // A step is taken only if it lowers the error: its evaluation stops once it cannot.
            let e = pose_error_points_kept(sp, &candidate, data, error, &order, Some(&mut trial));
            if e < error {
                std::mem::swap(&mut kept, &mut trial);
                // Converged once the pose or the error stops changing (relative: closed forms
                // are unit-sized, meshes hundreds of millimetres).
                let small = (w.norm() < 1e-7 && t.norm() < 1e-6) || error - e < 1e-5 * error;
                pose = candidate;
                error = e;
                improved = !small;
                break;
            }
            scale *= 0.5;
        }
        if !improved {
            break;
        }
    }
    (pose, error)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::mesh::test_shapes::torus;
    use crate::recognition::model::TableParams;
    use crate::recognition::recognize::{RecognizeParams, recognize};
    use crate::recognition::simulate_on_model;
    use crate::touch::simulate::{ContactSpec, SimulateParams};
    use crate::touch::{EstimateParams, estimate_contact};
    use rand::SeedableRng;

    fn torus_model() -> Model {
        // R 40, r 15 mm: k1 = 1/15 everywhere, k2 from -1/25 to 1/55, never umbilic.
        Model::from_mesh("torus", torus(40.0, 15.0, 360, 140), &TableParams::default())
    }

    /// The refinement's reused projections change what it costs, not what it returns: from
    /// poses off the truth by up to a few mm and degrees, the same pose and error bit for bit,
    /// for fewer distance queries.
    #[test]
    fn the_refinement_reusing_its_projections_returns_the_same_pose_bit_for_bit() {
        let model = torus_model();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
        let sim = SimulateParams { noise_mm: 0.1, ..SimulateParams::default() };
        let (touch, truth) = simulate_on_model(&model, ContactSpec::Near(Point3::new(0.0, 55.0, 0.0)), &sim, 9, &mut rng).unwrap();
        let est = estimate_contact(&touch, &EstimateParams::default()).unwrap();
        let truth_pose = truth.model_from_data();
        let (on, off) = (SearchParams::default(), SearchParams { reuse_projections: false, ..SearchParams::default() });
        for k in 0..6 {
            let f = k as f64;
            let nudge = Isometry3::new(Vector3::new(0.4 * f, -0.3 * f, 0.2), Vector3::new(0.0, 0.01 * f, 0.02));
            let start = nudge * truth_pose;
            let (mut a, mut b) = (on.superposer(&model, &est), off.superposer(&model, &est));
            let (pa, ea) = refine_pose(&mut a, start, 15);
            let (pb, eb) = refine_pose(&mut b, start, 15);
            assert_eq!(ea, eb, "start {k}");
            assert_eq!(pa, pb, "start {k}");
            assert!(a.evaluations < b.evaluations, "start {k}: {} queries against {}", a.evaluations, b.evaluations);
        }
    }

    #[test]
    fn seeded_rotation_matches_the_full_sweep_at_a_fraction_of_the_cost() {
        let model = torus_model();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let (touch, truth) =
            simulate_on_model(&model, ContactSpec::Near(Point3::new(55.0, 0.0, 0.0)), &SimulateParams::default(), 5, &mut rng).unwrap();
        let est = estimate_contact(&touch, &EstimateParams::default()).unwrap();
        let (entry, e) = model
            .table
            .entries
            .iter()
            .enumerate()
            .min_by(|a, b| (a.1.point - truth.contact()).norm().total_cmp(&(b.1.point - truth.contact()).norm()))
            .unwrap();
        let candidate = Candidate { entry, site: e.site, point_model: e.point, k1: e.k1, k2: e.k2, curvature_distance: 0.0, side: 0 };
        let seeded = SearchParams { mesh_descent: false, refine: false, ..SearchParams::default() };
        let full = SearchParams { theta_seed: false, ..seeded };
        assert!(seeded.seed_trusted(e.k1, e.k2, est.k1, est.k2, est.curvature_sigma));
        let a = LocalSearch::new(&model, &est, candidate, 0, &seeded).unwrap();
        let b = LocalSearch::new(&model, &est, candidate, 0, &full).unwrap();
        assert!(a.error() <= b.error() * 1.02 + 1e-4, "seeded {} vs full {}", a.error(), b.error());
        assert!(a.evaluations() * 2 < b.evaluations(), "seeded {} vs full {} evaluations", a.evaluations(), b.evaluations());
        assert_eq!(a.steps().len(), 1);
        assert_eq!(a.steps()[0].kind, StepKind::Start);
    }

    /// The rotation search's tolerance only places the refinement's start: from the default
    /// 1° and from the former 0.05°, the searches at the candidates nearest an ellipsoid
    /// touch's true contact end at the same fit (errors within 0.5%, contacts closer than the
    /// touch's ±0.1 mm noise), the coarse one for fewer distance queries. (On a torus, whose
    /// placement along its axial symmetry is not determined, the refinement's slow slide along
    /// it ends elsewhere.)
    #[test]
    fn a_coarse_rotation_tolerance_ends_at_the_fine_ones_fit_for_fewer_queries() {
        use crate::geometry::mesh::test_shapes::ellipsoid;
        let model = Model::from_mesh("ellipsoid", ellipsoid(45.0, 30.0, 20.0, 5), &TableParams::default());
        let coarse = SearchParams::default();
        let fine = SearchParams { theta_tol_deg: 0.05, ..coarse };
        assert_eq!(coarse.theta_tol_deg, 1.0);
        let mut compared = 0;
        for seed in [5u64, 6, 7, 8] {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
            let sim = SimulateParams { noise_mm: 0.1, ..SimulateParams::default() };
            let (touch, truth) = simulate_on_model(&model, ContactSpec::Random, &sim, seed, &mut rng).unwrap();
            let est = estimate_contact(&touch, &EstimateParams::default()).unwrap();
            let mut near: Vec<(usize, &crate::recognition::table::TableEntry)> = model.table.entries.iter().enumerate().collect();
            near.sort_by(|a, b| (a.1.point - truth.contact()).norm().total_cmp(&(b.1.point - truth.contact()).norm()));
            for &(entry, e) in near.iter().take(3) {
                let candidate =
                    Candidate { entry, site: e.site, point_model: e.point, k1: e.k1, k2: e.k2, curvature_distance: 0.0, side: 0 };
                let run = |p: &SearchParams| LocalSearch::new(&model, &est, candidate, 0, p).unwrap().run(&|| false);
                let (a, b) = (run(&coarse), run(&fine));
                let (ra, rb) = (&a.registration, &b.registration);
                assert!((ra.error - rb.error).abs() <= 5e-3 * rb.error, "seed {seed}: error {} against {}", ra.error, rb.error);
                assert!(
                    (ra.contact_model - rb.contact_model).norm() < 0.1,
                    "seed {seed}: contacts {} mm apart, errors {} and {}",
                    (ra.contact_model - rb.contact_model).norm(),
                    ra.error,
                    rb.error
                );
                assert!(a.evaluations() < b.evaluations(), "seed {seed}: {} queries against {}", a.evaluations(), b.evaluations());
                compared += 1;
            }
        }
        assert_eq!(compared, 12);
    }

    #[test]
    fn default_recognition_fits_a_torus_touch_as_well_as_the_true_pose() {
        let model = torus_model();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
        // The torus's symmetries (around its axis exactly, around the tube nearly: k1 = 1/15
        // everywhere) leave the place undetermined, so the test asks for the fit: an error no
        // worse than a quarter above the true pose's (slow convergence along the near-symmetry),
        // and the contact on the surface.
        let (touch, truth) =
            simulate_on_model(&model, ContactSpec::Near(Point3::new(55.0, 0.0, 0.0)), &SimulateParams::default(), 9, &mut rng).unwrap();
        let params = RecognizeParams::default();
        let r = recognize(std::slice::from_ref(&model), &touch, &params).unwrap();
        let best = r.best().unwrap();
        let est = &r.estimates[0];
        let true_pose = truth.model_from_data();
        let mut sp = params.search.superposer(&model, est);
        let true_error = pose_error(&mut sp, &true_pose);
        assert!(best.error <= 1.25 * true_error, "error {} vs the true pose's {true_error}", best.error);
        let p = best.contact_model;
        let tube = ((p.x * p.x + p.y * p.y).sqrt() - 40.0).hypot(p.z);
        assert!((tube - 15.0).abs() < 0.05, "contact {tube} mm from the tube axis");
        let m = &r.models[0];
        // The kept candidates are searched (twice each, from the screened pose and from the
        // site, the only model being in contention), and the winner again from its alternatives.
        let keep = if r.scanned { params.widen.scan_keep } else { params.screen.keep };
        let ranks: std::collections::HashSet<usize> = m.searches.iter().map(|s| s.candidate_rank).collect();
        assert!(!m.screening.is_empty() && ranks.len() <= keep + params.screen.alternatives, "{} candidates searched", ranks.len());
        assert!(m.searches.len() <= 2 * keep + params.screen.alternatives, "{} searches", m.searches.len());
        assert!(m.searches.iter().all(|s| s.steps.first().is_some_and(|st| st.kind == StepKind::Start)));
    }
}
