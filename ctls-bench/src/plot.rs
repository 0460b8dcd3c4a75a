//! SVG figures (plotters).

use std::path::Path;

use plotters::prelude::*;

/// Distinct colours that read on white.
const COLORS: [RGBColor; 10] = [
    RGBColor(0, 0, 0),
    RGBColor(230, 25, 75),
    RGBColor(0, 130, 200),
    RGBColor(60, 160, 60),
    RGBColor(145, 30, 180),
    RGBColor(245, 130, 48),
    RGBColor(0, 128, 128),
    RGBColor(128, 0, 0),
    RGBColor(128, 128, 0),
    RGBColor(100, 100, 100),
];

/// One curve.
#[derive(Debug, Clone)]
pub struct Series {
    /// Legend label.
    pub label: String,
    /// `(x, y)` points; non-finite or non-positive (on a log axis) are skipped.
    pub points: Vec<(f64, f64)>,
    /// Dashed (for bounds).
    pub dashed: bool,
}

fn range(values: impl Iterator<Item = f64>, log: bool) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite() && (!log || *v > 0.0))
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(v), b.max(v))
        });
    if !lo.is_finite() {
        return (1.0, 10.0);
    }
    if log {
        (lo / 2.0, hi * 2.0)
    } else {
        let pad = 0.05 * (hi - lo).max(1e-12);
        (lo - pad, hi + pad)
    }
}

type DrawResult = Result<(), Box<dyn std::error::Error>>;

fn tick(v: &f64) -> String {
    let a = v.abs();
    if a != 0.0 && !(1e-2..1e4).contains(&a) {
        format!("{v:.0e}")
    } else {
        // Log-axis ticks arrive as 99.99999999: round to what a reader expects.
        let s = format!("{v:.3}");
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    }
}

/// A line chart, each axis linear or logarithmic. Values above `y_cap`
/// (wild estimates) are drawn at the cap, so that one divergent estimator
/// does not flatten every other curve; the tables keep the true values.
pub fn line_chart(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series],
    log_x: bool,
    log_y: bool,
    y_cap: Option<f64>,
) -> DrawResult {
    // Sweeps rise from lower left to upper right; per-target charts are flat.
    let legend = if log_x {
        SeriesLabelPosition::LowerRight
    } else {
        SeriesLabelPosition::UpperRight
    };
    let root = SVGBackend::new(path, (960, 640)).into_drawing_area();
    root.fill(&WHITE)?;
    let capped: Vec<Series> = series
        .iter()
        .map(|s| Series {
            points: s
                .points
                .iter()
                .map(|&(x, y)| (x, y_cap.map_or(y, |c| if y.is_finite() { y.min(c) } else { y })))
                .collect(),
            ..s.clone()
        })
        .collect();
    let series = &capped[..];
    let valid = |x: f64, y: f64| x.is_finite() && y.is_finite() && (!log_x || x > 0.0) && (!log_y || y > 0.0);
    let (x0, x1) = range(series.iter().flat_map(|s| s.points.iter().map(|p| p.0)), log_x);
    let (y0, y1) = range(series.iter().flat_map(|s| s.points.iter().map(|p| p.1)), log_y);
    let mut builder = ChartBuilder::on(&root);
    builder
        .caption(title, ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(45)
        .y_label_area_size(75);
    macro_rules! draw {
        ($chart:expr) => {{
            let mut chart = $chart;
            chart
                .configure_mesh()
                .x_desc(x_label)
                .y_desc(y_label)
                .x_label_formatter(&tick)
                .y_label_formatter(&tick)
                .label_style(("sans-serif", 14))
                .draw()?;
            for (i, s) in series.iter().enumerate() {
                let color = COLORS[i % COLORS.len()];
                let pts: Vec<(f64, f64)> = s.points.iter().copied().filter(|&(x, y)| valid(x, y)).collect();
                let style = ShapeStyle::from(&color).stroke_width(2);
                let anno = if s.dashed {
                    chart.draw_series(DashedLineSeries::new(pts.clone(), 8, 5, style))?
                } else {
                    chart.draw_series(LineSeries::new(pts.clone(), style))?
                };
                anno.label(s.label.clone())
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], color.stroke_width(2)));
                chart.draw_series(pts.iter().map(|&p| Circle::new(p, 3, color.filled())))?;
            }
            chart
                .configure_series_labels()
                .position(legend)
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .label_font(("sans-serif", 13))
                .draw()?;
        }};
    }
    match (log_x, log_y) {
        (true, true) => draw!(builder.build_cartesian_2d((x0..x1).log_scale(), (y0..y1).log_scale())?),
        (true, false) => draw!(builder.build_cartesian_2d((x0..x1).log_scale(), y0..y1)?),
        (false, true) => draw!(builder.build_cartesian_2d(x0..x1, (y0..y1).log_scale())?),
        (false, false) => draw!(builder.build_cartesian_2d(x0..x1, y0..y1)?),
    }
    root.present()?;
    Ok(())
}

/// Tracks in the plane, with the receiver and transmitters marked.
pub fn track_chart(
    path: &Path,
    title: &str,
    tracks: &[Series],
    receiver: (f64, f64),
    transmitters: &[(f64, f64)],
) -> DrawResult {
    let root = SVGBackend::new(path, (900, 800)).into_drawing_area();
    root.fill(&WHITE)?;
    let xs = tracks
        .iter()
        .flat_map(|s| s.points.iter().map(|p| p.0))
        .chain(transmitters.iter().map(|t| t.0))
        .chain([receiver.0]);
    let ys = tracks
        .iter()
        .flat_map(|s| s.points.iter().map(|p| p.1))
        .chain(transmitters.iter().map(|t| t.1))
        .chain([receiver.1]);
    let (x0, x1) = range(xs, false);
    let (y0, y1) = range(ys, false);
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(45)
        .y_label_area_size(75)
        .build_cartesian_2d(x0 / 1e3..x1 / 1e3, y0 / 1e3..y1 / 1e3)?;
    chart
        .configure_mesh()
        .x_desc("x (km)")
        .y_desc("y (km)")
        .label_style(("sans-serif", 14))
        .draw()?;
    for (i, s) in tracks.iter().enumerate() {
        let color = COLORS[i % COLORS.len()];
        let pts: Vec<(f64, f64)> = s.points.iter().map(|p| (p.0 / 1e3, p.1 / 1e3)).collect();
        // The first track (the truth) is drawn wide so that an estimate
        // lying on it stays visible inside it.
        let width = if i == 0 { 7 } else { 2 };
        let color = if i == 0 { RGBColor(170, 170, 170) } else { color };
        chart
            .draw_series(LineSeries::new(pts.clone(), color.stroke_width(width)))?
            .label(s.label.clone())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], color.stroke_width(width)));
        if i > 0 {
            chart.draw_series(pts.iter().map(|&p| Circle::new(p, 3, color.filled())))?;
        }
    }
    chart
        .draw_series(
            transmitters
                .iter()
                .map(|t| TriangleMarker::new((t.0 / 1e3, t.1 / 1e3), 7, BLUE.filled())),
        )?
        .label("transmitters")
        .legend(|(x, y)| TriangleMarker::new((x + 12, y), 6, BLUE.filled()));
    chart
        .draw_series([Cross::new(
            (receiver.0 / 1e3, receiver.1 / 1e3),
            9,
            RED.stroke_width(3),
        )])?
        .label("receiver")
        .legend(|(x, y)| Cross::new((x + 12, y), 6, RED.stroke_width(2)));
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 13))
        .draw()?;
    root.present()?;
    Ok(())
}
