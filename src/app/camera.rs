//! The workbench's orbit camera: a perspective eye circling a target point, with the projection,
//! picking ray and scale that the software rasterizer (`crate::app::raster`) and the overlays share.
//!
//! World frame is z-up, millimetres. The eye sits at
//! `target + distance * (cos pitch cos yaw, cos pitch sin yaw, sin pitch)` and looks at `target`.
//! Pixel coordinates are continuous with the origin at the top-left corner of the image: pixel
//! `(i, j)` covers `[i, i+1) x [j, j+1)` and its centre is `(i + 0.5, j + 0.5)`, so the image
//! centre is `(width / 2, height / 2)`. View depth is the distance in mm along the viewing axis.

use nalgebra::{Matrix4, Perspective3, Point3, Vector3};
use serde::{Deserialize, Serialize};

/// Radians of yaw or pitch per pixel of mouse drag in [`OrbitCamera::orbit`].
pub const ORBIT_RAD_PER_PX: f32 = 0.01;

/// Near clipping plane as a fraction of the eye-target distance; geometry closer than this to the
/// eye is clipped away by the rasterizer and [`OrbitCamera::project`] returns `None` for it.
pub const NEAR_FRACTION: f32 = 0.01;

/// Far plane of [`OrbitCamera::view_proj`] as a multiple of the eye-target distance (the
/// rasterizer itself stores linear depth and has no far plane).
pub const FAR_FACTOR: f32 = 1000.0;

/// Pitch is kept this far (radians) from the poles so the view basis never degenerates.
const PITCH_LIMIT: f32 = std::f32::consts::FRAC_PI_2 - 1e-3;
const MIN_DISTANCE: f32 = 1e-3;
const MAX_DISTANCE: f32 = 1e7;
const DEFAULT_YAW_DEG: f32 = -50.0;
const DEFAULT_PITCH_DEG: f32 = 25.0;
const DEFAULT_FOV_Y_DEG: f32 = 35.0;

/// Errors of the camera module.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum CameraError {
    /// The box handed to `fit` has a NaN or infinite coordinate.
    #[error(
        "cannot frame the box {min:?}..{max:?}: a corner has a NaN or infinite coordinate; \
         compute the bounding box from finite vertices only"
    )]
    NonFiniteBox {
        /// Lower corner as given.
        min: [f32; 3],
        /// Upper corner as given.
        max: [f32; 3],
    },
}

/// A point projected to the image: pixel position (top-left origin) and view depth in mm.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Projected {
    /// Horizontal pixel coordinate, growing to the right.
    pub x: f32,
    /// Vertical pixel coordinate, growing downwards.
    pub y: f32,
    /// Distance in mm from the eye along the viewing axis (positive in front of the camera).
    pub depth: f32,
}

/// Orthonormal camera basis in world coordinates plus the eye position.
#[derive(Debug, Clone, Copy)]
pub(crate) struct ViewBasis {
    pub(crate) eye: [f32; 3],
    /// Screen right.
    pub(crate) right: [f32; 3],
    /// Screen up.
    pub(crate) up: [f32; 3],
    /// Viewing direction (from the eye towards the target).
    pub(crate) forward: [f32; 3],
    /// Focal length in pixels: `(height / 2) / tan(fov_y / 2)`.
    pub(crate) focal_px: f32,
    /// Near plane depth in mm.
    pub(crate) near: f32,
    pub(crate) centre: [f32; 2],
}

impl ViewBasis {
    /// View-space coordinates `(x right, y up, z depth)` of a world point, in mm.
    #[inline]
    pub(crate) fn view_of(&self, p: [f32; 3]) -> [f32; 3] {
        let d = sub(p, self.eye);
        [dot(d, self.right), dot(d, self.up), dot(d, self.forward)]
    }

    /// Pixel coordinates of a view-space point with positive depth.
    #[inline]
    pub(crate) fn view_to_pixel(&self, v: [f32; 3]) -> [f32; 2] {
        let s = self.focal_px / v[2];
        [self.centre[0] + v[0] * s, self.centre[1] - v[1] * s]
    }
}

/// An orbit camera around `target`; angles in radians, distances in mm, z-up world.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct OrbitCamera {
    /// Point the camera looks at and orbits around (world, mm).
    pub target: [f32; 3],
    /// Eye-to-target distance in mm.
    pub distance: f32,
    /// Azimuth of the eye around world z, radians, measured from +x towards +y.
    pub yaw: f32,
    /// Elevation of the eye above the xy plane through the target, radians.
    pub pitch: f32,
    /// Vertical field of view in degrees.
    pub fov_y_deg: f32,
}

impl Default for OrbitCamera {
    /// Looks at the origin from 200 mm, from the front-right and somewhat above.
    fn default() -> Self {
        Self {
            target: [0.0; 3],
            distance: 200.0,
            yaw: DEFAULT_YAW_DEG.to_radians(),
            pitch: DEFAULT_PITCH_DEG.to_radians(),
            fov_y_deg: DEFAULT_FOV_Y_DEG,
        }
    }
}

impl OrbitCamera {
    /// Rotates the eye around the target by a mouse drag of `(dx_px, dy_px)` screen pixels
    /// (the scene follows the mouse: dragging right turns it right, dragging down shows its top).
    pub fn orbit(&mut self, dx_px: f32, dy_px: f32) {
        if !(dx_px.is_finite() && dy_px.is_finite()) {
            return;
        }
        let tau = std::f32::consts::TAU;
        self.yaw = (self.yaw - dx_px * ORBIT_RAD_PER_PX).rem_euclid(tau);
        self.pitch = (self.pitch + dy_px * ORBIT_RAD_PER_PX).clamp(-PITCH_LIMIT, PITCH_LIMIT);
    }

    /// Slides the target in the view plane so that the point under the mouse follows a drag of
    /// `(dx_px, dy_px)` pixels in a viewport `viewport_height_px` tall.
    pub fn pan(&mut self, dx_px: f32, dy_px: f32, viewport_height_px: f32) {
        if !(dx_px.is_finite() && dy_px.is_finite() && viewport_height_px > 0.0) {
            return;
        }
        let b = self.basis([1, 1]);
        let mm_per_px = self.mm_per_px_at_target(viewport_height_px);
        for i in 0..3 {
            self.target[i] += (-b.right[i] * dx_px + b.up[i] * dy_px) * mm_per_px;
        }
    }

    /// Moves the eye towards the target by `factor` (2.0 halves the distance, 0.5 doubles it).
    pub fn zoom(&mut self, factor: f32) {
        if factor.is_finite() && factor > 0.0 {
            self.distance = (self.distance / factor).clamp(MIN_DISTANCE, MAX_DISTANCE);
        }
    }

    /// Frames the axis-aligned box `aabb_min..aabb_max` in a landscape (or square) viewport:
    /// targets its centre and backs off until its bounding sphere fits the vertical field of view
    /// with a 10 % margin. Orientation is kept. See [`OrbitCamera::fit_aspect`] for portrait views.
    pub fn fit(&mut self, aabb_min: [f32; 3], aabb_max: [f32; 3]) -> Result<(), CameraError> {
        self.fit_aspect(aabb_min, aabb_max, 1.0)
    }

    /// Like [`OrbitCamera::fit`] for a viewport of aspect `width / height`; the narrower of the
    /// two fields of view decides the distance.
    pub fn fit_aspect(&mut self, aabb_min: [f32; 3], aabb_max: [f32; 3], aspect: f32) -> Result<(), CameraError> {
        if !aabb_min.iter().chain(aabb_max.iter()).all(|c| c.is_finite()) {
            return Err(CameraError::NonFiniteBox { min: aabb_min, max: aabb_max });
        }
        let centre = [0, 1, 2].map(|i| 0.5 * (aabb_min[i] + aabb_max[i]));
        let half = [0, 1, 2].map(|i| 0.5 * (aabb_max[i] - aabb_min[i]).abs());
        // A point or a degenerate box still gets a sensible 1 mm-radius framing.
        let radius = norm(half).max(1.0);
        let half_fov_y = 0.5 * self.fov_y_rad();
        let aspect = if aspect.is_finite() && aspect > 0.0 { aspect.min(1.0) } else { 1.0 };
        let half_fov_x = (half_fov_y.tan() * aspect).atan();
        let half_fov = half_fov_y.min(half_fov_x);
        self.target = centre;
        self.distance = (1.1 * radius / half_fov.sin()).clamp(MIN_DISTANCE, MAX_DISTANCE);
        Ok(())
    }

    /// Restores the default orientation and field of view, keeping target and distance (so
    /// whatever was framed stays framed); use `OrbitCamera::default()` for a full reset.
    pub fn reset(&mut self) {
        let d = Self::default();
        self.yaw = d.yaw;
        self.pitch = d.pitch;
        self.fov_y_deg = d.fov_y_deg;
    }

    /// Eye position in world coordinates (mm).
    pub fn eye(&self) -> [f32; 3] {
        let (sy, cy) = self.yaw.sin_cos();
        let (sp, cp) = self.pitch.clamp(-PITCH_LIMIT, PITCH_LIMIT).sin_cos();
        let d = self.distance;
        [self.target[0] + d * cp * cy, self.target[1] + d * cp * sy, self.target[2] + d * sp]
    }

    /// OpenGL-style clip-from-world matrix (`Perspective3 * look_at_rh`, NDC z in [-1, 1]) for a
    /// viewport of aspect `width / height`; NDC `(x, y)` maps to pixels as
    /// `((x + 1) / 2 * width, (1 - y) / 2 * height)`.
    pub fn view_proj(&self, aspect: f32) -> Matrix4<f32> {
        let b = self.basis([1, 1]);
        let eye = Point3::from(b.eye);
        let target = eye + Vector3::from(b.forward);
        let view = Matrix4::look_at_rh(&eye, &target, &Vector3::from(b.up));
        let aspect = if aspect.is_finite() && aspect > 0.0 { aspect } else { 1.0 };
        let proj = Perspective3::new(aspect, self.fov_y_rad(), b.near, self.distance.max(MIN_DISTANCE) * FAR_FACTOR);
        proj.as_matrix() * view
    }

    /// Pixel position and view depth of world point `p` in an image of `size = [width, height]`
    /// pixels; `None` when `p` is not in front of the near plane (or the camera is invalid).
    pub fn project(&self, p: [f32; 3], size: [usize; 2]) -> Option<Projected> {
        let b = self.basis(size);
        let v = b.view_of(p);
        if !v.iter().all(|c| c.is_finite()) || v[2] <= b.near {
            return None;
        }
        let [x, y] = b.view_to_pixel(v);
        Some(Projected { x, y, depth: v[2] })
    }

    /// Picking ray through the continuous pixel position `pixel` (top-left origin): the eye and a
    /// unit direction in world coordinates.
    pub fn ray(&self, pixel: [f32; 2], size: [usize; 2]) -> ([f32; 3], [f32; 3]) {
        let b = self.basis(size);
        let sx = (pixel[0] - b.centre[0]) / b.focal_px;
        let sy = (b.centre[1] - pixel[1]) / b.focal_px;
        let d = [0, 1, 2].map(|i| b.forward[i] + sx * b.right[i] + sy * b.up[i]);
        let n = norm(d);
        let dir = if n > 0.0 && n.is_finite() { d.map(|c| c / n) } else { b.forward };
        (b.eye, dir)
    }

    /// Screen pixels per mm for a length lying in the view plane through the target (for a
    /// scale bar): `focal_px / distance`.
    pub fn pixels_per_mm_at_target(&self, size: [usize; 2]) -> f32 {
        self.basis(size).focal_px / self.distance.max(MIN_DISTANCE)
    }

    fn mm_per_px_at_target(&self, viewport_height_px: f32) -> f32 {
        2.0 * self.distance.max(MIN_DISTANCE) * (0.5 * self.fov_y_rad()).tan() / viewport_height_px
    }

    fn fov_y_rad(&self) -> f32 {
        let fov = if self.fov_y_deg.is_finite() { self.fov_y_deg } else { DEFAULT_FOV_Y_DEG };
        fov.clamp(1.0, 170.0).to_radians()
    }

    /// Camera basis, focal length and near plane for an image of `size` pixels.
    pub(crate) fn basis(&self, size: [usize; 2]) -> ViewBasis {
        let eye = self.eye();
        let (sy, cy) = self.yaw.sin_cos();
        let (sp, cp) = self.pitch.clamp(-PITCH_LIMIT, PITCH_LIMIT).sin_cos();
        // forward = -(offset direction); right = forward x z_world normalized; up = right x forward.
        let forward = [-cp * cy, -cp * sy, -sp];
        let right = [-sy, cy, 0.0];
        let up = cross(right, forward);
        let height = size[1].max(1) as f32;
        let focal_px = 0.5 * height / (0.5 * self.fov_y_rad()).tan();
        ViewBasis {
            eye,
            right,
            up,
            forward,
            focal_px,
            near: self.distance.max(MIN_DISTANCE) * NEAR_FRACTION,
            centre: [0.5 * size[0] as f32, 0.5 * size[1] as f32],
        }
    }
}

#[inline]
pub(crate) fn sub(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

#[inline]
pub(crate) fn dot(a: [f32; 3], b: [f32; 3]) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

#[inline]
pub(crate) fn cross(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

#[inline]
pub(crate) fn norm(a: [f32; 3]) -> f32 {
    dot(a, a).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    const SIZE: [usize; 2] = [800, 600];

    fn camera() -> OrbitCamera {
        OrbitCamera { target: [10.0, -5.0, 3.0], distance: 150.0, yaw: 0.7, pitch: 0.3, fov_y_deg: 40.0 }
    }

    #[test]
    fn project_of_target_is_image_centre_at_distance_depth() {
        let c = camera();
        let p = c.project(c.target, SIZE).unwrap();
        assert!((p.x - 400.0).abs() < 1e-3 && (p.y - 300.0).abs() < 1e-3, "{p:?}");
        assert!((p.depth - 150.0).abs() < 1e-3);
    }

    #[test]
    fn project_returns_none_behind_the_camera() {
        let c = camera();
        let eye = c.eye();
        let behind = [0, 1, 2].map(|i| eye[i] + (eye[i] - c.target[i]));
        assert_eq!(c.project(behind, SIZE), None);
        assert_eq!(c.project(eye, SIZE), None);
    }

    #[test]
    fn world_up_projects_upwards_and_right_to_the_right() {
        let c = OrbitCamera { yaw: 0.0, pitch: 0.0, ..camera() };
        let t = c.target;
        let above = c.project([t[0], t[1], t[2] + 10.0], SIZE).unwrap();
        assert!(above.y < 300.0 && (above.x - 400.0).abs() < 1e-3);
        // Eye on +x looking towards -x with z up: +y is screen right.
        let right = c.project([t[0], t[1] + 10.0, t[2]], SIZE).unwrap();
        assert!(right.x > 400.0 && (right.y - 300.0).abs() < 1e-3);
    }

    #[test]
    fn ray_through_centre_hits_target() {
        let c = camera();
        let (o, d) = c.ray([400.0, 300.0], SIZE);
        let to_target = sub(c.target, o);
        let t = dot(to_target, d);
        assert!((t - 150.0).abs() < 1e-3);
        let miss = norm([0, 1, 2].map(|i| o[i] + t * d[i] - c.target[i]));
        assert!(miss < 1e-3, "ray misses the target by {miss} mm");
        assert!((norm(d) - 1.0).abs() < 1e-6);
    }

    #[test]
    fn ray_and_project_are_inverse() {
        let c = camera();
        for pixel in [[0.0, 0.0], [799.0, 10.5], [123.25, 599.0]] {
            let (o, d) = c.ray(pixel, SIZE);
            let p = [0, 1, 2].map(|i| o[i] + 77.0 * d[i]);
            let q = c.project(p, SIZE).unwrap();
            assert!((q.x - pixel[0]).abs() < 1e-2 && (q.y - pixel[1]).abs() < 1e-2, "{q:?}");
        }
    }

    #[test]
    fn view_proj_agrees_with_project() {
        let c = camera();
        let m = c.view_proj(800.0 / 600.0);
        let p = [30.0, 12.0, -8.0];
        let clip = m * nalgebra::Vector4::new(p[0], p[1], p[2], 1.0);
        let (nx, ny) = (clip.x / clip.w, clip.y / clip.w);
        let px = [(nx + 1.0) * 0.5 * 800.0, (1.0 - ny) * 0.5 * 600.0];
        let q = c.project(p, SIZE).unwrap();
        assert!((q.x - px[0]).abs() < 1e-2 && (q.y - px[1]).abs() < 1e-2);
        assert!((clip.w - q.depth).abs() < 1e-3);
    }

    #[test]
    fn fit_puts_box_corners_inside_the_frame() {
        let (lo, hi) = ([-40.0, 5.0, 100.0], [60.0, 25.0, 180.0]);
        for (size, aspect) in [([800, 600], 800.0 / 600.0), ([300, 700], 300.0 / 700.0)] {
            let mut c = OrbitCamera::default();
            c.fit_aspect(lo, hi, aspect).unwrap();
            for k in 0..8 {
                let p = [0, 1, 2].map(|i| if k >> i & 1 == 0 { lo[i] } else { hi[i] });
                let q = c.project(p, size).unwrap();
                assert!(q.x > 0.0 && q.x < size[0] as f32, "{q:?}");
                assert!(q.y > 0.0 && q.y < size[1] as f32, "{q:?}");
            }
        }
        let mut c = OrbitCamera::default();
        assert!(c.fit([f32::NAN; 3], hi).is_err());
        assert_eq!(c, OrbitCamera::default());
    }

    #[test]
    fn pan_moves_the_target_point_with_the_mouse() {
        let mut c = camera();
        let before = c.target;
        c.pan(40.0, -25.0, 600.0);
        // The old target now appears where the mouse moved: 40 px right, 25 px up.
        let q = c.project(before, SIZE).unwrap();
        assert!((q.x - 440.0).abs() < 1e-2 && (q.y - 275.0).abs() < 1e-2, "{q:?}");
    }

    #[test]
    fn zoom_orbit_reset_and_scale() {
        let mut c = camera();
        let ppmm = c.pixels_per_mm_at_target(SIZE);
        // 300 px / tan(20 deg) / 150 mm.
        assert!((ppmm - 300.0 / 20f32.to_radians().tan() / 150.0).abs() < 1e-3);
        c.zoom(2.0);
        assert!((c.distance - 75.0).abs() < 1e-4);
        assert!((c.pixels_per_mm_at_target(SIZE) - 2.0 * ppmm).abs() < 1e-3);
        c.zoom(0.0);
        c.zoom(f32::NAN);
        assert!((c.distance - 75.0).abs() < 1e-4);
        c.orbit(100.0, 1e6);
        assert!((c.yaw - (0.7 - 1.0f32).rem_euclid(std::f32::consts::TAU)).abs() < 1e-5);
        assert!((c.pitch - PITCH_LIMIT).abs() < 1e-6);
        c.reset();
        let d = OrbitCamera::default();
        assert_eq!((c.yaw, c.pitch, c.fov_y_deg), (d.yaw, d.pitch, d.fov_y_deg));
        assert_eq!((c.target, c.distance), ([10.0, -5.0, 3.0], 75.0));
    }

    #[test]
    fn serde_round_trip_keeps_every_field() {
        let c = camera();
        let json = serde_json::to_string(&c).unwrap();
        let back: OrbitCamera = serde_json::from_str(&json).unwrap();
        assert_eq!(back, c);
    }
}
