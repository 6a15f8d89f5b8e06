//! CPU software rasterizer for the workbench viewport: triangle meshes with per-vertex colours
//! and smooth normals, z-buffered, near-plane clipped and two-sided Gouraud shaded under a
//! headlight, plus depth-tested points and polylines drawn into the same frame, and the colour
//! maps used for curvature.
//!
//! The frame is shown as an `egui` image, so the real window and headless `egui_kittest`
//! screenshots show identical pixels (no GPU, no depth buffer needed in egui's render pass).
//! Coverage uses edge functions in 24.8 fixed point with the top-left fill rule (watertight: a
//! pixel on an edge shared by two triangles is drawn exactly once); depth and colour are
//! interpolated perspective-correctly. Depth is linear view depth in mm (see
//! `crate::app::camera`), `f32::INFINITY` where nothing was drawn.

use crate::app::camera::{OrbitCamera, ViewBasis, cross, dot, norm, sub};

/// Fraction of full brightness a surface gets regardless of the light.
pub const AMBIENT: f32 = 0.22;

/// Headlight direction in camera coordinates (x right, y up, z towards the viewer), before
/// normalization: slightly above and left of the eye, so that flat faces seen head-on still shade
/// differently from their tilted neighbours.
pub const HEADLIGHT_CAMERA: [f32; 3] = [-0.25, 0.35, 1.0];

/// Depth bias of overlays, as a fraction of their view depth: a point or curve is treated as
/// visible when `depth * (1 - OVERLAY_DEPTH_BIAS_REL)` is not behind the mesh, so curves lying on
/// the surface are not lost to z-fighting against the facets.
pub const OVERLAY_DEPTH_BIAS_REL: f32 = 0.005;

/// Opacity of overlay pixels hidden behind the mesh (0 hides them, 1 ignores depth).
pub const HIDDEN_OVERLAY_ALPHA: f32 = 0.2;

/// Colour of vertices whose mesh has no (or too few) colours.
pub const DEFAULT_MESH_COLOR: [u8; 3] = [190, 190, 196];

pub use crate::colour::{NAN_COLOR, colormap_diverging, colormap_viridis};

/// Fixed-point subpixel precision: 8 bits.
const SUBPIXEL: f32 = 256.0;
/// Triangles reaching further than this many pixels from the image are skipped (keeps the fixed
/// point edge functions inside i64); only geometry grazing the near plane far off-screen gets there.
const GUARD_BAND_PX: f32 = 4.0e6;

/// Errors of the raster module.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum RasterError {
    /// Normals or colours are given but not one per vertex.
    #[error(
        "mesh has {n_positions} positions but {n_values} {what}; give one per vertex \
         (or none, to get smooth normals / the default colour)"
    )]
    LengthMismatch {
        /// Number of positions.
        n_positions: usize,
        /// Number of normals or colours.
        n_values: usize,
        /// "normals" or "colors".
        what: &'static str,
    },
    /// A triangle points past the vertex array.
    #[error("triangle {triangle_idx} references vertex {vertex_idx} but the mesh has {n_positions} vertices")]
    IndexOutOfRange {
        /// Index of the offending triangle.
        triangle_idx: usize,
        /// The out-of-range vertex index.
        vertex_idx: u32,
        /// Number of positions.
        n_positions: usize,
    },
    /// A vertex position is NaN or infinite.
    #[error("vertex {vertex_idx} has a NaN or infinite coordinate {position:?}")]
    NonFinitePosition {
        /// Index of the offending vertex.
        vertex_idx: usize,
        /// Its position.
        position: [f32; 3],
    },
}

/// A triangle mesh ready to draw, world coordinates in mm, one normal and one colour per vertex.
///
/// [`render`] never panics on a malformed mesh: triangles with out-of-range indices are skipped,
/// missing normals are recomputed, missing colours become [`DEFAULT_MESH_COLOR`].
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RasterMesh {
    /// Vertex positions (world, mm).
    pub positions: Vec<[f32; 3]>,
    /// Unit vertex normals (either orientation: both sides are lit).
    pub normals: Vec<[f32; 3]>,
    /// Vertex colours, sRGB bytes.
    pub colors: Vec<[u8; 3]>,
    /// Vertex indices of each triangle (either winding).
    pub triangles: Vec<[u32; 3]>,
}

impl RasterMesh {
    /// A validated mesh; empty `normals` are replaced by [`smooth_normals`], empty `colors` by
    /// [`DEFAULT_MESH_COLOR`].
    pub fn new(
        positions: Vec<[f32; 3]>,
        normals: Vec<[f32; 3]>,
        colors: Vec<[u8; 3]>,
        triangles: Vec<[u32; 3]>,
    ) -> Result<Self, RasterError> {
        let n = positions.len();
        if let Some((vertex_idx, &position)) = positions.iter().enumerate().find(|(_, p)| !p.iter().all(|c| c.is_finite())) {
            return Err(RasterError::NonFinitePosition { vertex_idx, position });
        }
        for (what, len) in [("normals", normals.len()), ("colors", colors.len())] {
            if len != 0 && len != n {
                return Err(RasterError::LengthMismatch { n_positions: n, n_values: len, what });
            }
        }
        for (triangle_idx, t) in triangles.iter().enumerate() {
            if let Some(&vertex_idx) = t.iter().find(|&&i| i as usize >= n) {
                return Err(RasterError::IndexOutOfRange { triangle_idx, vertex_idx, n_positions: n });
            }
        }
        let normals = if normals.is_empty() { smooth_normals(&positions, &triangles) } else { normals };
        let colors = if colors.is_empty() { vec![DEFAULT_MESH_COLOR; n] } else { colors };
        Ok(Self { positions, normals, colors, triangles })
    }

    /// A validated single-colour mesh with area-weighted smooth normals.
    pub fn with_color(positions: Vec<[f32; 3]>, triangles: Vec<[u32; 3]>, color: [u8; 3]) -> Result<Self, RasterError> {
        let n = positions.len();
        Self::new(positions, Vec::new(), vec![color; n], triangles)
    }

    /// Axis-aligned bounding box `(min, max)` of the finite vertices, `None` if there are none.
    pub fn aabb(&self) -> Option<([f32; 3], [f32; 3])> {
        let mut it = self.positions.iter().filter(|p| p.iter().all(|c| c.is_finite()));
        let first = *it.next()?;
        Some(it.fold((first, first), |(lo, hi), p| ([0, 1, 2].map(|i| lo[i].min(p[i])), [0, 1, 2].map(|i| hi[i].max(p[i])))))
    }
}

/// Area-weighted vertex normals (sum of unnormalized face normals, then normalized; `[0, 0, 0]`
/// for vertices in no non-degenerate triangle). Triangles with out-of-range indices are ignored.
pub fn smooth_normals(positions: &[[f32; 3]], triangles: &[[u32; 3]]) -> Vec<[f32; 3]> {
    let mut acc = vec![[0.0f32; 3]; positions.len()];
    for t in triangles {
        let [a, b, c] = t.map(|i| i as usize);
        let (Some(&pa), Some(&pb), Some(&pc)) = (positions.get(a), positions.get(b), positions.get(c)) else {
            continue;
        };
        let n = cross(sub(pb, pa), sub(pc, pa));
        for v in [a, b, c] {
            for k in 0..3 {
                acc[v][k] += n[k];
            }
        }
    }
    for n in &mut acc {
        let len = norm(*n);
        *n = if len > 0.0 && len.is_finite() { n.map(|c| c / len) } else { [0.0; 3] };
    }
    acc
}

/// A rendered image with its depth buffer, row-major from the top-left pixel.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// `[width, height]` in pixels.
    pub size: [usize; 2],
    /// RGBA bytes (alpha always 255), `width * height` of them.
    pub color: Vec<[u8; 4]>,
    /// View depth in mm per pixel; `f32::INFINITY` where only background shows.
    pub depth: Vec<f32>,
}

impl Frame {
    /// A frame of `size` filled with `background` at infinite depth.
    pub fn new(size: [usize; 2], background: [u8; 3]) -> Self {
        let n = size[0] * size[1];
        let [r, g, b] = background;
        Self { size, color: vec![[r, g, b, 255]; n], depth: vec![f32::INFINITY; n] }
    }

    /// Refills the frame with `background` at infinite depth, keeping its size and buffers
    /// (buffers of the wrong length, e.g. after editing `size`, are resized).
    pub fn clear(&mut self, background: [u8; 3]) {
        let n = self.size[0] * self.size[1];
        let [r, g, b] = background;
        self.color.clear();
        self.color.resize(n, [r, g, b, 255]);
        self.depth.clear();
        self.depth.resize(n, f32::INFINITY);
    }

    /// The colour of pixel `(x, y)`, `None` outside the frame.
    pub fn pixel(&self, x: usize, y: usize) -> Option<[u8; 4]> {
        if x >= self.size[0] || y >= self.size[1] {
            return None;
        }
        self.color.get(y * self.size[0] + x).copied()
    }

    /// Whether both buffers hold exactly `width * height` entries (fields are public, so a
    /// caller could break this; drawing into an inconsistent frame does nothing).
    fn is_consistent(&self) -> bool {
        let n = self.size[0] * self.size[1];
        self.color.len() == n && self.depth.len() == n
    }

    /// The frame as an egui image (same pixels, for a texture or a kittest snapshot).
    #[cfg(feature = "gui")]
    pub fn to_color_image(&self) -> egui::ColorImage {
        let mut pixels: Vec<egui::Color32> =
            self.color.iter().map(|&[r, g, b, a]| egui::Color32::from_rgba_unmultiplied(r, g, b, a)).collect();
        pixels.resize(self.size[0] * self.size[1], egui::Color32::BLACK);
        egui::ColorImage::new(self.size, pixels)
    }
}

/// View depth in mm of the surface drawn at pixel `(x, y)`; `None` outside the frame or where
/// only background shows.
pub fn depth_at(frame: &Frame, x: usize, y: usize) -> Option<f32> {
    if x >= frame.size[0] || y >= frame.size[1] {
        return None;
    }
    let d = *frame.depth.get(y * frame.size[0] + x)?;
    d.is_finite().then_some(d)
}

/// World point (mm) of the surface under pixel `(x, y)`, from the depth buffer (for picking a
/// contact point); `None` where only background shows. `camera` must be the one that rendered.
pub fn surface_point_at(frame: &Frame, camera: &OrbitCamera, x: usize, y: usize) -> Option<[f32; 3]> {
    let depth = depth_at(frame, x, y)?;
    let (origin, dir) = camera.ray([x as f32 + 0.5, y as f32 + 0.5], frame.size);
    let forward = camera.basis(frame.size).forward;
    let t = depth / dot(dir, forward);
    Some([0, 1, 2].map(|i| origin[i] + t * dir[i]))
}

/// Whether world point `p` is in the frame and not behind the rendered mesh by more than
/// `tolerance_mm` (view depth); use it to dim overlays drawn with the egui painter.
pub fn is_visible(frame: &Frame, camera: &OrbitCamera, p: [f32; 3], tolerance_mm: f32) -> bool {
    let Some(q) = camera.project(p, frame.size) else {
        return false;
    };
    if !(q.x >= 0.0 && q.y >= 0.0 && q.x < frame.size[0] as f32 && q.y < frame.size[1] as f32) {
        return false;
    }
    let Some(&buffer) = frame.depth.get(q.y as usize * frame.size[0] + q.x as usize) else {
        return false;
    };
    q.depth <= buffer + tolerance_mm.max(0.0)
}

/// Renders `meshes` seen by `camera` into a new frame of `size = [width, height]` pixels over a
/// `background` colour: z-buffered, near-plane clipped, both faces lit by
/// `AMBIENT + (1 - AMBIENT) * max(0, n·l)` with `n` the interpolated vertex normal turned towards
/// the eye and `l` the [`HEADLIGHT_CAMERA`] direction (Gouraud: lit per vertex).
pub fn render(meshes: &[&RasterMesh], camera: &OrbitCamera, size: [usize; 2], background: [u8; 3]) -> Frame {
    let mut frame = Frame::new(size, background);
    render_into(&mut frame, meshes, camera, background);
    frame
}

/// [`render`] into an existing frame (cleared to `background` first, at its own size), reusing
/// its buffers: a viewport that redraws every frame saves the allocation and page faults.
pub fn render_into(frame: &mut Frame, meshes: &[&RasterMesh], camera: &OrbitCamera, background: [u8; 3]) {
    frame.clear(background);
    let size = frame.size;
    if size[0] == 0 || size[1] == 0 {
        return;
    }
    let basis = camera.basis(size);
    let light = headlight_world(&basis);
    let mut verts: Vec<ShadedVertex> = Vec::new();
    for mesh in meshes {
        let computed;
        let normals: &[[f32; 3]] = if mesh.normals.len() == mesh.positions.len() {
            &mesh.normals
        } else {
            computed = smooth_normals(&mesh.positions, &mesh.triangles);
            &computed
        };
        shade_vertices(mesh, normals, &basis, light, size, &mut verts);
        let mut target = Target::new(frame);
        for t in &mesh.triangles {
            let (Some(a), Some(b), Some(c)) = (verts.get(t[0] as usize), verts.get(t[1] as usize), verts.get(t[2] as usize)) else {
                continue;
            };
            draw_triangle(&mut target, &basis, [a, b, c]);
        }
    }
}

/// Draws depth-tested round points into `frame` (radius in pixels, 1 px antialiased rim with a
/// dark outline); `colors` holds one colour per point, or a single colour for all. Hidden points
/// are drawn at [`HIDDEN_OVERLAY_ALPHA`]; the depth buffer is left unchanged.
pub fn draw_points(frame: &mut Frame, camera: &OrbitCamera, points: &[[f32; 3]], colors: &[[u8; 3]], radius_px: f32) {
    if !frame.is_consistent() || !radius_px.is_finite() || radius_px <= 0.0 {
        return;
    }
    let [w, h] = frame.size;
    for (i, &p) in points.iter().enumerate() {
        let color = colors.get(i).or(colors.last()).copied().unwrap_or([255; 3]);
        let Some(q) = camera.project(p, frame.size) else {
            continue;
        };
        let reach = radius_px + 1.0;
        let x0 = (q.x - reach).floor().max(0.0);
        let y0 = (q.y - reach).floor().max(0.0);
        let x1 = (q.x + reach).ceil().min(w as f32 - 1.0);
        let y1 = (q.y + reach).ceil().min(h as f32 - 1.0);
        if !(x0 <= x1 && y0 <= y1) {
            continue;
        }
        for y in y0 as usize..=y1 as usize {
            for x in x0 as usize..=x1 as usize {
                let d = ((x as f32 + 0.5 - q.x).powi(2) + (y as f32 + 0.5 - q.y).powi(2)).sqrt();
                let coverage = (radius_px + 0.5 - d).clamp(0.0, 1.0);
                if coverage <= 0.0 {
                    continue;
                }
                // A dark 1 px outline keeps points readable over any surface colour.
                let rim = if radius_px >= 2.0 { 0.6 * (d - (radius_px - 1.5)).clamp(0.0, 1.0) } else { 0.0 };
                let c = color.map(|v| v as f32 * (1.0 - rim));
                let idx = y * w + x;
                let alpha = coverage * visibility(frame.depth[idx], q.depth);
                blend_alpha(&mut frame.color[idx], c, alpha);
            }
        }
    }
}

/// Draws a depth-tested antialiased polyline through `points` into `frame`, `width_px` wide with
/// round joints; segments are clipped at the near plane. Hidden parts are drawn at
/// [`HIDDEN_OVERLAY_ALPHA`]; the depth buffer is left unchanged.
pub fn draw_polyline(frame: &mut Frame, camera: &OrbitCamera, points: &[[f32; 3]], color: [u8; 3], width_px: f32) {
    if !frame.is_consistent() || !width_px.is_finite() || width_px <= 0.0 {
        return;
    }
    let [w, h] = frame.size;
    let basis = camera.basis(frame.size);
    let half = 0.5 * width_px;
    let c = color.map(|v| v as f32);
    // Screen end points of the previous segment when it ends where this one starts: pixels it
    // already covered only get topped up to this segment's coverage, so joints do not darken.
    let mut previous: Option<ScreenSegment> = None;
    for pair in points.windows(2) {
        let mut a = basis.view_of(pair[0]);
        let mut b = basis.view_of(pair[1]);
        if !a.iter().chain(b.iter()).all(|v| v.is_finite()) || (a[2] <= basis.near && b[2] <= basis.near) {
            previous = None;
            continue;
        }
        let mut clipped_start = false;
        let mut clipped_end = false;
        if a[2] <= basis.near {
            a = lerp3(a, b, (basis.near - a[2]) / (b[2] - a[2]));
            a[2] = basis.near;
            clipped_start = true;
        } else if b[2] <= basis.near {
            b = lerp3(b, a, (basis.near - b[2]) / (a[2] - b[2]));
            b[2] = basis.near;
            clipped_end = true;
        }
        let pa = basis.view_to_pixel(a);
        let pb = basis.view_to_pixel(b);
        let (iza, izb) = (1.0 / a[2], 1.0 / b[2]);
        let seg = ScreenSegment { a: pa, b: pb, inv_z: [iza, izb] };
        let prev = if clipped_start { None } else { previous };
        previous = if clipped_end { None } else { Some(seg) };
        let reach = half + 1.0;
        let y0 = (pa[1].min(pb[1]) - reach).floor().max(0.0);
        let y1 = (pa[1].max(pb[1]) + reach).ceil().min(h as f32 - 1.0);
        if y0 > y1 {
            continue;
        }
        for y in y0 as usize..=y1 as usize {
            // Only the part of the segment within `reach` rows of this one can touch it, so a
            // long diagonal segment costs its length, not its bounding box.
            let yc = y as f32 + 0.5;
            let dy = pb[1] - pa[1];
            let (t0, t1) = if dy.abs() > 1e-6 {
                let ta = (yc - reach - pa[1]) / dy;
                let tb = (yc + reach - pa[1]) / dy;
                (ta.min(tb).max(0.0), ta.max(tb).min(1.0))
            } else {
                (0.0, 1.0)
            };
            if t0 > t1 {
                continue;
            }
            let (xa, xb) = (pa[0] + t0 * (pb[0] - pa[0]), pa[0] + t1 * (pb[0] - pa[0]));
            let x0 = (xa.min(xb) - reach).floor().max(0.0);
            let x1 = (xa.max(xb) + reach).ceil().min(w as f32 - 1.0);
            if x0 > x1 {
                continue;
            }
            for x in x0 as usize..=x1 as usize {
                let p = [x as f32 + 0.5, y as f32 + 0.5];
                let idx = y * w + x;
                let alpha = seg.alpha_at(p, half, frame.depth[idx]);
                if alpha <= 0.0 {
                    continue;
                }
                let done = prev.map_or(0.0, |q| q.alpha_at(p, half, frame.depth[idx]));
                if alpha > done {
                    // Blending a' over a pixel already blended with `done` gives `alpha` in total.
                    blend_alpha(&mut frame.color[idx], c, (alpha - done) / (1.0 - done));
                }
            }
        }
    }
}

/// A polyline segment in pixels with `1/z` at its ends.
#[derive(Debug, Clone, Copy)]
struct ScreenSegment {
    a: [f32; 2],
    b: [f32; 2],
    inv_z: [f32; 2],
}

impl ScreenSegment {
    /// Opacity this segment, `half` pixels wide on each side, gives pixel centre `p` over a
    /// surface at `surface_depth`: antialiased coverage times [`visibility`].
    #[inline]
    fn alpha_at(&self, p: [f32; 2], half: f32, surface_depth: f32) -> f32 {
        let ab = [self.b[0] - self.a[0], self.b[1] - self.a[1]];
        let ap = [p[0] - self.a[0], p[1] - self.a[1]];
        let len2 = ab[0] * ab[0] + ab[1] * ab[1];
        let t = if len2 > 0.0 { ((ap[0] * ab[0] + ap[1] * ab[1]) / len2).clamp(0.0, 1.0) } else { 0.0 };
        let d = ((ap[0] - t * ab[0]).powi(2) + (ap[1] - t * ab[1]).powi(2)).sqrt();
        let coverage = (half + 0.5 - d).clamp(0.0, 1.0);
        if coverage <= 0.0 {
            return 0.0;
        }
        // 1/z is affine in screen space, so interpolate it along the screen segment.
        let z = 1.0 / (self.inv_z[0] + t * (self.inv_z[1] - self.inv_z[0]));
        coverage * visibility(surface_depth, z)
    }
}

#[cfg(feature = "gui")]
/// A horizontal legend strip of `size` pixels sampling `map` from `t_min` (left) to `t_max`
/// (right) at pixel centres, to show beside a colour-mapped mesh.
pub fn colormap_strip(map: impl Fn(f32) -> [u8; 3], t_min: f32, t_max: f32, size: [usize; 2]) -> egui::ColorImage {
    let [w, h] = size;
    let row: Vec<egui::Color32> = (0..w)
        .map(|x| {
            let s = (x as f32 + 0.5) / w as f32;
            let [r, g, b] = map(t_min + s * (t_max - t_min));
            egui::Color32::from_rgb(r, g, b)
        })
        .collect();
    let mut pixels = Vec::with_capacity(w * h);
    for _ in 0..h {
        pixels.extend_from_slice(&row);
    }
    egui::ColorImage::new(size, pixels)
}

/// A vertex after lighting: view-space position (mm), lit colour (0..255 floats) and, when in
/// front of the near plane, its snapped fixed-point pixel position, `1/z` and outcode.
#[derive(Debug, Clone, Copy, Default)]
struct ShadedVertex {
    view: [f32; 3],
    color: [f32; 3],
    fx: i64,
    fy: i64,
    inv_z: f32,
    /// Bits: `LEFT | RIGHT | ABOVE | BELOW` outside the image, `NEAR` behind the near plane,
    /// `FAR_OUT` outside the guard band.
    outcode: u8,
}

const OUT_LEFT: u8 = 1;
const OUT_RIGHT: u8 = 2;
const OUT_ABOVE: u8 = 4;
const OUT_BELOW: u8 = 8;
const OUT_NEAR: u8 = 16;
const OUT_GUARD: u8 = 32;

impl ShadedVertex {
    /// Vertex at view position `view` with lit colour `color`, projected for an image of
    /// `width x height` when in front of the near plane.
    #[inline]
    fn new(view: [f32; 3], color: [f32; 3], basis: &ViewBasis, width: f32, height: f32) -> Self {
        let mut v = Self { view, color, ..Self::default() };
        if view[2].is_nan() || view[2] <= basis.near {
            v.outcode = OUT_NEAR;
            return v;
        }
        let [sx, sy] = basis.view_to_pixel(view);
        let mut code = 0;
        if sx < 0.0 {
            code |= OUT_LEFT;
        }
        if sx > width {
            code |= OUT_RIGHT;
        }
        if sy < 0.0 {
            code |= OUT_ABOVE;
        }
        if sy > height {
            code |= OUT_BELOW;
        }
        if !(sx.abs() < GUARD_BAND_PX && sy.abs() < GUARD_BAND_PX) {
            code |= OUT_GUARD;
        } else {
            // Truncation is as good as rounding at 1/256 px, and avoids a libm call.
            v.fx = (sx * SUBPIXEL) as i64;
            v.fy = (sy * SUBPIXEL) as i64;
        }
        v.outcode = code;
        v.inv_z = 1.0 / view[2];
        v
    }
}

/// What a triangle is drawn into: the frame's buffers borrowed once per mesh.
struct Target<'a> {
    width: usize,
    height: usize,
    color: &'a mut [[u8; 4]],
    depth: &'a mut [f32],
}

impl<'a> Target<'a> {
    fn new(frame: &'a mut Frame) -> Self {
        Self { width: frame.size[0], height: frame.size[1], color: &mut frame.color, depth: &mut frame.depth }
    }
}

fn headlight_world(b: &ViewBasis) -> [f32; 3] {
    let [lx, ly, lz] = HEADLIGHT_CAMERA;
    // Camera z points towards the viewer, i.e. against `forward`.
    let l = [0, 1, 2].map(|i| lx * b.right[i] + ly * b.up[i] - lz * b.forward[i]);
    let n = norm(l);
    l.map(|c| c / n)
}

fn shade_vertices(
    mesh: &RasterMesh,
    normals: &[[f32; 3]],
    basis: &ViewBasis,
    light: [f32; 3],
    size: [usize; 2],
    out: &mut Vec<ShadedVertex>,
) {
    out.clear();
    out.reserve(mesh.positions.len());
    let diffuse = 1.0 - AMBIENT;
    let (width, height) = (size[0] as f32, size[1] as f32);
    for (i, &p) in mesh.positions.iter().enumerate() {
        let n = normals[i];
        // Two-sided lighting: light the side that faces the eye.
        let to_eye = sub(basis.eye, p);
        let n = if dot(n, to_eye) < 0.0 { n.map(|c| -c) } else { n };
        let lambert = dot(n, light).max(0.0);
        let intensity = if lambert.is_finite() { AMBIENT + diffuse * lambert.min(1.0) } else { AMBIENT };
        let base = mesh.colors.get(i).copied().unwrap_or(DEFAULT_MESH_COLOR);
        let color = base.map(|c| c as f32 * intensity);
        out.push(ShadedVertex::new(basis.view_of(p), color, basis, width, height));
    }
}

/// Culls, clips against the near plane and rasterizes one triangle.
#[inline]
fn draw_triangle(target: &mut Target, basis: &ViewBasis, v: [&ShadedVertex; 3]) {
    let (o0, o1, o2) = (v[0].outcode, v[1].outcode, v[2].outcode);
    if o0 & o1 & o2 != 0 {
        // All beyond the same image side, or all behind the near plane.
        return;
    }
    if (o0 | o1 | o2) & OUT_NEAR == 0 {
        if (o0 | o1 | o2) & OUT_GUARD == 0 {
            rasterize(target, [v[0], v[1], v[2]]);
        }
        return;
    }
    // Sutherland-Hodgman against z = near: a triangle becomes at most a quad.
    let near = basis.near;
    let (width, height) = (target.width as f32, target.height as f32);
    let mut poly = [ShadedVertex::default(); 4];
    let mut n = 0;
    for i in 0..3 {
        let (a, b) = (v[i], v[(i + 1) % 3]);
        let (ina, inb) = (a.outcode & OUT_NEAR == 0, b.outcode & OUT_NEAR == 0);
        if ina {
            poly[n] = *a;
            n += 1;
        }
        if ina != inb {
            let t = (near - a.view[2]) / (b.view[2] - a.view[2]);
            let mut view = lerp3(a.view, b.view, t);
            // Nudge inside so the new vertex is never classified as behind the plane.
            view[2] = near * (1.0 + 1e-6);
            poly[n] = ShadedVertex::new(view, lerp3(a.color, b.color, t), basis, width, height);
            n += 1;
        }
    }
    for k in 1..n.saturating_sub(1) {
        let tri = [&poly[0], &poly[k], &poly[k + 1]];
        let codes = tri.map(|v| v.outcode);
        // A NaN position leaves the clipped vertex "behind" too: never rasterize such a vertex.
        let any = codes[0] | codes[1] | codes[2];
        if codes[0] & codes[1] & codes[2] == 0 && any & (OUT_GUARD | OUT_NEAR) == 0 {
            rasterize(target, tri);
        }
    }
}

/// Edge-function rasterization of a triangle whose vertices are all in front of the near plane
/// and inside the guard band.
#[inline]
fn rasterize(target: &mut Target, v: [&ShadedVertex; 3]) {
    let (a, mut b, mut c) = (v[0], v[1], v[2]);
    let mut area = (b.fx - a.fx) * (c.fy - a.fy) - (b.fy - a.fy) * (c.fx - a.fx);
    if area == 0 {
        return;
    }
    if area < 0 {
        // Either winding is drawn (two-sided); make it positive.
        std::mem::swap(&mut b, &mut c);
        area = -area;
    }
    let x = [a.fx, b.fx, c.fx];
    let y = [a.fy, b.fy, c.fy];
    // Pixel range whose centres can be inside (centre of pixel i is i + 0.5).
    let s = SUBPIXEL as i64;
    let half = s / 2;
    let min_fx = x[0].min(x[1]).min(x[2]);
    let max_fx = x[0].max(x[1]).max(x[2]);
    let min_fy = y[0].min(y[1]).min(y[2]);
    let max_fy = y[0].max(y[1]).max(y[2]);
    // Arithmetic shifts floor-divide by 256 for negative values too.
    let px0 = ((min_fx - half) >> 8).max(0);
    let px1 = ((max_fx - half) >> 8).min(target.width as i64 - 1);
    let py0 = ((min_fy - half) >> 8).max(0);
    let py1 = ((max_fy - half) >> 8).min(target.height as i64 - 1);
    if px0 > px1 || py0 > py1 {
        return;
    }

    // Edge k is opposite vertex k: from vertex k+1 to vertex k+2.
    let mut e_row = [0i64; 3];
    let mut step_x = [0i64; 3];
    let mut step_y = [0i64; 3];
    let sx = px0 * s + half;
    let sy = py0 * s + half;
    for k in 0..3 {
        let (i, j) = ((k + 1) % 3, (k + 2) % 3);
        let dx = x[j] - x[i];
        let dy = y[j] - y[i];
        // Top-left rule: keep centres exactly on left edges (dE/dx > 0) and top edges.
        let bias = if dy < 0 || (dy == 0 && dx > 0) { 0 } else { -1 };
        e_row[k] = dx * (sy - y[i]) - dy * (sx - x[i]) + bias;
        step_x[k] = -dy * s;
        step_y[k] = dx * s;
    }

    // Attribute planes over pixel coordinates: 1/z and colour/z are affine in screen space.
    let xf = x.map(|c| c as f32 * (1.0 / SUBPIXEL));
    let yf = y.map(|c| c as f32 * (1.0 / SUBPIXEL));
    let inv_area = SUBPIXEL * SUBPIXEL / area as f32;
    let (x10, y10, x20, y20) = (xf[1] - xf[0], yf[1] - yf[0], xf[2] - xf[0], yf[2] - yf[0]);
    let (ox, oy) = (px0 as f32 + 0.5 - xf[0], py0 as f32 + 0.5 - yf[0]);
    let plane = |a0: f32, a1: f32, a2: f32| -> [f32; 3] {
        let (d1, d2) = (a1 - a0, a2 - a0);
        let ddx = (d1 * y20 - d2 * y10) * inv_area;
        let ddy = (d2 * x10 - d1 * x20) * inv_area;
        // Value at the centre of pixel (px0, py0), then per-pixel slopes.
        [a0 + ddx * ox + ddy * oy, ddx, ddy]
    };
    let iz = plane(a.inv_z, b.inv_z, c.inv_z);
    let channel = |k: usize| plane(a.color[k] * a.inv_z, b.color[k] * b.inv_z, c.color[k] * c.inv_z);
    let (rz, gz, bz) = (channel(0), channel(1), channel(2));

    let width = target.width;
    let (px0u, px1u) = (px0 as usize, px1 as usize);
    for py in py0 as usize..=py1 as usize {
        let row = py * width;
        let dyf = (py as i64 - py0) as f32;
        let [mut e0, mut e1, mut e2] = e_row;
        let iz_row = iz[0] + iz[2] * dyf;
        let depth_row = &mut target.depth[row + px0u..=row + px1u];
        for (dx, depth) in depth_row.iter_mut().enumerate() {
            let dxf = dx as f32;
            let inv_z = iz_row + iz[1] * dxf;
            // z < depth  <=>  inv_z * depth > 1 for positive values: no division to reject.
            // One combined branch: coverage alone is unpredictable on small triangles.
            let inside = (e0 | e1 | e2) >= 0;
            if inside & (inv_z * *depth > 1.0) {
                let z = 1.0 / inv_z;
                *depth = z;
                // Float-to-u8 `as` saturates, so rounding overshoot cannot wrap.
                let r = ((rz[0] + rz[1] * dxf + rz[2] * dyf) * z) as u8;
                let g = ((gz[0] + gz[1] * dxf + gz[2] * dyf) * z) as u8;
                let b = ((bz[0] + bz[1] * dxf + bz[2] * dyf) * z) as u8;
                target.color[row + px0u + dx] = [r, g, b, 255];
            }
            e0 += step_x[0];
            e1 += step_x[1];
            e2 += step_x[2];
        }
        for k in 0..3 {
            e_row[k] += step_y[k];
        }
    }
}

/// Opacity factor of an overlay pixel at view depth `depth` over a surface at `surface_depth`:
/// 1 when in front (after the [`OVERLAY_DEPTH_BIAS_REL`] bias), [`HIDDEN_OVERLAY_ALPHA`] behind.
#[inline]
fn visibility(surface_depth: f32, depth: f32) -> f32 {
    if depth * (1.0 - OVERLAY_DEPTH_BIAS_REL) <= surface_depth { 1.0 } else { HIDDEN_OVERLAY_ALPHA }
}

/// Alpha-blends `color` (0..255 floats) over `dst` with opacity `alpha` in `[0, 1]`.
#[inline]
fn blend_alpha(dst: &mut [u8; 4], color: [f32; 3], alpha: f32) {
    if alpha <= 0.0 {
        return;
    }
    for k in 0..3 {
        dst[k] = (dst[k] as f32 + alpha * (color[k] - dst[k] as f32) + 0.5) as u8;
    }
}

#[inline]
fn lerp3(a: [f32; 3], b: [f32; 3], t: f32) -> [f32; 3] {
    [0, 1, 2].map(|i| a[i] + t * (b[i] - a[i]))
}

#[cfg(all(test, feature = "gui"))]
mod tests {
    use super::*;

    const BG: [u8; 3] = [10, 20, 30];

    /// Camera on +x looking at the origin, z up, so screen right is +y and screen up is +z.
    fn front_camera(distance: f32) -> OrbitCamera {
        OrbitCamera { target: [0.0; 3], distance, yaw: 0.0, pitch: 0.0, fov_y_deg: 40.0 }
    }

    fn uv_sphere(radius: f32, n_lat: u32, n_lon: u32, color: [u8; 3]) -> RasterMesh {
        let mut positions = Vec::new();
        let mut normals = Vec::new();
        for i in 0..=n_lat {
            let theta = std::f32::consts::PI * i as f32 / n_lat as f32;
            for j in 0..n_lon {
                let phi = std::f32::consts::TAU * j as f32 / n_lon as f32;
                let n = [theta.sin() * phi.cos(), theta.sin() * phi.sin(), theta.cos()];
                positions.push(n.map(|c| c * radius));
                normals.push(n);
            }
        }
        let mut triangles = Vec::new();
        for i in 0..n_lat {
            for j in 0..n_lon {
                let a = i * n_lon + j;
                let b = i * n_lon + (j + 1) % n_lon;
                let (c, d) = (a + n_lon, b + n_lon);
                triangles.push([a, c, b]);
                triangles.push([b, c, d]);
            }
        }
        let n = positions.len();
        RasterMesh::new(positions, normals, vec![color; n], triangles).unwrap()
    }

    /// Axis-aligned quad in the plane x = `x`, spanning `half` around (y, z) = (0, 0).
    fn quad_x(x: f32, half: f32, color: [u8; 3]) -> RasterMesh {
        let positions = vec![[x, -half, -half], [x, half, -half], [x, half, half], [x, -half, half]];
        RasterMesh::new(positions, vec![[1.0, 0.0, 0.0]; 4], vec![color; 4], vec![[0, 1, 2], [0, 2, 3]]).unwrap()
    }

    fn cube(half: f32, color: [u8; 3]) -> RasterMesh {
        let mut positions = Vec::new();
        let mut normals = Vec::new();
        let mut triangles = Vec::new();
        // Flat-shaded: four own vertices per face.
        for axis in 0..3 {
            for sign in [-1.0f32, 1.0] {
                let (u, w) = ((axis + 1) % 3, (axis + 2) % 3);
                let base = positions.len() as u32;
                for (a, b) in [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)] {
                    let mut p = [0.0; 3];
                    p[axis] = sign * half;
                    p[u] = a * half;
                    p[w] = b * half;
                    positions.push(p);
                    let mut n = [0.0; 3];
                    n[axis] = sign;
                    normals.push(n);
                }
                triangles.push([base, base + 1, base + 2]);
                triangles.push([base, base + 2, base + 3]);
            }
        }
        let n = positions.len();
        RasterMesh::new(positions, normals, vec![color; n], triangles).unwrap()
    }

    fn is_bg(f: &Frame, x: usize, y: usize) -> bool {
        f.pixel(x, y).unwrap()[..3] == BG
    }

    fn count_covered(f: &Frame) -> usize {
        f.depth.iter().filter(|d| d.is_finite()).count()
    }

    #[test]
    fn sphere_covers_its_projected_disc_and_leaves_corners_empty() {
        let (r, d, size) = (10.0f32, 100.0f32, [200usize, 150usize]);
        let cam = front_camera(d);
        let mesh = uv_sphere(r, 48, 96, [200, 100, 50]);
        let f = render(&[&mesh], &cam, size, BG);
        // Silhouette radius: focal * tan(asin(r / d)).
        let focal = 75.0 / 20f32.to_radians().tan();
        let r_px = focal * (r / d).asin().tan();
        assert!(!is_bg(&f, 100, 75));
        for (x, y) in [(0, 0), (199, 0), (0, 149), (199, 149)] {
            assert!(is_bg(&f, x, y));
        }
        assert!(!is_bg(&f, (100.0 + 0.9 * r_px) as usize, 75));
        assert!(is_bg(&f, (100.0 + 1.1 * r_px) as usize + 1, 75));
        let expected = std::f32::consts::PI * r_px * r_px;
        let covered = count_covered(&f) as f32;
        assert!((covered / expected - 1.0).abs() < 0.03, "{covered} vs {expected}");
        // Depth at the centre: nearest point of the sphere.
        assert!((depth_at(&f, 100, 75).unwrap() - (d - r)).abs() < 0.1);
    }

    #[test]
    fn cube_face_on_covers_the_projected_square_at_the_face_depth() {
        let (half, d, size) = (10.0f32, 100.0f32, [200usize, 200usize]);
        let cam = front_camera(d);
        let f = render(&[&cube(half, [255, 255, 255])], &cam, size, BG);
        let focal = 100.0 / 20f32.to_radians().tan();
        let side_px = 2.0 * focal * half / (d - half);
        let covered = count_covered(&f) as f32;
        assert!((covered - side_px * side_px).abs() < 4.0 * side_px, "{covered}");
        assert!((depth_at(&f, 100, 100).unwrap() - (d - half)).abs() < 1e-3);
        assert!(is_bg(&f, 0, 0) && is_bg(&f, 199, 199));
        // Face seen head-on: ambient + diffuse * (n . l), n = towards viewer.
        let l = HEADLIGHT_CAMERA;
        let lambert = l[2] / norm(l);
        let expected = (255.0 * (AMBIENT + (1.0 - AMBIENT) * lambert)) as u8;
        let got = f.pixel(100, 100).unwrap();
        assert!((got[0] as i32 - expected as i32).abs() <= 1, "{got:?} vs {expected}");
        // The picked surface point is on the front face x = +half.
        let p = surface_point_at(&f, &cam, 100, 100).unwrap();
        // Pixel centre (100.5, 100.5) is half a pixel right of and below the image centre.
        let off = 0.5 * (d - half) / focal;
        let want = [half, off, -off];
        assert!((0..3).all(|i| (p[i] - want[i]).abs() < 1e-3), "{p:?} vs {want:?}");
    }

    #[test]
    fn near_small_quad_occludes_far_big_quad_in_either_order() {
        let cam = front_camera(100.0);
        let far = quad_x(-20.0, 30.0, [255, 0, 0]);
        let near = quad_x(20.0, 5.0, [0, 255, 0]);
        let size = [160, 120];
        let f1 = render(&[&far, &near], &cam, size, BG);
        let f2 = render(&[&near, &far], &cam, size, BG);
        assert_eq!(f1, f2);
        let centre = f1.pixel(80, 60).unwrap();
        assert!(centre[1] > 100 && centre[0] == 0, "{centre:?}");
        assert!((depth_at(&f1, 80, 60).unwrap() - 80.0).abs() < 1e-3);
        // Beside the small quad the big one shows, at its own depth.
        let side = f1.pixel(80, 20).unwrap();
        assert!(side[0] > 100 && side[1] == 0, "{side:?}");
        assert!((depth_at(&f1, 80, 20).unwrap() - 120.0).abs() < 1e-3);
    }

    #[test]
    fn back_faces_are_lit_like_front_faces() {
        let cam = front_camera(100.0);
        let front = quad_x(0.0, 10.0, [200, 200, 200]);
        let mut back = front.clone();
        for t in &mut back.triangles {
            t.swap(1, 2);
        }
        for n in &mut back.normals {
            *n = n.map(|c| -c);
        }
        let size = [100, 100];
        assert_eq!(render(&[&front], &cam, size, BG), render(&[&back], &cam, size, BG));
    }

    #[test]
    fn shared_edges_leave_no_gaps() {
        // A fine grid of triangles facing the camera: every pixel inside is covered.
        let cam = front_camera(100.0);
        let n = 37u32;
        let mut positions = Vec::new();
        for i in 0..=n {
            for j in 0..=n {
                let (u, v) = (i as f32 / n as f32, j as f32 / n as f32);
                positions.push([0.3 * u * v, -15.0 + 30.0 * u, -15.0 + 30.0 * v]);
            }
        }
        let mut triangles = Vec::new();
        for i in 0..n {
            for j in 0..n {
                let a = i * (n + 1) + j;
                triangles.push([a, a + n + 1, a + 1]);
                triangles.push([a + 1, a + n + 1, a + n + 2]);
            }
        }
        let mesh = RasterMesh::with_color(positions, triangles, [255, 255, 255]).unwrap();
        let f = render(&[&mesh], &cam, [120, 120], BG);
        let q0 = cam.project([0.3, -14.0, -14.0], [120, 120]).unwrap();
        let q1 = cam.project([0.0, 14.0, 14.0], [120, 120]).unwrap();
        let (x0, x1) = (q0.x.min(q1.x) as usize, q0.x.max(q1.x) as usize);
        let (y0, y1) = (q0.y.min(q1.y) as usize, q0.y.max(q1.y) as usize);
        for y in y0..=y1 {
            for x in x0..=x1 {
                assert!(!is_bg(&f, x, y), "gap at ({x}, {y})");
            }
        }
    }

    #[test]
    fn triangles_crossing_the_near_plane_are_clipped_not_dropped() {
        // A floor z = -10 reaching far behind the eye: the part in front fills the lower half.
        let cam = OrbitCamera { distance: 50.0, ..front_camera(50.0) };
        let floor = RasterMesh::with_color(
            vec![[-1000.0, -1000.0, -10.0], [1000.0, -1000.0, -10.0], [1000.0, 1000.0, -10.0], [-1000.0, 1000.0, -10.0]],
            vec![[0, 1, 2], [0, 2, 3]],
            [255, 255, 255],
        )
        .unwrap();
        let f = render(&[&floor], &cam, [100, 100], BG);
        assert!(!is_bg(&f, 50, 99) && !is_bg(&f, 0, 99) && !is_bg(&f, 99, 99));
        assert!(is_bg(&f, 50, 10));
        // The bottom row sees the floor at depth 10 / tan(angle below the axis).
        let focal = 50.0 / 20f32.to_radians().tan();
        let below = 49.5 / focal;
        let expected = 10.0 / below;
        assert!((depth_at(&f, 50, 99).unwrap() - expected).abs() < 1e-2 * expected);
    }

    #[test]
    fn empty_meshes_and_zero_size_render_background() {
        let cam = front_camera(100.0);
        let empty = RasterMesh::default();
        let f = render(&[&empty], &cam, [30, 20], BG);
        assert_eq!(f, Frame::new([30, 20], BG));
        assert!(f.color.iter().all(|c| *c == [10, 20, 30, 255]));
        assert_eq!(render(&[], &cam, [0, 5], BG).color.len(), 0);
        let img = f.to_color_image();
        assert_eq!(img.size, [30, 20]);
        assert_eq!(img.pixels[599], egui::Color32::from_rgb(10, 20, 30));
    }

    #[test]
    fn render_into_a_reused_frame_matches_a_fresh_render() {
        let cam = front_camera(100.0);
        let sphere = uv_sphere(10.0, 16, 32, [200, 100, 50]);
        let cube = cube(8.0, [0, 200, 0]);
        let mut frame = render(&[&cube], &cam, [64, 48], [255, 255, 255]);
        draw_points(&mut frame, &cam, &[[0.0; 3]], &[[1, 2, 3]], 5.0);
        render_into(&mut frame, &[&sphere], &cam, BG);
        assert_eq!(frame, render(&[&sphere], &cam, [64, 48], BG));
        // A frame whose buffers no longer match its size is refilled, not indexed out of range.
        frame.size = [10, 10];
        render_into(&mut frame, &[&sphere], &cam, BG);
        assert_eq!(frame.depth.len(), 100);
        frame.color.clear();
        draw_polyline(&mut frame, &cam, &[[0.0; 3], [0.0, 5.0, 0.0]], [0; 3], 2.0);
        assert_eq!(frame.pixel(5, 5), None);
        assert_eq!(frame.to_color_image().pixels.len(), 100);
    }

    #[test]
    fn malformed_meshes_are_rejected_or_skipped_without_panic() {
        let err = RasterMesh::with_color(vec![[0.0; 3]; 3], vec![[0, 1, 7]], [1, 2, 3]);
        assert_eq!(err, Err(RasterError::IndexOutOfRange { triangle_idx: 0, vertex_idx: 7, n_positions: 3 }));
        assert!(matches!(
            RasterMesh::new(vec![[0.0; 3]; 2], vec![[0.0; 3]; 1], vec![], vec![]),
            Err(RasterError::LengthMismatch { what: "normals", .. })
        ));
        // Built by hand, bypassing validation: the bad triangle is skipped, the good one drawn,
        // missing normals recomputed, missing colours defaulted.
        let mut mesh = quad_x(0.0, 10.0, [255, 255, 255]);
        mesh.triangles[1] = [0, 2, 99];
        mesh.normals.clear();
        mesh.colors.truncate(1);
        let cam = front_camera(100.0);
        let focal = 50.0 / 20f32.to_radians().tan();
        let half_square = 0.5 * (2.0 * focal * 10.0 / 100.0f32).powi(2);
        let f = render(&[&mesh], &cam, [100, 100], BG);
        assert!((count_covered(&f) as f32 - half_square).abs() < 30.0);
        // NaN and infinite positions only lose the triangles that use them.
        for bad in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
            let mut mesh = quad_x(0.0, 10.0, [255, 255, 255]);
            mesh.positions[3] = [bad, 0.0, bad];
            let f = render(&[&mesh], &cam, [100, 100], BG);
            assert!((count_covered(&f) as f32 - half_square).abs() < 30.0, "{bad}");
        }
        assert!(matches!(
            RasterMesh::with_color(vec![[f32::NAN; 3]], vec![], [0; 3]),
            Err(RasterError::NonFinitePosition { vertex_idx: 0, .. })
        ));
    }

    #[test]
    fn visibility_follows_the_depth_buffer() {
        let cam = front_camera(100.0);
        let far = quad_x(-20.0, 30.0, [255, 0, 0]);
        let near = quad_x(20.0, 5.0, [0, 255, 0]);
        let f = render(&[&far, &near], &cam, [160, 120], BG);
        assert!(is_visible(&f, &cam, [20.0, 0.0, 0.0], 0.01));
        assert!(!is_visible(&f, &cam, [-20.0, 0.0, 0.0], 0.01));
        assert!(is_visible(&f, &cam, [-20.0, 0.0, 0.0], 50.0));
        assert!(is_visible(&f, &cam, [-20.0, 0.0, 20.0], 0.01));
        assert!(!is_visible(&f, &cam, [0.0, 1000.0, 0.0], 0.01));
        assert!(!is_visible(&f, &cam, [200.0, 0.0, 0.0], 0.01));
    }

    #[test]
    fn points_on_the_surface_show_and_hidden_points_are_ghosted() {
        let cam = front_camera(100.0);
        let far = quad_x(-20.0, 30.0, [0, 0, 0]);
        let near = quad_x(20.0, 5.0, [0, 0, 0]);
        let mut f = render(&[&far, &near], &cam, [160, 120], BG);
        let under = f.pixel(80, 60).unwrap();
        let on_surface = [20.0, 0.0, 0.0];
        let hidden = [-20.0, 0.0, 0.0];
        draw_points(&mut f, &cam, &[on_surface], &[[250, 250, 250]], 3.0);
        assert_eq!(f.pixel(80, 60).unwrap(), [250, 250, 250, 255]);
        let mut g = render(&[&far, &near], &cam, [160, 120], BG);
        draw_points(&mut g, &cam, &[hidden], &[[250, 250, 250]], 3.0);
        let ghost = (under[0] as f32 + HIDDEN_OVERLAY_ALPHA * (250.0 - under[0] as f32)).round();
        assert_eq!(g.pixel(80, 60).unwrap()[0], ghost as u8);
        // The depth buffer is untouched by overlays.
        assert_eq!(g.depth, render(&[&far, &near], &cam, [160, 120], BG).depth);
    }

    #[test]
    fn polyline_on_a_curved_surface_shows_along_its_length() {
        // A great circle on the sphere's visible side, sampled at 2 degree steps.
        let cam = front_camera(100.0);
        let mesh = uv_sphere(20.0, 32, 64, [40, 40, 40]);
        let mut f = render(&[&mesh], &cam, [200, 200], BG);
        let arc: Vec<[f32; 3]> = (-40..=40)
            .map(|k| {
                let a = (2.0 * k as f32).to_radians();
                [20.0 * a.cos(), 20.0 * a.sin(), 0.0]
            })
            .collect();
        draw_polyline(&mut f, &cam, &arc, [255, 255, 0], 3.0);
        for p in arc.iter().step_by(5) {
            let q = cam.project(*p, [200, 200]).unwrap();
            let c = f.pixel(q.x as usize, q.y as usize).unwrap();
            assert_eq!(c, [255, 255, 0, 255], "at {q:?}");
        }
        // The part behind the sphere is ghosted, not drawn at full strength.
        let back: Vec<[f32; 3]> = vec![[-20.0, -10.0, 0.0], [-20.0, 10.0, 0.0]];
        assert_eq!(f.pixel(100, 100).unwrap(), [255, 255, 0, 255]);
        draw_polyline(&mut f, &cam, &back, [255, 0, 255], 3.0);
        // 20 % magenta over yellow: g = 255 - 0.2 * 255, b = 0.2 * 255.
        assert_eq!(f.pixel(100, 100).unwrap(), [255, 204, 51, 255]);
    }

    #[test]
    fn polyline_crossing_the_near_plane_is_clipped() {
        let cam = front_camera(100.0);
        let mut f = Frame::new([100, 100], BG);
        // From the target to behind the eye, passing 10 mm to its right: the kept part runs
        // from the centre to the right edge; projecting the far end unclipped would mirror it
        // to the left.
        let line = [[0.0, 0.0, 0.0], [300.0, 30.0, 0.0]];
        draw_polyline(&mut f, &cam, &line, [255, 0, 0], 3.0);
        for x in [50, 70, 99] {
            assert_eq!(f.pixel(x, 50).unwrap(), [255, 0, 0, 255], "x = {x}");
        }
        assert!(is_bg(&f, 5, 50) && is_bg(&f, 45, 50) && is_bg(&f, 10, 10));
    }

    #[test]
    fn the_legend_strip_samples_the_map_at_pixel_centres() {
        let strip = colormap_strip(colormap_diverging, 0.0, 1.0, [4, 2]);
        assert_eq!(strip.size, [4, 2]);
        assert_eq!(strip.pixels[0], strip.pixels[4]);
        let [r, g, b] = colormap_diverging(0.125);
        assert_eq!(strip.pixels[0], egui::Color32::from_rgb(r, g, b));
    }

    #[test]
    fn smooth_normals_of_a_sphere_point_outwards() {
        let s = uv_sphere(5.0, 12, 24, [0; 3]);
        let n = smooth_normals(&s.positions, &s.triangles);
        for (p, n) in s.positions.iter().zip(&n).skip(24).take(100) {
            let radial = p.map(|c| c / 5.0);
            assert!(dot(radial, *n).abs() > 0.98, "{p:?} {n:?}");
        }
        let (lo, hi) = s.aabb().unwrap();
        assert!((hi[2] - 5.0).abs() < 1e-5 && (lo[2] + 5.0).abs() < 1e-5);
    }
}
