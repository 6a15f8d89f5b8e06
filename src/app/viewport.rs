//! The 3D viewport: the shown model rasterized on the CPU with its overlays (table vertices,
//! candidates, touched and registered curves, descent path, contacts, axes), displayed as an
//! egui image; orbit (drag), pan (right/middle drag or shift+drag), zoom (scroll), pick (click).

use std::collections::HashMap;

use egui::{Color32, Pos2, Sense, TextureHandle, TextureOptions, Vec2};

use super::camera::OrbitCamera;
use super::raster::{Frame, RasterMesh, colormap_diverging, draw_points, draw_polyline, render, surface_point_at};
use super::state::{ColourBy, Workbench};
use crate::geometry::tessellate::tessellate;
use crate::recognition::{Model, ModelGeometry};

/// Background of the 3D view.
pub const BACKGROUND: [u8; 3] = [24, 26, 30];
/// Colour of the curves where they were touched (truth).
pub const TOUCHED_COLOR: [u8; 3] = [90, 220, 255];
/// Colour of the curves registered at the current step.
pub const REGISTERED_COLOR: [u8; 3] = [255, 60, 200];
/// Colour of the descent path.
pub const PATH_COLOR: [u8; 3] = [255, 210, 40];
/// Colour of candidate points.
pub const CANDIDATE_COLOR: [u8; 3] = [255, 140, 0];

/// Display meshes and the last rendered frame, kept between frames.
#[derive(Default)]
pub struct Viewport {
    meshes: HashMap<(String, ColourBy), (RasterMesh, f64)>,
    texture: Option<TextureHandle>,
    last_key: Option<u64>,
    /// The last rendered frame (colour and depth), also what "export view" writes.
    pub frame: Option<Frame>,
    /// Milliseconds the last render took.
    pub render_ms: f64,
}

/// The display mesh of a model coloured by a curvature measure, and the colour scale's half-range.
pub fn display_mesh(model: &Model, colour_by: ColourBy) -> (RasterMesh, f64) {
    let (positions, triangles, values): (Vec<[f32; 3]>, Vec<[u32; 3]>, Vec<f64>) = match &model.geometry {
        ModelGeometry::Mesh(mesh) => {
            let positions = mesh.vertices().iter().map(|p| [p.x as f32, p.y as f32, p.z as f32]).collect();
            let values = if colour_by == ColourBy::None { Vec::new() } else { nearest_table_values(model, colour_by) };
            (positions, mesh.triangles().to_vec(), values)
        }
        ModelGeometry::ClosedForm(spec) => {
            let (vs, ts) = tessellate(spec.surface.as_ref(), &spec.domain, 160, 120);
            let values = if colour_by == ColourBy::None {
                Vec::new()
            } else {
                // Exact curvature at each display vertex.
                let (nu, nv) = (160usize, 120usize);
                let d = spec.domain;
                let cols = if d.u_periodic { nu } else { nu + 1 };
                let (eu, ev) = d.extent();
                (0..vs.len())
                    .map(|k| {
                        let (i, j) = (k % cols, k / cols);
                        let (u, v) = (d.u.0 + i as f64 * eu / nu as f64, d.v.0 + j as f64 * ev / nv as f64);
                        crate::geometry::surface::curvature_at(spec.surface.as_ref(), u, v).map_or(0.0, |c| colour_by.value(c.k1, c.k2))
                    })
                    .collect()
            };
            (vs.iter().map(|p| [p.x as f32, p.y as f32, p.z as f32]).collect(), ts, values)
        }
    };
    let range = crate::colour::robust_range(values.iter().copied());
    let colors: Vec<[u8; 3]> =
        if values.is_empty() { Vec::new() } else { values.iter().map(|&v| crate::colour::signed_colour(v, range)).collect() };
    let mesh = RasterMesh::new(positions, Vec::new(), colors, triangles)
        .unwrap_or_else(|_| RasterMesh::with_color(Vec::new(), Vec::new(), [160, 160, 160]).expect("an empty mesh is valid"));
    (mesh, range)
}

/// Per mesh vertex, the measure at the nearest table entry.
fn nearest_table_values(model: &Model, colour_by: ColourBy) -> Vec<f64> {
    let ModelGeometry::Mesh(mesh) = &model.geometry else { return Vec::new() };
    match model.table.nearest_entries(mesh.vertices()) {
        Some(nearest) => nearest.iter().map(|&i| colour_by.value(model.table.entries[i].k1, model.table.entries[i].k2)).collect(),
        None => vec![0.0; mesh.vertices().len()],
    }
}

fn f32p(p: &nalgebra::Point3<f64>) -> [f32; 3] {
    [p.x as f32, p.y as f32, p.z as f32]
}

impl Viewport {
    /// The display mesh of the shown model (built once per model and colouring).
    pub fn mesh_for(&mut self, model: &Model, colour_by: ColourBy) -> &(RasterMesh, f64) {
        self.meshes.entry((model.name.clone(), colour_by)).or_insert_with(|| display_mesh(model, colour_by))
    }

    /// Renders the shown model and its overlays into a frame of `size` pixels.
    pub fn render_frame(&mut self, wb: &Workbench, size: [usize; 2]) -> Frame {
        let Some(model) = wb.shown_model() else { return Frame::new(size, BACKGROUND) };
        let camera = wb.camera;
        let mut frame = if wb.layers.model {
            let (mesh, _) = self.mesh_for(model, wb.colour_by);
            render(&[mesh], &camera, size, BACKGROUND)
        } else {
            Frame::new(size, BACKGROUND)
        };
        draw_overlays(&mut frame, &camera, wb, model);
        frame
    }

    /// Shows the viewport in `ui`, handling camera input and touch placement by click.
    pub fn ui(&mut self, ui: &mut egui::Ui, wb: &mut Workbench) {
        let avail = ui.available_size().max(Vec2::new(64.0, 64.0));
        let (rect, response) = ui.allocate_exact_size(avail, Sense::click_and_drag());
        let ppp = ui.ctx().pixels_per_point();
        let size = [((rect.width() * ppp) as usize).max(1), ((rect.height() * ppp) as usize).max(1)];
        if wb.fit_pending {
            if let Some(model) = wb.shown_model() {
                let (mesh, _) = self.mesh_for(model, wb.colour_by);
                if let Some((lo, hi)) = mesh.aabb() {
                    let _ = wb.camera.fit(lo, hi);
                }
            }
            wb.fit_pending = false;
        }
        // Camera input.
        let shift = ui.input(|i| i.modifiers.shift);
        if response.dragged_by(egui::PointerButton::Primary) && !shift {
            let d = response.drag_delta();
            wb.camera.orbit(d.x, d.y);
        } else if response.dragged_by(egui::PointerButton::Secondary)
            || response.dragged_by(egui::PointerButton::Middle)
            || (shift && response.dragged())
        {
            let d = response.drag_delta() * ppp;
            wb.camera.pan(d.x, d.y, size[1] as f32);
        }
        if response.hovered() {
            let scroll = ui.input(|i| i.smooth_scroll_delta.y);
            if scroll != 0.0 {
                wb.camera.zoom((scroll * 0.002).exp());
            }
        }
        let key = self.frame_key(wb, size);
        if self.last_key != Some(key) || self.frame.is_none() {
            let t = std::time::Instant::now();
            let frame = self.render_frame(wb, size);
            self.render_ms = t.elapsed().as_secs_f64() * 1000.0;
            let image = frame.to_color_image();
            match &mut self.texture {
                Some(tex) => tex.set(image, TextureOptions::LINEAR),
                None => self.texture = Some(ui.ctx().load_texture("tactus-viewport", image, TextureOptions::LINEAR)),
            }
            self.frame = Some(frame);
            self.last_key = Some(key);
        }
        if let Some(tex) = &self.texture {
            ui.painter().image(tex.id(), rect, egui::Rect::from_min_max(Pos2::ZERO, Pos2::new(1.0, 1.0)), Color32::WHITE);
        }
        // Click on the surface: place a simulated touch there.
        if response.clicked()
            && let (Some(pos), Some(frame)) = (response.interact_pointer_pos(), &self.frame)
        {
            let px = ((pos.x - rect.left()) * ppp) as usize;
            let py = ((pos.y - rect.top()) * ppp) as usize;
            match surface_point_at(frame, &wb.camera, px, py) {
                Some(p) => {
                    let p = nalgebra::Point3::new(p[0] as f64, p[1] as f64, p[2] as f64);
                    let placed = if wb.click_adds_to_sequence { wb.add_sequence_touch_at(Some(p)) } else { wb.place_touch_at(p) };
                    if let Err(e) = placed {
                        wb.status = format!("error: {e}");
                    }
                }
                None => wb.status = "click on the model's surface to place a touch".into(),
            }
        }
        self.labels_ui(ui, rect, ppp, wb, size);
    }

    /// Candidate ranks, legend and scale bar, painted over the image.
    fn labels_ui(&self, ui: &egui::Ui, rect: egui::Rect, ppp: f32, wb: &Workbench, size: [usize; 2]) {
        let painter = ui.painter_at(rect);
        let font = egui::FontId::monospace(11.0);
        if wb.layers.candidates
            && let Some(result) = wb.model_result()
        {
            for (rank, c) in result.candidates.iter().enumerate().take(12) {
                if let Some(q) = wb.camera.project(f32p(&c.point_model), size) {
                    let pos = rect.min + Vec2::new(q.x / ppp + 5.0, q.y / ppp - 5.0);
                    painter.text(pos, egui::Align2::LEFT_BOTTOM, format!("#{rank}"), font.clone(), Color32::from_rgb(255, 170, 60));
                }
            }
        }
        if wb.layers.axes {
            let ppmm = wb.camera.pixels_per_mm_at_target(size) / ppp;
            let bar_mm = nice_length(80.0 / ppmm.max(1e-6));
            let len = bar_mm * ppmm;
            let y = rect.bottom() - 14.0;
            let x0 = rect.left() + 14.0;
            painter.line_segment([Pos2::new(x0, y), Pos2::new(x0 + len, y)], egui::Stroke::new(2.0, Color32::WHITE));
            painter.text(Pos2::new(x0, y - 4.0), egui::Align2::LEFT_BOTTOM, format!("{bar_mm} mm"), font.clone(), Color32::WHITE);
        }
        if wb.colour_by != ColourBy::None
            && let Some(model) = wb.shown_model()
        {
            let range = self.meshes.get(&(model.name.clone(), wb.colour_by)).map_or(1.0, |m| m.1);
            let (w, h) = (160.0, 10.0);
            let x0 = rect.right() - w - 14.0;
            let y0 = rect.bottom() - 30.0;
            for i in 0..32 {
                let t = i as f32 / 31.0;
                let c = colormap_diverging(t);
                let r = egui::Rect::from_min_size(Pos2::new(x0 + t * (w - w / 32.0), y0), Vec2::new(w / 32.0 + 0.5, h));
                painter.rect_filled(r, 0.0, Color32::from_rgb(c[0], c[1], c[2]));
            }
            let unit = if wb.colour_by == ColourBy::Gaussian { "1/mm²" } else { "1/mm" };
            painter.text(Pos2::new(x0, y0 + h + 2.0), egui::Align2::LEFT_TOP, format!("{:.3}", -range), font.clone(), Color32::WHITE);
            painter.text(Pos2::new(x0 + w, y0 + h + 2.0), egui::Align2::RIGHT_TOP, format!("{range:.3}"), font.clone(), Color32::WHITE);
            painter.text(
                Pos2::new(x0 + w / 2.0, y0 - 2.0),
                egui::Align2::CENTER_BOTTOM,
                format!("{} {unit}", wb.colour_by.label()),
                font,
                Color32::WHITE,
            );
        }
    }

    fn frame_key(&self, wb: &Workbench, size: [usize; 2]) -> u64 {
        use std::hash::{Hash, Hasher};
        let mut h = std::collections::hash_map::DefaultHasher::new();
        size.hash(&mut h);
        wb.model.hash(&mut h);
        wb.search.hash(&mut h);
        wb.step.hash(&mut h);
        (wb.colour_by as u8).hash(&mut h);
        format!("{:?}{:?}", wb.camera, wb.layers).hash(&mut h);
        wb.models.len().hash(&mut h);
        (std::sync::Arc::as_ptr(&wb.models) as usize).hash(&mut h);
        wb.recognition.as_ref().map(|r| std::sync::Arc::as_ptr(r) as usize).hash(&mut h);
        wb.touch.as_ref().map(|t| t.n_points()).hash(&mut h);
        wb.truth.as_ref().map(|t| format!("{:?}", t.contact_model)).hash(&mut h);
        wb.sequence.touches.len().hash(&mut h);
        wb.sequence.prefixes.last().map(|j| std::sync::Arc::as_ptr(j) as usize).hash(&mut h);
        wb.sequence.proposal.as_ref().and_then(|p| p.next.as_ref()).map(|n| format!("{:?}", n.point_model)).hash(&mut h);
        h.finish()
    }
}

/// A round length near `x`: 1, 2 or 5 times a power of ten.
pub fn nice_length(x: f32) -> f32 {
    let p = 10f32.powf(x.max(1e-6).log10().floor());
    let m = x / p;
    (if m < 2.0 {
        1.0
    } else if m < 5.0 {
        2.0
    } else {
        5.0
    }) * p
}

/// The data curves mapped into the model frame by `model_from_data`.
pub fn curves_in_model(touch: &crate::touch::Touch, model_from_data: &nalgebra::Isometry3<f64>) -> Vec<Vec<[f32; 3]>> {
    touch.curves.iter().map(|c| c.iter().map(|p| f32p(&(model_from_data * p))).collect()).collect()
}

fn draw_overlays(frame: &mut Frame, camera: &OrbitCamera, wb: &Workbench, model: &Model) {
    let size_mm = model.size_mm().max(1e-6);
    if wb.layers.table {
        let measure = if wb.colour_by == ColourBy::None { ColourBy::Mean } else { wb.colour_by };
        let values: Vec<f64> = model.table.entries.iter().map(|e| measure.value(e.k1, e.k2)).collect();
        let range = crate::colour::robust_range(values.iter().copied());
        let pts: Vec<[f32; 3]> = model.table.entries.iter().map(|e| f32p(&e.point)).collect();
        let cols: Vec<[u8; 3]> = values.iter().map(|&v| crate::colour::signed_colour(v, range)).collect();
        draw_points(frame, camera, &pts, &cols, 2.5);
    }
    if wb.layers.axes {
        let l = 0.15 * size_mm as f32;
        for (k, c) in [[230, 60, 60], [60, 200, 60], [70, 110, 255]].iter().enumerate() {
            let mut e = [0.0f32; 3];
            e[k] = l;
            draw_polyline(frame, camera, &[[0.0; 3], e], *c, 2.0);
        }
    }
    let result = wb.model_result();
    if wb.layers.candidates
        && let Some(r) = result
    {
        let pts: Vec<[f32; 3]> = r.candidates.iter().map(|c| f32p(&c.point_model)).collect();
        draw_points(frame, camera, &pts, &vec![CANDIDATE_COLOR; pts.len()], 4.0);
    }
    if let (true, Some(touch), Some(truth)) = (wb.layers.touched, &wb.touch, &wb.truth)
        && truth.model == model.name
    {
        for c in curves_in_model(touch, &truth.model_from_data()) {
            draw_polyline(frame, camera, &c, TOUCHED_COLOR, 2.0);
        }
    }
    if let (true, Some(touch), Some(st)) = (wb.layers.registered, &wb.touch, wb.current_step()) {
        for c in curves_in_model(touch, &st.model_from_data) {
            draw_polyline(frame, camera, &c, REGISTERED_COLOR, 2.0);
            draw_points(frame, camera, &c, &vec![REGISTERED_COLOR; c.len()], 2.0);
        }
    }
    // The path goes over the registered curves: it is short and would hide under them.
    if wb.layers.path
        && let Some(s) = wb.current_search()
    {
        let path: Vec<[f32; 3]> = s.steps.iter().map(|st| f32p(&st.point_model)).collect();
        draw_polyline(frame, camera, &path, PATH_COLOR, 3.5);
        draw_points(frame, camera, &path, &vec![PATH_COLOR; path.len()], 3.5);
        if let Some(st) = wb.current_step() {
            draw_points(frame, camera, &[f32p(&st.point_model)], &[[255, 40, 40]], 6.0);
        }
    }
    draw_sequence(frame, camera, wb, model);
    if wb.layers.contact {
        if let Some(b) = result.and_then(|r| r.best()) {
            draw_points(frame, camera, &[f32p(&b.contact_model)], &[[60, 255, 90]], 6.0);
        }
        if let Some(t) = wb.truth.as_ref().filter(|t| t.model == model.name) {
            draw_points(
                frame,
                camera,
                &[[t.contact_model[0] as f32, t.contact_model[1] as f32, t.contact_model[2] as f32]],
                &[[255, 255, 255]],
                5.0,
            );
        }
    }
}

/// The touch sequence on the shown model: every touch under the model's one joint pose
/// (yellow, contacts white), and the proposed next touch (magenta, an arrow along its approach)
/// when this model leads.
fn draw_sequence(frame: &mut Frame, camera: &OrbitCamera, wb: &Workbench, model: &Model) {
    let Some(j) = wb.sequence.latest() else { return };
    if let Some(b) = j.model(&model.name).and_then(|m| m.best()) {
        for t in &wb.sequence.touches[..j.touches.min(wb.sequence.touches.len())] {
            for c in curves_in_model(t, &b.model_from_data) {
                draw_polyline(frame, camera, &c, SEQUENCE_COLOR, 2.0);
            }
        }
        let contacts: Vec<[f32; 3]> = b.contacts_model.iter().map(f32p).collect();
        draw_points(frame, camera, &contacts, &vec![[255, 255, 255]; contacts.len()], 6.0);
    }
    if let Some(p) = &wb.sequence.proposal
        && p.leading == model.name
        && let Some(n) = &p.next
    {
        let len = 0.12 * model.size_mm();
        let from = n.point_model + n.normal_model * len;
        draw_polyline(frame, camera, &[f32p(&from), f32p(&n.point_model)], PROPOSAL_COLOR, 3.0);
        draw_points(frame, camera, &[f32p(&n.point_model)], &[PROPOSAL_COLOR], 9.0);
    }
}

/// Colour of the sequence's touches under the joint pose.
const SEQUENCE_COLOR: [u8; 3] = [255, 200, 40];
/// Colour of the proposed next touch.
const PROPOSAL_COLOR: [u8; 3] = [255, 60, 200];
