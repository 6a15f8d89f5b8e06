//! Principal curvatures on a triangle mesh by local quadric fits (method §6), and the choice of
//! lookup-table vertices by ring shrinking (method §6).
//!
//! At a point `p` with unit normal `n`, neighbours get local coordinates `(x, y, z)` in a frame
//! whose z is `n`; a least-squares fit of `z = a x² + b x y + c y²` (optionally `+ d x + e y`)
//! per neighbourhood gives `k1, k2` as the eigenvalues of `-[[2a, b], [b, 2c]]` (convex
//! positive w.r.t. `n`, `k1 >= k2`); `k1` and `k2` are each the median over the neighbourhoods.

use nalgebra::{Matrix3, Point3, SMatrix, SVector, Vector3};
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;

use crate::geometry::Curvature;
use crate::geometry::mesh::Mesh;

/// Which mesh vertices around a point enter one quadric fit.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum Neighbourhood {
    /// The `k` vertices nearest to the point (Euclidean), the point's own vertex excluded.
    Nearest(usize),
    /// All vertices within this distance (mm) of the point, its own vertex and vertices whose
    /// normal faces away from the point's (the far side of a thin wall) excluded.
    RadiusMm(f64),
}

/// Parameters of the mesh curvature estimate (method §6).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MeshCurvatureParams {
    /// Neighbourhoods fitted separately; `k1` and `k2` are each the median over them.
    /// Default: the 30, 40, 50, 60 and 70 nearest vertices (method §6).
    pub neighbourhoods: Vec<Neighbourhood>,
    /// Also fit the linear terms `d x + e y` (a tilted tangent plane), and read the curvatures
    /// from the shape operator of the fitted graph. Default `false`: the method's
    /// `z = a x² + b x y + c y²`.
    pub fit_linear_terms: bool,
}

impl Default for MeshCurvatureParams {
    fn default() -> Self {
        MeshCurvatureParams {
            neighbourhoods: [30, 40, 50, 60, 70].into_iter().map(Neighbourhood::Nearest).collect(),
            fit_linear_terms: false,
        }
    }
}

/// A fit needs at least this many points per unknown coefficient.
const MIN_POINTS_PER_UNKNOWN: usize = 2;

/// Smallest accepted ratio of the eigenvalues of the neighbours' 2×2 tangent-plane second
/// moment: below it the points are (nearly) collinear and the fit is ill-posed.
const MIN_SPREAD_RATIO: f64 = 1e-6;

/// Principal curvatures at vertex `v`: frame at the vertex with z along its vertex normal,
/// neighbours from `params` (the vertex itself excluded). `None` if `v` is out of range or no
/// neighbourhood has enough well-spread points (method §6).
pub fn curvature_at_vertex(mesh: &Mesh, v: u32, params: &MeshCurvatureParams) -> Option<Curvature> {
    if v as usize >= mesh.n_vertices() {
        return None;
    }
    fit_curvature(mesh, &mesh.vertex(v), &mesh.vertex_normal(v), Some(v), params)
}

/// Principal curvatures at an arbitrary surface `point` with unit `normal` (outward), from the
/// same fits as [`curvature_at_vertex`] about that point; used for ground truth at contacts.
pub fn curvature_at_point(mesh: &Mesh, point: Point3<f64>, normal: Vector3<f64>, params: &MeshCurvatureParams) -> Option<Curvature> {
    fit_curvature(mesh, &point, &normal, None, params)
}

/// Principal curvatures `(k1, k2)` of the paraboloid `z = a x² + b x y + c y²` fitted by least
/// squares through `points` given in a frame whose origin is on the surface and whose `z` is
/// its outward normal (convex positive), as one neighbourhood of [`curvature_at_vertex`] is
/// fitted; `None` when too few or too poorly spread points. A touch's data points in its
/// estimate's frame fit the same way ([`crate::experiment::retrieval`]).
pub fn paraboloid_curvatures(points: impl IntoIterator<Item = [f64; 3]>) -> Option<(f64, f64)> {
    let mut sums = Sums::new();
    for [x, y, z] in points {
        sums.add(x, y, z);
    }
    let fit = fit_to_world(sums.solve(false)?, &Vector3::x(), &Vector3::y(), &Vector3::z())?;
    Some((fit.k1, fit.k2))
}

/// One neighbourhood's fit, in world coordinates.
#[derive(Clone, Copy, Debug)]
struct Fit {
    k1: f64,
    k2: f64,
    dir1: Vector3<f64>,
    normal: Vector3<f64>,
}

/// Running normal-equation sums over rows `(x², xy, y², x, y)` with right-hand side `z`.
#[derive(Clone, Copy)]
struct Sums {
    ata: SMatrix<f64, 5, 5>,
    atb: SVector<f64, 5>,
    count: usize,
}

impl Sums {
    fn new() -> Self {
        Sums { ata: SMatrix::zeros(), atb: SVector::zeros(), count: 0 }
    }

    fn add(&mut self, x: f64, y: f64, z: f64) {
        let row = SVector::<f64, 5>::new(x * x, x * y, y * y, x, y);
        // Upper triangle only; mirrored when solving.
        for i in 0..5 {
            for j in i..5 {
                self.ata[(i, j)] += row[i] * row[j];
            }
        }
        self.atb += row * z;
        self.count += 1;
    }

    /// Solves for `(a, b, c, d, e)` (`d = e = 0` without linear terms), or `None` when too few
    /// or too poorly spread points.
    fn solve(&self, linear: bool) -> Option<[f64; 5]> {
        let unknowns = if linear { 5 } else { 3 };
        if self.count < MIN_POINTS_PER_UNKNOWN * unknowns {
            return None;
        }
        let (sxx, sxy, syy) = (self.ata[(3, 3)], self.ata[(3, 4)], self.ata[(4, 4)]);
        let mean = 0.5 * (sxx + syy);
        let dev = (0.25 * (sxx - syy).powi(2) + sxy * sxy).sqrt();
        let well_spread = mean - dev > MIN_SPREAD_RATIO * (mean + dev);
        if !well_spread {
            return None;
        }
        let mut full = self.ata;
        full.fill_lower_triangle_with_upper_triangle();
        if linear {
            let x = full.cholesky()?.solve(&self.atb);
            x.iter().all(|c| c.is_finite()).then(|| [x[0], x[1], x[2], x[3], x[4]])
        } else {
            let m: Matrix3<f64> = full.fixed_view::<3, 3>(0, 0).into_owned();
            let rhs = Vector3::new(self.atb[0], self.atb[1], self.atb[2]);
            let x = m.cholesky()?.solve(&rhs);
            x.iter().all(|c| c.is_finite()).then(|| [x[0], x[1], x[2], 0.0, 0.0])
        }
    }
}

/// A right-handed orthonormal tangent basis `(e1, e2)` with `e1 × e2 = n` (n unit).
pub(crate) fn tangent_basis(n: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
    let helper = if n.x.abs() < 0.6 {
        Vector3::x()
    } else if n.y.abs() < 0.6 {
        Vector3::y()
    } else {
        Vector3::z()
    };
    let e1 = (helper - n * n.dot(&helper)).normalize();
    let e2 = n.cross(&e1);
    (e1, e2)
}

/// Curvatures of the graph `z = a x² + b x y + c y² + d x + e y` at the origin, in the local
/// frame `(e1, e2, n)`, mapped to world vectors.
fn fit_to_world(coef: [f64; 5], e1: &Vector3<f64>, e2: &Vector3<f64>, n: &Vector3<f64>) -> Option<Fit> {
    let [a, b, c, d, e] = coef;
    let to_world = |v: Vector3<f64>| e1 * v.x + e2 * v.y + n * v.z;
    if d == 0.0 && e == 0.0 {
        // Shape matrix -[[2a, b], [b, 2c]] (convex positive w.r.t. n).
        let (l, m, nn) = (-2.0 * a, -b, -2.0 * c);
        let half_sum = 0.5 * (l + nn);
        let root = (0.25 * (l - nn).powi(2) + m * m).sqrt();
        let psi = 0.5 * (2.0 * m).atan2(l - nn);
        let dir1 = to_world(Vector3::new(psi.cos(), psi.sin(), 0.0));
        return Some(Fit { k1: half_sum + root, k2: half_sum - root, dir1, normal: *n });
    }
    // Shape operator W = -I⁻¹ II of the graph, in the basis (X_u, X_v) = ((1,0,d), (0,1,e)).
    let w = (1.0 + d * d + e * e).sqrt();
    let det_i = 1.0 + d * d + e * e;
    let inv_i = [[(1.0 + e * e) / det_i, -d * e / det_i], [-d * e / det_i, (1.0 + d * d) / det_i]];
    let second = [[2.0 * a / w, b / w], [b / w, 2.0 * c / w]];
    let mut wm = [[0.0; 2]; 2];
    for i in 0..2 {
        for j in 0..2 {
            wm[i][j] = -(inv_i[i][0] * second[0][j] + inv_i[i][1] * second[1][j]);
        }
    }
    let half_tr = 0.5 * (wm[0][0] + wm[1][1]);
    let det_w = wm[0][0] * wm[1][1] - wm[0][1] * wm[1][0];
    let root = (half_tr * half_tr - det_w).max(0.0).sqrt();
    let (k1, k2) = (half_tr + root, half_tr - root);
    let v_a = (wm[0][1], k1 - wm[0][0]);
    let v_b = (k1 - wm[1][1], wm[1][0]);
    let (p, q) = if v_a.0.hypot(v_a.1) >= v_b.0.hypot(v_b.1) { v_a } else { v_b };
    let (p, q) = if p.hypot(q) > 1e-14 * (1.0 + k1.abs()) { (p, q) } else { (1.0, 0.0) };
    let normal_local = Vector3::new(-d, -e, 1.0) / w;
    let t = Vector3::new(p, q, p * d + q * e);
    let t = (t - normal_local * t.dot(&normal_local)).try_normalize(1e-300)?;
    Some(Fit { k1, k2, dir1: to_world(t), normal: to_world(normal_local) })
}

fn median(values: &mut [f64]) -> f64 {
    values.sort_by(f64::total_cmp);
    let n = values.len();
    if n % 2 == 1 { values[n / 2] } else { 0.5 * (values[n / 2 - 1] + values[n / 2]) }
}

fn fit_curvature(
    mesh: &Mesh,
    origin: &Point3<f64>,
    normal: &Vector3<f64>,
    skip: Option<u32>,
    params: &MeshCurvatureParams,
) -> Option<Curvature> {
    let n = normal.try_normalize(1e-12)?;
    if !origin.coords.iter().all(|c| c.is_finite()) {
        return None;
    }
    let (e1, e2) = tangent_basis(&n);
    let linear = params.fit_linear_terms;

    let mut fits: Vec<Option<Fit>> = vec![None; params.neighbourhoods.len()];
    // Each list is sorted by distance, so every neighbourhood is a prefix: accumulate the
    // normal equations once along the list and solve at each neighbourhood's cut.
    let mut run = |list: Vec<u32>, cuts: &mut Vec<(usize, usize)>| {
        cuts.sort_unstable();
        let mut sums = Sums::new();
        let mut taken = 0usize;
        for &(cut, which) in cuts.iter() {
            while taken < cut.min(list.len()) {
                let q = mesh.vertex(list[taken]) - origin;
                sums.add(q.dot(&e1), q.dot(&e2), q.dot(&n));
                taken += 1;
            }
            if cut <= list.len() {
                fits[which] = sums.solve(linear).and_then(|coef| fit_to_world(coef, &e1, &e2, &n));
            }
        }
    };

    let nearest_k: Vec<(usize, usize)> = params
        .neighbourhoods
        .iter()
        .enumerate()
        .filter_map(|(i, nb)| match *nb {
            Neighbourhood::Nearest(k) if k > 0 => Some((k, i)),
            _ => None,
        })
        .collect();
    if let Some(max_k) = nearest_k.iter().map(|c| c.0).max() {
        let mut list = mesh.nearest_vertices(origin, max_k + usize::from(skip.is_some()));
        list.retain(|&w| Some(w) != skip);
        list.truncate(max_k);
        let mut cuts = nearest_k;
        run(list, &mut cuts);
    }

    let radii: Vec<(f64, usize)> = params
        .neighbourhoods
        .iter()
        .enumerate()
        .filter_map(|(i, nb)| match *nb {
            Neighbourhood::RadiusMm(r) if r > 0.0 && r.is_finite() => Some((r, i)),
            _ => None,
        })
        .collect();
    if let Some(max_r) = radii.iter().map(|c| c.0).reduce(f64::max) {
        let mut list = mesh.vertices_within(origin, max_r);
        // A radius in millimetres can reach across a thin wall: vertices whose normal faces
        // away from `n` belong to the other side and are left out.
        list.retain(|&w| Some(w) != skip && mesh.vertex_normal(w).dot(&n) > 0.0);
        let dist2: Vec<f64> = list.iter().map(|&w| (mesh.vertex(w) - origin).norm_squared()).collect();
        let mut cuts: Vec<(usize, usize)> = radii.iter().map(|&(r, i)| (dist2.partition_point(|&d2| d2 <= r * r), i)).collect();
        run(list, &mut cuts);
    }

    let ok: Vec<Fit> = fits.into_iter().flatten().collect();
    if ok.is_empty() {
        return None;
    }
    let k1 = median(&mut ok.iter().map(|f| f.k1).collect::<Vec<_>>());
    let k2 = median(&mut ok.iter().map(|f| f.k2).collect::<Vec<_>>());
    let pick = ok.iter().min_by(|a, b| (a.k1 - k1).abs().total_cmp(&(b.k1 - k1).abs()))?;
    let dir1 = pick.dir1;
    let normal = pick.normal;
    Some(Curvature { k1, k2, dir1, dir2: normal.cross(&dir1), normal })
}

/// Parameters of the lookup-table vertex sampling (method §6).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TableSamplingParams {
    /// A ring is shrunk while one of its triangle normals is more than this many degrees from
    /// the picked vertex's normal. Default 20° (method §6).
    pub alpha_deg: f64,
    /// Ring size tried first. Default 6 (method §6).
    pub max_ring: usize,
    /// Rings are never shrunk below this. Default 2 (method §6).
    pub min_ring: usize,
    /// Sampling stops once this fraction of the vertices is marked. Default 0.5 (method §6).
    pub marked_fraction: f64,
    /// Seed of the ChaCha8 generator that picks the vertices.
    pub seed: u64,
}

impl Default for TableSamplingParams {
    fn default() -> Self {
        TableSamplingParams { alpha_deg: 20.0, max_ring: 6, min_ring: 2, marked_fraction: 0.5, seed: 0 }
    }
}

/// Lookup-table vertices (method §6): repeatedly pick a random unmarked vertex `v`, take its
/// `max_ring`-ring, shrink it while a triangle of the ring has a normal more than `alpha_deg`
/// from `n_v` (not below `min_ring`), mark the ring's vertices and keep `v`, until
/// `marked_fraction` of the vertices are marked. Returned in the order picked.
///
/// The triangles of the k-ring are those incident to a vertex of the (k−1)-ring.
pub fn sample_table_vertices(mesh: &Mesh, params: &TableSamplingParams) -> Vec<u32> {
    sample_table_rings(mesh, params).into_iter().map(|(v, _)| v).collect()
}

/// Lookup-table vertices by minimum spacing (ours, a denser alternative to the method's ring
/// sampling): visit the vertices in a seeded random order and keep each one that is at least
/// `spacing_mm` from every vertex kept before with a normal within 60° of its own (greedy
/// Poisson-disk sampling). Returned in the
/// order picked. A non-positive or non-finite spacing keeps every vertex.
pub fn sample_spaced_vertices(mesh: &Mesh, spacing_mm: f64, seed: u64) -> Vec<u32> {
    let n = mesh.n_vertices();
    if !(spacing_mm > 0.0 && spacing_mm.is_finite()) {
        return (0..n as u32).collect();
    }
    let mut order: Vec<u32> = (0..n as u32).collect();
    order.shuffle(&mut ChaCha8Rng::seed_from_u64(seed));
    let mut covered = vec![false; n];
    let mut picks = Vec::new();
    for &v in &order {
        if covered[v as usize] {
            continue;
        }
        // Vertices within the spacing of a kept one are covered, unless their normal faces
        // away (the other side of a thin part is not the same surface patch).
        let n_v = mesh.vertex_normal(v);
        for w in mesh.vertices_within(&mesh.vertex(v), spacing_mm) {
            if mesh.vertex_normal(w).dot(&n_v) > 0.5 {
                covered[w as usize] = true;
            }
        }
        covered[v as usize] = true;
        picks.push(v);
    }
    picks
}

/// [`sample_table_vertices`] with the ring size each pick kept.
fn sample_table_rings(mesh: &Mesh, params: &TableSamplingParams) -> Vec<(u32, usize)> {
    let n = mesh.n_vertices();
    let fraction = if params.marked_fraction.is_finite() { params.marked_fraction.clamp(0.0, 1.0) } else { 0.5 };
    let target = ((fraction * n as f64).ceil() as usize).min(n);
    let max_ring = params.max_ring;
    let min_ring = params.min_ring.min(max_ring);
    let cos_alpha = params.alpha_deg.to_radians().cos();

    let mut order: Vec<u32> = (0..n as u32).collect();
    order.shuffle(&mut ChaCha8Rng::seed_from_u64(params.seed));

    let mut marked = vec![false; n];
    let mut n_marked = 0usize;
    let mut picks = Vec::new();
    let mut walker = mesh.ring_walker();
    let mut ring = Vec::new();
    let mut layer_ends = Vec::new();
    let mut layer_min_cos = vec![1.0f64; max_ring];

    for &v in &order {
        if n_marked >= target {
            break;
        }
        if marked[v as usize] {
            continue;
        }
        let n_v = mesh.vertex_normal(v);
        walker.layers_into(v, max_ring, &mut ring, &mut layer_ends);
        // layer_min_cos[j]: smallest cos(normal deviation) over faces touching layer j.
        let mut layer_start = 0;
        for (j, slot) in layer_min_cos.iter_mut().enumerate() {
            let mut min_cos = 1.0f64;
            for &w in &ring[layer_start..layer_ends[j]] {
                for f in mesh.vertex_faces(w).iter() {
                    min_cos = min_cos.min(mesh.face_normal(f).dot(&n_v));
                }
            }
            *slot = min_cos;
            layer_start = layer_ends[j];
        }
        // Largest k whose faces (those of layers 0..k) all stay within alpha.
        let mut k = max_ring;
        while k > min_ring && layer_min_cos[..k].iter().any(|&c| c < cos_alpha) {
            k -= 1;
        }
        for &w in &ring[..layer_ends[k]] {
            if !marked[w as usize] {
                marked[w as usize] = true;
                n_marked += 1;
            }
        }
        picks.push((v, k));
    }
    picks
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::mesh::test_shapes::{ellipsoid, icosphere, torus};

    /// Median absolute errors of k1 and k2 at `vertices`, as fractions of `k_max`.
    fn median_errors(
        mesh: &Mesh,
        vertices: &[u32],
        params: &MeshCurvatureParams,
        truth: impl Fn(&Point3<f64>) -> (f64, f64),
        k_max: f64,
    ) -> (f64, f64) {
        let mut e1 = Vec::new();
        let mut e2 = Vec::new();
        for &v in vertices {
            let c = curvature_at_vertex(mesh, v, params).expect("enough neighbours");
            let (t1, t2) = truth(&mesh.vertex(v));
            e1.push((c.k1 - t1).abs());
            e2.push((c.k2 - t2).abs());
            // Frame invariants.
            assert!((c.dir1.norm() - 1.0).abs() < 1e-9 && (c.dir2.norm() - 1.0).abs() < 1e-9);
            assert!(c.dir1.dot(&c.normal).abs() < 1e-9);
            assert!((c.dir1.cross(&c.dir2) - c.normal).norm() < 1e-9);
            assert!(c.k1 >= c.k2);
        }
        (median(&mut e1) / k_max, median(&mut e2) / k_max)
    }

    fn param_sets() -> [(&'static str, MeshCurvatureParams); 4] {
        let radius = MeshCurvatureParams { neighbourhoods: vec![Neighbourhood::RadiusMm(3.0)], fit_linear_terms: false };
        [
            ("nearest 30..70", MeshCurvatureParams::default()),
            ("nearest 30..70 + linear", MeshCurvatureParams { fit_linear_terms: true, ..Default::default() }),
            ("radius 3 mm", radius.clone()),
            ("radius 3 mm + linear", MeshCurvatureParams { fit_linear_terms: true, ..radius }),
        ]
    }

    fn table(mesh: &Mesh, cap: usize) -> Vec<u32> {
        let mut t = sample_table_vertices(mesh, &TableSamplingParams { seed: 7, ..Default::default() });
        t.truncate(cap);
        t
    }

    #[test]
    fn sphere_r33_curvature_within_3_percent() {
        let mesh = icosphere(33.0, 70);
        assert_eq!(mesh.n_vertices(), 49_002);
        let verts = table(&mesh, 300);
        let k = 1.0 / 33.0;
        for (name, params) in param_sets() {
            let (e1, e2) = median_errors(&mesh, &verts, &params, |_| (k, k), k);
            eprintln!("sphere r=33, {name}: median |dk1| = {:.3}%, |dk2| = {:.3}% of max|k|", 100.0 * e1, 100.0 * e2);
            assert!(e1 <= 0.03 && e2 <= 0.03, "{name}: {e1} {e2}");
        }
    }

    #[test]
    fn torus_curvature_within_3_percent_and_directions_right() {
        let (big_r, small_r) = (40.0, 15.0);
        let mesh = torus(big_r, small_r, 360, 140);
        let verts = table(&mesh, 300);
        let truth = |p: &Point3<f64>| {
            let rho = p.x.hypot(p.y);
            let cos_v = (rho - big_r) / small_r;
            let kb = cos_v / rho;
            (1.0 / small_r, kb)
        };
        for (name, params) in param_sets() {
            let (e1, e2) = median_errors(&mesh, &verts, &params, truth, 1.0 / small_r);
            eprintln!("torus 40/15, {name}: median |dk1| = {:.3}%, |dk2| = {:.3}% of max|k|", 100.0 * e1, 100.0 * e2);
            assert!(e1 <= 0.03 && e2 <= 0.03, "{name}: {e1} {e2}");
        }
        // dir1 (k1 = 1/r, around the tube) is perpendicular to the azimuthal direction.
        let mut off: Vec<f64> = verts
            .iter()
            .map(|&v| {
                let p = mesh.vertex(v);
                let azimuth = Vector3::new(-p.y, p.x, 0.0).normalize();
                curvature_at_vertex(&mesh, v, &MeshCurvatureParams::default()).unwrap().dir1.dot(&azimuth).abs()
            })
            .collect();
        assert!(median(&mut off) < 0.05, "{}", median(&mut off));
    }

    #[test]
    fn ellipsoid_curvature_within_3_percent() {
        let (a, b, c) = (60.0, 40.0, 25.0);
        let mesh = ellipsoid(a, b, c, 70);
        let verts = table(&mesh, 300);
        let truth = |p: &Point3<f64>| {
            // Shape operator of the implicit surface: P H P / |∇f|, with f = Σ x_i²/a_i².
            let grad = Vector3::new(2.0 * p.x / (a * a), 2.0 * p.y / (b * b), 2.0 * p.z / (c * c));
            let g = grad.norm();
            let n = grad / g;
            let h = Matrix3::from_diagonal(&Vector3::new(2.0 / (a * a), 2.0 / (b * b), 2.0 / (c * c)));
            let proj = Matrix3::identity() - n * n.transpose();
            let eig = (proj * h * proj / g).symmetric_eigen();
            let mut ks: Vec<(f64, f64)> = (0..3).map(|i| (eig.eigenvalues[i], eig.eigenvectors.column(i).dot(&n).abs())).collect();
            ks.sort_by(|x, y| x.1.total_cmp(&y.1));
            let (k1, k2) = (ks[0].0.max(ks[1].0), ks[0].0.min(ks[1].0));
            (k1, k2)
        };
        let k_max = a / (c * c);
        for (name, params) in param_sets() {
            let (e1, e2) = median_errors(&mesh, &verts, &params, truth, k_max);
            eprintln!("ellipsoid 60/40/25, {name}: median |dk1| = {:.3}%, |dk2| = {:.3}% of max|k|", 100.0 * e1, 100.0 * e2);
            assert!(e1 <= 0.03 && e2 <= 0.03, "{name}: {e1} {e2}");
        }
    }

    #[test]
    fn curvature_at_point_matches_vertex_fit_and_sphere() {
        let mesh = icosphere(33.0, 30);
        let p = Point3::new(1.0, 2.0, 3.0).coords.normalize() * 33.0;
        let proj = mesh.project_point(&Point3::from(p));
        let n = mesh.surface_point_frame(proj.face, &proj.point).unwrap();
        let c = curvature_at_point(&mesh, proj.point, n, &MeshCurvatureParams::default()).unwrap();
        assert!((c.k1 - 1.0 / 33.0).abs() < 0.03 / 33.0 && (c.k2 - 1.0 / 33.0).abs() < 0.03 / 33.0, "{c:?}");
        // Inward normal flips the sign (convex positive w.r.t. the given normal).
        let c = curvature_at_point(&mesh, proj.point, -n, &MeshCurvatureParams::default()).unwrap();
        assert!((c.k1 + 1.0 / 33.0).abs() < 0.03 / 33.0, "{c:?}");
    }

    #[test]
    fn exact_paraboloid_gives_exact_curvatures() {
        // Vertices exactly on z = -(x²/2 + 3y²/2)/10 → k1 = 0.3, k2 = 0.1 at the apex with +z normal;
        // a rotated copy checks the directions: k1 along y.
        let n = 20;
        let mut verts = Vec::new();
        for i in 0..=n {
            for j in 0..=n {
                let (x, y) = (-2.0 + 4.0 * j as f64 / n as f64, -2.0 + 4.0 * i as f64 / n as f64);
                verts.push(Point3::new(x, y, -(0.1 * x * x + 0.3 * y * y) / 2.0));
            }
        }
        let id = |i: usize, j: usize| (i * (n + 1) + j) as u32;
        let mut tris = Vec::new();
        for i in 0..n {
            for j in 0..n {
                tris.push([id(i, j), id(i, j + 1), id(i + 1, j + 1)]);
                tris.push([id(i, j), id(i + 1, j + 1), id(i + 1, j)]);
            }
        }
        let (mesh, _) = Mesh::from_triangles(verts, tris).unwrap();
        let apex = id(n / 2, n / 2);
        assert!((mesh.vertex_normal(apex) - Vector3::z()).norm() < 1e-12);
        for linear in [false, true] {
            let params = MeshCurvatureParams { fit_linear_terms: linear, ..Default::default() };
            let c = curvature_at_vertex(&mesh, apex, &params).unwrap();
            // Exact up to the positions' rounding to f32 (1e-8 mm here): 1e-7 mm⁻¹.
            assert!((c.k1 - 0.3).abs() < 1e-7 && (c.k2 - 0.1).abs() < 1e-7, "{c:?}");
            assert!(c.dir1.y.abs() > 1.0 - 1e-9, "{:?}", c.dir1);
        }
        // In a tilted frame the graph gains linear (and small cubic) terms; fitting the linear
        // terms recovers the shape operator and the true normal.
        let at = Point3::new(0.0, 0.0, 0.0);
        let tilted = Vector3::new(0.05, -0.02, 1.0).normalize();
        let c = curvature_at_point(&mesh, at, tilted, &MeshCurvatureParams { fit_linear_terms: true, ..Default::default() }).unwrap();
        assert!((c.k1 - 0.3).abs() < 1e-4 && (c.k2 - 0.1).abs() < 1e-4, "{c:?}");
        assert!((c.normal - Vector3::z()).norm() < 1e-3);
    }

    #[test]
    fn points_on_a_saddle_paraboloid_give_its_curvatures_and_too_few_none() {
        // z = -(0.2 x² - 0.05 y²)/2 + 0.01 x y: shape matrix [[0.2, -0.01], [-0.01, -0.05]].
        let points: Vec<[f64; 3]> = (-5..=5)
            .flat_map(|i| (-5..=5).map(move |j| (i as f64, j as f64)))
            .map(|(x, y)| [x, y, -(0.2 * x * x - 0.05 * y * y) / 2.0 + 0.01 * x * y])
            .collect();
        let (k1, k2) = paraboloid_curvatures(points.iter().copied()).unwrap();
        let (mean, root) = (0.075, (0.125f64.powi(2) + 0.01f64.powi(2)).sqrt());
        assert!((k1 - (mean + root)).abs() < 1e-12 && (k2 - (mean - root)).abs() < 1e-12, "{k1} {k2}");
        // On one line, no paraboloid is determined.
        assert_eq!(paraboloid_curvatures((0..20).map(|i| [i as f64, 0.0, 0.0])), None);
    }

    #[test]
    fn too_few_points_gives_none() {
        let mesh = icosphere(10.0, 1); // 12 vertices
        let params = MeshCurvatureParams { neighbourhoods: vec![Neighbourhood::Nearest(30)], fit_linear_terms: false };
        assert!(curvature_at_vertex(&mesh, 0, &params).is_none());
        let params = MeshCurvatureParams { neighbourhoods: vec![Neighbourhood::RadiusMm(0.01)], fit_linear_terms: false };
        assert!(curvature_at_vertex(&mesh, 0, &params).is_none());
        assert!(curvature_at_vertex(&mesh, 99, &MeshCurvatureParams::default()).is_none());
        let params = MeshCurvatureParams { neighbourhoods: vec![Neighbourhood::Nearest(5)], fit_linear_terms: false };
        assert!(curvature_at_vertex(&mesh, 0, &params).is_none(), "5 points < the 6 a 3-term fit needs");
        let params = MeshCurvatureParams { neighbourhoods: vec![Neighbourhood::Nearest(6)], fit_linear_terms: false };
        assert!(curvature_at_vertex(&mesh, 0, &params).is_some());
    }

    #[test]
    fn table_sampling_marks_half_keeps_full_rings_on_smooth_sphere() {
        let mesh = icosphere(33.0, 40);
        let params = TableSamplingParams { seed: 3, ..Default::default() };
        let picks = sample_table_rings(&mesh, &params);
        // Mean edge ~0.97 mm: a 6-ring spans ~6 mm, normals within ~11° < 20°, so no shrinking.
        assert!(picks.iter().all(|&(_, k)| k == 6));
        let mut marked = vec![false; mesh.n_vertices()];
        for &(v, k) in &picks {
            for w in mesh.ring(v, k) {
                marked[w as usize] = true;
            }
        }
        let n_marked = marked.iter().filter(|&&m| m).count();
        assert!(n_marked >= mesh.n_vertices() / 2);
        // Stopping rule: without the last pick, fewer than half were marked.
        let mut marked = vec![false; mesh.n_vertices()];
        for &(v, k) in &picks[..picks.len() - 1] {
            for w in mesh.ring(v, k) {
                marked[w as usize] = true;
            }
        }
        assert!(marked.iter().filter(|&&m| m).count() < mesh.n_vertices().div_ceil(2));
        let mut unique: Vec<u32> = picks.iter().map(|p| p.0).collect();
        unique.sort();
        unique.dedup();
        assert_eq!(unique.len(), picks.len());
        assert_eq!(sample_table_vertices(&mesh, &params), picks.iter().map(|p| p.0).collect::<Vec<_>>());
        assert_ne!(sample_table_vertices(&mesh, &TableSamplingParams { seed: 4, ..params }), sample_table_vertices(&mesh, &params));
    }

    #[test]
    fn table_sampling_shrinks_rings_on_a_coarse_sphere() {
        // 42 vertices, edges ~0.55 r: one ring already turns normals by ~30°.
        let mesh = icosphere(10.0, 2);
        let picks = sample_table_rings(&mesh, &TableSamplingParams::default());
        assert!(picks.iter().all(|&(_, k)| k == 2), "{picks:?}");
        let picks = sample_table_rings(&mesh, &TableSamplingParams { alpha_deg: 180.0, ..Default::default() });
        assert_eq!(picks.len(), 1, "a 6-ring covers the whole sphere");
        assert_eq!(picks[0].1, 6);
    }

    #[test]
    fn spaced_sampling_is_separated_and_covers_the_sphere() {
        let mesh = icosphere(33.0, 40);
        let spacing = 2.0;
        let picks = sample_spaced_vertices(&mesh, spacing, 7);
        // Every pair of picks at least the spacing apart (all normals agree within 60° locally).
        for (i, &a) in picks.iter().enumerate() {
            for &b in &picks[..i] {
                assert!((mesh.vertex(a) - mesh.vertex(b)).norm() >= spacing);
            }
        }
        // Every vertex within the spacing of a pick.
        for v in 0..mesh.n_vertices() as u32 {
            assert!(picks.iter().any(|&p| (mesh.vertex(p) - mesh.vertex(v)).norm() <= spacing + 1e-9));
        }
        // Sphere area 4π·33² ≈ 13685 mm²; a disk packing at spacing 2 holds between
        // area / (π·2²) ≈ 1089 and area / (π·1²)·0.91 ≈ 3960 picks.
        assert!(picks.len() > 1089 && picks.len() < 3960, "{} picks", picks.len());
        assert_eq!(picks, sample_spaced_vertices(&mesh, spacing, 7));
        assert_eq!(sample_spaced_vertices(&mesh, 0.0, 7).len(), mesh.n_vertices());
    }
}
