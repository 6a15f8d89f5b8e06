//! The closest-point and ray queries of a mesh: a parry3d BVH over clusters of triangles.
//!
//! parry3d's `TriMesh` keeps its own f32 copy of the vertices and triangles and one BVH leaf per
//! triangle (6.4 MB for a 50,000-vertex scan, a third of a model's memory). This index keeps
//! only a permutation of the triangles: a median split of their centroids orders them into
//! compact clusters of [`CLUSTER`] consecutive ones, and parry3d's
//! [`Bvh`] is built over the clusters' boxes (f32, rounded outwards, so a box always contains
//! its triangles). A query walks the BVH best first and computes every distance or hit in f64
//! on the mesh's own vertices, so the answer is the closest triangle in f64 arithmetic; the
//! boxes only prune, with their distances rounded down and the best so far rounded up, so no
//! triangle that could be closer is ever pruned.
//!
//! The BVH itself is built on the first query that needs it ([`FaceBvh::tree`]), not when the
//! index is made or read back from the model cache: building it (parry3d's binned build over
//! the clusters' boxes) was about 40% of opening a database, and a model that no query reaches
//! (a touch whose budget screens none of its candidates, or whose points all stay within the
//! nearest-vertex grid's band) never needs it. The tree is the same whenever it is built: the
//! same boxes in the same order.

use std::cell::Cell;
use std::sync::OnceLock;

use nalgebra::{Point3, Vector3};
use parry3d::bounding_volume::Aabb;
use parry3d::math::Vector;
use parry3d::partitioning::{Bvh, BvhBuildStrategy, BvhNode};

use super::indices::{IndexSlice, Indices};
use super::mesh::{Triangles, closest_point_on_triangle};
use super::positions::VertexPositions;

/// Triangles per BVH leaf: 8 keeps the index at about a fifth of a per-triangle BVH and a
/// query's leaf tests cheap (a far query visits a few leaves).
pub const CLUSTER: usize = 8;

/// A BVH over clusters of a mesh's triangles (see the module docs).
#[derive(Debug)]
pub struct FaceBvh {
    /// Built on the first query ([`FaceBvh::tree`]).
    bvh: OnceLock<Bvh>,
    /// The triangles in cluster order: cluster `c` holds `order[c * CLUSTER..]`, at most
    /// [`CLUSTER`] of them (two bytes a triangle up to 65,536 of them).
    order: Indices,
}

/// A point's closest triangle ([`FaceBvh::project`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Closest {
    /// The triangle.
    pub face: u32,
    /// The closest point on it, mm.
    pub point: Point3<f64>,
    /// Its distance, mm.
    pub distance: f64,
}

/// f32 below or at `x`.
fn down(x: f64) -> f32 {
    let f = x as f32;
    if f64::from(f) > x { f.next_down() } else { f }
}

/// f32 above or at `x`.
fn up(x: f64) -> f32 {
    let f = x as f32;
    if f64::from(f) < x { f.next_up() } else { f }
}

/// Orders `faces` so that every run of [`CLUSTER`] is compact: split at a multiple of
/// [`CLUSTER`] near the middle along the longest axis of their centroids, recursively (a
/// median-split tree whose leaves are the clusters).
fn split(faces: &mut [u32], centroids: &[Point3<f64>]) {
    if faces.len() <= CLUSTER {
        return;
    }
    let (mut lo, mut hi) = (Point3::from([f64::INFINITY; 3]), Point3::from([f64::NEG_INFINITY; 3]));
    for &f in faces.iter() {
        lo = lo.inf(&centroids[f as usize]);
        hi = hi.sup(&centroids[f as usize]);
    }
    let axis = (hi - lo).imax();
    let mid = (faces.len().div_ceil(CLUSTER) / 2).max(1) * CLUSTER;
    faces.select_nth_unstable_by(mid, |&a, &b| centroids[a as usize][axis].total_cmp(&centroids[b as usize][axis]).then(a.cmp(&b)));
    let (left, right) = faces.split_at_mut(mid);
    split(left, centroids);
    split(right, centroids);
}

/// A lower bound of the squared distance from `p` to a node's box, in f32: `p32` is `p`
/// rounded to f32 and `slack` at least its rounding error per axis, taken off every gap; the
/// sum is shrunk by more than its own rounding. 0 inside.
fn box_distance_sq(node: &BvhNode, p32: Vector, slack: f32) -> f32 {
    let gap = (node.mins() - p32).max(p32 - node.maxs()) - Vector::splat(slack);
    gap.max(Vector::ZERO).length_squared() * (1.0 - 1e-6)
}

/// The ray parameter of the hit of `origin + t dir` with triangle `abc` (either side), f64
/// (Möller–Trumbore), if any with `t >= 0`.
fn ray_triangle(origin: &Point3<f64>, dir: &Vector3<f64>, a: &Point3<f64>, b: &Point3<f64>, c: &Point3<f64>) -> Option<f64> {
    let e1 = b - a;
    let e2 = c - a;
    let pv = dir.cross(&e2);
    let det = e1.dot(&pv);
    if det.abs() <= 1e-300 {
        return None;
    }
    let inv = 1.0 / det;
    let tv = origin - a;
    let u = tv.dot(&pv) * inv;
    if !(0.0..=1.0).contains(&u) {
        return None;
    }
    let qv = tv.cross(&e1);
    let v = dir.dot(&qv) * inv;
    if v < 0.0 || u + v > 1.0 {
        return None;
    }
    let t = e2.dot(&qv) * inv;
    (t >= 0.0).then_some(t)
}

impl FaceBvh {
    /// Orders the clusters of `triangles` over `vertices` (indices in range, at least one
    /// triangle); the BVH over them is built on the first query.
    pub fn build(vertices: &(impl VertexPositions + ?Sized), triangles: &Triangles) -> FaceBvh {
        let corner = |f: usize, k: usize| vertices.at(triangles.at(f)[k] as usize);
        let centroids: Vec<Point3<f64>> =
            (0..triangles.len()).map(|f| Point3::from((corner(f, 0).coords + corner(f, 1).coords + corner(f, 2).coords) / 3.0)).collect();
        let mut order: Vec<u32> = (0..triangles.len() as u32).collect();
        split(&mut order, &centroids);
        FaceBvh::from_valid_order(order, triangles.len())
    }

    /// The index of `triangles` with its clusters already ordered (`order`, a permutation of
    /// the triangles, as [`FaceBvh::order`] gave it, read back from the model cache), without
    /// the median split; the BVH over the clusters is built on the first query. `None` if
    /// `order` is not a permutation of the triangles or a triangle has a vertex out of range.
    pub fn from_order(vertices: &(impl VertexPositions + ?Sized), triangles: &Triangles, order: Vec<u32>) -> Option<FaceBvh> {
        if order.len() != triangles.len() || triangles.is_empty() {
            return None;
        }
        let mut seen = vec![false; triangles.len()];
        for &f in &order {
            if std::mem::replace(seen.get_mut(f as usize)?, true) {
                return None;
            }
        }
        if triangles.iter().flatten().any(|v| v as usize >= vertices.count()) {
            return None;
        }
        Some(FaceBvh::from_valid_order(order, triangles.len()))
    }

    /// [`FaceBvh::from_order`] of an order known to be a permutation of in-range triangles:
    /// the tree is left to the first query.
    fn from_valid_order(order: Vec<u32>, n_triangles: usize) -> FaceBvh {
        FaceBvh { bvh: OnceLock::new(), order: Indices::of(order, n_triangles) }
    }

    /// The BVH over the clusters' boxes, built on the first call (the clusters' boxes of
    /// `vertices` and `triangles`, the mesh this index was made for, and parry3d's binned build
    /// over them); concurrent first callers wait for one build.
    pub(crate) fn tree(&self, vertices: &(impl VertexPositions + ?Sized), triangles: &Triangles) -> &Bvh {
        self.bvh.get_or_init(|| Bvh::from_leaves(BvhBuildStrategy::Binned, &self.boxes(vertices, triangles)))
    }

    /// Whether the BVH has been built ([`FaceBvh::tree`]).
    pub fn is_built(&self) -> bool {
        self.bvh.get().is_some()
    }

    /// The clusters' boxes, f32 rounded outwards.
    fn boxes(&self, vertices: &(impl VertexPositions + ?Sized), triangles: &Triangles) -> Vec<Aabb> {
        let corner = |f: usize, k: usize| vertices.at(triangles.at(f)[k] as usize);
        (0..self.order.len().div_ceil(CLUSTER))
            .map(|leaf| {
                let (mut l, mut h) = (Point3::from([f64::INFINITY; 3]), Point3::from([f64::NEG_INFINITY; 3]));
                for f in self.cluster(leaf as u32).iter() {
                    for k in 0..3 {
                        let v = corner(f as usize, k);
                        l = l.inf(&v);
                        h = h.sup(&v);
                    }
                }
                Aabb::new(Vector::new(down(l.x), down(l.y), down(l.z)), Vector::new(up(h.x), up(h.y), up(h.z)))
            })
            .collect()
    }

    /// The triangles in cluster order (what [`FaceBvh::from_order`] takes back).
    pub fn order(&self) -> &Indices {
        &self.order
    }

    /// The triangles of cluster `leaf`.
    #[inline]
    fn cluster(&self, leaf: u32) -> IndexSlice<'_> {
        let start = leaf as usize * CLUSTER;
        self.order.slice(start.min(self.order.len())..(start + CLUSTER).min(self.order.len()))
    }

    /// The triangle closest to `p` and the closest point on it, in f64; the first found among
    /// equally close ones. A non-finite `p` gives triangle 0 and a NaN distance.
    pub fn project(&self, vertices: &(impl VertexPositions + ?Sized), triangles: &Triangles, p: &Point3<f64>) -> Closest {
        match self.project_below(vertices, triangles, p, f64::INFINITY) {
            Some(c) => c,
            // Unreachable with an infinite cap: some triangle is always found.
            None => self.on_triangle(vertices, triangles, p, 0),
        }
    }

    /// [`FaceBvh::project`] of a point whose distance matters only below `cap`, mm: the same
    /// triangle, point and distance as `project` when the distance is below `cap`, and `None`
    /// exactly when it is not. The search starts with `cap` as its best so far, so it prunes
    /// every node farther away from the start: a point far off the surface, asked by a bounded
    /// sum with little left before its limit, costs a few box tests. The answer is the same
    /// because a pruned node holds no triangle closer than `cap`, and the depth-first walk visits
    /// the other nodes in the same order (the closest triangle's leaf is never pruned, and the
    /// first found of equally close ones stays first). A non-finite `p` gives triangle 0 and a
    /// NaN distance, whatever the cap.
    pub fn project_below(
        &self,
        vertices: &(impl VertexPositions + ?Sized),
        triangles: &Triangles,
        p: &Point3<f64>,
        cap: f64,
    ) -> Option<Closest> {
        if !(p.x.is_finite() && p.y.is_finite() && p.z.is_finite()) {
            return Some(Closest { distance: f64::NAN, ..self.on_triangle(vertices, triangles, p, 0) });
        }
        if cap.is_nan() || cap <= 0.0 {
            return None;
        }
        let on = |f: u32| {
            let t = triangles.at(f as usize);
            let q = closest_point_on_triangle(p, &vertices.at(t[0] as usize), &vertices.at(t[1] as usize), &vertices.at(t[2] as usize));
            (f, q, (q - p).norm_squared())
        };
        // Squared distances throughout (the same order); the costs the BVH compares are f32,
        // a box's rounded down and the best triangle's rounded up, and so is the cap.
        // A cap whose square underflows to 0 still lets a distance of 0 through: the start is
        // at least the smallest positive f32.
        let start = if cap.is_finite() { up(cap * cap * (1.0 + 4.0 * f64::EPSILON)).max(f32::from_bits(1)) } else { f32::MAX };
        let best: Cell<Option<(u32, Point3<f64>, f64)>> = Cell::new(None);
        let p32 = Vector::new(p.x as f32, p.y as f32, p.z as f32);
        let slack = 4.0 * f32::EPSILON * p.coords.amax().max(1.0) as f32;
        self.tree(vertices, triangles).find_best(
            start,
            |node: &BvhNode, _| box_distance_sq(node, p32, slack),
            |leaf, _| {
                let mut improved = None;
                self.cluster(leaf).for_each(|f| {
                    let c = on(f);
                    if best.get().is_none_or(|b| c.2 < b.2) {
                        best.set(Some(c));
                        improved = Some(up(c.2));
                    }
                });
                improved
            },
        );
        let (face, point, _) = match best.get() {
            Some(b) => b,
            // An infinite cap prunes nothing (a tree of one partial leaf aside): triangle 0 is
            // the answer only where the walk found none, as before.
            None if !cap.is_finite() => on(0),
            None => return None,
        };
        let distance = (point - p).norm();
        (distance < cap).then_some(Closest { face, point, distance })
    }

    /// Triangle `f`'s closest point to `p`.
    fn on_triangle(&self, vertices: &(impl VertexPositions + ?Sized), triangles: &Triangles, p: &Point3<f64>, f: u32) -> Closest {
        let t = triangles.at(f as usize);
        let point = closest_point_on_triangle(p, &vertices.at(t[0] as usize), &vertices.at(t[1] as usize), &vertices.at(t[2] as usize));
        Closest { face: f, point, distance: (point - p).norm() }
    }

    /// The first hit of the ray `origin + t dir`, `t >= 0`, with a triangle (either side): the
    /// triangle and `t`, in f64.
    pub fn cast_ray(
        &self,
        vertices: &(impl VertexPositions + ?Sized),
        triangles: &Triangles,
        origin: &Point3<f64>,
        dir: &Vector3<f64>,
    ) -> Option<(u32, f64)> {
        let ray = parry3d::query::Ray::new(
            Vector::new(origin.x as f32, origin.y as f32, origin.z as f32),
            Vector::new(dir.x as f32, dir.y as f32, dir.z as f32),
        );
        let best: Cell<Option<(u32, f64)>> = Cell::new(None);
        self.tree(vertices, triangles).find_best(
            f32::MAX,
            // The f32 slab test can miss a box the ray grazes; widen every box by a margin
            // of its own size before the test.
            |node: &BvhNode, best_so_far| {
                let aabb = node.aabb();
                let margin = 1e-4 * (aabb.maxs - aabb.mins).max_element().max(1e-3);
                let grown = Aabb::new(aabb.mins - Vector::splat(margin), aabb.maxs + Vector::splat(margin));
                match parry3d::query::RayCast::cast_local_ray(&grown, &ray, best_so_far, true) {
                    Some(t) => (t * (1.0 - 1e-4)).max(0.0),
                    None => f32::MAX,
                }
            },
            |leaf, _| {
                let mut improved = None;
                for f in self.cluster(leaf).iter() {
                    let t = triangles.at(f as usize);
                    let (a, b, c) = (vertices.at(t[0] as usize), vertices.at(t[1] as usize), vertices.at(t[2] as usize));
                    if let Some(tf) = ray_triangle(origin, dir, &a, &b, &c)
                        && best.get().is_none_or(|(_, bt)| tf < bt)
                    {
                        best.set(Some((f, tf)));
                        improved = Some(up(tf));
                    }
                }
                improved
            },
        );
        best.get()
    }

    /// This index with its order in four bytes a triangle, no BVH built (the tests of a
    /// mesh's two widths).
    #[cfg(test)]
    pub(crate) fn widened(&self) -> FaceBvh {
        FaceBvh { bvh: OnceLock::new(), order: Indices::Wide(self.order.to_vec()) }
    }

    /// Bytes held: the BVH once built and the triangle order.
    pub fn heap_bytes(&self) -> usize {
        self.bvh.get().map_or(0, Bvh::total_memory_size) + self.order.heap_bytes()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::mesh::test_shapes::icosphere;

    /// Uniform numbers in [0, 1) from a 64-bit LCG seeded with `seed`.
    fn uniform(mut s: u64) -> impl FnMut() -> f64 {
        move || {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (s >> 11) as f64 / (1u64 << 53) as f64
        }
    }

    /// Brute force over every triangle.
    fn brute(vertices: &(impl VertexPositions + ?Sized), triangles: &Triangles, p: &Point3<f64>) -> f64 {
        triangles
            .iter()
            .map(|t| {
                let (a, b, c) = (vertices.at(t[0] as usize), vertices.at(t[1] as usize), vertices.at(t[2] as usize));
                (closest_point_on_triangle(p, &a, &b, &c) - p).norm()
            })
            .fold(f64::INFINITY, f64::min)
    }

    #[test]
    fn the_closest_triangle_is_the_brute_force_one_near_and_far() {
        let mesh = icosphere(30.0, 12);
        let (v, t) = (mesh.vertices(), mesh.triangles());
        let bvh = FaceBvh::build(v, t);
        assert!(!bvh.is_built(), "the tree waits for the first query");
        let mut next = uniform(12345u64);
        for i in 0..400 {
            // Radii from inside the sphere to far outside it.
            let r = [5.0, 29.0, 30.0, 31.0, 60.0, 400.0][i % 6];
            let d = Vector3::new(next() - 0.5, next() - 0.5, next() - 0.5).normalize();
            let p = Point3::from(d * r);
            let c = bvh.project(v, t, &p);
            assert_eq!(c.distance, brute(v, t, &p), "point {p:?}");
            assert!((c.point - p).norm() == c.distance);
        }
        assert!(bvh.is_built());
        assert!(bvh.project(v, t, &Point3::new(f64::NAN, 0.0, 0.0)).distance.is_nan());
    }

    /// A search that starts at a cap gives the uncapped search's triangle, point and distance
    /// bit for bit whenever the distance is below the cap, and nothing exactly when it is not:
    /// caps around the distance itself, points from inside to far outside, and points straight
    /// off a vertex, whose triangles around it tie at the same distance (the first found wins
    /// in both).
    #[test]
    fn a_capped_search_is_the_full_one_below_its_cap_and_nothing_above() {
        let mesh = icosphere(30.0, 12);
        let (v, t) = (mesh.vertices(), mesh.triangles());
        let bvh = FaceBvh::build(v, t);
        let mut next = uniform(777u64);
        let (mut below, mut above) = (0, 0);
        for i in 0..300 {
            let r = [5.0, 29.5, 31.0, 45.0, 90.0, 400.0][i % 6];
            let dir = if i % 3 == 0 {
                v.at((i * 37) % v.len()).coords.normalize()
            } else {
                Vector3::new(next() - 0.5, next() - 0.5, next() - 0.5).normalize()
            };
            let p = Point3::from(dir * r);
            let full = bvh.project(v, t, &p);
            let d = full.distance;
            for cap in [0.0, 0.5 * d, d * (1.0 - 1e-15), d, d.next_up(), d * (1.0 + 1e-15), 1.5 * d + 0.01, 1e9, f64::INFINITY] {
                match bvh.project_below(v, t, &p, cap) {
                    Some(c) => {
                        assert!(d < cap, "point {i}: found at {d} with cap {cap}");
                        assert_eq!((c.face, c.point, c.distance.to_bits()), (full.face, full.point, d.to_bits()), "point {i}, cap {cap}");
                        below += 1;
                    }
                    None => {
                        assert!(d >= cap, "point {i}: nothing found below {cap} though the distance is {d}");
                        above += 1;
                    }
                }
            }
        }
        assert!(below > 1000 && above > 600, "{below} found, {above} not");
        assert!(bvh.project_below(v, t, &Point3::new(f64::NAN, 0.0, 0.0), 1.0).is_some_and(|c| c.distance.is_nan()));
        // A point on the surface under a cap whose square underflows (found in review): still
        // found, at distance 0.
        for cap in [1e-200, f64::MIN_POSITIVE, 5e-324] {
            let on = bvh.project_below(v, t, &v.at(7), cap).expect("a vertex is on the surface");
            assert_eq!(on.distance, 0.0);
            assert_eq!(on.face, bvh.project(v, t, &v.at(7)).face);
        }
        assert!(bvh.project_below(v, t, &Point3::origin(), f64::NAN).is_none());
    }

    #[test]
    fn a_ray_hits_the_first_triangle_in_front_either_side() {
        let mesh = icosphere(30.0, 12);
        let (v, t) = (mesh.vertices(), mesh.triangles());
        let bvh = FaceBvh::build(v, t);
        // From outside: the near side, at about 30 - 0 = 30 mm short of the centre.
        let (f, tt) = bvh.cast_ray(v, t, &Point3::new(0.0, 0.0, -100.0), &Vector3::z()).unwrap();
        assert!((tt - 70.0).abs() < 0.5, "{tt}");
        let [a, b, c] = t.at(f as usize).map(|k| v.at(k as usize));
        assert!(ray_triangle(&Point3::new(0.0, 0.0, -100.0), &Vector3::z(), &a, &b, &c).is_some());
        // From inside: the far wall, from its back side.
        let (_, tt) = bvh.cast_ray(v, t, &Point3::origin(), &Vector3::x()).unwrap();
        assert!((tt - 30.0).abs() < 0.5, "{tt}");
        // Away from the sphere: nothing.
        assert!(bvh.cast_ray(v, t, &Point3::new(0.0, 0.0, -100.0), &-Vector3::z()).is_none());
        assert!(bvh.heap_bytes() > 0);
    }
}
