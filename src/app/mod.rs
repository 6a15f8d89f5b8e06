//! The egui workbench: a researcher sees every stage of a recognition, places touches by
//! clicking on the model, steps through the local searches and exports views. The same `show`
//! draws the real window (eframe) and headless screenshots (egui_kittest on wgpu/lavapipe).
//!
//! `state.rs` holds the state without egui types; `viewport.rs` and `panels_ui.rs` draw it;
//! heavy work (table building, recognition) runs on background threads (`state::Job`).

//!
//! Without the `gui` feature only the egui-free parts are built (`state`, `session`, `view`,
//! `camera`, `raster`): sessions still load, validate and fuzz.

pub mod camera;
#[cfg(feature = "gui")]
pub mod panels_ui;
pub mod raster;
pub mod sequence;
pub mod session;
pub mod state;
pub mod view;
#[cfg(feature = "gui")]
pub mod viewport;

#[cfg(feature = "gui")]
use std::path::{Path, PathBuf};

#[cfg(feature = "gui")]
use anyhow::Context as _;

#[cfg(feature = "gui")]
use panels_ui::PanelState;
use state::Workbench;
#[cfg(feature = "gui")]
use viewport::Viewport;

#[cfg(feature = "gui")]
/// The whole app: state, viewport caches and panel text fields.
pub struct TactusApp {
    /// The workbench state.
    pub wb: Workbench,
    /// The 3D view.
    pub viewport: Viewport,
    /// Panel text fields.
    pub panels: PanelState,
    last_play_step: f64,
}

#[cfg(feature = "gui")]
impl TactusApp {
    /// An app on a database, optionally opening a session.
    pub fn new(models: Vec<PathBuf>, session: Option<&Path>) -> anyhow::Result<TactusApp> {
        let mut wb = Workbench::new(models);
        if let Some(s) = session {
            wb.open_session(s)?;
        }
        let session_path = session.map_or_else(|| "sessions/my-session.json".to_string(), |p| p.display().to_string());
        Ok(TactusApp {
            wb,
            viewport: Viewport::default(),
            panels: PanelState {
                touch_path: String::new(),
                session_path,
                recording_path: "sessions/recording.rrd".into(),
                export_path: "screenshots/view.png".into(),
                sequence_path: String::new(),
            },
            last_play_step: 0.0,
        })
    }

    /// Draws one frame of the whole workbench into `ui`.
    pub fn show(&mut self, ui: &mut egui::Ui) {
        let changed = self.wb.poll();
        let ctx = ui.ctx().clone();
        // Keyboard step-through, unless a text field has focus.
        if ctx.memory(|m| m.focused().is_none()) {
            let (right, left, space) =
                ui.input(|i| (i.key_pressed(egui::Key::ArrowRight), i.key_pressed(egui::Key::ArrowLeft), i.key_pressed(egui::Key::Space)));
            if right {
                self.wb.step_forward();
            }
            if left {
                self.wb.step_back();
            }
            if space {
                self.wb.playing = !self.wb.playing;
            }
        }
        let now = ui.input(|i| i.time);
        if self.wb.playing && now - self.last_play_step > 0.35 {
            self.wb.step_forward();
            self.last_play_step = now;
        }
        egui::Panel::top("top-bar").show(ui, |ui| panels_ui::top_bar_ui(ui, &mut self.wb, &mut self.panels, self.viewport.frame.as_ref()));
        egui::Panel::bottom("status").show(ui, |ui| {
            ui.horizontal(|ui| {
                if self.wb.busy() {
                    ui.spinner();
                }
                ui.label(&self.wb.status);
            });
        });
        egui::Panel::left("left").default_size(330.0).show(ui, |ui| panels_ui::left_panel_ui(ui, &mut self.wb, &mut self.panels));
        egui::Panel::right("right").default_size(330.0).show(ui, |ui| panels_ui::right_panel_ui(ui, &mut self.wb, self.viewport.render_ms));
        egui::CentralPanel::no_frame().show(ui, |ui| self.viewport.ui(ui, &mut self.wb));
        if self.wb.busy() || self.wb.playing || changed {
            ctx.request_repaint_after(std::time::Duration::from_millis(50));
        }
    }
}

#[cfg(feature = "gui")]
impl eframe::App for TactusApp {
    fn ui(&mut self, ui: &mut egui::Ui, _frame: &mut eframe::Frame) {
        self.show(ui);
    }
}

#[cfg(feature = "gui")]
/// Opens the workbench in a window.
pub fn run_native(models: Vec<PathBuf>, session: Option<PathBuf>) -> anyhow::Result<()> {
    let app = TactusApp::new(models, session.as_deref())?;
    let options = eframe::NativeOptions {
        viewport: egui::ViewportBuilder::default().with_inner_size([1500.0, 920.0]).with_title("tactus workbench"),
        renderer: eframe::Renderer::Wgpu,
        ..Default::default()
    };
    eframe::run_native("tactus", options, Box::new(move |_cc| Ok(Box::new(app))))
        .map_err(|e| anyhow::anyhow!("could not open the window: {e}"))
}

/// Applies a named view preset to the workbench.
pub fn apply_view(wb: &mut Workbench, view: &str) -> anyhow::Result<()> {
    let l = &mut wb.layers;
    match view {
        "registration" => {
            *l = state::Layers::default();
            l.candidates = false;
        }
        "candidates" => {
            *l = state::Layers { registered: false, path: false, ..state::Layers::default() };
        }
        "table" => {
            *l = state::Layers {
                table: true,
                candidates: false,
                registered: false,
                path: false,
                touched: false,
                ..state::Layers::default()
            };
            wb.colour_by = state::ColourBy::Mean;
        }
        "step" => *l = state::Layers::default(),
        other => anyhow::bail!("unknown view `{other}` (registration, candidates, table, step)"),
    }
    Ok(())
}

#[cfg(feature = "gui")]
/// A headless harness around the app, rendering through wgpu (lavapipe on machines without a GPU).
pub fn harness(app: TactusApp, size: [u32; 2]) -> egui_kittest::Harness<'static, TactusApp> {
    egui_kittest::Harness::builder()
        .with_size(egui::Vec2::new(size[0] as f32, size[1] as f32))
        .wgpu()
        // A model name or a file path may hold a character the bundled fonts lack: draw a box
        // rather than abort the screenshot.
        .allow_missing_glyphs()
        // The grid's value fields are labelled by the cell beside them, not by accesskit names.
        .with_accessibility_check(false)
        .build_ui_state(|ui, app: &mut TactusApp| app.show(ui), app)
}

#[cfg(feature = "gui")]
/// Renders a session headless to a PNG (`tactus screenshot`).
pub fn screenshot(session: &Path, view: &str, model: Option<&str>, step: Option<usize>, size: [u32; 2], out: &Path) -> anyhow::Result<()> {
    let mut app = TactusApp::new(Vec::new(), None)?;
    app.wb.open_session_blocking(session)?;
    apply_view(&mut app.wb, view)?;
    if let Some(m) = model {
        anyhow::ensure!(app.wb.select_model_by_name(m), "{}: no model named `{m}` in the session's database", session.display());
        app.wb.select_best_search();
    }
    if let Some(s) = step {
        let n = app.wb.current_search().map_or(0, |t| t.steps.len());
        anyhow::ensure!(s < n.max(1), "--step {s}: the search shown has {n} steps");
        app.wb.step = s;
    }
    if model.is_some() {
        app.wb.focus_contact();
    }
    let mut h = harness(app, size);
    h.run_steps(3);
    let img = h.render().map_err(|e| anyhow::anyhow!("headless rendering failed (is mesa-vulkan-drivers installed?): {e}"))?;
    write_png(&img, out)?;
    println!("{}: {}x{}", out.display(), img.width(), img.height());
    Ok(())
}

#[cfg(feature = "gui")]
/// Writes an image as PNG, atomically.
pub fn write_png(img: &image::RgbaImage, out: &Path) -> anyhow::Result<()> {
    let mut bytes = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut bytes), image::ImageFormat::Png).context("encoding the PNG")?;
    crate::io::write_atomic(out, &bytes).map_err(|e| anyhow::anyhow!("{}: {e}", out.display()))
}
