//! `tactus screenshot`: renders the workbench offscreen on the CPU to a PNG.

use std::path::PathBuf;

use clap::Args;

/// Arguments of `tactus screenshot`.
#[derive(Args, Debug)]
pub struct ScreenshotArgs {
    /// The session to show.
    #[arg(long)]
    pub session: PathBuf,
    /// Which view: `registration` (default), `candidates`, `table`, `step`.
    #[arg(long, default_value = "registration")]
    pub view: String,
    /// The model to focus (default: the recognized one).
    #[arg(long)]
    pub model: Option<String>,
    /// The search step to show (step view).
    #[arg(long)]
    pub step: Option<usize>,
    /// Image size `WxH`.
    #[arg(long, default_value = "1280x800")]
    pub size: String,
    /// The PNG to write.
    #[arg(long)]
    pub out: PathBuf,
}

/// Runs `tactus screenshot`.
pub fn run(args: ScreenshotArgs) -> anyhow::Result<()> {
    let (w, h) = args
        .size
        .split_once('x')
        .and_then(|(w, h)| Some((w.parse::<u32>().ok()?, h.parse::<u32>().ok()?)))
        .filter(|(w, h)| (200..=8000).contains(w) && (200..=8000).contains(h))
        .ok_or_else(|| anyhow::anyhow!("--size must be WxH with each side from 200 to 8000 pixels, got `{}`", args.size))?;
    crate::io::refuse_overwriting_input(&args.out, &[&args.session])?;
    render(&args, [w, h])
}

#[cfg(feature = "gui")]
fn render(args: &ScreenshotArgs, size: [u32; 2]) -> anyhow::Result<()> {
    crate::app::screenshot(&args.session, &args.view, args.model.as_deref(), args.step, size, &args.out)
}

/// Without the `gui` feature there is nothing to render with.
#[cfg(not(feature = "gui"))]
fn render(_args: &ScreenshotArgs, _size: [u32; 2]) -> anyhow::Result<()> {
    anyhow::bail!("tactus screenshot: this tactus was built without the `gui` feature (rebuild with default features)")
}
