//! Line plots as PNG (plotters, with an embedded DejaVu Sans Mono so no system fonts are needed).
use crate::error::{Error, Result};
use plotters::prelude::*;
use std::path::Path;
use std::sync::Once;

/// One named curve.
pub struct Series {
    /// Legend label.
    pub name: String,
    /// Points (x, y).
    pub points: Vec<(f64, f64)>,
    /// Draw dashed-looking thin line (for reference envelopes).
    pub thin: bool,
}

/// A panel of curves.
pub struct Panel {
    /// Title above the panel.
    pub title: String,
    /// x-axis label.
    pub x_label: String,
    /// y-axis label.
    pub y_label: String,
    /// Logarithmic y axis.
    pub log_y: bool,
    /// The curves.
    pub series: Vec<Series>,
}

fn register() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        let _ = plotters::style::register_font(
            "sans-serif",
            FontStyle::Normal,
            include_bytes!("../data/fonts/DejaVuSansMono.ttf"),
        );
    });
}

/// Draws `panels` stacked vertically into a PNG of `width × (height · panels)` pixels.
pub fn plot_png(path: &Path, width: u32, height: u32, panels: &[Panel]) -> Result<()> {
    register();
    let err = |e: String| Error::image(path, e);
    let total_h = height * panels.len().max(1) as u32;
    let mut buf = vec![0u8; (width * total_h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (width, total_h)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
        let areas = root.split_evenly((panels.len().max(1), 1));
        for (panel, area) in panels.iter().zip(areas) {
            draw_panel(&area, panel).map_err(err)?;
        }
        root.present().map_err(|e| err(e.to_string()))?;
    }
    crate::output::write_png_rgb8(path, width, total_h, buf)
}

fn draw_panel(
    area: &DrawingArea<BitMapBackend, plotters::coord::Shift>,
    p: &Panel,
) -> std::result::Result<(), String> {
    let pts = p.series.iter().flat_map(|s| s.points.iter());
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for &(x, y) in pts {
        if !x.is_finite() || !y.is_finite() || (p.log_y && y <= 0.0) {
            continue;
        }
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    if x0 > x1 {
        return Err("nothing to plot".into());
    }
    if x1 <= x0 {
        x1 = x0 + 1.0;
    }
    let colors = [
        RGBColor(31, 119, 180),
        RGBColor(255, 127, 14),
        RGBColor(44, 160, 44),
        RGBColor(214, 39, 40),
        RGBColor(148, 103, 189),
        RGBColor(140, 86, 75),
        RGBColor(227, 119, 194),
        RGBColor(127, 127, 127),
        RGBColor(188, 189, 34),
    ];
    fn e<E: std::fmt::Display>(x: E) -> String {
        x.to_string()
    }
    macro_rules! body {
        ($chart:expr) => {{
            let mut chart = $chart;
            chart
                .configure_mesh()
                .x_desc(p.x_label.as_str())
                .y_desc(p.y_label.as_str())
                .draw()
                .map_err(e)?;
            for (k, s) in p.series.iter().enumerate() {
                let c = colors[k % colors.len()];
                let style = if s.thin {
                    c.stroke_width(1)
                } else {
                    c.stroke_width(2)
                };
                let pts: Vec<(f64, f64)> = s
                    .points
                    .iter()
                    .copied()
                    .filter(|&(x, y)| x.is_finite() && y.is_finite() && (!p.log_y || y > 0.0))
                    .collect();
                chart
                    .draw_series(LineSeries::new(pts, style))
                    .map_err(e)?
                    .label(s.name.clone())
                    .legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 18, y)], c.stroke_width(2))
                    });
            }
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .position(SeriesLabelPosition::UpperRight)
                .draw()
                .map_err(e)?;
        }};
    }
    let mut builder = ChartBuilder::on(area);
    builder
        .caption(p.title.as_str(), ("sans-serif", 18))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(70);
    if p.log_y {
        let (lo, hi) = (y0 * 0.8, y1 * 1.25);
        body!(builder
            .build_cartesian_2d(x0..x1, (lo..hi).log_scale())
            .map_err(e)?);
    } else {
        let pad = 0.05 * (y1 - y0).max(1e-12);
        body!(builder
            .build_cartesian_2d(x0..x1, (y0 - pad)..(y1 + pad))
            .map_err(e)?);
    }
    Ok(())
}

/// A PPM render's convergence plot: mean Y per pass and, when measured, the RMSE against a
/// reference on a log scale (`curve`: pass, mean Y, RMSE or NaN).
pub fn convergence_png(path: &Path, curve: &[(f64, f64, f64)], with_rmse: bool) -> Result<()> {
    let mut panels = vec![Panel {
        title: "PPM: mean Y per pass".into(),
        x_label: "pass".into(),
        y_label: "mean Y".into(),
        log_y: false,
        series: vec![Series {
            name: "mean Y".into(),
            points: curve.iter().map(|c| (c.0, c.1)).collect(),
            thin: false,
        }],
    }];
    if with_rmse {
        panels.push(Panel {
            title: "PPM: RMSE against the reference (log scale)".into(),
            x_label: "pass".into(),
            y_label: "RMSE (linear sRGB)".into(),
            log_y: true,
            series: vec![Series {
                name: "RMSE".into(),
                points: curve.iter().map(|c| (c.0, c.2)).collect(),
                thin: false,
            }],
        });
    }
    plot_png(path, 800, 360, &panels)
}

/// μa(λ) and μs(λ) of each layer (log scale), two panels, into the PNG `path`.
pub fn layer_optics_png(
    path: &Path,
    site: &str,
    layers: &[(String, f64, crate::optics::LayerOptics)],
) -> Result<()> {
    use crate::spectrum::{lambda_nm, Spectrum, N_BINS};
    let series = |f: &dyn Fn(&crate::optics::LayerOptics) -> &Spectrum| {
        layers
            .iter()
            .map(|(name, _, o)| Series {
                name: name.clone(),
                points: (0..N_BINS).map(|b| (lambda_nm(b), f(o)[b])).collect(),
                thin: false,
            })
            .collect()
    };
    let panels = [
        Panel {
            title: format!("{site}: absorption μa(λ)"),
            x_label: "wavelength [nm]".into(),
            y_label: "μa [1/mm]".into(),
            log_y: true,
            series: series(&|o| &o.mu_a),
        },
        Panel {
            title: format!("{site}: scattering μs(λ)"),
            x_label: "wavelength [nm]".into(),
            y_label: "μs [1/mm]".into(),
            log_y: true,
            series: series(&|o| &o.mu_s),
        },
    ];
    plot_png(path, 900, 480, &panels)
}
