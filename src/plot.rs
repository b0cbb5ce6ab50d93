//! SVG figures for reports, drawn with plotters: panels stacked on one
//! shared time axis, each with its title, its y axis (numbers with units,
//! or named levels such as a piston phase), labelled reference lines and
//! its legend to the right of the data, never over it. Ticks fall on 1, 2
//! or 5 × 10ⁿ and print no `.0` on whole numbers.
//!
//! A leaf: plain data in, an SVG file out. `simulate`, `replay` and
//! `calibrate` build their figures from it; it knows nothing of them.
//! Text is set in the generic "sans-serif" family, which every SVG
//! renderer resolves (browsers, librsvg).

use std::ops::Range;
use std::path::Path;

use plotters::coord::Shift;
use plotters::coord::ranged1d::{KeyPointHint, NoDefaultFormatting, ValueFormatter};
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

/// A colour, red, green, blue.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Rgb(pub u8, pub u8, pub u8);

impl Rgb {
    fn color(self) -> RGBColor {
        RGBColor(self.0, self.1, self.2)
    }
}

/// How a line is drawn: its colour, width in pixels and dash pattern
/// (pixels on, pixels off), solid without one.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pen {
    pub color: Rgb,
    pub width: u32,
    pub dash: Option<(u32, u32)>,
}

impl Pen {
    pub const fn solid(color: Rgb, width: u32) -> Pen {
        Pen { color, width, dash: None }
    }
    pub const fn dashed(color: Rgb, width: u32, on: u32, off: u32) -> Pen {
        Pen { color, width, dash: Some((on, off)) }
    }
}

/// The palette the figures share, so that a quantity has one colour
/// whichever command drew it.
pub mod palette {
    use super::Rgb;
    pub const INPUT: Rgb = Rgb(85, 85, 85);
    pub const PIPE: Rgb = Rgb(31, 119, 180);
    pub const CHAMBER: Rgb = Rgb(214, 39, 40);
    pub const STROKE: Rgb = Rgb(44, 160, 44);
    pub const FORCE: Rgb = Rgb(140, 86, 75);
    pub const PHASE: Rgb = Rgb(0, 128, 128);
    pub const STATUS: Rgb = Rgb(50, 50, 50);
    pub const MEASURED: Rgb = Rgb(180, 180, 180);
    pub const THRESHOLD: Rgb = Rgb(230, 120, 0);
    pub const CONTACT: Rgb = Rgb(148, 60, 190);
}

/// One line of a panel. `steps`: held from each point to the next (a
/// phase, a status), rather than joined by straight lines. A non-finite
/// value breaks the line (no estimate there).
#[derive(Clone, Debug)]
pub struct Series {
    pub name: String,
    pub pen: Pen,
    pub points: Vec<(f64, f64)>,
    pub steps: bool,
}

/// A labelled horizontal reference line across the panel (a threshold).
#[derive(Clone, Debug)]
pub struct Guide {
    pub y: f64,
    pub name: String,
    pub pen: Pen,
}

/// One panel. With `levels`, the y axis names them at 0, 1, 2…, bottom to
/// top, in place of numbers.
#[derive(Clone, Debug, Default)]
pub struct Panel {
    pub title: String,
    pub y_label: String,
    pub levels: Vec<String>,
    pub series: Vec<Series>,
    pub guides: Vec<Guide>,
    /// Height in pixels, the panel's title and tick labels included.
    pub height: u32,
}

/// Panels stacked on one x axis, under a title.
#[derive(Clone, Debug)]
pub struct Figure {
    pub title: String,
    pub x_label: String,
    pub panels: Vec<Panel>,
}

/// Why a figure was not written: one line that names the file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PlotError(pub String);

impl std::fmt::Display for PlotError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for PlotError {}

const WIDTH: u32 = 1200;
const LEGEND_W: u32 = 290;
const HEAD_H: u32 = 44;
const PANEL_TITLE_H: u32 = 24;
const X_TICKS_H: u32 = 26;
const X_DESC_H: u32 = 24;
const Y_AREA_W: u32 = 112;
const MARGIN_L: u32 = 8;
const MARGIN_R: u32 = 14;
/// Points drawn per line at most (the thinning keeps each bucket's extremes).
const MAX_POINTS: usize = 4000;

/// Text of `px` pixels as rendered (plotters' SVG backend writes
/// `font-size` as the size given / 1.24).
fn font(px: f64) -> TextStyle<'static> {
    TextStyle::from(("sans-serif", px * 1.24).into_font()).color(&BLACK)
}

/// Draws `figure` and writes it to `path`, creating its folder (and the
/// folders above) when missing, like `mkdir -p`.
pub fn write_svg(path: &Path, figure: &Figure) -> Result<(), PlotError> {
    let svg = render_svg(figure)
        .map_err(|e| PlotError(format!("{}: cannot draw the plot: {e}", path.display())))?;
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| {
            PlotError(format!("{}: cannot create the plot's folder {}: {e}", path.display(), dir.display()))
        })?;
    }
    std::fs::write(path, svg)
        .map_err(|e| PlotError(format!("{}: cannot write the plot: {e}", path.display())))
}

/// The SVG text of `figure`.
pub fn render_svg(figure: &Figure) -> Result<String, String> {
    let heights: Vec<u32> = figure
        .panels
        .iter()
        .enumerate()
        .map(|(i, p)| p.height.max(120) + if i + 1 == figure.panels.len() { X_DESC_H } else { 0 })
        .collect();
    let total = HEAD_H + heights.iter().sum::<u32>() + 6;
    let (mut x_lo, mut x_hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for p in figure.panels.iter().flat_map(|p| &p.series).flat_map(|s| &s.points) {
        if p.0.is_finite() {
            x_lo = x_lo.min(p.0);
            x_hi = x_hi.max(p.0);
        }
    }
    if x_lo.partial_cmp(&x_hi) != Some(std::cmp::Ordering::Less) {
        (x_lo, x_hi) = if x_lo.is_finite() { (x_lo - 0.5, x_lo + 0.5) } else { (0.0, 1.0) };
    }
    let x_ticks = Ticks::nice(x_lo, x_hi, 12);
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (WIDTH, total)).into_drawing_area();
        let e = |e: DrawingAreaErrorKind<std::io::Error>| e.to_string();
        root.fill(&WHITE).map_err(e)?;
        let (head, body) = root.split_vertically(HEAD_H);
        let left = (MARGIN_L + Y_AREA_W) as i32;
        head.draw(&Text::new(
            figure.title.clone(),
            (left, HEAD_H as i32 / 2 + 2),
            font(19.0).pos(Pos::new(HPos::Left, VPos::Center)),
        ))
        .map_err(e)?;
        let mut rest = body;
        for (i, panel) in figure.panels.iter().enumerate() {
            let last = i + 1 == figure.panels.len();
            let (area, below) =
                if last { (rest.clone(), rest.clone()) } else { rest.split_vertically(heights[i]) };
            rest = below;
            let x_label = if last { Some(figure.x_label.as_str()) } else { None };
            draw_panel(&area, panel, (x_lo, x_hi), &x_ticks, x_label)?;
        }
        root.present().map_err(e)?;
    }
    Ok(svg)
}

fn draw_panel(
    area: &DrawingArea<SVGBackend, Shift>,
    panel: &Panel,
    (x_lo, x_hi): (f64, f64),
    x_ticks: &Ticks,
    x_label: Option<&str>,
) -> Result<(), String> {
    let e = |e: DrawingAreaErrorKind<std::io::Error>| e.to_string();
    let (title_area, body) = area.split_vertically(PANEL_TITLE_H);
    let (chart_area, legend_area) = body.split_horizontally(WIDTH - LEGEND_W);
    title_area
        .draw(&Text::new(
            panel.title.clone(),
            ((MARGIN_L + Y_AREA_W) as i32, PANEL_TITLE_H as i32 - 6),
            font(15.0).pos(Pos::new(HPos::Left, VPos::Bottom)),
        ))
        .map_err(e)?;
    let x_area = X_TICKS_H + if x_label.is_some() { X_DESC_H } else { 0 };
    let plot_h = body.dim_in_pixel().1.saturating_sub(x_area + 8);
    let (y_lo, y_hi, y_ticks) = if panel.levels.is_empty() {
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        let ys = panel.series.iter().flat_map(|s| s.points.iter().map(|p| p.1));
        for y in ys.chain(panel.guides.iter().map(|g| g.y)).filter(|y| y.is_finite()) {
            lo = lo.min(y);
            hi = hi.max(y);
        }
        if lo.partial_cmp(&hi) != Some(std::cmp::Ordering::Less) {
            (lo, hi) = if lo.is_finite() { (lo - 1.0, lo + 1.0) } else { (0.0, 1.0) };
        }
        let pad = 0.06 * (hi - lo);
        let (lo, hi) = (lo - pad, hi + pad);
        (lo, hi, Ticks::nice(lo, hi, (plot_h as usize / 26).max(3)))
    } else {
        let n = panel.levels.len();
        (-0.5, n as f64 - 0.5, Ticks::levels(&panel.levels))
    };
    let mut chart = ChartBuilder::on(&chart_area)
        .margin_left(MARGIN_L)
        .margin_right(MARGIN_R)
        .margin_top(4)
        .margin_bottom(4)
        .x_label_area_size(x_area)
        .y_label_area_size(Y_AREA_W)
        .build_cartesian_2d(
            TickAxis { range: x_lo..x_hi, ticks: x_ticks.clone() },
            TickAxis { range: y_lo..y_hi, ticks: y_ticks },
        )
        .map_err(e)?;
    let mut mesh = chart.configure_mesh();
    mesh.label_style(font(13.0))
        .axis_desc_style(font(13.5))
        .bold_line_style(RGBColor(218, 218, 218))
        .light_line_style(RGBColor(241, 241, 241))
        .axis_style(RGBColor(120, 120, 120));
    if !panel.y_label.is_empty() {
        mesh.y_desc(panel.y_label.as_str());
    }
    if let Some(label) = x_label {
        mesh.x_desc(label);
    }
    mesh.draw().map_err(e)?;
    for g in &panel.guides {
        draw_line(&mut chart, &[(x_lo, g.y), (x_hi, g.y)], g.pen).map_err(e)?;
    }
    for s in &panel.series {
        for run in s.points.split(|p| !(p.0.is_finite() && p.1.is_finite())) {
            let mut points = thin(run, MAX_POINTS);
            if s.steps {
                points = held(&points);
            }
            draw_line(&mut chart, &points, s.pen).map_err(e)?;
        }
    }
    // The legend: to the right of the data, from the top of the plotting
    // area down; the lines first, then the reference lines.
    let (_, plot_y) = chart.plotting_area().get_pixel_range();
    let top = plot_y.start - legend_area.get_base_pixel().1 + 8;
    let entries = panel
        .series
        .iter()
        .filter(|s| !s.name.is_empty())
        .map(|s| (s.name.as_str(), s.pen, 0))
        .chain(panel.guides.iter().map(|g| (g.name.as_str(), g.pen, 6)));
    let mut y = top;
    for (k, (name, pen, gap)) in entries.enumerate() {
        if k > 0 {
            y += 20 + gap;
        }
        legend_sample(&legend_area, (4, y), 30, pen).map_err(e)?;
        legend_area
            .draw(&Text::new(name.to_string(), (42, y), font(13.0).pos(Pos::new(HPos::Left, VPos::Center))))
            .map_err(e)?;
    }
    Ok(())
}

type Chart<'a, 'b> = ChartContext<'a, SVGBackend<'b>, Cartesian2d<TickAxis, TickAxis>>;

/// A linear axis with its own ticks (bold grid lines), half-way light
/// lines and labels.
struct TickAxis {
    range: Range<f64>,
    ticks: Ticks,
}

impl Ranged for TickAxis {
    type FormatOption = NoDefaultFormatting;
    type ValueType = f64;

    fn map(&self, value: &f64, limit: (i32, i32)) -> i32 {
        let f = (value - self.range.start) / (self.range.end - self.range.start);
        limit.0 + (f * f64::from(limit.1 - limit.0)).round() as i32
    }

    fn key_points<Hint: KeyPointHint>(&self, hint: Hint) -> Vec<f64> {
        if hint.weight().allow_light_points() { self.ticks.minor.clone() } else { self.ticks.values.clone() }
    }

    fn range(&self) -> Range<f64> {
        self.range.clone()
    }
}

impl ValueFormatter<f64> for TickAxis {
    fn format_ext(&self, value: &f64) -> String {
        self.ticks.label(*value)
    }
}

fn draw_line(
    chart: &mut Chart<'_, '_>,
    points: &[(f64, f64)],
    pen: Pen,
) -> Result<(), DrawingAreaErrorKind<std::io::Error>> {
    let style = ShapeStyle::from(&pen.color.color()).stroke_width(pen.width);
    match pen.dash {
        None => chart.draw_series(LineSeries::new(points.iter().copied(), style))?,
        Some((on, off)) => {
            chart.draw_series(DashedLineSeries::new(points.iter().copied(), on, off, style))?
        }
    };
    Ok(())
}

/// A legend's short line in `pen`, from `at` rightwards.
fn legend_sample(
    area: &DrawingArea<SVGBackend, Shift>,
    (x, y): (i32, i32),
    len: i32,
    pen: Pen,
) -> Result<(), DrawingAreaErrorKind<std::io::Error>> {
    let style = ShapeStyle::from(&pen.color.color()).stroke_width(pen.width);
    let (on, off) = pen.dash.map_or((len, 0), |(on, off)| (on as i32, off as i32));
    let mut a = 0;
    while a < len {
        let b = (a + on.max(1)).min(len);
        area.draw(&PathElement::new([(x + a, y), (x + b, y)], style))?;
        a = b + off;
    }
    Ok(())
}

/// Points held from each to the next: a staircase.
fn held(points: &[(f64, f64)]) -> Vec<(f64, f64)> {
    let mut out = Vec::with_capacity(2 * points.len());
    for (i, &p) in points.iter().enumerate() {
        if i > 0 && points[i - 1].1 != p.1 {
            out.push((p.0, points[i - 1].1));
        }
        out.push(p);
    }
    out
}

/// Tick positions and how they are labelled.
#[derive(Clone, Debug, PartialEq)]
struct Ticks {
    values: Vec<f64>,
    minor: Vec<f64>,
    step: f64,
    decimals: usize,
    /// Level names in place of numbers, at 0, 1, 2…
    names: Vec<String>,
}

impl Ticks {
    /// At most `max` ticks inside `lo..=hi`, a step of 1, 2 or 5 × 10ⁿ.
    fn nice(lo: f64, hi: f64, max: usize) -> Ticks {
        let span = (hi - lo).abs().max(f64::MIN_POSITIVE);
        let raw = span / max.max(1) as f64;
        let magnitude = 10f64.powf(raw.log10().floor());
        let mantissa = [1.0, 2.0, 5.0, 10.0].into_iter().find(|m| m * magnitude >= raw * (1.0 - 1e-9));
        let step = mantissa.unwrap_or(10.0) * magnitude;
        let decimals = (-step.log10().floor()).max(0.0) as usize;
        let at = |k: f64| {
            let v = k * step;
            if v == 0.0 { 0.0 } else { v }
        };
        let (k_lo, k_hi) = ((lo / step - 1e-9).ceil(), (hi / step + 1e-9).floor());
        let count = (k_hi - k_lo).max(-1.0) as i64 + 1;
        let values = (0..count).map(|i| at(k_lo + i as f64)).collect();
        // A light line half way between ticks.
        let (m_lo, m_hi) = ((2.0 * lo / step - 1e-9).ceil(), (2.0 * hi / step + 1e-9).floor());
        let minor = (0..((m_hi - m_lo).max(-1.0) as i64 + 1))
            .map(|i| m_lo + i as f64)
            .filter(|m| m.rem_euclid(2.0) == 1.0)
            .map(|m| m * step / 2.0)
            .collect();
        Ticks { values, minor, step, decimals, names: Vec::new() }
    }

    fn levels(names: &[String]) -> Ticks {
        let values = (0..names.len()).map(|i| i as f64).collect();
        Ticks { values, minor: Vec::new(), step: 1.0, decimals: 0, names: names.to_vec() }
    }

    /// A whole number without decimals; others with the step's decimals.
    fn label(&self, v: f64) -> String {
        if !self.names.is_empty() {
            let i = v.round();
            return if i >= 0.0 {
                self.names.get(i as usize).cloned().unwrap_or_default()
            } else {
                String::new()
            };
        }
        if (v - v.round()).abs() <= self.step * 1e-6 {
            let r = v.round();
            format!("{}", if r == 0.0 { 0.0 } else { r })
        } else {
            format!("{v:.*}", self.decimals)
        }
    }
}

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

    fn labels(lo: f64, hi: f64, max: usize) -> Vec<String> {
        let t = Ticks::nice(lo, hi, max);
        t.values.iter().map(|&v| t.label(v)).collect()
    }

    #[test]
    fn ticks_are_round_and_whole_numbers_have_no_decimals() {
        assert_eq!(labels(0.0, 5.0, 12), ["0", "0.5", "1", "1.5", "2", "2.5", "3", "3.5", "4", "4.5", "5"]);
        assert_eq!(labels(0.0, 10.0, 12), ["0", "1", "2", "3", "4", "5", "6", "7", "8", "9", "10"]);
        assert_eq!(labels(-0.3, 0.31, 7), ["-0.3", "-0.2", "-0.1", "0", "0.1", "0.2", "0.3"]);
        assert_eq!(labels(2.0, 902.0, 10), ["100", "200", "300", "400", "500", "600", "700", "800", "900"]);
        assert_eq!(labels(0.0, 0.05, 5), ["0", "0.01", "0.02", "0.03", "0.04", "0.05"]);
        assert_eq!(labels(0.0, 23.7, 5), ["0", "5", "10", "15", "20"]);
        let t = Ticks::nice(0.0, 2.0, 4);
        assert_eq!(t.minor, [0.25, 0.75, 1.25, 1.75]);
        let t = Ticks::levels(&["Valid".into(), "InputLost".into()]);
        assert_eq!(
            (t.label(0.0), t.label(1.0), t.label(2.0)),
            ("Valid".into(), "InputLost".into(), "".into())
        );
    }

    #[test]
    fn held_points_make_a_staircase() {
        assert_eq!(
            held(&[(0.0, 1.0), (1.0, 1.0), (2.0, 3.0)]),
            [(0.0, 1.0), (1.0, 1.0), (2.0, 1.0), (2.0, 3.0)]
        );
    }

    fn figure() -> Figure {
        let ramp: Vec<(f64, f64)> = (0..100).map(|k| (f64::from(k) * 0.05, f64::from(k))).collect();
        Figure {
            title: "a figure".into(),
            x_label: "time (s)".into(),
            panels: vec![
                Panel {
                    title: "Pressure".into(),
                    y_label: "pressure (kPa)".into(),
                    series: vec![Series {
                        name: "ramp".into(),
                        pen: Pen::solid(palette::CHAMBER, 2),
                        points: ramp.clone(),
                        steps: false,
                    }],
                    guides: vec![Guide {
                        y: 40.0,
                        name: "threshold 40 kPa".into(),
                        pen: Pen::dashed(palette::THRESHOLD, 2, 8, 4),
                    }],
                    height: 300,
                    ..Panel::default()
                },
                Panel {
                    title: "Piston phase".into(),
                    levels: vec!["Released".into(), "Clamping".into()],
                    series: vec![Series {
                        name: "phase".into(),
                        pen: Pen::solid(palette::PHASE, 2),
                        points: vec![(0.0, 0.0), (2.0, 1.0), (f64::NAN, f64::NAN), (3.0, 0.0), (4.95, 0.0)],
                        steps: true,
                    }],
                    height: 150,
                    ..Panel::default()
                },
            ],
        }
    }

    #[test]
    fn a_figure_names_its_panels_legends_and_levels_and_its_legend_is_beside_the_data() {
        let svg = render_svg(&figure()).unwrap();
        for text in ["a figure", "Pressure", "pressure (kPa)", "ramp", "threshold 40 kPa", "Piston phase"] {
            assert!(svg.contains(&format!("\n{text}\n")), "no `{text}` in the SVG");
        }
        for text in ["Released", "Clamping", "time (s)", "\n0.5\n", "\n1\n", "\n4.5\n"] {
            assert!(svg.contains(text), "no `{text}` in the SVG");
        }
        assert!(!svg.contains("\n1.0\n"), "a whole tick with `.0`");
        assert!(svg.contains("font-family=\"sans-serif\""));
        // Every legend entry starts right of the plotting area.
        let legend_x = |name: &str| -> i32 {
            let at = svg.find(&format!("\n{name}\n")).unwrap();
            let tag = &svg[svg[..at].rfind("<text").unwrap()..at];
            let x = tag.split("x=\"").nth(1).unwrap().split('"').next().unwrap();
            x.parse().unwrap()
        };
        for name in ["ramp", "threshold 40 kPa", "phase"] {
            assert!(legend_x(name) > (WIDTH - LEGEND_W) as i32, "{name} at {}", legend_x(name));
        }
    }

    #[test]
    fn a_plot_is_written_into_a_new_folder_and_a_write_error_names_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("not/yet/there/figure.svg");
        write_svg(&path, &figure()).unwrap();
        assert!(std::fs::read_to_string(&path).unwrap().contains("Piston phase"));
        // A folder that cannot be made: a file is in the way.
        let blocked = dir.path().join("not/yet/there/figure.svg/inside.svg");
        let e = write_svg(&blocked, &figure()).unwrap_err().to_string();
        assert!(e.starts_with(&format!("{}: cannot create", blocked.display())), "{e}");
        assert!(!e.contains('\n'), "{e}");
        let e = write_svg(dir.path(), &figure()).unwrap_err().to_string();
        assert!(e.starts_with(&format!("{}: cannot write the plot: ", dir.path().display())), "{e}");
    }
}
