//! The superposition error (method §3): the data placed on a model at a site with normals
//! aligned and rotated by `θ` about the normal, and the mean distance of the placed points to
//! the model; its minimization over `θ` (brackets and golden section, method §V).

use std::f64::consts::TAU;

use nalgebra::{Isometry3, Matrix3, Point3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use super::model::{Model, ModelGeometry, SiteFrame};
use crate::geometry::mesh::MeshProjection;
use crate::touch::ContactEstimate;

/// The point-to-model distance `d_i` on a closed form.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum ClosedFormDistance {
    /// First-order Taylor distance to the implicit surface, `|f| / ‖∇f‖` (method §V).
    Taylor,
    /// Numerical closest point on the parametric surface (method §V, the parametric-only route).
    ClosestPoint,
}

/// The point-to-model distance `d_i` on a mesh.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum MeshDistance {
    /// Exact distance to the triangle surface, by BVH projection (ours, method §7).
    Projection,
    /// Exact distance to the triangles around the nearest vertex (k-d tree): the projection's
    /// value for points near the surface at a fraction of its cost (ours).
    Local,
    /// The method's correspondence: walk the rotated data planes along the mesh from the site
    /// and compare points at equal arc length (method §VI).
    PlaneWalk,
    /// [`MeshDistance::Local`] with the nearest vertex from the k-d tree alone, not the
    /// nearest-vertex grid ([`crate::geometry::near_grid`]): the same values, slower (to measure
    /// what the grid saves).
    LocalKdTree,
}

/// A placement of the data on the model: the site's frame with its first tangent turned.
#[derive(Clone, Copy, Debug)]
pub struct Placement {
    /// The site's point, model frame.
    pub point: Point3<f64>,
    /// Outward normal there.
    pub normal: Vector3<f64>,
    /// The tangent the data's `u1` is aligned with.
    pub t1: Vector3<f64>,
}

impl Placement {
    /// The placement of `frame` rotated by `theta` about its normal.
    pub fn at(frame: &SiteFrame, theta: f64) -> Placement {
        let (s, c) = theta.sin_cos();
        Placement { point: frame.point, normal: frame.normal, t1: frame.t1 * c + frame.t2 * s }
    }

    /// The same placement with `t1` rotated by `theta` about the normal.
    pub fn rotated(&self, theta: f64) -> Placement {
        let t2 = self.normal.cross(&self.t1);
        let (s, c) = theta.sin_cos();
        Placement { t1: self.t1 * c + t2 * s, ..*self }
    }

    /// `M = [t1 t2 n]`: local → model rotation.
    pub fn model_from_local(&self) -> Matrix3<f64> {
        Matrix3::from_columns(&[self.t1, self.normal.cross(&self.t1), self.normal])
    }

    /// Moves this placement's tangent to a new frame (parallel transport by projection).
    pub fn transported_to(&self, frame: &SiteFrame) -> Placement {
        let t1 = (self.t1 - frame.normal * frame.normal.dot(&self.t1)).try_normalize(1e-12).unwrap_or(frame.t1);
        Placement { point: frame.point, normal: frame.normal, t1 }
    }

    /// The angle of `t1` in `frame`'s tangent basis, radians in `[0, 2π)`.
    pub fn theta_in(&self, frame: &SiteFrame) -> f64 {
        self.t1.dot(&frame.t2).atan2(self.t1.dot(&frame.t1)).rem_euclid(TAU)
    }

    /// The rigid pose data → model of this placement.
    pub fn model_from_data(&self, estimate: &ContactEstimate) -> Isometry3<f64> {
        self.model_from_data_by(estimate, rotation_of_frames)
    }

    /// [`Placement::model_from_data`] with the rotation read from the frames' product by
    /// `rotation` (nalgebra's iterative `UnitQuaternion::from_matrix`, to measure what the
    /// closed form saves).
    pub fn model_from_data_by(&self, estimate: &ContactEstimate, rotation: fn(&Matrix3<f64>) -> UnitQuaternion<f64>) -> Isometry3<f64> {
        let r = self.model_from_local() * estimate.data_from_local().transpose();
        let rot = rotation(&r);
        let t = self.point.coords - rot * estimate.contact.coords;
        Isometry3::from_parts(Translation3::from(t), rot)
    }
}

/// How far from orthonormal (the largest entry of `RᵀR − I`) a matrix may be for
/// [`rotation_of_frames`] to read its rotation in closed form.
const ORTHONORMAL_TOLERANCE: f64 = 1e-9;

/// The rotation of `r`, a product of orthonormal frames (a rotation up to rounding): in closed
/// form (nalgebra's trace method, then normalized), which gives the rotation nearest `r` to
/// within the rounding that is left. A matrix farther from a rotation (or a reflection) gets
/// the nearest rotation by nalgebra's iterative extraction, which the closed form replaces on
/// the hot path: a placement's pose is read once per screened candidate (issue 11; it took an
/// eighth of a lifted touch's time at 1,000 models, BENCHMARKS.md, twenty-fourth round).
pub fn rotation_of_frames(r: &Matrix3<f64>) -> UnitQuaternion<f64> {
    let off = (r.transpose() * r - Matrix3::identity()).abs().max();
    if off <= ORTHONORMAL_TOLERANCE && r.determinant() > 0.0 {
        let q = UnitQuaternion::from_rotation_matrix(&nalgebra::Rotation3::from_matrix_unchecked(*r));
        UnitQuaternion::new_normalize(q.into_inner())
    } else {
        UnitQuaternion::from_matrix(r)
    }
}

/// Evaluates the superposition error of one estimate on one model and counts the distance queries.
pub struct Superposer<'a> {
    /// The model.
    pub model: &'a Model,
    /// The touch's local geometry (one normal orientation).
    pub estimate: &'a ContactEstimate,
    /// Closed-form distance.
    pub closed_form_distance: ClosedFormDistance,
    /// Mesh distance.
    pub mesh_distance: MeshDistance,
    /// Distance queries so far.
    pub evaluations: u64,
    /// Parameters of the current site for the closed-point search's start.
    pub uv_hint: (f64, f64),
    /// Whether the bounded sums stop early ([`crate::recognition::SearchParams::bounded_sums`]).
    pub bounded_sums: bool,
    /// Whether [`Superposer::point_distance_kept`] hands out its projections
    /// ([`crate::recognition::SearchParams::reuse_projections`]).
    pub reuse_projections: bool,
    /// Whether bounded sums ask for the distances of the points farthest from the contact first
    /// ([`crate::recognition::SearchParams::far_first`]).
    pub far_first: bool,
    /// The order of [`Superposer::farthest_first`] for the stride it was last asked for.
    pub far_order: Option<(usize, Vec<usize>)>,
    /// Whether a bounded sum's terms tell the mesh how much of the sum is left
    /// ([`Superposer::point_distance_below`]; [`crate::recognition::SearchParams::capped_queries`]).
    pub capped_queries: bool,
    /// Whether a screening's bounded sums take the points' lower bounds first
    /// ([`crate::recognition::SearchParams::local_floors`]).
    pub local_floors: bool,
    /// Sums stopped by those lower bounds alone, without a projection (a diagnostic).
    pub floored: u64,
    /// Closed forms with [`ClosedFormDistance::ClosestPoint`]: the refinement's
    /// correspondences are the closest points on the domain too (not the implicit surface's
    /// projection), so that a point past an edge is pulled back over it, and every closest-point
    /// search starts from the nearest point of a grid over the domain instead of `uv_hint`
    /// (the joint recognition's touches lie far apart on the model). The domain is the model's
    /// own, not widened by a touch's reach as a measurement's is ([`crate::recognition::recognize::exact_mean_distance`]):
    /// what it refines is measured again. Off in a search.
    pub on_domain: bool,
}

impl<'a> Superposer<'a> {
    /// The placed data points `p'_i = s + q_x t1 + q_y t2 + q_z n`.
    pub fn placed(&self, pl: &Placement) -> impl Iterator<Item = Point3<f64>> + '_ {
        let m = pl.model_from_local();
        let s = pl.point;
        self.estimate.local_points.iter().map(move |q| s + m * Vector3::new(q[0], q[1], q[2]))
    }

    /// Distance of one point to the model.
    pub fn point_distance(&mut self, p: &Point3<f64>) -> f64 {
        self.evaluations += 1;
        match &self.model.geometry {
            ModelGeometry::ClosedForm(spec) => match self.closed_form_distance {
                ClosedFormDistance::Taylor => spec.surface.taylor_distance(p),
                ClosedFormDistance::ClosestPoint if self.on_domain => {
                    crate::geometry::surface::closest_point_from_grid(spec.surface.as_ref(), &spec.domain, p).2
                }
                ClosedFormDistance::ClosestPoint => {
                    crate::geometry::surface::closest_point(spec.surface.as_ref(), &spec.domain, p, self.uv_hint.0, self.uv_hint.1).2
                }
            },
            ModelGeometry::Mesh(mesh) => self.mesh_projection(mesh, p).distance,
        }
    }

    /// The projection of `p` onto `mesh` by this superposer's mesh distance (the plane walk's
    /// per-point distance is the local one).
    fn mesh_projection(&self, mesh: &crate::geometry::mesh::Mesh, p: &Point3<f64>) -> MeshProjection {
        match self.mesh_distance {
            MeshDistance::Projection => mesh.project_point(p),
            MeshDistance::Local | MeshDistance::PlaneWalk => mesh.local_projection(p),
            MeshDistance::LocalKdTree => mesh.local_projection_kd(p),
        }
    }

    /// [`Superposer::point_distance`] of a term of a bounded sum that stops once this term
    /// reaches `cap` ([`bounded_sum`]): the same distance when it is below `cap`; at or above
    /// it, the distance or `∞`. On a mesh with the local distance, a point off the grid's band
    /// gets its exact projection from a BVH search that prunes from `cap` on
    /// ([`crate::geometry::mesh::Mesh::local_projection_below`]): a placement far from fitting
    /// costs a few box tests per point instead of a search. One distance query either way.
    pub fn point_distance_below(&mut self, p: &Point3<f64>, cap: f64) -> f64 {
        if let (ModelGeometry::Mesh(mesh), MeshDistance::Local, true) = (&self.model.geometry, self.mesh_distance, self.capped_queries)
            && cap.is_finite()
        {
            self.evaluations += 1;
            return mesh.local_projection_below(p, cap).map_or(f64::INFINITY, |q| q.distance);
        }
        self.point_distance(p)
    }

    /// [`Superposer::point_distance_kept`] of a term of a bounded sum that stops once this term
    /// reaches `cap` ([`Superposer::point_distance_below`]): no projection when the distance
    /// came back as `∞`.
    pub fn point_distance_kept_below(&mut self, p: &Point3<f64>, cap: f64) -> (f64, Option<MeshProjection>) {
        if let (ModelGeometry::Mesh(mesh), MeshDistance::Local, true, true) =
            (&self.model.geometry, self.mesh_distance, self.capped_queries, self.reuse_projections)
            && cap.is_finite()
        {
            self.evaluations += 1;
            return match mesh.local_projection_below(p, cap) {
                Some(q) => (q.distance, Some(q)),
                None => (f64::INFINITY, None),
            };
        }
        self.point_distance_kept(p)
    }

    /// [`Superposer::point_distance`], and the projection it came from where the closest point
    /// and normal of that point ([`Superposer::closest_point`]) derive from it (meshes, the
    /// local distances): a refinement that evaluated a pose then takes its correspondences
    /// from these ([`Superposer::closest_of`]) instead of querying the same points again.
    pub fn point_distance_kept(&mut self, p: &Point3<f64>) -> (f64, Option<MeshProjection>) {
        // The exact projection is not what `closest_point` uses: nothing to reuse there.
        if let (ModelGeometry::Mesh(mesh), true) = (&self.model.geometry, self.reuse_projections)
            && self.mesh_distance != MeshDistance::Projection
        {
            self.evaluations += 1;
            let proj = self.mesh_projection(mesh, p);
            return (proj.distance, Some(proj));
        }
        (self.point_distance(p), None)
    }

    /// The closest point and outward normal of a projection kept by
    /// [`Superposer::point_distance_kept`]: what [`Superposer::closest_point`] gives for the
    /// point that was projected, without a second query.
    pub fn closest_of(&self, proj: &MeshProjection) -> Option<(Point3<f64>, Vector3<f64>)> {
        match &self.model.geometry {
            ModelGeometry::Mesh(mesh) => Some((proj.point, mesh.surface_point_frame(proj.face, &proj.point).unwrap_or_else(Vector3::z))),
            ModelGeometry::ClosedForm(_) => None,
        }
    }

    /// The closest model point to `p` and the outward normal there ([`Model::closest_point`]),
    /// by this superposer's mesh distance.
    pub fn closest_point(&self, p: &Point3<f64>) -> Option<(Point3<f64>, Vector3<f64>)> {
        match (&self.model.geometry, self.mesh_distance) {
            (ModelGeometry::Mesh(mesh), MeshDistance::LocalKdTree) => self.closest_of(&mesh.local_projection_kd(p)),
            (ModelGeometry::ClosedForm(spec), _) if self.on_domain && self.closed_form_distance == ClosedFormDistance::ClosestPoint => {
                let s = spec.surface.as_ref();
                let dom = &spec.domain;
                let (u, v, d) = crate::geometry::surface::closest_point_from_grid(s, dom, p);
                let c = s.point(u, v);
                // On an edge (a point past it) the direction to the point, else the surface's
                // normal there.
                let edge = |x: f64, (lo, hi): (f64, f64), periodic: bool| !periodic && (x <= lo || x >= hi);
                let n = if d > 1e-9 && (edge(u, dom.u, dom.u_periodic) || edge(v, dom.v, dom.v_periodic)) {
                    (p - c) / d
                } else {
                    crate::geometry::surface::tangent_frame(s, u, v)?.3
                };
                Some((c, n))
            }
            _ => self.model.closest_point(p),
        }
    }

    /// The every-`stride`-th local points (the screening's subset) by decreasing distance from
    /// the contact, by their place in the subset: far from the contact, a wrong placement is
    /// farthest off, so a bounded sum asked for these first stops soonest. Computed once per
    /// stride; taken out of the superposer, to be put back in `far_order` after use.
    pub fn farthest_first(&mut self, stride: usize) -> Vec<usize> {
        match self.far_order.take() {
            Some((s, order)) if s == stride => order,
            _ => far_order_of(self.estimate, stride),
        }
    }

    /// The superposer with the order of [`Superposer::farthest_first`] for `stride` given
    /// (computed once per estimate by [`far_order_of`], where many superposers share it).
    pub fn with_far_order(mut self, stride: usize, order: Option<&[usize]>) -> Self {
        if let Some(o) = order {
            self.far_order = Some((stride.max(1), o.to_vec()));
        }
        self
    }

    /// The sum of `n` distances at which a bounded sum may stop: their mean then cannot be
    /// below `bound` (∞ when the bounded sums are off). The relative slack keeps the test
    /// exact under rounding: a sum stopped here would have ended at a mean of at least `bound`.
    pub fn sum_limit(&self, bound: f64, n: usize) -> f64 {
        if self.bounded_sums { bound * n as f64 * (1.0 + 1e-12) } else { f64::INFINITY }
    }

    /// Superposition error `ε` of a placement: mean distance of the placed points, mm.
    pub fn error(&mut self, pl: &Placement) -> f64 {
        if let (ModelGeometry::Mesh(mesh), MeshDistance::PlaneWalk) = (&self.model.geometry, self.mesh_distance) {
            return self.plane_walk_error(mesh, pl);
        }
        let m = pl.model_from_local();
        let mut sum = 0.0;
        let n = self.estimate.local_points.len();
        for i in 0..n {
            let q = self.estimate.local_points[i];
            let p = pl.point + m * Vector3::new(q[0], q[1], q[2]);
            sum += self.point_distance(&p);
        }
        sum / n.max(1) as f64
    }

    /// The method's plane-walk correspondence on a mesh: each data curve's plane, rotated with
    /// the placement, cut through the mesh from the site; `d_i` is the distance between the
    /// placed data point and the walked point at the same arc length. Points the walk cannot
    /// reach (a boundary) fall back to the projection distance.
    fn plane_walk_error(&mut self, mesh: &crate::geometry::mesh::Mesh, pl: &Placement) -> f64 {
        let m = pl.model_from_local();
        let est = self.estimate;
        let r_t = est.data_from_local().transpose();
        let face = mesh.project_point(&pl.point).face;
        let mut sum = 0.0;
        let n = est.local_points.len();
        for curve in 0..3u8 {
            let fit = &est.fits[curve as usize];
            let plane_normal = m * (r_t * fit.plane_normal);
            let tangent = m * (r_t * fit.tangent);
            for sign in [1.0f64, -1.0] {
                let idx: Vec<usize> = (0..n).filter(|&i| est.point_curve[i] == curve && est.point_arc[i] * sign > 0.0).collect();
                let arcs: Vec<f64> = idx.iter().map(|&i| est.point_arc[i].abs()).collect();
                let mut order: Vec<usize> = (0..idx.len()).collect();
                order.sort_by(|&a, &b| arcs[a].total_cmp(&arcs[b]));
                let sorted_arcs: Vec<f64> = order.iter().map(|&k| arcs[k]).collect();
                self.evaluations += idx.len() as u64;
                let walked = crate::geometry::section::walk_section(mesh, pl.point, face, plane_normal, tangent * sign, &sorted_arcs);
                for (rank, &k) in order.iter().enumerate() {
                    let i = idx[k];
                    let q = est.local_points[i];
                    let p = pl.point + m * Vector3::new(q[0], q[1], q[2]);
                    sum += match &walked {
                        Ok(w) if rank < w.len() => (w[rank] - p).norm(),
                        _ => mesh.project_point(&p).distance,
                    };
                }
            }
        }
        sum / n.max(1) as f64
    }
}

/// Result of a rotation search.
#[derive(Clone, Debug)]
pub struct ThetaFit {
    /// The best placement.
    pub placement: Placement,
    /// Its error.
    pub error: f64,
    /// The `(θ, ε)` samples taken, θ relative to the input placement.
    pub profile: Vec<(f64, f64)>,
}

const INV_PHI: f64 = 0.618_033_988_749_894_9;

/// Golden-section search of `f` on `[a, b]`; returns `(x, f(x))` and records samples.
fn golden(f: &mut impl FnMut(f64) -> f64, mut a: f64, mut b: f64, tol: f64, profile: &mut Vec<(f64, f64)>) -> (f64, f64) {
    let mut c = b - INV_PHI * (b - a);
    let mut d = a + INV_PHI * (b - a);
    let mut fc = f(c);
    let mut fd = f(d);
    profile.push((c, fc));
    profile.push((d, fd));
    while (b - a).abs() > tol {
        if fc < fd {
            b = d;
            d = c;
            fd = fc;
            c = b - INV_PHI * (b - a);
            fc = f(c);
            profile.push((c, fc));
        } else {
            a = c;
            c = d;
            fc = fd;
            d = a + INV_PHI * (b - a);
            fd = f(d);
            profile.push((d, fd));
        }
    }
    if fc < fd { (c, fc) } else { (d, fd) }
}

/// Full rotation search (method §V): `ε` at every `step` over `[0, 2π)`, then golden section in
/// every bracket whose middle is lower than both ends; the best minimum wins.
pub fn theta_search_full(sp: &mut Superposer, base: &Placement, step: f64, tol: f64) -> ThetaFit {
    let k = ((TAU / step).round() as usize).max(3);
    let h = TAU / k as f64;
    let samples: Vec<(f64, f64)> = (0..k).map(|i| (i as f64 * h, sp.error(&base.rotated(i as f64 * h)))).collect();
    let mut profile = samples.clone();
    let mut best = samples.iter().copied().min_by(|a, b| a.1.total_cmp(&b.1)).unwrap_or((0.0, f64::INFINITY));
    for i in 0..k {
        let (prev, cur, next) = (samples[(i + k - 1) % k].1, samples[i].1, samples[(i + 1) % k].1);
        if cur <= prev && cur <= next {
            let centre = samples[i].0;
            let mut f = |t: f64| sp.error(&base.rotated(t));
            let (t, e) = golden(&mut f, centre - h, centre + h, tol, &mut profile);
            if e < best.1 {
                best = (t, e);
            }
        }
    }
    profile.sort_by(|a, b| a.0.rem_euclid(TAU).total_cmp(&b.0.rem_euclid(TAU)));
    ThetaFit { placement: base.rotated(best.0), error: best.1, profile }
}

/// Local rotation search around the current `t1` (during descent): golden section on
/// `[−half_width, half_width]`, keeping `θ = 0` if it is better.
pub fn theta_search_local(sp: &mut Superposer, base: &Placement, half_width: f64, tol: f64) -> ThetaFit {
    let mut profile = Vec::new();
    let e0 = sp.error(base);
    profile.push((0.0, e0));
    let mut f = |t: f64| sp.error(&base.rotated(t));
    let (t, e) = golden(&mut f, -half_width, half_width, tol, &mut profile);
    profile.sort_by(|a, b| a.0.total_cmp(&b.0));
    if e < e0 { ThetaFit { placement: base.rotated(t), error: e, profile } } else { ThetaFit { placement: *base, error: e0, profile } }
}

/// Seeded rotation search (ours): the data's `u1` aligned with a model direction `dir1`
/// (projected on the tangent plane), both signs, and golden section on
/// `[seed − half_width, seed + half_width]` around each seed; the best wins. Profile θ are
/// relative to `base`. Falls back to the full search when `dir1` is (nearly) normal.
pub fn theta_search_seeded(
    sp: &mut Superposer,
    base: &Placement,
    dir1: &Vector3<f64>,
    half_width: f64,
    tol: f64,
    full_step: f64,
) -> ThetaFit {
    let d = dir1 - base.normal * base.normal.dot(dir1);
    let Some(d) = d.try_normalize(1e-9) else {
        return theta_search_full(sp, base, full_step, tol);
    };
    let t2 = base.normal.cross(&base.t1);
    let theta0 = d.dot(&t2).atan2(d.dot(&base.t1));
    let mut profile = Vec::new();
    let mut best = (0.0, f64::INFINITY);
    for seed in [theta0, theta0 + std::f64::consts::PI] {
        let e0 = sp.error(&base.rotated(seed));
        profile.push((seed, e0));
        if e0 < best.1 {
            best = (seed, e0);
        }
        let mut f = |t: f64| sp.error(&base.rotated(t));
        let (t, e) = golden(&mut f, seed - half_width, seed + half_width, tol, &mut profile);
        if e < best.1 {
            best = (t, e);
        }
    }
    for s in &mut profile {
        s.0 = s.0.rem_euclid(TAU);
    }
    profile.sort_by(|a, b| a.0.total_cmp(&b.0));
    ThetaFit { placement: base.rotated(best.0), error: best.1, profile }
}

/// Superposition error `ε` over every `stride`-th data point only (a cheap screening score, ours).
pub fn subset_error(sp: &mut Superposer, pl: &Placement, stride: usize) -> f64 {
    subset_error_below(sp, pl, stride, f64::INFINITY)
}

/// [`subset_error`], or `∞` as soon as the partial sum shows that it is at least `bound`: the
/// remaining distances are not asked for (ours, issue 11). Exact: distances are never
/// negative, so a placement whose error is below `bound` is always evaluated in full.
pub fn subset_error_below(sp: &mut Superposer, pl: &Placement, stride: usize, bound: f64) -> f64 {
    let m = pl.model_from_local();
    let stride = stride.max(1);
    let count = sp.estimate.local_points.len().div_ceil(stride);
    let n = count.max(1);
    let limit = sp.sum_limit(bound, n);
    let order = if limit.is_finite() && sp.far_first { sp.farthest_first(stride) } else { Vec::new() };
    let est = sp.estimate;
    let sum = match &sp.model.geometry {
        ModelGeometry::Mesh(mesh) if sp.local_floors && sp.mesh_distance == MeshDistance::Local && order.len() == count && count <= 64 => {
            let mut points = [Point3::origin(); 64];
            for (k, p) in points[..count].iter_mut().enumerate() {
                let q = est.local_points[k * stride];
                *p = pl.point + m * Vector3::new(q[0], q[1], q[2]);
            }
            floored_sum(sp, mesh, &points[..count], &order, limit)
        }
        _ => bounded_sum(count, &order, limit, |k, cap| {
            let q = est.local_points[k * stride];
            sp.point_distance_below(&(pl.point + m * Vector3::new(q[0], q[1], q[2])), cap)
        }),
    };
    if !order.is_empty() {
        sp.far_order = Some((stride, order));
    }
    sum / n as f64
}

/// The sum of `n` non-negative terms `term(0) + term(1) + …` in index order, or `∞` as soon as
/// it is certain to reach `limit`. With `order` (a permutation of `0..n`) the terms are asked
/// for in that order, the most telling first, so that a sum bound to reach the limit stops
/// early; the terms are then added in index order all the same, so the value is bit for bit
/// that of the index-order sum, and `∞` comes back exactly when that sum reaches `limit` (the
/// stop test on the reordered partial sum keeps a relative slack above rounding). Without an
/// order (or of the wrong length) the terms are summed and tested in index order.
///
/// Each term is asked with a cap: a term at or above its cap would make the sum stop there,
/// so it may come back as `∞` instead of its value (a query that can tell "at least this much"
/// sooner than "exactly this much": [`Superposer::point_distance_below`]). The cap is rounded
/// up, so a term below it is one the sum still needs, and the answer is the same either way.
/// An infinite limit gives infinite caps.
///
/// For finite terms (distances of finite points). A NaN term gives NaN or `∞` depending on
/// where it falls, in either order; callers treat both alike (neither is below any bound).
pub fn bounded_sum(n: usize, order: &[usize], limit: f64, mut term: impl FnMut(usize, f64) -> f64) -> f64 {
    if order.len() != n || n == 0 || !limit.is_finite() {
        let mut sum = 0.0;
        for i in 0..n {
            sum += term(i, cap_before(limit, sum));
            if sum >= limit {
                return f64::INFINITY;
            }
        }
        return sum;
    }
    let mut stack = [0.0f64; 64];
    let mut heap = Vec::new();
    let terms: &mut [f64] = if n <= stack.len() {
        &mut stack[..n]
    } else {
        heap.resize(n, 0.0);
        &mut heap
    };
    // Two sums of the same `n` non-negative terms in different orders differ by at most about
    // `n ε` of their value: the slack stays above that for any `n`.
    let stop = limit * (1.0 + 1e-12f64.max(4.0 * n as f64 * f64::EPSILON));
    let mut partial = 0.0;
    for &i in order {
        let t = term(i, cap_before(stop, partial));
        terms[i] = t;
        partial += t;
        if partial >= stop {
            return f64::INFINITY;
        }
    }
    let sum = terms.iter().fold(0.0, |a, &t| a + t);
    if sum >= limit { f64::INFINITY } else { sum }
}

/// [`bounded_sum`] of the local distances of `points` on `mesh` (at most 64, `order` a
/// permutation of them), with each point's lower bound looked up first
/// ([`crate::geometry::mesh::Mesh::local_floor`], which also gives its nearest vertex): in
/// `order`, the bounds are added up and the sum stops as soon as they reach the limit; then
/// the distances are asked in `order`, each with the bounds of the points still to come taken
/// off its cap, and the sum stops as soon as the distances so far and those bounds reach it.
/// Exact: every bound is below its distance, so a sum that stops here would have reached the
/// limit in [`bounded_sum`] too (the bounds' relative slack of `1e-9` is far above the
/// rounding of sums taken in other orders), and a sum that does not stop is the same sum of
/// the same distances in index order. One distance query per point whose bound is looked up.
fn floored_sum(sp: &mut Superposer, mesh: &crate::geometry::mesh::Mesh, points: &[Point3<f64>], order: &[usize], limit: f64) -> f64 {
    let n = points.len();
    let stop = limit * (1.0 + 1e-12f64.max(4.0 * n as f64 * f64::EPSILON));
    let (mut vertices, mut floors) = ([None; 64], [0.0f64; 64]);
    let mut partial = 0.0;
    for &i in order {
        let (v, lb) = mesh.local_floor(&points[i]);
        sp.evaluations += 1;
        (vertices[i], floors[i]) = (v, lb);
        partial += lb;
        if partial >= stop {
            sp.floored += 1;
            return f64::INFINITY;
        }
    }
    // What the bounds of the points after each one in `order` add up to.
    let mut after = [0.0f64; 64];
    for k in (0..n.saturating_sub(1)).rev() {
        after[k] = after[k + 1] + floors[order[k + 1]];
    }
    let capped = sp.capped_queries;
    let mut terms = [0.0f64; 64];
    let mut partial = 0.0;
    for (k, &i) in order.iter().enumerate() {
        let cap = if capped { cap_before(stop, partial + after[k]) } else { f64::INFINITY };
        let t = mesh.local_projection_from(&points[i], vertices[i], cap).map_or(f64::INFINITY, |q| q.distance);
        terms[i] = t;
        partial += t;
        if partial + after[k] >= stop {
            return f64::INFINITY;
        }
    }
    let sum = terms[..n].iter().fold(0.0, |a, &t| a + t);
    if sum >= limit { f64::INFINITY } else { sum }
}

/// The smallest term that certainly brings a sum at `partial` to `limit`, rounded up: for any
/// `t` at least this, `partial + t` (rounded) is at least `limit` (∞ for an infinite or NaN
/// limit, which nothing reaches).
fn cap_before(limit: f64, partial: f64) -> f64 {
    if !limit.is_finite() {
        return f64::INFINITY;
    }
    // `limit − partial` is rounded by at most half an ulp of itself: four ulps up cover it, and
    // the smallest normal covers a difference in the subnormals.
    (limit - partial).max(0.0) * (1.0 + 4.0 * f64::EPSILON) + f64::MIN_POSITIVE
}

/// The indices of every `stride`-th data point of `estimate` by decreasing distance from its
/// contact ([`Superposer::farthest_first`]).
pub fn far_order_of(estimate: &ContactEstimate, stride: usize) -> Vec<usize> {
    let pts = estimate.local_points.iter().step_by(stride.max(1)).map(|q| Point3::new(q[0], q[1], q[2]));
    farthest_first_from(pts, &Point3::origin())
}

/// The indices `0..n` of `points` by decreasing distance from `centre` (ties by index): the
/// order in which a bounded sum asks for their distances ([`bounded_sum`]).
pub fn farthest_first_from(points: impl Iterator<Item = Point3<f64>>, centre: &Point3<f64>) -> Vec<usize> {
    let d: Vec<f64> = points.map(|p| (p - centre).norm_squared()).collect();
    let mut order: Vec<usize> = (0..d.len()).collect();
    order.sort_by(|&a, &b| d[b].total_cmp(&d[a]).then(a.cmp(&b)));
    order
}

#[cfg(test)]
mod tests {
    use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};

    use super::rotation_of_frames;

    /// The closed form gives the iterative extraction's rotation on products of frames, to
    /// rounding; a matrix that is not a rotation gets the iterative nearest rotation.
    #[test]
    fn rotation_of_frames_matches_the_nearest_rotation() {
        let mut worst = 0.0f64;
        for i in 0..200 {
            let f = f64::from(i);
            // Rotations all over the sphere of axes and angles up to π (the trace method's
            // four branches).
            let axis = Vector3::new((0.7 * f).sin(), (1.3 * f).cos(), (0.31 * f + 0.2).sin());
            let angle = std::f64::consts::PI * (f / 199.0);
            let a = Rotation3::from_axis_angle(&nalgebra::Unit::new_normalize(axis), angle).into_inner();
            let b = Rotation3::from_euler_angles(0.1 * f, -0.05 * f, 0.02 * f).into_inner();
            let r = a * b.transpose();
            let closed = rotation_of_frames(&r);
            let iterative = UnitQuaternion::from_matrix(&r);
            worst = worst.max(closed.angle_to(&iterative));
            assert!((closed.to_rotation_matrix().into_inner() - r).abs().max() < 1e-12, "{r}");
        }
        assert!(worst < 1e-7, "{worst}");
        // Not orthonormal, and a reflection: the iterative extraction's answer.
        let skewed = Matrix3::new(1.0, 0.1, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0);
        assert_eq!(rotation_of_frames(&skewed), UnitQuaternion::from_matrix(&skewed));
        let mirror = Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, -1.0));
        assert_eq!(rotation_of_frames(&mirror), UnitQuaternion::from_matrix(&mirror));
        assert!(rotation_of_frames(&mirror).into_inner().norm().is_finite());
    }
}
