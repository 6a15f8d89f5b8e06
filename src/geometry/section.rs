//! Plane sections of a triangle mesh, walked triangle to triangle from a surface point, with
//! points placed at given arc lengths along the cut (method §6, registration on a mesh).
//!
//! The cut of the mesh with a plane is followed edge crossing by edge crossing. A vertex
//! lying exactly on the plane counts as being on its positive side (symbolic perturbation), so
//! every triangle the walk enters has exactly two crossed edges and the walk never stalls on
//! vertices or edges that lie in the plane; it then passes through them as zero-length steps.

use nalgebra::{Point3, Vector3};

use crate::geometry::mesh::Mesh;

/// Problems while walking a plane section.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum SectionError {
    /// The cut reached an open boundary of the mesh before the last requested arc length.
    #[error("the section ran off an open boundary of the mesh after {at_length} mm")]
    RanOffBoundary {
        /// Arc length walked when the boundary was reached (mm).
        at_length: f64,
    },
    /// The cut is a closed loop shorter than the last requested arc length.
    #[error("the section closed on itself after {loop_length} mm, before the requested arc length {requested} mm")]
    ClosedTooSoon {
        /// Length of the closed loop (mm).
        loop_length: f64,
        /// The first arc length that could not be placed (mm).
        requested: f64,
    },
    /// The plane, the direction or the start point do not define a cut to walk.
    #[error("degenerate section: {reason}")]
    Degenerate {
        /// What is degenerate.
        reason: String,
    },
    /// The start face does not exist.
    #[error("start face {face} does not exist: the mesh has {n_faces} triangles")]
    FaceOutOfRange {
        /// The face given.
        face: u32,
        /// Number of triangles in the mesh.
        n_faces: usize,
    },
    /// Arc lengths must be finite, non-negative and non-decreasing.
    #[error("arc length {value} mm at position {index} is not finite, negative or smaller than the one before")]
    BadArcLength {
        /// Position in the list.
        index: usize,
        /// The offending value (mm).
        value: f64,
    },
    /// A section parameter is out of range.
    #[error("bad section parameter: {reason}")]
    BadParams {
        /// Which parameter and why.
        reason: String,
    },
}

/// Signed distances of mesh vertices to the cutting plane, and edge crossings.
struct Cut<'a> {
    mesh: &'a Mesh,
    origin: Point3<f64>,
    normal: Vector3<f64>,
}

impl Cut<'_> {
    fn s(&self, v: u32) -> f64 {
        (self.mesh.vertex(v) - self.origin).dot(&self.normal)
    }

    /// Side of the plane with exact zeros on the positive side.
    fn positive(&self, v: u32) -> bool {
        self.s(v) >= 0.0
    }

    /// Local edges of face `f` whose endpoints lie on different sides (0 or 2 of them).
    fn crossed_edges(&self, f: u32) -> ([usize; 2], usize) {
        let t = self.mesh.triangles().at(f as usize);
        let side = [self.positive(t[0]), self.positive(t[1]), self.positive(t[2])];
        let mut out = [0usize; 2];
        let mut n = 0;
        for i in 0..3 {
            if side[i] != side[(i + 1) % 3] {
                out[n.min(1)] = i;
                n += 1;
            }
        }
        (out, n)
    }

    /// Where the plane crosses local edge `i` of face `f`, computed from the edge's vertices in
    /// index order so that both faces of the edge get the same bits.
    fn crossing(&self, f: u32, i: usize) -> Point3<f64> {
        let t = self.mesh.triangles().at(f as usize);
        let (a, b) = (t[i].min(t[(i + 1) % 3]), t[i].max(t[(i + 1) % 3]));
        let (sa, sb) = (self.s(a), self.s(b));
        let (pa, pb) = (self.mesh.vertex(a), self.mesh.vertex(b));
        if sa == 0.0 {
            return pa;
        }
        if sb == 0.0 {
            return pb;
        }
        let t = sa / (sa - sb);
        pa + (pb - pa) * t
    }
}

/// Distance from `p` to the segment `ab`.
fn distance_to_segment(p: &Point3<f64>, a: &Point3<f64>, b: &Point3<f64>) -> f64 {
    let ab = b - a;
    let len2 = ab.norm_squared();
    let t = if len2 > 0.0 { ((p - a).dot(&ab) / len2).clamp(0.0, 1.0) } else { 0.0 };
    (p - (a + ab * t)).norm()
}

/// The local edge of face `g` joining vertices `a` and `b`.
fn local_edge(mesh: &Mesh, g: u32, a: u32, b: u32) -> Option<usize> {
    let t = mesh.triangles().at(g as usize);
    (0..3).find(|&i| {
        let (p, q) = (t[i], t[(i + 1) % 3]);
        (p == a && q == b) || (p == b && q == a)
    })
}

/// Points at `arc_lengths` (mm, non-decreasing, from `start`) along the cut of the mesh with the
/// plane through `start` with normal `plane_normal`, leaving `start` in the direction closest to
/// `direction` (projected into the plane).
///
/// `start` lies on the surface in `start_face`, possibly on one of its edges or vertices; then
/// the incident face whose cut leaves closest to `direction` is used. The walk crosses edges
/// into neighbour faces; the points may lie inside triangles or on edges.
pub fn walk_section(
    mesh: &Mesh,
    start: Point3<f64>,
    start_face: u32,
    plane_normal: Vector3<f64>,
    direction: Vector3<f64>,
    arc_lengths: &[f64],
) -> Result<Vec<Point3<f64>>, SectionError> {
    let n_faces = mesh.n_triangles();
    if start_face as usize >= n_faces {
        return Err(SectionError::FaceOutOfRange { face: start_face, n_faces });
    }
    let mut previous = 0.0;
    for (index, &value) in arc_lengths.iter().enumerate() {
        if !(value.is_finite() && value >= previous) {
            return Err(SectionError::BadArcLength { index, value });
        }
        previous = value;
    }
    if !start.coords.iter().all(|c| c.is_finite()) {
        return Err(SectionError::Degenerate { reason: "the start point is not finite".into() });
    }
    let normal = plane_normal.try_normalize(1e-12).ok_or_else(|| SectionError::Degenerate { reason: "the plane normal is zero".into() })?;
    let dir = (direction - normal * normal.dot(&direction))
        .try_normalize(1e-12)
        .ok_or_else(|| SectionError::Degenerate { reason: "the direction is parallel to the plane normal".into() })?;
    let cut = Cut { mesh, origin: start, normal };

    let (f0, e0, x0) = first_exit(&cut, start, start_face, &dir)?;

    let mut out = Vec::with_capacity(arc_lengths.len());
    let mut next = 0usize;
    // Emit every requested arc length on the segment p → q that starts at length `walked`.
    let mut emit = |p: &Point3<f64>, q: &Point3<f64>, walked: f64, next: &mut usize| -> f64 {
        let seg = (q - p).norm();
        while *next < arc_lengths.len() && arc_lengths[*next] <= walked + seg {
            let u = if seg > 0.0 { ((arc_lengths[*next] - walked) / seg).clamp(0.0, 1.0) } else { 0.0 };
            out.push(p + (q - p) * u);
            *next += 1;
        }
        walked + seg
    };

    let mut walked = emit(&start, &x0, 0.0, &mut next);
    let (mut face, mut exit, mut point) = (f0, e0, x0);
    let max_steps = 4 * n_faces + 16;
    for _ in 0..max_steps {
        if next == arc_lengths.len() {
            return Ok(out);
        }
        let t = mesh.triangles().at(face as usize);
        let (a, b) = (t[exit], t[(exit + 1) % 3]);
        let Some(g) = mesh.face_neighbour(face, exit) else {
            return Err(SectionError::RanOffBoundary { at_length: walked });
        };
        let entry = local_edge(mesh, g, a, b)
            .ok_or_else(|| SectionError::Degenerate { reason: format!("faces {face} and {g} are neighbours but share no edge") })?;
        let (crossed, count) = cut.crossed_edges(g);
        if count != 2 || !crossed.contains(&entry) {
            return Err(SectionError::Degenerate { reason: format!("the cut enters face {g} but does not cross it") });
        }
        let g_exit = if crossed[0] == entry { crossed[1] } else { crossed[0] };
        if g == f0 && g_exit == e0 {
            // Back in the start face heading for the first exit: the loop passes `start`.
            let loop_length = emit(&point, &start, walked, &mut next);
            if next < arc_lengths.len() {
                return Err(SectionError::ClosedTooSoon { loop_length, requested: arc_lengths[next] });
            }
            return Ok(out);
        }
        let q = cut.crossing(g, g_exit);
        walked = emit(&point, &q, walked, &mut next);
        (face, exit, point) = (g, g_exit, q);
    }
    if next == arc_lengths.len() {
        return Ok(out);
    }
    Err(SectionError::Degenerate { reason: format!("the walk did not end after {max_steps} faces") })
}

/// The face, exit edge and exit point of the first step from `start`: among `start_face` and,
/// when `start` sits on one of its vertices or edges, the faces around them, the cut segment
/// through `start` whose far end lies closest to `dir`.
fn first_exit(cut: &Cut<'_>, start: Point3<f64>, start_face: u32, dir: &Vector3<f64>) -> Result<(u32, usize, Point3<f64>), SectionError> {
    let mesh = cut.mesh;
    let eps = 1e-7 * mesh.diagonal().max(1e-3) + 1e-4 * mesh.mean_edge_length();
    let t = mesh.triangles().at(start_face as usize);
    let mut candidates: Vec<u32> = vec![start_face];
    for (i, &v) in t.iter().enumerate() {
        if (mesh.vertex(v) - start).norm() <= eps {
            candidates.extend(mesh.vertex_faces(v).iter());
        }
        let w = t[(i + 1) % 3];
        if distance_to_segment(&start, &mesh.vertex(v), &mesh.vertex(w)) <= eps {
            candidates.extend(mesh.face_neighbour(start_face, i));
        }
    }
    candidates.sort_unstable();
    candidates.dedup();

    let mut best: Option<(f64, u32, usize, Point3<f64>)> = None;
    for &g in &candidates {
        let (crossed, count) = cut.crossed_edges(g);
        if count != 2 {
            continue;
        }
        let ends = [cut.crossing(g, crossed[0]), cut.crossing(g, crossed[1])];
        if distance_to_segment(&start, &ends[0], &ends[1]) > 10.0 * eps {
            continue;
        }
        for k in 0..2 {
            let v = ends[k] - start;
            let len = v.norm();
            if len <= eps {
                continue;
            }
            let score = v.dot(dir) / len;
            if best.is_none_or(|b| score > b.0) {
                best = Some((score, g, crossed[k], ends[k]));
            }
        }
    }
    best.map(|(_, g, e, x)| (g, e, x)).ok_or_else(|| SectionError::Degenerate {
        reason: format!("the plane does not cut the surface through the start point in or around face {start_face}"),
    })
}

/// Parameters of the three normal sections through a contact (method §1).
#[derive(Clone, Debug, PartialEq)]
pub struct NormalSectionParams {
    /// Angle between consecutive section planes about the normal line. Default 60° (method §1).
    pub plane_angle_deg: f64,
    /// Points per curve, odd; the contact is the middle one. Default 21 (method §1, meshes).
    pub n_points: usize,
    /// Arc-length spacing of the points along each curve. Default 1.2 mm (method §1, meshes).
    pub spacing_mm: f64,
}

impl Default for NormalSectionParams {
    fn default() -> Self {
        NormalSectionParams { plane_angle_deg: 60.0, n_points: 21, spacing_mm: 1.2 }
    }
}

/// Three normal sections through `contact` (on the surface in `face`): the cuts with the planes
/// that contain the line along `normal` and the tangents `first_tangent` rotated about `normal`
/// by 0, `plane_angle_deg` and twice that. Each curve has `n_points` points at uniform arc
/// length `spacing_mm`, walked both ways, ordered from the end opposite its tangent to the end
/// along it; the contact is the middle point.
pub fn normal_sections(
    mesh: &Mesh,
    contact: Point3<f64>,
    face: u32,
    normal: Vector3<f64>,
    first_tangent: Vector3<f64>,
    params: &NormalSectionParams,
) -> Result<[Vec<Point3<f64>>; 3], SectionError> {
    if params.n_points.is_multiple_of(2) {
        return Err(SectionError::BadParams {
            reason: format!("n_points must be odd so the contact is the middle point, got {}", params.n_points),
        });
    }
    if !(params.spacing_mm.is_finite() && params.spacing_mm > 0.0) {
        return Err(SectionError::BadParams { reason: format!("spacing_mm must be positive, got {}", params.spacing_mm) });
    }
    if !params.plane_angle_deg.is_finite() {
        return Err(SectionError::BadParams { reason: format!("plane_angle_deg must be finite, got {}", params.plane_angle_deg) });
    }
    let n = normal.try_normalize(1e-12).ok_or_else(|| SectionError::Degenerate { reason: "the contact normal is zero".into() })?;
    let t0 = (first_tangent - n * n.dot(&first_tangent))
        .try_normalize(1e-12)
        .ok_or_else(|| SectionError::Degenerate { reason: "the first tangent is parallel to the normal".into() })?;
    let half = params.n_points / 2;
    let arcs: Vec<f64> = (1..=half).map(|i| params.spacing_mm * i as f64).collect();
    let angle = params.plane_angle_deg.to_radians();
    let mut curves: [Vec<Point3<f64>>; 3] = Default::default();
    for (j, curve) in curves.iter_mut().enumerate() {
        let theta = angle * j as f64;
        let t = t0 * theta.cos() + n.cross(&t0) * theta.sin();
        let plane_normal = n.cross(&t);
        let forward = walk_section(mesh, contact, face, plane_normal, t, &arcs)?;
        let backward = walk_section(mesh, contact, face, plane_normal, -t, &arcs)?;
        curve.reserve(params.n_points);
        curve.extend(backward.into_iter().rev());
        curve.push(contact);
        curve.extend(forward);
    }
    Ok(curves)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::mesh::test_shapes::{grid, icosphere};

    #[test]
    fn sphere_section_follows_a_great_circle_at_the_right_spacing() {
        let r = 33.0;
        let mesh = icosphere(r, 40);
        let sag = mesh.mean_edge_length().powi(2) / (2.0 * r);
        let proj = mesh.project_point(&Point3::new(10.0, 20.0, 30.0));
        let c = proj.point.coords.normalize();
        let t = c.cross(&Vector3::new(0.3, -1.0, 0.2)).normalize();
        let plane_normal = c.cross(&t); // contains the centre → great circle
        let spacing = 1.2;
        let arcs: Vec<f64> = (0..=150).map(|i| spacing * i as f64).collect(); // 180 mm, 87% of the loop
        let pts = walk_section(&mesh, proj.point, proj.face, plane_normal, t, &arcs).unwrap();
        assert_eq!(pts.len(), arcs.len());
        assert_eq!(pts[0], proj.point);
        let pn = plane_normal.normalize();
        for (i, p) in pts.iter().enumerate() {
            assert!((p - proj.point).dot(&pn).abs() < 1e-9, "point {i} off the plane");
            let dr = p.coords.norm() - r;
            assert!(dr <= 1e-9 && dr >= -sag, "point {i}: radius error {dr}");
            // Angle from the start times r is the arc length (polyline vs circle: < 0.1%).
            let arc = r * p.coords.normalize().dot(&c).clamp(-1.0, 1.0).acos();
            let expected = arcs[i].min(2.0 * std::f64::consts::PI * r - arcs[i]);
            assert!((arc - expected).abs() < 1e-3 * arcs[i] + 1e-6, "point {i}: arc {arc} vs {expected}");
        }
        // Leaving along +t.
        assert!((pts[1] - pts[0]).normalize().dot(&t) > 0.999);
        for w in pts.windows(2) {
            assert!(((w[1] - w[0]).norm() - spacing).abs() < 2e-3);
        }
        // Past the loop length the walk reports closing.
        let err = walk_section(&mesh, proj.point, proj.face, plane_normal, t, &[10.0, 300.0]).unwrap_err();
        let SectionError::ClosedTooSoon { loop_length, requested } = err else { panic!("{err:?}") };
        let circumference = 2.0 * std::f64::consts::PI * r;
        assert!(loop_length < circumference && loop_length > circumference * (1.0 - 1e-3), "{loop_length}");
        assert_eq!(requested, 300.0);
    }

    #[test]
    fn tiny_closed_shape_gives_closed_too_soon() {
        let mesh = icosphere(1.0, 3);
        let proj = mesh.project_point(&Point3::new(0.2, 0.9, 0.1));
        let arcs: Vec<f64> = (1..=10).map(f64::from).collect();
        let err = walk_section(&mesh, proj.point, proj.face, Vector3::new(1.0, 0.0, 0.3), Vector3::new(0.0, 0.0, 1.0), &arcs).unwrap_err();
        let SectionError::ClosedTooSoon { loop_length, requested } = err else { panic!("{err:?}") };
        assert!(loop_length < 2.0 * std::f64::consts::PI && loop_length > 1.0, "{loop_length}");
        assert!(requested > loop_length && requested - loop_length <= 1.0, "{requested} vs {loop_length}");
    }

    #[test]
    fn section_off_an_open_boundary_errors_at_the_boundary() {
        let mesh = grid(10.0, 10);
        let start = Point3::new(5.3, 5.1, 0.0);
        let face = mesh.project_point(&start).face;
        let arcs: Vec<f64> = (1..=8).map(f64::from).collect();
        let err = walk_section(&mesh, start, face, Vector3::y(), Vector3::x(), &arcs).unwrap_err();
        let SectionError::RanOffBoundary { at_length } = err else { panic!("{err:?}") };
        assert!((at_length - 4.7).abs() < 1e-9, "{at_length}");
        let pts = walk_section(&mesh, start, face, Vector3::y(), -Vector3::x(), &[0.0, 1.0, 5.3]).unwrap();
        for (p, x) in pts.iter().zip([5.3, 4.3, 0.0]) {
            assert!((p - Point3::new(x, 5.1, 0.0)).norm() < 1e-12, "{p}");
        }
    }

    #[test]
    fn start_on_a_vertex_with_the_plane_through_mesh_edges() {
        let mesh = grid(10.0, 10);
        let start = Point3::new(5.0, 5.0, 0.0);
        let v = mesh.nearest_vertices(&start, 1)[0];
        assert_eq!(mesh.vertex(v), start);
        let diag = Vector3::new(1.0, 1.0, 0.0).normalize();
        let plane_normal = Vector3::new(1.0, -1.0, 0.0);
        // Try every face around the vertex as the given start face, both directions.
        for f in mesh.vertex_faces(v).iter() {
            for sign in [1.0, -1.0] {
                let pts = walk_section(&mesh, start, f, plane_normal, diag * sign, &[0.0, 0.5, 3.0, 7.0]).unwrap();
                for (p, a) in pts.iter().zip([0.0, 0.5, 3.0, 7.0]) {
                    let expected = start + diag * (sign * a);
                    assert!((p - expected).norm() < 1e-12, "face {f}, sign {sign}: {p} vs {expected}");
                }
            }
        }
        let err = walk_section(&mesh, start, mesh.vertex_faces(v).first().unwrap(), plane_normal, diag, &[8.0]).unwrap_err();
        assert!(matches!(err, SectionError::RanOffBoundary { at_length } if (at_length - 50f64.sqrt()).abs() < 1e-9), "{err:?}");
    }

    #[test]
    fn start_on_an_edge_with_the_plane_along_a_grid_line() {
        let mesh = grid(10.0, 10);
        let start = Point3::new(5.0, 2.5, 0.0); // on the vertical edge (5,2)-(5,3)
        let faces: Vec<u32> = (0..mesh.n_triangles() as u32)
            .filter(|&f| {
                let [a, b, c] = mesh.triangle_points(f);
                crate::geometry::mesh::closest_point_on_triangle(&start, &a, &b, &c) == start
            })
            .collect();
        assert_eq!(faces.len(), 2);
        for &f in &faces {
            for sign in [1.0, -1.0] {
                let pts = walk_section(&mesh, start, f, Vector3::x(), Vector3::y() * sign, &[1.0, 2.5]).unwrap();
                assert!((pts[0] - Point3::new(5.0, 2.5 + sign, 0.0)).norm() < 1e-12, "{}", pts[0]);
                assert!((pts[1] - Point3::new(5.0, 2.5 + 2.5 * sign, 0.0)).norm() < 1e-12, "{}", pts[1]);
            }
        }
    }

    #[test]
    fn bad_inputs_are_errors() {
        let mesh = grid(10.0, 4);
        let p = Point3::new(5.0, 5.0, 0.0);
        assert!(matches!(walk_section(&mesh, p, 999, Vector3::y(), Vector3::x(), &[1.0]), Err(SectionError::FaceOutOfRange { .. })));
        assert!(matches!(
            walk_section(&mesh, p, 0, Vector3::y(), Vector3::x(), &[2.0, 1.0]),
            Err(SectionError::BadArcLength { index: 1, .. })
        ));
        assert!(matches!(walk_section(&mesh, p, 0, Vector3::zeros(), Vector3::x(), &[1.0]), Err(SectionError::Degenerate { .. })));
        assert!(matches!(walk_section(&mesh, p, 0, Vector3::y(), Vector3::y(), &[1.0]), Err(SectionError::Degenerate { .. })));
        // The plane z = 0 contains the whole grid: nothing to walk.
        let f = mesh.project_point(&p).face;
        assert!(matches!(walk_section(&mesh, p, f, Vector3::z(), Vector3::x(), &[1.0]), Err(SectionError::Degenerate { .. })));
        let bad = NormalSectionParams { n_points: 20, ..Default::default() };
        assert!(matches!(normal_sections(&mesh, p, f, Vector3::z(), Vector3::x(), &bad), Err(SectionError::BadParams { .. })));
    }

    #[test]
    fn three_normal_sections_on_a_sphere() {
        let r = 33.0;
        let mesh = icosphere(r, 40);
        let sag = mesh.mean_edge_length().powi(2) / (2.0 * r);
        let proj = mesh.project_point(&Point3::new(-5.0, 30.0, 12.0));
        let n = mesh.surface_point_frame(proj.face, &proj.point).unwrap();
        let params = NormalSectionParams::default();
        let curves = normal_sections(&mesh, proj.point, proj.face, n, Vector3::x(), &params).unwrap();
        let t0 = (Vector3::x() - n * n.x).normalize();
        let mut tangents = Vec::new();
        for (j, curve) in curves.iter().enumerate() {
            assert_eq!(curve.len(), 21);
            assert_eq!(curve[10], proj.point);
            for w in curve.windows(2) {
                assert!(((w[1] - w[0]).norm() - 1.2).abs() < 2e-3);
            }
            for p in curve {
                let dr = p.coords.norm() - r;
                assert!(dr <= 1e-9 && dr >= -sag, "curve {j}: {dr}");
            }
            let tangent = (curve[11] - curve[9]).normalize();
            assert!(tangent.dot(&n).abs() < 0.01);
            tangents.push(tangent);
        }
        assert!(tangents[0].dot(&t0) > 0.999, "ordered from the -t end to the +t end");
        for (j, t) in tangents.iter().enumerate() {
            let angle = t0.dot(t).clamp(-1.0, 1.0).acos().to_degrees();
            assert!((angle - 60.0 * j as f64).abs() < 0.5, "curve {j}: {angle}°");
            assert!(n.dot(&t0.cross(t)) >= -1e-9, "rotation is counter-clockwise about n");
        }
    }
}
