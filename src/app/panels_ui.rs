//! The workbench's side panels: database, touch, recognition (left); layers, step-through and
//! plots (right); the session bar (top).

use egui::{Color32, RichText};
use egui_plot::{Line, Plot, PlotPoints, Points};

use super::state::{ColourBy, Workbench};
use crate::recognition::ModelStatus;
use crate::trace::StepKind;

/// Text fields kept between frames.
#[derive(Default)]
pub struct PanelState {
    /// Path typed in the "load touch" field.
    pub touch_path: String,
    /// Path typed in the session field.
    pub session_path: String,
    /// Where recordings go.
    pub recording_path: String,
    /// Where "export view" writes.
    pub export_path: String,
    /// Path typed in the sequence's "add touch file" field.
    pub sequence_path: String,
}

/// The top bar: session open/save, Rerun recording, view export.
pub fn top_bar_ui(ui: &mut egui::Ui, wb: &mut Workbench, ps: &mut PanelState, frame: Option<&super::raster::Frame>) {
    ui.horizontal(|ui| {
        ui.label(RichText::new("tactus").strong());
        ui.separator();
        ui.label("session");
        ui.add(egui::TextEdit::singleline(&mut ps.session_path).desired_width(220.0));
        if ui.button("Save session").clicked() {
            let p = std::path::PathBuf::from(&ps.session_path);
            if let Err(e) = wb.save_session(&p) {
                wb.status = format!("error: {e}");
            }
        }
        if ui.button("Open session").clicked() {
            let p = std::path::PathBuf::from(&ps.session_path);
            if let Err(e) = wb.open_session(&p) {
                wb.status = format!("error: {e}");
            }
        }
        ui.separator();
        let was = wb.record_rerun;
        ui.checkbox(&mut wb.record_rerun, "Record to Rerun");
        ui.add(egui::TextEdit::singleline(&mut ps.recording_path).desired_width(160.0));
        if wb.record_rerun && !was {
            match crate::rerun_log::Logger::from_args(Some(std::path::Path::new(&ps.recording_path)), None, "tactus workbench") {
                Ok(mut l) => {
                    l.log_models(&wb.models);
                    wb.recorder = Some(l);
                    wb.status = format!("recording to {}", ps.recording_path);
                }
                Err(e) => {
                    wb.record_rerun = false;
                    wb.status = format!("error: {e}");
                }
            }
        }
        if ui.button("Save recording").clicked() {
            match wb.recorder.take() {
                Some(l) => match l.finish() {
                    Ok(()) => wb.status = format!("recording saved to {}", ps.recording_path),
                    Err(e) => wb.status = format!("error: {e}"),
                },
                None => wb.status = "nothing recorded: tick \"Record to Rerun\" first".into(),
            }
            wb.record_rerun = false;
        }
        ui.separator();
        ui.add(egui::TextEdit::singleline(&mut ps.export_path).desired_width(160.0));
        if ui.button("Export view").clicked() {
            match frame {
                Some(f) => match export_png(f, std::path::Path::new(&ps.export_path)) {
                    Ok(()) => wb.status = format!("view exported to {}", ps.export_path),
                    Err(e) => wb.status = format!("error: {e}"),
                },
                None => wb.status = "nothing rendered yet".into(),
            }
        }
    });
}

/// Writes a rendered frame as PNG, atomically.
pub fn export_png(frame: &super::raster::Frame, path: &std::path::Path) -> anyhow::Result<()> {
    let mut img = image::RgbaImage::new(frame.size[0] as u32, frame.size[1] as u32);
    for (i, px) in frame.color.iter().enumerate() {
        img.put_pixel((i % frame.size[0]) as u32, (i / frame.size[0]) as u32, image::Rgba(*px));
    }
    let mut bytes = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut bytes), image::ImageFormat::Png)?;
    crate::io::write_atomic(path, &bytes).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))
}

/// The left panel: the database, the touch and the recognition.
pub fn left_panel_ui(ui: &mut egui::Ui, wb: &mut Workbench, ps: &mut PanelState) {
    egui::ScrollArea::vertical().show(ui, |ui| {
        // The answers first: what the touches say is the first thing one sees.
        sequence_ui(ui, wb, ps);
        answer_ui(ui, wb);
        ui.separator();
        ui.heading("Database");
        if let Some(job) = &wb.loading {
            ui.horizontal(|ui| {
                ui.spinner();
                ui.label(&job.label);
            });
        }
        let names: Vec<(String, &'static str, usize)> =
            wb.models.iter().map(|m| (m.name.clone(), m.kind(), m.table.entries.len())).collect();
        for (i, (name, kind, n)) in names.iter().enumerate() {
            if ui.selectable_label(wb.model == i, format!("{name}  ({kind}, {n} table entries)")).clicked() {
                wb.select_model(i);
            }
        }
        ui.horizontal(|ui| {
            ui.label("colour by");
            egui::ComboBox::from_id_salt("colour-by").selected_text(wb.colour_by.label()).show_ui(ui, |ui| {
                for c in ColourBy::ALL {
                    ui.selectable_value(&mut wb.colour_by, c, c.label());
                }
            });
            if ui.button("Fit view").clicked() {
                wb.fit_pending = true;
            }
            if ui.button("Reset view").clicked() {
                wb.camera.reset();
            }
            if ui.button("Focus touch").clicked() {
                wb.focus_contact();
            }
        });
        ui.separator();
        ui.heading("Touch");
        ui.label("Click on the model to place a simulated touch there.");
        egui::Grid::new("touch-grid").num_columns(2).show(ui, |ui| {
            ui.label("points per curve");
            ui.add(egui::DragValue::new(&mut wb.simulate.n_points).range(5..=201));
            ui.end_row();
            ui.label("spacing, mm");
            ui.add(egui::DragValue::new(&mut wb.simulate.spacing_mm).range(0.001..=20.0).speed(0.05));
            ui.end_row();
            ui.label("plane angle, °");
            ui.add(egui::DragValue::new(&mut wb.simulate.plane_angle_deg).range(5.0..=88.0));
            ui.end_row();
            ui.label("noise, mm");
            ui.add(egui::DragValue::new(&mut wb.simulate.noise_mm).range(0.0..=5.0).speed(0.01));
            ui.end_row();
            ui.label("seed");
            ui.add(egui::DragValue::new(&mut wb.seed));
            ui.end_row();
        });
        if wb.simulate.n_points.is_multiple_of(2) {
            wb.simulate.n_points += 1;
        }
        if ui.button("Random touch").clicked()
            && let Err(e) = wb.place_random_touch()
        {
            wb.status = format!("error: {e}");
        }
        ui.horizontal(|ui| {
            ui.add(egui::TextEdit::singleline(&mut ps.touch_path).hint_text("touch.json").desired_width(170.0));
            if ui.button("Load touch").clicked() {
                let p = std::path::PathBuf::from(&ps.touch_path);
                if let Err(e) = wb.load_touch(&p) {
                    wb.status = format!("error: {e}");
                }
            }
        });
        match (&wb.touch, &wb.truth) {
            (Some(t), Some(truth)) => {
                ui.label(format!("touch: {} points, simulated on {}", t.n_points(), truth.model));
            }
            (Some(t), None) => {
                ui.label(format!("touch: {} points (no truth)", t.n_points()));
            }
            _ => {
                ui.label("no touch yet");
            }
        }
        ui.separator();
        ui.heading("Recognition");
        ui.horizontal(|ui| {
            let can = wb.touch.is_some() && wb.recognizing.is_none() && wb.loading.is_none();
            if ui.add_enabled(can, egui::Button::new("Recognize")).clicked()
                && let Err(e) = wb.start_recognition()
            {
                wb.status = format!("error: {e}");
            }
            if wb.recognizing.is_some() && ui.button("Cancel").clicked() {
                wb.cancel_recognition();
            }
        });
        if let Some(job) = &wb.recognizing {
            ui.add(egui::ProgressBar::new(job.fraction()).show_percentage());
        }
        egui::ComboBox::from_id_salt("sides").selected_text(format!("{:?}", wb.params.sides)).show_ui(ui, |ui| {
            ui.selectable_value(&mut wb.params.sides, crate::recognition::Sides::Both, "Both sides");
            ui.selectable_value(&mut wb.params.sides, crate::recognition::Sides::Convex, "Convex side (method)");
        });
        egui::Grid::new("params-grid").num_columns(2).show(ui, |ui| {
            ui.label("τ, 1/mm");
            ui.add(egui::DragValue::new(&mut wb.params.lookup.tolerance).range(0.0001..=1.0).speed(0.0005));
            ui.end_row();
            ui.label("max candidates");
            ui.add(egui::DragValue::new(&mut wb.params.lookup.max_candidates).range(0..=500));
            ui.end_row();
            ui.label("refine");
            ui.checkbox(&mut wb.params.search.refine, "");
            ui.end_row();
        });
        ui.horizontal(|ui| {
            let can = wb.matrix_job.is_none() && wb.loading.is_none() && !wb.models.is_empty();
            if ui
                .add_enabled(can, egui::Button::new("Error matrix"))
                .on_hover_text("one simulated touch per model, each recognized against all")
                .clicked()
                && let Err(e) = wb.start_error_matrix()
            {
                wb.status = format!("error: {e}");
            }
            if let Some(job) = &wb.matrix_job {
                ui.add(egui::ProgressBar::new(job.fraction()).show_percentage());
                if ui.button("Stop").clicked() {
                    job.progress.cancel.store(true, std::sync::atomic::Ordering::Relaxed);
                }
            }
        });
        if let Some(trials) = wb.matrix.clone() {
            egui::CollapsingHeader::new("error matrix, mm (rows: models, columns: touched)").default_open(true).show(ui, |ui| {
                egui::ScrollArea::horizontal().id_salt("matrix-scroll").show(ui, |ui| {
                    egui::Grid::new("matrix").striped(true).show(ui, |ui| {
                        ui.label("");
                        for t in trials.iter() {
                            ui.label(RichText::new(&t.truth.model).small());
                        }
                        ui.end_row();
                        for m in wb.models.iter() {
                            ui.label(RichText::new(&m.name).small());
                            for t in trials.iter() {
                                let err = t.recognition.model(&m.name).and_then(|r| r.error());
                                let best = t.recognition.models.first().is_some_and(|b| b.name == m.name);
                                let text = err.map_or("NC".to_string(), |e| format!("{e:.3}"));
                                let text = if best {
                                    RichText::new(text).strong().color(Color32::LIGHT_GREEN)
                                } else {
                                    RichText::new(text).small()
                                };
                                ui.label(text);
                            }
                            ui.end_row();
                        }
                    });
                });
                let ok = trials.iter().filter(|t| t.correct()).count();
                ui.label(format!("{ok}/{} touches recognized", trials.len()));
            });
        }
    });
}

/// The single touch's answer, its verdict and the ranking.
fn answer_ui(ui: &mut egui::Ui, wb: &mut Workbench) {
    if let Some(r) = wb.recognition.clone() {
        let e = &r.estimates[0];
        ui.label(format!("k1 = {:.4}, k2 = {:.4} 1/mm (σ {:.4})", e.k1, e.k2, e.curvature_sigma));
        let answer = match &r.recognized {
            Some(name) => RichText::new(format!("recognized: {name} (confidence {:.2})", r.confidence)).strong(),
            None => RichText::new(format!("unknown (confidence {:.2})", r.confidence)).strong().color(Color32::from_rgb(255, 170, 60)),
        };
        ui.label(answer);
        for line in r.verdict() {
            ui.label(line);
        }
        egui::Grid::new("ranking").striped(true).num_columns(4).show(ui, |ui| {
            ui.label("model");
            ui.label("error, mm");
            ui.label("cand.");
            ui.label("s");
            ui.end_row();
            for m in &r.models {
                let truth_here = wb.truth.as_ref().is_some_and(|t| t.model == m.name);
                let name = if truth_here { RichText::new(&m.name).color(Color32::LIGHT_GREEN) } else { RichText::new(&m.name) };
                if ui.selectable_label(wb.shown_model().is_some_and(|s| s.name == m.name), name).clicked() {
                    wb.select_model_by_name(&m.name);
                }
                let error = ui.label(match (m.status, m.error()) {
                    (_, Some(e)) => format!("{e:.4}"),
                    _ if m.left_out_by_budget() => "budget".into(),
                    (ModelStatus::NoCandidates, None) => "NC".into(),
                    _ => "—".into(),
                });
                if let Some(w) = m.whiteness {
                    error.on_hover_text(format!(
                        "residuals along the curves: whiteness {w:.2} (1 = like independent noise, lower = a smooth misfit)"
                    ));
                }
                let screened = if m.over_budget > 0 {
                    "candidates screened; the screening budget left this model's others unscreened for nearer ones (or, by height rings, better-matching ones) elsewhere in the database"
                } else {
                    "candidates looked up and screened"
                };
                let cut = match m.cut_by_bound {
                    0 => String::new(),
                    k => format!("; {k} of them cut by the bound across the database (placed nowhere near the best fit so far: neither refined nor searched)"),
                };
                ui.label(m.candidates_text()).on_hover_text(format!("{screened}{cut}"));
                ui.label(format!("{:.2}", m.lookup_secs + m.screening_secs + m.search_secs)).on_hover_text(format!(
                    "lookup {:.3} s, screening {:.3} s, local searches {:.3} s; {} distance queries; its results hold {:.1} kB",
                    m.lookup_secs,
                    m.screening_secs,
                    m.search_secs,
                    m.evaluations(),
                    m.memory().total() as f64 / 1024.0
                ));
                ui.end_row();
            }
        });
    }
}

/// The touch sequence: touches on one still object, the joint answer after each, the
/// hypotheses' scores, and the proposed next touch.
fn sequence_ui(ui: &mut egui::Ui, wb: &mut Workbench, ps: &mut PanelState) {
    ui.heading("Touch sequence");
    ui.checkbox(&mut wb.click_adds_to_sequence, "clicks on the model add to the sequence (one still object)");
    ui.horizontal(|ui| {
        let idle = wb.sequence.job.is_none() && wb.loading.is_none();
        if ui.add_enabled(idle, egui::Button::new("Add random touch")).clicked()
            && let Err(e) = wb.add_sequence_touch_at(None)
        {
            wb.status = format!("error: {e}");
        }
        let can_take = idle && wb.sequence.proposal.as_ref().is_some_and(|p| p.next.is_some()) && wb.sequence.truth.is_some();
        if ui
            .add_enabled(can_take, egui::Button::new("Take proposed touch"))
            .on_hover_text("simulate the next touch where the proposal points")
            .clicked()
            && let Err(e) = wb.take_proposal()
        {
            wb.status = format!("error: {e}");
        }
        if !wb.sequence.touches.is_empty() && ui.button("Clear").clicked() {
            wb.clear_sequence();
        }
    });
    ui.horizontal(|ui| {
        ui.add(egui::TextEdit::singleline(&mut ps.sequence_path).hint_text("t1.json").desired_width(170.0));
        if ui.button("Add touch file").clicked() {
            let p = std::path::PathBuf::from(&ps.sequence_path);
            if let Err(e) = wb.add_sequence_touch_file(&p) {
                wb.status = format!("error: {e}");
            }
        }
    });
    if let Some(job) = &wb.sequence.job {
        ui.horizontal(|ui| {
            ui.spinner();
            ui.label(&job.label);
        });
    }
    if wb.sequence.touches.is_empty() {
        return;
    }
    let prefixes = wb.sequence.prefixes.clone();
    if let Some(j) = prefixes.last() {
        let answer = match &j.recognized {
            Some(name) => RichText::new(format!("after {} touches: {name} (confidence {:.3})", j.touches, j.confidence)).strong(),
            None => RichText::new(format!("after {} touches: unknown (confidence {:.3})", j.touches, j.confidence))
                .strong()
                .color(Color32::from_rgb(255, 170, 60)),
        };
        ui.label(answer);
        for line in j.verdict().iter().skip(1) {
            ui.label(line);
        }
    }
    // The hypotheses' scores after each touch: fit ratio and probability per model.
    if !prefixes.is_empty() {
        let names: Vec<String> = prefixes.last().map(|j| j.models.iter().map(|m| m.name.clone()).collect()).unwrap_or_default();
        egui::Grid::new("sequence-scores").striped(true).show(ui, |ui| {
            ui.label("model");
            for j in &prefixes {
                ui.label(format!("after {}", j.touches)).on_hover_text("fit ratio (× noise floor) and probability");
            }
            ui.end_row();
            for name in &names {
                let truth_here = wb.sequence.truth.as_ref().is_some_and(|t| &t.model == name);
                let label = if truth_here { RichText::new(name).color(Color32::LIGHT_GREEN) } else { RichText::new(name) };
                if ui.selectable_label(wb.shown_model().is_some_and(|s| &s.name == name), label).clicked() {
                    wb.select_model_by_name(name);
                }
                for j in &prefixes {
                    match j.model(name).and_then(|m| Some((m.fit_ratio()?, m.confidence))) {
                        Some((z, p)) => ui.label(format!("{z:.2}× · {p:.2}")),
                        None => ui.label("—"),
                    };
                }
                ui.end_row();
            }
            ui.label("decided");
            for j in &prefixes {
                ui.label(if j.decided { "yes" } else { "no" });
            }
            ui.end_row();
        });
    }
    if let Some(p) = &wb.sequence.proposal {
        ui.label(RichText::new(p.summary()).color(Color32::from_rgb(255, 120, 220)));
    }
}

/// The right panel: layers, step-through and plots.
pub fn right_panel_ui(ui: &mut egui::Ui, wb: &mut Workbench, render_ms: f64) {
    egui::ScrollArea::vertical().show(ui, |ui| {
        ui.heading("Layers");
        let l = &mut wb.layers;
        ui.checkbox(&mut l.model, "model");
        ui.checkbox(&mut l.table, "table vertices");
        ui.checkbox(&mut l.candidates, "candidates");
        ui.checkbox(&mut l.touched, "data curves as touched");
        ui.checkbox(&mut l.registered, "registered curves");
        ui.checkbox(&mut l.path, "descent path");
        ui.checkbox(&mut l.contact, "contact (estimated, true)");
        ui.checkbox(&mut l.axes, "axes and scale bar");
        ui.separator();
        ui.heading("Step-through");
        let n_searches = wb.model_result().map_or(0, |m| m.searches.len());
        if n_searches == 0 {
            ui.label("Run a recognition to step through its searches.");
            return;
        }
        let mut search = wb.search;
        egui::ComboBox::from_id_salt("search").selected_text(format!("search #{search}")).show_ui(ui, |ui| {
            if let Some(m) = wb.model_result() {
                for (i, s) in m.searches.iter().enumerate() {
                    let best = m.best_search == Some(i);
                    let start = match (s.from_screened, s.contended) {
                        (true, _) => ", from the screened pose",
                        (false, true) => ", from the site",
                        (false, false) => "",
                    };
                    ui.selectable_value(
                        &mut search,
                        i,
                        format!(
                            "#{i}: candidate {}{start}, ε {:.4} mm, {} steps{}",
                            s.candidate_rank,
                            s.registration.error,
                            s.steps.len(),
                            if best { " (best)" } else { "" }
                        ),
                    );
                }
            }
        });
        if search != wb.search {
            wb.select_search(search);
        }
        let n_steps = wb.current_search().map_or(0, |s| s.steps.len());
        ui.horizontal(|ui| {
            if ui.button("|<").on_hover_text("first step").clicked() {
                wb.step = 0;
            }
            if ui.button("< Back").clicked() {
                wb.step_back();
            }
            if ui.button(if wb.playing { "Pause" } else { "Play" }).clicked() {
                wb.playing = !wb.playing;
            }
            if ui.button("Step >").clicked() {
                wb.step_forward();
            }
            if ui.button(">|").on_hover_text("last step").clicked() {
                wb.step = n_steps.saturating_sub(1);
            }
        });
        let mut step = wb.step;
        ui.add(egui::Slider::new(&mut step, 0..=n_steps.saturating_sub(1)).text("step"));
        wb.step = step;
        if let Some(st) = wb.current_step() {
            ui.label(format!(
                "{:?}: ε = {:.5} mm, θ = {:.1}°, {} distance queries",
                st.kind,
                st.error,
                st.theta.to_degrees(),
                st.evaluations
            ));
        }
        ui.label("keys: left/right arrows step, space plays");
        ui.separator();
        ui.label("error along the search");
        if let Some(s) = wb.current_search() {
            let pts: Vec<[f64; 2]> = s.steps.iter().enumerate().map(|(i, st)| [i as f64, st.error]).collect();
            let cur = wb.step.min(pts.len().saturating_sub(1));
            let cur_pt = pts.get(cur).copied();
            Plot::new("error-plot").height(140.0).allow_scroll(false).show(ui, |p| {
                p.line(Line::new("ε", PlotPoints::from(pts)));
                if let Some(c) = cur_pt {
                    p.points(Points::new("current", vec![c]).radius(4.0).color(Color32::RED));
                }
            });
        }
        ui.label("error against the rotation at this step");
        if let Some(st) = wb.current_step() {
            if st.theta_profile.is_empty() {
                // An empty plot would read as a search that found nothing.
                ui.label(no_rotation_search(st.kind, wb.current_search().is_some_and(|s| s.from_screened)));
            } else {
                let pts: Vec<[f64; 2]> = st.theta_profile.iter().map(|(t, e)| [t.to_degrees(), *e]).collect();
                Plot::new("theta-plot").height(140.0).allow_scroll(false).show(ui, |p| {
                    p.points(Points::new("ε(θ)", pts).radius(2.0));
                });
            }
        }
        ui.separator();
        ui.label(format!("viewport render: {render_ms:.1} ms"));
    });
}

/// What the rotation plot says at a step that searched no rotation.
pub fn no_rotation_search(kind: StepKind, from_screened: bool) -> &'static str {
    match kind {
        StepKind::Refine => "none: the rigid refinement moves the whole pose at once, without a rotation search",
        StepKind::Start if from_screened => {
            "none: this search started from its candidate's best screened pose (a model out of contention, or the scan)"
        }
        StepKind::Start | StepKind::Descent => "none: this step searched no rotation",
        StepKind::Measured => "none: this step measured the same pose again by the closest point on the model's domain",
    }
}
