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
                if s.points.is_empty() {
                    continue;
                }
                let style = ShapeStyle::from(colour).stroke_width(3);
                chart
                    .draw_series(LineSeries::new(s.points.iter().copied(), style))
                    .map_err(|e| anyhow::anyhow!("drawing: {e}"))?
                    .label(s.name)
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], style));
                chart
                    .draw_series(s.points.iter().map(|&p| Circle::new(p, 4, colour.filled())))
                    .map_err(|e| anyhow::anyhow!("drawing: {e}"))?;
            }
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::LowerLeft)
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .label_font(("sans-serif", 15))
                .draw()
                .map_err(|e| anyhow::anyhow!("drawing: {e}"))?;
        }
        root.present().map_err(|e| anyhow::anyhow!("drawing: {e}"))?;
    }
    let img = image::RgbImage::from_raw(w, h, rgb).ok_or_else(|| anyhow::anyhow!("drawing: buffer size"))?;
    let mut png = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)?;
    Ok(png)
}
