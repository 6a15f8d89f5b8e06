//! Simulated touches: the three normal-plane sections of a model through a contact point,
//! sampled at a fixed arc-length spacing with the contact in the middle, seeded uniform noise,
//! and an optional random rigid motion so the data frame is unknown (method §1).

use nalgebra::{Matrix3, Point3, UnitQuaternion, Vector3, Vector4};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::{Touch, Truth};
use crate::geometry::surface::Surface;

/// How a touch is simulated.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct SimulateParams {
    /// Points per curve (odd; the contact is the middle one). Paper: 61 (simulation), 41
    /// (algebraic objects), 21 (meshes).
    pub n_points: usize,
    /// Arc-length spacing of the samples, mm.
    pub spacing_mm: f64,
    /// Angle between consecutive section planes about the normal, degrees (method: 60).
    pub plane_angle_deg: f64,
    /// Half-width of the uniform noise added to every coordinate, mm.
    pub noise_mm: f64,
    /// Whether to move the touch by a random rigid motion (rotation uniform, translation
    /// uniform in `[-translation_mm, translation_mm]³`).
    pub rigid_motion: bool,
    /// Range of the random translation, mm.
    pub translation_mm: f64,
}

impl Default for SimulateParams {
    fn default() -> Self {
        SimulateParams { n_points: 21, spacing_mm: 1.2, plane_angle_deg: 60.0, noise_mm: 0.1, rigid_motion: true, translation_mm: 100.0 }
    }
}

/// What can go wrong simulating a touch.
#[derive(Debug, thiserror::Error)]
pub enum SimulateError {
    /// The contact is not a regular point of the surface.
    #[error("the surface has no well-defined normal at the contact")]
    NoNormal,
    /// Tracing the section failed.
    #[error("the section in plane {plane} could not be traced: {reason}")]
    Trace { plane: usize, reason: String },
    /// Bad parameters.
    #[error("{0}")]
    Params(String),
}

impl SimulateParams {
    /// Checks the parameters make a touch the estimator can use.
    pub fn validate(&self) -> Result<(), SimulateError> {
        if self.n_points < 5 || self.n_points.is_multiple_of(2) {
            return Err(SimulateError::Params(format!("points per curve must be odd and at least 5, got {}", self.n_points)));
        }
        let max = crate::touch::format::MAX_POINTS_PER_CURVE;
        if self.n_points > max {
            return Err(SimulateError::Params(format!(
                "points per curve must be at most {max} (a touch file's limit), got {}",
                self.n_points
            )));
        }
        if !(self.spacing_mm > 0.0 && self.spacing_mm <= 1000.0) {
            return Err(SimulateError::Params(format!("spacing must be positive and at most 1000 mm, got {:?}", self.spacing_mm)));
        }
        if !(self.translation_mm >= 0.0 && self.translation_mm <= 1e6) {
            return Err(SimulateError::Params(format!("translation must be from 0 to 1e6 mm, got {:?}", self.translation_mm)));
        }
        if !(self.noise_mm >= 0.0 && self.noise_mm.is_finite()) {
            return Err(SimulateError::Params(format!("noise must be zero or positive, got {}", self.noise_mm)));
        }
        // The planes are at 0, a and 2a: as lines their curves are a, a and min(2a, 180° − 2a)
        // apart, each at least the estimate's smallest angle between curves.
        let min = crate::touch::estimate::MIN_CURVE_ANGLE_DEG;
        if !(self.plane_angle_deg >= min && self.plane_angle_deg <= 90.0 - min / 2.0) {
            return Err(SimulateError::Params(format!(
                "plane angle must be in [{min}°, {}°] (its curves at least {min}° apart, as the estimate needs), got {}°",
                90.0 - min / 2.0,
                self.plane_angle_deg
            )));
        }
        Ok(())
    }
}

/// Traces the section of an implicit surface with the plane through `start` of normal
/// `plane_normal`, leaving in `direction`, and returns the points at the given increasing arc
/// lengths (predictor along the section tangent, corrector back onto `f = 0` within the plane).
pub fn trace_implicit_section(
    surface: &dyn Surface,
    start: &Point3<f64>,
    plane_normal: &Vector3<f64>,
    direction: &Vector3<f64>,
    arc_lengths: &[f64],
    step_mm: f64,
) -> Result<Vec<Point3<f64>>, String> {
    let m = plane_normal.try_normalize(1e-300).ok_or("zero plane normal")?;
    let project = |mut x: Point3<f64>| -> Option<Point3<f64>> {
        for _ in 0..20 {
            let f = surface.implicit(&x);
            let g = surface.gradient(&x);
            let gp = g - m * m.dot(&g);
            let gg = gp.norm_squared();
            if gg < 1e-300 {
                return None;
            }
            let dx = gp * (f / gg);
            x -= dx;
            if dx.norm() < 1e-13 * (1.0 + x.coords.norm()) {
                break;
            }
        }
        Some(x)
    };
    let mut out = Vec::with_capacity(arc_lengths.len());
    let mut x = *start;
    let mut dir = *direction;
    let mut travelled = 0.0;
    let mut next = 0;
    let max_steps = 1_000_000;
    for _ in 0..max_steps {
        if next >= arc_lengths.len() {
            return Ok(out);
        }
        let g = surface.gradient(&x);
        let t = m.cross(&g).try_normalize(1e-300).ok_or("singular point on the section")?;
        let t = if t.dot(&dir) < 0.0 { -t } else { t };
        let target = arc_lengths[next];
        let h = step_mm.min(target - travelled).max(1e-12);
        // Midpoint predictor for second-order accuracy, then the corrector.
        let mid = x + t * (0.5 * h);
        let gm = surface.gradient(&mid);
        let tm = m.cross(&gm).try_normalize(1e-300).ok_or("singular point on the section")?;
        let tm = if tm.dot(&t) < 0.0 { -tm } else { tm };
        let y = project(x + tm * h).ok_or("the corrector did not converge")?;
        travelled += (y - x).norm();
        dir = y - x;
        x = y;
        if travelled >= target - 1e-12 {
            out.push(x);
            next += 1;
        }
    }
    Err("too many steps".into())
}

/// The three clean normal sections of a closed-form surface through `contact`: planes containing
/// the normal, the first along `first_tangent`, the others rotated by the plane angle.
/// Each curve runs from one end to the other with the contact as its middle sample.
pub fn closed_form_sections(
    surface: &dyn Surface,
    contact: &Point3<f64>,
    first_tangent: &Vector3<f64>,
    params: &SimulateParams,
) -> Result<[Vec<Point3<f64>>; 3], SimulateError> {
    let n = surface.normal_at(contact).ok_or(SimulateError::NoNormal)?;
    let t0 = (first_tangent - n * n.dot(first_tangent)).try_normalize(1e-300).ok_or(SimulateError::NoNormal)?;
    let half = params.n_points / 2;
    let arcs: Vec<f64> = (1..=half).map(|k| k as f64 * params.spacing_mm).collect();
    let step = params.spacing_mm / 20.0;
    let mut curves: [Vec<Point3<f64>>; 3] = Default::default();
    for (j, curve) in curves.iter_mut().enumerate() {
        let angle = (j as f64 * params.plane_angle_deg).to_radians();
        let t = super::estimate::rotation_about(&n, angle) * t0;
        let m = n.cross(&t);
        let fwd =
            trace_implicit_section(surface, contact, &m, &t, &arcs, step).map_err(|reason| SimulateError::Trace { plane: j, reason })?;
        let back =
            trace_implicit_section(surface, contact, &m, &(-t), &arcs, step).map_err(|reason| SimulateError::Trace { plane: j, reason })?;
        curve.extend(back.into_iter().rev());
        curve.push(*contact);
        curve.extend(fwd);
    }
    Ok(curves)
}

/// A uniformly distributed rotation.
pub fn random_rotation(rng: &mut ChaCha8Rng) -> Matrix3<f64> {
    loop {
        let q = Vector4::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        );
        let nn = q.norm();
        if nn > 0.1 && nn <= 1.0 {
            let uq = UnitQuaternion::from_quaternion(nalgebra::Quaternion::from_vector(q / nn));
            return *uq.to_rotation_matrix().matrix();
        }
    }
}

/// Turns clean model-frame curves into a touch: uniform noise on every coordinate, the contact
/// as the mean of the three noisy middle samples (as in the public benchmark), then a random
/// rigid motion when asked. Returns the touch and its truth.
pub fn finish_touch(
    model: &str,
    clean: &[Vec<Point3<f64>>; 3],
    contact_model: &Point3<f64>,
    normal_model: &Vector3<f64>,
    params: &SimulateParams,
    seed: u64,
    rng: &mut ChaCha8Rng,
) -> (Touch, Truth) {
    let mut curves = clean.clone();
    if params.noise_mm > 0.0 {
        for c in &mut curves {
            for p in c.iter_mut() {
                for k in 0..3 {
                    p[k] += rng.random_range(-params.noise_mm..=params.noise_mm);
                }
            }
        }
    }
    let mid = |c: &Vec<Point3<f64>>| c[c.len() / 2].coords;
    let contact = Point3::from((mid(&curves[0]) + mid(&curves[1]) + mid(&curves[2])) / 3.0);
    let touch_model = Touch { curves, contact: Some(contact) };
    let (rotation, translation) = if params.rigid_motion {
        let r = random_rotation(rng);
        let t = Vector3::new(
            rng.random_range(-params.translation_mm..=params.translation_mm),
            rng.random_range(-params.translation_mm..=params.translation_mm),
            rng.random_range(-params.translation_mm..=params.translation_mm),
        );
        (r, t)
    } else {
        (Matrix3::identity(), Vector3::zeros())
    };
    let touch = touch_model.transformed(&rotation, &translation);
    let truth = Truth {
        model: model.to_string(),
        contact_model: [contact_model.x, contact_model.y, contact_model.z],
        normal_model: Some([normal_model.x, normal_model.y, normal_model.z]),
        rotation: [
            [rotation[(0, 0)], rotation[(0, 1)], rotation[(0, 2)]],
            [rotation[(1, 0)], rotation[(1, 1)], rotation[(1, 2)]],
            [rotation[(2, 0)], rotation[(2, 1)], rotation[(2, 2)]],
        ],
        translation: [translation.x, translation.y, translation.z],
        seed,
    };
    (touch, truth)
}

/// Where on the model a simulated touch is made.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ContactSpec {
    /// A uniformly random surface point (by area on meshes, by parameters on closed forms).
    Random,
    /// Closed forms: these parameters.
    Uv(f64, f64),
    /// Meshes: the surface point nearest to this model-frame point.
    Near(Point3<f64>),
}

/// What a touch is simulated on: a closed form over its domain, or a mesh.
#[derive(Clone, Copy, Debug)]
pub enum Target<'a> {
    /// A closed-form surface.
    ClosedForm(&'a crate::geometry::surfaces::ClosedFormSpec),
    /// A triangle mesh.
    Mesh(&'a crate::geometry::mesh::Mesh),
}

/// Simulates one touch on the surface of the model named `name`: clean sections, then noise
/// and motion. Random contacts whose sections run off a boundary or close on themselves too
/// soon are redrawn (up to 200 times). (`recognition::simulate_on_model` does it for a model.)
pub fn simulate_on(
    name: &str,
    target: Target<'_>,
    contact: ContactSpec,
    params: &SimulateParams,
    seed: u64,
    rng: &mut ChaCha8Rng,
) -> Result<(Touch, Truth), SimulateError> {
    params.validate()?;
    let attempts = if contact == ContactSpec::Random { 200 } else { 1 };
    let mut last_err = SimulateError::Params("no attempt made".into());
    for _ in 0..attempts {
        let phi0: f64 = rng.random_range(0.0..std::f64::consts::TAU);
        let attempt = match target {
            Target::ClosedForm(spec) => {
                let d = spec.domain;
                let (u, v) = match contact {
                    ContactSpec::Uv(u, v) => (u, v),
                    _ => {
                        // Keep a margin so the curves stay on the modelled piece.
                        let (eu, ev) = d.extent();
                        let mu = if d.u_periodic { 0.0 } else { 0.15 * eu };
                        let mv = if d.v_periodic { 0.0 } else { 0.15 * ev };
                        (rng.random_range(d.u.0 + mu..d.u.1 - mu), rng.random_range(d.v.0 + mv..d.v.1 - mv))
                    }
                };
                let s = spec.surface.as_ref();
                match crate::geometry::surface::tangent_frame(s, u, v) {
                    None => Err(SimulateError::NoNormal),
                    Some((p, t1, t2, n)) => {
                        let t0 = t1 * phi0.cos() + t2 * phi0.sin();
                        closed_form_sections(s, &p, &t0, params).map(|c| (c, p, n))
                    }
                }
            }
            Target::Mesh(mesh) => {
                let (p, face) = match contact {
                    ContactSpec::Near(q) => {
                        let proj = mesh.project_point(&q);
                        (proj.point, proj.face)
                    }
                    _ => random_surface_point(mesh, rng),
                };
                let n = mesh.surface_point_frame(face, &p).unwrap_or_else(Vector3::z);
                let e1 = crate::geometry::any_perpendicular(&n);
                let e2 = n.cross(&e1);
                let t0 = e1 * phi0.cos() + e2 * phi0.sin();
                let sp = crate::geometry::section::NormalSectionParams {
                    plane_angle_deg: params.plane_angle_deg,
                    n_points: params.n_points,
                    spacing_mm: params.spacing_mm,
                };
                crate::geometry::section::normal_sections(mesh, p, face, n, t0, &sp)
                    .map(|c| (c, p, n))
                    .map_err(|e| SimulateError::Trace { plane: 0, reason: e.to_string() })
            }
        };
        match attempt {
            Ok((curves, p, n)) => return Ok(finish_touch(name, &curves, &p, &n, params, seed, rng)),
            Err(e) => last_err = e,
        }
    }
    Err(last_err)
}

/// A uniformly random point of a mesh's surface (faces by area, then uniform barycentrics).
pub fn random_surface_point(mesh: &crate::geometry::mesh::Mesh, rng: &mut ChaCha8Rng) -> (Point3<f64>, u32) {
    let areas: Vec<f64> = (0..mesh.triangles().len() as u32)
        .map(|f| {
            let [a, b, c] = mesh.triangle_points(f);
            0.5 * (b - a).cross(&(c - a)).norm()
        })
        .collect();
    let total: f64 = areas.iter().sum();
    let mut x = rng.random_range(0.0..total.max(1e-300));
    let mut face = 0u32;
    for (f, a) in areas.iter().enumerate() {
        face = f as u32;
        if x < *a {
            break;
        }
        x -= a;
    }
    let (mut r1, mut r2): (f64, f64) = (rng.random_range(0.0..1.0), rng.random_range(0.0..1.0));
    if r1 + r2 > 1.0 {
        r1 = 1.0 - r1;
        r2 = 1.0 - r2;
    }
    let [a, b, c] = mesh.triangle_points(face);
    (a + (b - a) * r1 + (c - a) * r2, face)
}
