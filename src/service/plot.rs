//! SVG plots of traces with plotters: stacked panels that share the time
//! axis, for `simulate`, `replay` and `calibrate`.

use std::path::Path;

use plotters::prelude::*;

/// One line of a panel.
pub struct Series {
    pub name: String,
    pub color: RGBColor,
    pub points: Vec<(f64, f64)>,
    pub dashed: bool,
}

/// One panel: its y axis and its lines, with labelled horizontal guides
/// (the threshold and contact pressures, say).
pub struct Panel {
    pub y_label: String,
    pub series: Vec<Series>,
    pub guides: Vec<(f64, String)>,
}

pub const EPB: RGBColor = RGBColor(120, 120, 120);
pub const PIPE: RGBColor = RGBColor(31, 119, 180);
pub const CHAMBER: RGBColor = RGBColor(214, 39, 40);
pub const STROKE: RGBColor = RGBColor(44, 160, 44);
pub const MEASURED: RGBColor = RGBColor(0, 0, 0);

/// Keeps at most `max` points, with each bucket's extremes, so steps and
/// peaks survive the thinning.
fn thin(points: &[(f64, f64)], max: usize) -> Vec<(f64, f64)> {
    if points.len() <= max {
        return points.to_vec();
    }
    let bucket = points.len().div_ceil(max / 2);
    let mut out = Vec::with_capacity(max + 2);
    for chunk in points.chunks(bucket) {
        let lo = chunk.iter().min_by(|a, b| a.1.total_cmp(&b.1)).copied();
        let hi = chunk.iter().max_by(|a, b| a.1.total_cmp(&b.1)).copied();
        if let (Some(lo), Some(hi)) = (lo, hi) {
            if lo.0 <= hi.0 {
                out.extend([lo, hi]);
            } else {
                out.extend([hi, lo]);
            }
        }
    }
    out
}

/// Writes `panels` stacked in one SVG file.
pub fn write_svg(path: &Path, title: &str, x_label: &str, panels: &[Panel]) -> Result<(), String> {
    let heights: Vec<u32> = panels.iter().enumerate().map(|(i, _)| if i == 0 { 420 } else { 220 }).collect();
    let total: u32 = heights.iter().sum::<u32>() + 40;
    let root = SVGBackend::new(path, (1000, total)).into_drawing_area();
    let fail = |e: &dyn std::fmt::Display| format!("{}: cannot draw the plot: {e}", path.display());
    root.fill(&WHITE).map_err(|e| fail(&e))?;
    let (head, body) = root.split_vertically(40);
    head.titled(title, ("sans-serif", 22)).map_err(|e| fail(&e))?;
    let (mut x_lo, mut x_hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for p in panels.iter().flat_map(|p| &p.series).flat_map(|s| &s.points) {
        x_lo = x_lo.min(p.0);
        x_hi = x_hi.max(p.0);
    }
    if x_lo.partial_cmp(&x_hi) != Some(std::cmp::Ordering::Less) {
        x_lo = 0.0;
        x_hi = 1.0;
    }
    let mut rest = body;
    for (i, panel) in panels.iter().enumerate() {
        let (area, below) = if i + 1 < panels.len() {
            rest.split_vertically(heights[i])
        } else {
            (rest.clone(), rest.clone())
        };
        rest = below;
        let (mut y_lo, mut y_hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for p in panel.series.iter().flat_map(|s| &s.points) {
            y_lo = y_lo.min(p.1);
            y_hi = y_hi.max(p.1);
        }
        for (y, _) in &panel.guides {
            y_lo = y_lo.min(*y);
            y_hi = y_hi.max(*y);
        }
        if y_lo.partial_cmp(&y_hi) != Some(std::cmp::Ordering::Less) {
            y_lo -= 1.0;
            y_hi += 1.0;
        }
        let pad = 0.05 * (y_hi - y_lo);
        let mut chart = ChartBuilder::on(&area)
            .margin(8)
            .x_label_area_size(if i + 1 == panels.len() { 40 } else { 20 })
            .y_label_area_size(60)
            .build_cartesian_2d(x_lo..x_hi, (y_lo - pad)..(y_hi + pad))
            .map_err(|e| fail(&e))?;
        let mut mesh = chart.configure_mesh();
        mesh.y_desc(panel.y_label.as_str()).light_line_style(RGBColor(235, 235, 235));
        if i + 1 == panels.len() {
            mesh.x_desc(x_label);
        }
        mesh.draw().map_err(|e| fail(&e))?;
        for (y, label) in &panel.guides {
            let style = ShapeStyle::from(&RGBColor(150, 150, 150)).stroke_width(1);
            chart
                .draw_series(DashedLineSeries::new([(x_lo, *y), (x_hi, *y)], 6, 4, style))
                .map_err(|e| fail(&e))?
                .label(label.as_str())
                .legend(|(x, y)| PathElement::new([(x, y), (x + 16, y)], RGBColor(150, 150, 150)));
        }
        for s in &panel.series {
            let style = ShapeStyle::from(&s.color).stroke_width(2);
            let points = thin(&s.points, 4000);
            let color = s.color;
            let drawn = if s.dashed {
                chart.draw_series(DashedLineSeries::new(points, 8, 5, style))
            } else {
                chart.draw_series(LineSeries::new(points, style))
            };
            drawn
                .map_err(|e| fail(&e))?
                .label(s.name.as_str())
                .legend(move |(x, y)| PathElement::new([(x, y), (x + 16, y)], color.stroke_width(2)));
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.85))
            .border_style(RGBColor(200, 200, 200))
            .draw()
            .map_err(|e| fail(&e))?;
    }
    root.present().map_err(|e| fail(&e))?;
    Ok(())
}
