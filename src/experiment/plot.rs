//! Figures of the studies, drawn with plotters into memory and encoded as PNG (written by the
//! caller, atomically). The font is egui's bundled Ubuntu Light, so a figure looks the same on
//! every machine and needs no system fonts.

use plotters::prelude::*;

/// One line of a panel: `(x, rate)` points, rates in [0, 1].
pub struct Series {
    /// Legend text.
    pub name: &'static str,
    /// The points, in x order.
    pub points: Vec<(f64, f64)>,
}

/// One panel: an x axis and its lines.
pub struct Panel {
    /// The x axis's title.
    pub x_label: String,
    /// The lines.
    pub series: Vec<Series>,
}

const COLOURS: [RGBColor; 4] = [RGBColor(31, 119, 180), RGBColor(44, 160, 44), RGBColor(214, 39, 40), RGBColor(148, 103, 189)];

fn register_font() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        // The bytes are a valid TrueType font compiled into the binary; a failure here would be
        // a broken build, and text would then simply not be drawn.
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, epaint_default_fonts::UBUNTU_LIGHT);
    });
}

/// Draws one line of a chart: the line, its legend entry and a dot at each point.
fn draw_line<'a, DB, X, Y>(
    chart: &mut ChartContext<'a, DB, Cartesian2d<X, Y>>,
    name: &str,
    points: &[(f64, f64)],
    colour: &'a RGBColor,
) -> anyhow::Result<()>
where
    DB: DrawingBackend + 'a,
    X: Ranged<ValueType = f64>,
    Y: Ranged<ValueType = f64>,
{
    let style = ShapeStyle::from(colour).stroke_width(3);
    chart
        .draw_series(LineSeries::new(points.iter().copied(), style))
        .map_err(|e| anyhow::anyhow!("drawing: {e}"))?
        .label(name)
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], style));
    chart.draw_series(points.iter().map(|&p| Circle::new(p, 4, colour.filled()))).map_err(|e| anyhow::anyhow!("drawing: {e}"))?;
    Ok(())
}

/// Draws a chart's legend box at `position`.
fn draw_legend<'a, DB, X, Y>(chart: &mut ChartContext<'a, DB, Cartesian2d<X, Y>>, position: SeriesLabelPosition) -> anyhow::Result<()>
where
    DB: DrawingBackend + 'a,
    X: Ranged<ValueType = f64>,
    Y: Ranged<ValueType = f64>,
{
    chart
        .configure_series_labels()
        .position(position)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 15))
        .draw()
        .map_err(|e| anyhow::anyhow!("drawing: {e}"))
}

/// The PNG bytes of a `w × h` RGB buffer.
fn encode_png(w: u32, h: u32, rgb: Vec<u8>) -> anyhow::Result<Vec<u8>> {
    let img = image::RgbImage::from_raw(w, h, rgb).ok_or_else(|| anyhow::anyhow!("drawing: buffer size"))?;
    let mut png = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)?;
    Ok(png)
}

/// Width and height of a figure, pixels.
pub const SIZE: (u32, u32) = (1200, 900);

/// Draws up to four rate panels (two by two) under `title` and returns the PNG bytes.
pub fn rates_png(title: &str, panels: &[Panel]) -> anyhow::Result<Vec<u8>> {
    register_font();
    let (w, h) = SIZE;
    let mut rgb = vec![255u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| anyhow::anyhow!("drawing: {e}"))?;
        let root = root.titled(title, ("sans-serif", 28)).map_err(|e| anyhow::anyhow!("drawing: {e}"))?;
        let areas = root.split_evenly((2, 2));
        for (area, panel) in areas.iter().zip(panels) {
            let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
            for s in &panel.series {
                for &(x, _) in &s.points {
                    lo = lo.min(x);
                    hi = hi.max(x);
                }
            }
            if !lo.is_finite() {
                continue;
            }
            let pad = ((hi - lo) * 0.05).max(1e-3);
            let mut chart = ChartBuilder::on(area)
                .margin(18)
                .x_label_area_size(45)
                .y_label_area_size(55)
                .build_cartesian_2d((lo - pad)..(hi + pad), 0.0f64..1.02)
                .map_err(|e| anyhow::anyhow!("drawing: {e}"))?;
            chart
                .configure_mesh()
                .x_desc(panel.x_label.as_str())
                .y_desc("rate")
                .x_label_formatter(&|v| {
                    let t = format!("{v:.2}");
                    t.trim_end_matches('0').trim_end_matches('.').to_string()
                })
                .y_label_formatter(&|v| format!("{:.0}%", 100.0 * v))
                .label_style(("sans-serif", 16))
                .axis_desc_style(("sans-serif", 18))
                .light_line_style(RGBColor(235, 235, 235))
                .draw()
                .map_err(|e| anyhow::anyhow!("drawing: {e}"))?;
            for (s, colour) in panel.series.iter().zip(COLOURS.iter().cycle()) {
                if !s.points.is_empty() {
                    draw_line(&mut chart, s.name, &s.points, colour)?;
                }
            }
            draw_legend(&mut chart, SeriesLabelPosition::LowerLeft)?;
        }
        root.present().map_err(|e| anyhow::anyhow!("drawing: {e}"))?;
    }
    encode_png(w, h, rgb)
}

/// One database of the scaling figure ([`scaling_png`]).
#[derive(Clone, Copy, Debug)]
pub struct ScalingPoint {
    /// Models in the database.
    pub models: f64,
    /// Seconds per touch, median.
    pub median_s: f64,
    /// Seconds per touch, 90th percentile.
    pub p90_s: f64,
    /// Seconds per touch, mean (with the median, since the times are bimodal: touches answered
    /// in the first passes and those that run the last-resort scan).
    pub mean_s: f64,
    /// The touches answered without the last-resort scan: how many, their median seconds.
    pub first_pass: (usize, Option<f64>),
    /// The touches that ran the last-resort scan: how many, their median seconds.
    pub scanned: (usize, Option<f64>),
    /// Seconds to load the database.
    pub load_s: f64,
    /// Peak resident memory, MB.
    pub peak_mb: f64,
    /// Share of the touches named right.
    pub top1: f64,
    /// Touches recognized.
    pub touches: f64,
}

/// One panel of the scaling figure: its y label and its named series of (models, value).
type ScalingPanel<'a> = (&'a str, Vec<(&'a str, Vec<(f64, f64)>)>);

/// Two panels against the number of models (log scales): seconds per touch (the mean, the
/// medians of the touches answered without and with the last-resort scan) and load seconds;
/// peak resident memory. Returns the PNG bytes.
pub fn scaling_png(title: &str, points: &[ScalingPoint]) -> anyhow::Result<Vec<u8>> {
    register_font();
    let (w, h) = (1200u32, 600u32);
    let mut rgb = vec![255u8; (w * h * 3) as usize];
    let draw_err = |e: &dyn std::fmt::Display| anyhow::anyhow!("drawing: {e}");
    {
        let root = BitMapBackend::with_buffer(&mut rgb, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| draw_err(&e))?;
        let root = root.titled(title, ("sans-serif", 28)).map_err(|e| draw_err(&e))?;
        let areas = root.split_evenly((1, 2));
        let xs = points.iter().map(|p| p.models).filter(|x| *x > 0.0);
        let (xlo, xhi) = xs.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| (a.min(x), b.max(x)));
        anyhow::ensure!(xlo.is_finite(), "no database to plot");
        let xr = (xlo / 1.3)..(xhi * 1.3);
        let panels: [ScalingPanel; 2] = [
            (
                "seconds",
                vec![
                    ("per touch, mean", points.iter().map(|p| (p.models, p.mean_s)).collect()),
                    ("answered without the scan, median", points.iter().filter_map(|p| Some((p.models, p.first_pass.1?))).collect()),
                    ("with the last-resort scan, median", points.iter().filter_map(|p| Some((p.models, p.scanned.1?))).collect()),
                    ("loading the database", points.iter().map(|p| (p.models, p.load_s)).collect()),
                ],
            ),
            ("peak resident memory, MB", vec![("peak resident memory", points.iter().map(|p| (p.models, p.peak_mb)).collect())]),
        ];
        for (area, (y_label, series)) in areas.iter().zip(panels) {
            let ys = series.iter().flat_map(|s| s.1.iter().map(|p| p.1)).filter(|y| *y > 0.0);
            let (ylo, yhi) = ys.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), y| (a.min(y), b.max(y)));
            if !ylo.is_finite() {
                continue;
            }
            let mut chart = ChartBuilder::on(area)
                .margin(18)
                .x_label_area_size(45)
                .y_label_area_size(65)
                .build_cartesian_2d(xr.clone().log_scale(), ((ylo / 2.0)..(yhi * 2.0)).log_scale())
                .map_err(|e| draw_err(&e))?;
            chart
                .configure_mesh()
                .x_desc("models in the database")
                .y_desc(y_label)
                .x_label_formatter(&|v| format!("{v:.0}"))
                .y_label_formatter(&|v| if *v >= 10.0 { format!("{v:.0}") } else { format!("{v:.2}") })
                .label_style(("sans-serif", 16))
                .axis_desc_style(("sans-serif", 18))
                .light_line_style(RGBColor(235, 235, 235))
                .draw()
                .map_err(|e| draw_err(&e))?;
            for ((name, pts), colour) in series.iter().zip(COLOURS.iter().cycle()) {
                // Log axes: only positive values can be drawn.
                let pts: Vec<(f64, f64)> = pts.iter().copied().filter(|p| p.0 > 0.0 && p.1 > 0.0).collect();
                draw_line(&mut chart, name, &pts, colour)?;
            }
            draw_legend(&mut chart, SeriesLabelPosition::UpperLeft)?;
        }
        root.present().map_err(|e| draw_err(&e))?;
    }
    encode_png(w, h, rgb)
}
