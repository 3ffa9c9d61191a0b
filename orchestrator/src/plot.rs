//! Figures: every run's error plot, the paper's `rho^2 pbar` figure, a sweep's plot.
//! SVG and PNG, drawn with plotters; text uses the embedded DejaVu Sans, so nothing outside
//! the build is needed.

use anyhow::{anyhow, Result};
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::Path;
use std::sync::Once;

fn fonts() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        let _ = plotters::style::register_font(
            "sans-serif",
            FontStyle::Normal,
            dejavu::sans::regular(),
        );
        let _ = plotters::style::register_font("sans-serif", FontStyle::Bold, dejavu::sans::bold());
    });
}

/// A line of a figure.
pub struct Series {
    pub label: String,
    pub points: Vec<(f64, f64)>,
    pub color: RGBColor,
    pub dashed: bool,
    pub markers: bool,
}

/// A figure: title, axis labels, log or linear y, and its series.
pub struct Figure {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub log_y: bool,
    pub series: Vec<Series>,
    /// Extra lines of legend text (adversaries, crashed nodes).
    pub notes: Vec<String>,
    /// A horizontal reference line `(y, label)`.
    pub hline: Option<(f64, String)>,
}

/// Colours by index (levels, `m`): a fixed, colour-blind-friendly palette.
pub fn palette(i: usize) -> RGBColor {
    const P: [RGBColor; 8] = [
        RGBColor(0, 114, 178),
        RGBColor(230, 159, 0),
        RGBColor(0, 158, 115),
        RGBColor(204, 121, 167),
        RGBColor(86, 180, 233),
        RGBColor(213, 94, 0),
        RGBColor(240, 228, 66),
        RGBColor(0, 0, 0),
    ];
    P[i % P.len()]
}

fn bounds(fig: &Figure) -> (f64, f64, f64, f64) {
    let mut xs = (f64::INFINITY, f64::NEG_INFINITY);
    let mut ys = (f64::INFINITY, f64::NEG_INFINITY);
    for s in &fig.series {
        for &(x, y) in &s.points {
            if x.is_finite() && y.is_finite() && (!fig.log_y || y > 0.0) {
                xs = (xs.0.min(x), xs.1.max(x));
                ys = (ys.0.min(y), ys.1.max(y));
            }
        }
    }
    if let Some((y, _)) = fig.hline {
        ys = (ys.0.min(y), ys.1.max(y));
    }
    if !xs.0.is_finite() {
        xs = (0.0, 1.0);
    }
    if !ys.0.is_finite() {
        ys = if fig.log_y { (1e-16, 1.0) } else { (0.0, 1.0) };
    }
    if xs.1 <= xs.0 {
        xs.1 = xs.0 + 1.0;
    }
    if fig.log_y {
        ys = (ys.0.max(1e-300) / 3.0, ys.1 * 3.0);
    } else {
        let pad = (ys.1 - ys.0).abs().max(1e-12) * 0.05;
        ys = (ys.0 - pad, ys.1 + pad);
    }
    (xs.0, xs.1, ys.0, ys.1)
}

fn draw<DB: DrawingBackend>(root: DrawingArea<DB, Shift>, fig: &Figure) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let err = |e: DrawingAreaErrorKind<DB::ErrorType>| anyhow!("drawing: {e:?}");
    root.fill(&WHITE).map_err(err)?;
    let (x0, x1, y0, y1) = bounds(fig);
    let mut builder = ChartBuilder::on(&root);
    builder
        .caption(&fig.title, ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(44)
        .y_label_area_size(72);
    macro_rules! body {
        ($chart:expr) => {{
            let mut chart = $chart;
            let wide = (x1 - x0) > 20.0;
            let xfmt = move |x: &f64| {
                if wide {
                    format!("{x:.0}")
                } else {
                    format!("{x:.2}")
                }
            };
            let log = fig.log_y;
            let yfmt = move |y: &f64| {
                if log {
                    format!("{y:.0e}")
                } else {
                    format!("{y:.2}")
                }
            };
            chart
                .configure_mesh()
                .x_label_formatter(&xfmt)
                .y_label_formatter(&yfmt)
                .x_desc(fig.x_label.as_str())
                .y_desc(fig.y_label.as_str())
                .label_style(("sans-serif", 14))
                .draw()
                .map_err(err)?;
            if let Some((y, label)) = &fig.hline {
                chart
                    .draw_series(LineSeries::new(
                        vec![(x0, *y), (x1, *y)],
                        BLACK.stroke_width(2),
                    ))
                    .map_err(err)?
                    .label(label.as_str())
                    .legend(|(x, y)| {
                        PathElement::new(vec![(x, y), (x + 18, y)], BLACK.stroke_width(2))
                    });
            }
            for s in &fig.series {
                let pts: Vec<(f64, f64)> = s
                    .points
                    .iter()
                    .copied()
                    .filter(|(x, y)| x.is_finite() && y.is_finite() && (!fig.log_y || *y > 0.0))
                    .collect();
                let color = s.color;
                let style = if s.dashed {
                    color.stroke_width(1)
                } else {
                    color.stroke_width(2)
                };
                let anno = if s.dashed {
                    chart
                        .draw_series(DashedLineSeries::new(pts.clone(), 6, 4, style))
                        .map_err(err)?
                } else {
                    chart
                        .draw_series(LineSeries::new(pts.clone(), style))
                        .map_err(err)?
                };
                if !s.label.is_empty() {
                    anno.label(s.label.as_str()).legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(2))
                    });
                }
                if s.markers {
                    chart
                        .draw_series(
                            pts.iter()
                                .map(|&(x, y)| Circle::new((x, y), 3, color.filled())),
                        )
                        .map_err(err)?;
                }
            }
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .label_font(("sans-serif", 13))
                .position(SeriesLabelPosition::UpperRight)
                .draw()
                .map_err(err)?;
        }};
    }
    if fig.log_y {
        body!(builder
            .build_cartesian_2d(x0..x1, (y0..y1).log_scale())
            .map_err(err)?);
    } else {
        body!(builder.build_cartesian_2d(x0..x1, y0..y1).map_err(err)?);
    }
    for (i, note) in fig.notes.iter().enumerate() {
        root.draw(&Text::new(
            note.as_str(),
            (90, 40 + 16 * i as i32),
            ("sans-serif", 13).into_font().color(&BLACK),
        ))
        .map_err(err)?;
    }
    root.present().map_err(err)?;
    Ok(())
}

/// Writes `<stem>.svg` and `<stem>.png` in `dir`; returns their paths.
pub fn write(fig: &Figure, dir: &Path, stem: &str) -> Result<Vec<std::path::PathBuf>> {
    fonts();
    let svg = dir.join(format!("{stem}.svg"));
    let png = dir.join(format!("{stem}.png"));
    draw(SVGBackend::new(&svg, (1000, 640)).into_drawing_area(), fig)?;
    draw(
        BitMapBackend::new(&png, (1000, 640)).into_drawing_area(),
        fig,
    )?;
    Ok(vec![svg, png])
}
