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

/// A trace of any length kept in a bounded number of points while it is
/// made (`replay --plot` of an hours-long log): the lowest and highest
/// sample of each bucket of consecutive samples, so that steps and peaks
/// survive, with the buckets' width doubling (neighbours merged) whenever
/// they fill. At most `2 × buckets + 2` points, whatever the length.
#[derive(Clone, Debug)]
pub struct Decimator {
    /// Samples per bucket.
    width: u64,
    buckets: usize,
    done: Vec<[(f64, f64); 2]>,
    current: Option<[(f64, f64); 2]>,
    in_current: u64,
}

impl Decimator {
    pub fn new(buckets: usize) -> Decimator {
        // An even count, so that merging pairs leaves no bucket alone.
        let buckets = buckets.max(2) & !1;
        Decimator { width: 1, buckets, done: Vec::with_capacity(buckets), current: None, in_current: 0 }
    }

    pub fn push(&mut self, t: f64, y: f64) {
        let p = (t, y);
        self.current = Some(match self.current {
            None => [p, p],
            Some([lo, hi]) => [lower(lo, p), higher(hi, p)],
        });
        self.in_current += 1;
        if self.in_current < self.width {
            return;
        }
        if let Some(b) = self.current.take() {
            self.done.push(b);
        }
        self.in_current = 0;
        if self.done.len() >= self.buckets {
            // Neighbours merged in place: bucket i/2 of the wider ones.
            for i in (0..self.done.len()).step_by(2) {
                let a = self.done[i];
                self.done[i / 2] = match self.done.get(i + 1) {
                    Some(b) => [lower(a[0], b[0]), higher(a[1], b[1])],
                    None => a,
                };
            }
            self.done.truncate(self.done.len().div_ceil(2));
            self.width *= 2;
        }
    }

    /// The kept points in time order.
    pub fn points(&self) -> Vec<(f64, f64)> {
        let mut out = Vec::with_capacity(2 * self.done.len() + 2);
        for [lo, hi] in self.done.iter().chain(self.current.as_ref()) {
            let (a, b) = if lo.0 <= hi.0 { (lo, hi) } else { (hi, lo) };
            out.push(*a);
            if b != a {
                out.push(*b);
            }
        }
        out
    }
}

/// The lower of two points by value, the earlier on a tie.
fn lower(a: (f64, f64), b: (f64, f64)) -> (f64, f64) {
    if b.1.total_cmp(&a.1).is_lt() { b } else { a }
}

/// The higher of two points by value, the earlier on a tie.
fn higher(a: (f64, f64), b: (f64, f64)) -> (f64, f64) {
    if b.1.total_cmp(&a.1).is_gt() { b } else { a }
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_decimated_trace_is_bounded_and_keeps_its_peaks() {
        let mut d = Decimator::new(100);
        let n = 1_000_003u64;
        for k in 0..n {
            // A slow ramp with one spike up and one down.
            let y = match k {
                500_000 => 1e6,
                700_001 => -1e6,
                _ => k as f64 * 1e-3,
            };
            d.push(k as f64, y);
        }
        let p = d.points();
        assert!(p.len() <= 202, "{}", p.len());
        assert!(p.windows(2).all(|w| w[0].0 < w[1].0), "time order");
        assert!(p.contains(&(500_000.0, 1e6)) && p.contains(&(700_001.0, -1e6)));
        assert_eq!(p.first(), Some(&(0.0, 0.0)));
        assert_eq!(p.last().map(|l| l.0), Some((n - 1) as f64));
        // A short trace is kept whole.
        let mut d = Decimator::new(100);
        for k in 0..50 {
            d.push(f64::from(k), f64::from(k % 7));
        }
        assert_eq!(d.points().len(), 50);
    }
}
