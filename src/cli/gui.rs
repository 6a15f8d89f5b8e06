//! `tactus gui`: the interactive workbench; without a display (or with `--headless`) the same
//! pipeline runs headless: it opens the session (or simulates an example touch), recognizes,
//! prints the ranking, renders a screenshot and can save the session.

use std::path::PathBuf;

#[cfg(feature = "gui")]
use anyhow::Context;
use clap::Args;

#[cfg(feature = "gui")]
use crate::app::TactusApp;

/// Arguments of `tactus gui`.
#[derive(Args, Debug)]
pub struct GuiArgs {
    /// Models (default: the bundled meshes).
    #[arg(long, num_args = 1..)]
    pub models: Vec<PathBuf>,
    /// Open a saved session.
    #[arg(long)]
    pub session: Option<PathBuf>,
    /// Run headless even when a display is present.
    #[arg(long)]
    pub headless: bool,
    /// Headless: the model to simulate the example touch on (default: the first).
    #[arg(long)]
    pub example_model: Option<String>,
    /// Headless: the seed of the example touch.
    #[arg(long, default_value_t = 7)]
    pub seed: u64,
    /// Headless: save the resulting session here.
    #[arg(long)]
    pub save: Option<PathBuf>,
    /// Headless: write a screenshot of the workbench here.
    #[arg(long, default_value = "screenshots/headless.png")]
    pub screenshot: PathBuf,
}

/// Runs `tactus gui`.
#[cfg(feature = "gui")]
pub fn run(args: GuiArgs) -> anyhow::Result<()> {
    let has_display = std::env::var_os("DISPLAY").is_some() || std::env::var_os("WAYLAND_DISPLAY").is_some();
    let models = if args.models.is_empty() { super::default_models() } else { args.models.clone() };
    if has_display && !args.headless {
        return crate::app::run_native(models, args.session);
    }
    if !args.headless {
        eprintln!(
            "tactus gui: no display (DISPLAY and WAYLAND_DISPLAY are unset), running headless.\n\
             For the window, run under a display or Xvfb: `xvfb-run -a cargo run -- gui`."
        );
    }
    headless(&args, models)
}

#[cfg(feature = "gui")]
fn headless(args: &GuiArgs, models: Vec<PathBuf>) -> anyhow::Result<()> {
    let mut app = TactusApp::new(Vec::new(), None)?;
    match &args.session {
        Some(s) => app.wb.open_session_blocking(s)?,
        None => {
            app.wb.load_database(models);
            app.wb.wait_idle();
            anyhow::ensure!(!app.wb.models.is_empty(), "{}", app.wb.status);
            if let Some(name) = &args.example_model {
                anyhow::ensure!(app.wb.select_model_by_name(name), "no model named `{name}` in the database");
            }
            app.wb.seed = args.seed;
            app.wb.place_random_touch().map_err(|e| anyhow::anyhow!(e))?;
        }
    }
    if app.wb.recognition.is_none() {
        app.wb.start_recognition().map_err(|e| anyhow::anyhow!(e))?;
        app.wb.wait_idle();
    }
    let r = app.wb.recognition.clone().with_context(|| app.wb.status.clone())?;
    print!("{}", super::recognize::recognition_table("touch", &r));
    if let Some(t) = &app.wb.truth {
        println!(
            "simulated on {} at [{:.2}, {:.2}, {:.2}] (model frame)",
            t.model, t.contact_model[0], t.contact_model[1], t.contact_model[2]
        );
    }
    if let Some(path) = &args.save {
        app.wb.save_session(path)?;
        println!("session saved to {}", path.display());
    }
    app.wb.focus_contact();
    let mut h = crate::app::harness(app, [1400, 860]);
    h.run_steps(3);
    let img = h.render().map_err(|e| anyhow::anyhow!("headless rendering failed (is mesa-vulkan-drivers installed?): {e}"))?;
    crate::app::write_png(&img, &args.screenshot)?;
    println!("screenshot: {}", args.screenshot.display());
    Ok(())
}

/// Without the `gui` feature there is no workbench.
#[cfg(not(feature = "gui"))]
pub fn run(_args: GuiArgs) -> anyhow::Result<()> {
    anyhow::bail!("tactus gui: this tactus was built without the `gui` feature (rebuild with default features)")
}
