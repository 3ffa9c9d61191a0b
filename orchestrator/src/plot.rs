//! Figures: every run's error plot, the paper's `rho^2 pbar` figure, a sweep's plot.
//! SVG and PNG, drawn with plotters; text uses the embedded DejaVu Sans, so nothing outside
//! the build is needed.

use anyhow::{anyhow, Result};
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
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
    /// Joined by a line (else markers alone: points that belong to no curve).
    pub line: bool,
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
    /// A horizontal reference line `(y, label)`, drawn on top of the data and labelled.
    pub hline: Option<(f64, String)>,
    /// How the x axis is labelled.
    pub x_ticks: XTicks,
}

/// The x axis' labels.
#[derive(Clone, Debug, Default, PartialEq)]
pub enum XTicks {
    /// Numbers, with decimals when the range is narrow.
    #[default]
    Auto,
    /// Whole numbers only (rounds, `m`, `f`, seeds).
    Integer,
    /// The points `0, 1, ...` are categories with these names (strategies, models).
    Categories(Vec<String>),
}

/// Colours by index (levels, `m`, groups): the colour-blind-friendly Okabe-Ito colours
/// without black (black is for reference lines), then hues spread by the golden angle, so
/// any number of indices stays distinct.
pub fn palette(i: usize) -> RGBColor {
    const P: [RGBColor; 7] = [
        RGBColor(0, 114, 178),
        RGBColor(230, 159, 0),
        RGBColor(0, 158, 115),
        RGBColor(204, 121, 167),
        RGBColor(86, 180, 233),
        RGBColor(213, 94, 0),
        RGBColor(120, 94, 240),
    ];
    if let Some(c) = P.get(i) {
        return *c;
    }
    let h = ((i - P.len()) as f64 * 137.507_764) % 360.0;
    let (s, l) = (0.65, if i.is_multiple_of(2) { 0.42 } else { 0.55 });
    let c = (1.0 - (2.0 * l - 1.0_f64).abs()) * s;
    let x = c * (1.0 - ((h / 60.0) % 2.0 - 1.0).abs());
    let (r, g, b) = match (h / 60.0) as u32 {
        0 => (c, x, 0.0),
        1 => (x, c, 0.0),
        2 => (0.0, c, x),
        3 => (0.0, x, c),
        4 => (x, 0.0, c),
        _ => (c, 0.0, x),
    };
    let m = l - c / 2.0;
    let to = |v: f64| ((v + m) * 255.0).round().clamp(0.0, 255.0) as u8;
    RGBColor(to(r), to(g), to(b))
}

/// The corner of the plot with the fewest data points, for the legend.
fn emptiest_corner(fig: &Figure, x0: f64, x1: f64, y0: f64, y1: f64) -> SeriesLabelPosition {
    let norm_y = |y: f64| {
        if fig.log_y {
            (y.max(1e-300).ln() - y0.ln()) / (y1.ln() - y0.ln())
        } else {
            (y - y0) / (y1 - y0)
        }
    };
    let mut counts = [0usize; 4]; // upper right, upper left, lower left, lower right
    for s in &fig.series {
        for &(x, y) in &s.points {
            if !x.is_finite() || !y.is_finite() {
                continue;
            }
            let (u, v) = ((x - x0) / (x1 - x0), norm_y(y));
            let right = u > 0.55;
            let upper = v > 0.6;
            let left = u < 0.45;
            let lower = v < 0.4;
            if upper && right {
                counts[0] += 1;
            }
            if upper && left {
                counts[1] += 1;
            }
            if lower && left {
                counts[2] += 1;
            }
            if lower && right {
                counts[3] += 1;
            }
        }
    }
    let best = (0..4).min_by_key(|&i| (counts[i], i)).unwrap_or(0);
    match best {
        0 => SeriesLabelPosition::UpperRight,
        1 => SeriesLabelPosition::UpperLeft,
        2 => SeriesLabelPosition::LowerLeft,
        _ => SeriesLabelPosition::LowerRight,
    }
}

/// The largest magnitude an axis reaches (a finite span of ticks on either kind of axis).
const Y_MAX: f64 = 1e300;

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
        // One x: in the middle.
        xs = (xs.0 - 0.5, xs.0 + 0.5);
    }
    // Categories sit in the middle of their slots, names fully visible.
    if let XTicks::Categories(names) = &fig.x_ticks {
        xs = (-0.5, names.len().max(1) as f64 - 0.5);
    }
    // Finite axes whatever the data (an adversary's value near `f64::MAX` made the log
    // axis' upper end infinite, and plotters then looked for its ticks without end): what
    // lies beyond `Y_MAX` is drawn at the frame's edge.
    if fig.log_y {
        let lo = ys.0.clamp(1e-300, Y_MAX) / 3.0;
        ys = (lo, (ys.1 * 3.0).min(Y_MAX).max(lo * 10.0));
    } else {
        let (lo, hi) = (ys.0.max(-Y_MAX), ys.1.min(Y_MAX));
        let pad = (hi - lo).abs().max(1e-12) * 0.05;
        ys = (lo - pad, hi + pad);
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
    // The title, then the notes in a band of their own: never over the data.
    let notes_band = 18 * fig.notes.len() as u32;
    let (width, _) = root.dim_in_pixel();
    let (top, area) = root.split_vertically(40 + notes_band);
    top.draw(&Text::new(
        fig.title.as_str(),
        (width as i32 / 2, 10),
        ("sans-serif", 22)
            .into_font()
            .color(&BLACK)
            .pos(Pos::new(HPos::Center, VPos::Top)),
    ))
    .map_err(err)?;
    for (i, note) in fig.notes.iter().enumerate() {
        top.draw(&Text::new(
            note.as_str(),
            (90, 38 + 18 * i as i32),
            ("sans-serif", 13).into_font().color(&BLACK),
        ))
        .map_err(err)?;
    }
    let mut builder = ChartBuilder::on(&area);
    builder
        .margin(12)
        .x_label_area_size(44)
        .y_label_area_size(72);
    let legend_at = emptiest_corner(fig, x0, x1, y0, y1);
    macro_rules! body {
        ($chart:expr) => {{
            let mut chart = $chart;
            let wide = (x1 - x0) > 20.0;
            let ticks = fig.x_ticks.clone();
            let xfmt = move |x: &f64| match &ticks {
                XTicks::Categories(names) => {
                    let i = x.round();
                    if (x - i).abs() < 1e-6 && i >= 0.0 {
                        names.get(i as usize).cloned().unwrap_or_default()
                    } else {
                        String::new()
                    }
                }
                XTicks::Integer => {
                    if (x - x.round()).abs() < 1e-6 {
                        format!("{x:.0}")
                    } else {
                        String::new()
                    }
                }
                XTicks::Auto if wide => format!("{x:.0}"),
                XTicks::Auto => format!("{x:.2}"),
            };
            let x_labels = match &fig.x_ticks {
                XTicks::Categories(names) => names.len().max(2),
                XTicks::Integer => ((x1 - x0).round() as usize + 1).clamp(2, 12),
                XTicks::Auto => 10,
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
                .x_labels(x_labels)
                .x_label_formatter(&xfmt)
                .y_label_formatter(&yfmt)
                .x_desc(fig.x_label.as_str())
                .y_desc(fig.y_label.as_str())
                .label_style(("sans-serif", 14))
                .draw()
                .map_err(err)?;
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
                let joined = if s.line { pts.clone() } else { Vec::new() };
                let anno = if s.dashed {
                    chart
                        .draw_series(DashedLineSeries::new(joined, 6, 4, style))
                        .map_err(err)?
                } else {
                    chart
                        .draw_series(LineSeries::new(joined, style))
                        .map_err(err)?
                };
                if !s.label.is_empty() {
                    // The legend draws each entry as the plot does: dashed or solid, with
                    // its marker.
                    let (dashed, markers) = (s.dashed, s.markers);
                    let line = s.line;
                    anno.label(s.label.as_str()).legend(move |(x, y)| {
                        let (a, b) = if dashed { (7, 11) } else { (9, 9) };
                        let w = if dashed { 1 } else { 2 };
                        let seg = |from: i32, to: i32| {
                            let ends = if line {
                                vec![(from, 0), (to, 0)]
                            } else {
                                vec![]
                            };
                            PathElement::new(ends, color.stroke_width(w))
                        };
                        EmptyElement::at((x, y))
                            + seg(0, a)
                            + seg(b, 18)
                            + Circle::new((9, 0), if markers { 3 } else { 0 }, color.filled())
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
            // Reference lines on top of the data, labelled at their right end.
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
                // At the end away from the legend.
                let legend_right = matches!(
                    legend_at,
                    SeriesLabelPosition::UpperRight | SeriesLabelPosition::LowerRight
                );
                let at = if legend_right {
                    let p = chart.backend_coord(&(x0, *y));
                    (p.0 + 8, p.1 - 16)
                } else {
                    let p = chart.backend_coord(&(x1, *y));
                    (p.0 - 8 - 7 * label.len() as i32, p.1 - 16)
                };
                root.draw(&Text::new(
                    label.as_str(),
                    at,
                    ("sans-serif", 13).into_font().color(&BLACK),
                ))
                .map_err(err)?;
            }
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .label_font(("sans-serif", 13))
                .position(legend_at)
                .draw()
                .map_err(err)?;
        }};
    }
    if fig.log_y {
        let (bold, light) = log_ticks(y0, y1);
        body!(builder
            .build_cartesian_2d(
                x0..x1,
                (y0..y1)
                    .log_scale()
                    .with_key_points(bold)
                    .with_light_points(light)
            )
            .map_err(err)?);
    } else {
        body!(builder.build_cartesian_2d(x0..x1, y0..y1).map_err(err)?);
    }
    root.present().map_err(err)?;
    Ok(())
}

/// The labelled and the light ticks of a log axis from `lo` to `hi` (`0 < lo < hi`, finite):
/// at most about ten labelled powers of ten (every one, else every second, fifth, ...), the
/// multiples 2 and 5 labelled too on an axis of one or two decades, and the other multiples
/// or decades as light lines. plotters' own ticks of a log axis leave out every value below
/// `f64::EPSILON` (it takes them for the axis' zero), so an axis reaching 1e-20 had no label
/// below 1e-15.
fn log_ticks(lo: f64, hi: f64) -> (Vec<f64>, Vec<f64>) {
    // `m * 10^k`, the double nearest to it (a power computed by multiplication drifts).
    let at = |m: u32, k: i32| format!("{m}e{k}").parse::<f64>().unwrap_or(f64::NAN);
    let (mut k0, mut k1) = (lo.log10().floor() as i32, hi.log10().ceil() as i32);
    while at(1, k0) < lo {
        k0 += 1;
    }
    while at(1, k1) > hi {
        k1 -= 1;
    }
    let inside = |v: f64| v >= lo && v <= hi;
    let (mut bold, mut light) = (Vec::new(), Vec::new());
    // Where no power of ten lies inside (`bounds` makes the axis a decade at least, so only
    // for other callers): the decades around it.
    let decades = (k1 - k0 + 1).max(0) as u32;
    let step = decades.div_ceil(10).max(1) as i32;
    for k in (k0 - 1)..=(k1 + 1) {
        for m in 1..=9 {
            let v = at(m, k);
            if !inside(v) {
                continue;
            }
            let labelled = if decades <= 2 {
                matches!(m, 1 | 2 | 5)
            } else {
                m == 1 && k.rem_euclid(step) == 0
            };
            if labelled {
                bold.push(v);
            } else if step == 1 || m == 1 {
                light.push(v);
            }
        }
    }
    (bold, light)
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

#[cfg(test)]
mod tests {
    use super::*;

    /// Values at the ends of `f64` (an adversary's constant of `1e308`, subnormal errors) on
    /// a log and a linear axis: drawn, within a deadline (the log axis once looked for its
    /// ticks without end), with finite bounds.
    #[test]
    fn figures_of_extreme_values_are_drawn() {
        let dir = std::env::temp_dir().join(format!("secest-plot-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap_or_else(|e| panic!("{e}"));
        let extremes = [1e308, f64::MAX, -f64::MAX, 1e-320, 5e-324, 1.0];
        for (i, log_y) in [true, false].into_iter().enumerate() {
            for (j, pair) in extremes.windows(2).enumerate() {
                let fig = Figure {
                    title: "extremes".into(),
                    x_label: "round".into(),
                    y_label: "error".into(),
                    log_y,
                    series: vec![Series {
                        label: "s".into(),
                        points: vec![(0.0, pair[0]), (1.0, pair[1])],
                        color: palette(0),
                        dashed: false,
                        markers: true,
                        line: true,
                    }],
                    notes: Vec::new(),
                    hline: Some((1e-6, "tol".into())),
                    x_ticks: XTicks::Auto,
                };
                let (x0, x1, y0, y1) = bounds(&fig);
                assert!(
                    [x0, x1, y0, y1].iter().all(|v| v.is_finite()) && y0 < y1,
                    "{pair:?}, log {log_y}: {:?}",
                    (x0, x1, y0, y1)
                );
                let (tx, rx) = std::sync::mpsc::channel();
                let d = dir.clone();
                std::thread::spawn(move || {
                    let _ = tx.send(write(&fig, &d, &format!("x{i}{j}")).map(|_| ()));
                });
                let drawn = rx
                    .recv_timeout(std::time::Duration::from_secs(60))
                    .unwrap_or_else(|_| panic!("{pair:?}, log {log_y}: not drawn within 60 s"));
                assert!(drawn.is_ok(), "{pair:?}, log {log_y}: {drawn:?}");
            }
        }
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// The labels of a log axis reach the bottom of the data, however low: plotters' own
    /// ticks stopped at 1e-15 (below `f64::EPSILON` it left them out).
    #[test]
    fn a_log_axis_is_labelled_down_to_its_lowest_values() {
        let dir = std::env::temp_dir().join(format!("secest-ticks-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap_or_else(|e| panic!("{e}"));
        let fig = Figure {
            title: "low".into(),
            x_label: "round".into(),
            y_label: "error".into(),
            log_y: true,
            series: vec![Series {
                label: "s".into(),
                points: vec![(0.0, 1.0), (1.0, 1e-20)],
                color: palette(0),
                dashed: false,
                markers: true,
                line: true,
            }],
            notes: Vec::new(),
            hline: None,
            x_ticks: XTicks::Auto,
        };
        let paths = write(&fig, &dir, "low").unwrap_or_else(|e| panic!("{e:#}"));
        let svg = std::fs::read_to_string(&paths[0]).unwrap_or_else(|e| panic!("{e}"));
        let labels: Vec<i32> = svg
            .split('>')
            .filter_map(|t| t.split('<').next()?.trim().strip_prefix("1e")?.parse().ok())
            .collect();
        assert!(
            labels.contains(&-18) && labels.contains(&0),
            "the axis' labels: {labels:?}"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// Ticks of log axes from a fraction of a decade to 600 decades: inside the axis, at most
    /// eleven labelled (at least two), none further than one step from either end.
    #[test]
    fn log_ticks_cover_their_axis() {
        let cases = [
            (2e-3, 3e-2),
            (1e-3, 1e-2),
            (3.3e-21, 3.0),
            (1e-300, 1e300),
            (0.5, 5.0),
            (1e-7, 1e-6),
            (4e-6, 5e-6),
        ];
        for (lo, hi) in cases {
            let (bold, light) = log_ticks(lo, hi);
            let all: Vec<f64> = bold.iter().chain(&light).copied().collect();
            assert!(
                all.iter().all(|&v| v >= lo && v <= hi),
                "{lo:e}..{hi:e}: {all:?}"
            );
            assert!(
                bold.windows(2).all(|w| w[0] < w[1]),
                "{lo:e}..{hi:e}: {bold:?}"
            );
            let decades = (hi / lo).log10();
            if decades >= 1.0 {
                assert!(
                    (2..=11).contains(&bold.len()),
                    "{lo:e}..{hi:e}: {} labels {bold:?}",
                    bold.len()
                );
                let step = bold
                    .windows(2)
                    .map(|w| (w[1] / w[0]).log10())
                    .fold(0.0, f64::max)
                    .ceil();
                let (first, last) = (bold[0], bold[bold.len() - 1]);
                assert!(
                    (first / lo).log10() <= step + 1e-9 && (hi / last).log10() <= step + 1e-9,
                    "{lo:e}..{hi:e}: {bold:?}"
                );
            }
        }
        // A decade's labels are its 1, 2 and 5; the powers of ten are the nearest doubles.
        assert_eq!(log_ticks(1e-3, 1e-2).0, vec![1e-3, 2e-3, 5e-3, 1e-2]);
        assert!(log_ticks(3.3e-21, 3.0).0.contains(&1e-18));
    }

    #[test]
    fn the_palette_stays_distinct_and_never_black() {
        let colours: Vec<RGBColor> = (0..40).map(palette).collect();
        for (i, a) in colours.iter().enumerate() {
            assert_ne!((a.0, a.1, a.2), (0, 0, 0), "index {i} is black");
            for (j, b) in colours.iter().enumerate().skip(i + 1) {
                let d = (a.0 as i32 - b.0 as i32).abs()
                    + (a.1 as i32 - b.1 as i32).abs()
                    + (a.2 as i32 - b.2 as i32).abs();
                assert!(d > 20, "indices {i} and {j} look alike: {a:?} {b:?}");
            }
        }
    }
}
