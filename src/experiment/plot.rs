//! Line plots with error bars as SVG (plotters' SVG backend needs no system fonts, so plots
//! render the same on a headless server).

use std::path::Path;

use plotters::prelude::*;

use crate::error::{Error, Result};

/// One curve: `(x, y, optional ± error)` points.
pub struct Series {
    pub name: String,
    pub points: Vec<(f32, f32, Option<f32>)>,
    pub dashed: bool,
}

const COLORS: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
];

/// Writes a line plot of `series` to `path` (SVG), atomically.
pub fn line_plot(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series],
) -> Result<()> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (720, 480)).into_drawing_area();
        let plot_err = |e: &dyn std::fmt::Display| {
            Error::invalid(path.display().to_string(), "plot", e.to_string())
        };
        root.fill(&WHITE).map_err(|e| plot_err(&e))?;
        let finite = series
            .iter()
            .flat_map(|s| s.points.iter())
            .filter(|p| p.1.is_finite());
        let (mut x0, mut x1, mut y1) = (f32::INFINITY, f32::NEG_INFINITY, 0.0f32);
        for (x, y, e) in finite {
            x0 = x0.min(*x);
            x1 = x1.max(*x);
            y1 = y1.max(y + e.unwrap_or(0.0));
        }
        if !x0.is_finite() {
            (x0, x1) = (0.0, 1.0);
        }
        if x1 <= x0 {
            x1 = x0 + 1.0;
        }
        let y1 = if y1 > 0.0 { y1 * 1.08 } else { 1.0 };
        let pad = 0.03 * (x1 - x0);
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 20))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d((x0 - pad)..(x1 + pad), 0f32..y1)
            .map_err(|e| plot_err(&e))?;
        chart
            .configure_mesh()
            .x_desc(x_label)
            .y_desc(y_label)
            .draw()
            .map_err(|e| plot_err(&e))?;
        for (k, s) in series.iter().enumerate() {
            let color = COLORS[k % COLORS.len()];
            let pts: Vec<(f32, f32)> = s
                .points
                .iter()
                .filter(|p| p.1.is_finite())
                .map(|p| (p.0, p.1))
                .collect();
            let style = ShapeStyle::from(&color).stroke_width(2);
            let drawn = if s.dashed {
                chart.draw_series(DashedLineSeries::new(pts.clone(), 8, 5, style))
            } else {
                chart.draw_series(LineSeries::new(pts.clone(), style))
            }
            .map_err(|e| plot_err(&e))?;
            drawn.label(s.name.clone()).legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(2))
            });
            chart
                .draw_series(pts.iter().map(|p| Circle::new(*p, 3, color.filled())))
                .map_err(|e| plot_err(&e))?;
            let bars = s
                .points
                .iter()
                .filter(|p| p.1.is_finite())
                .filter_map(|(x, y, e)| {
                    e.map(|e| {
                        ErrorBar::new_vertical(
                            *x,
                            (y - e).max(0.0),
                            *y,
                            y + e,
                            color.stroke_width(1),
                            6,
                        )
                    })
                });
            chart.draw_series(bars).map_err(|e| plot_err(&e))?;
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .position(SeriesLabelPosition::UpperLeft)
            .draw()
            .map_err(|e| plot_err(&e))?;
        root.present().map_err(|e| plot_err(&e))?;
    }
    crate::io::write_atomic(path, svg.as_bytes())
}
