//! `simulate`: the model alone on an EPB pressure profile (a reference
//! scenario of docs/model.md §9 or a `t_s,p_epb_kpa` CSV), written as a trace
//! CSV and a plot.

use std::path::PathBuf;

use crate::config::Config;
use crate::error::CliError;
use crate::model::profile::{Profile, Row, Scenario, simulate};
use crate::model::{Model, ModelParams};
use crate::service::{plot, trace};

/// What `simulate` was asked to do.
pub struct SimulateArgs {
    pub config: Option<PathBuf>,
    pub scenario: Option<String>,
    pub profile: Option<PathBuf>,
    pub set: Vec<String>,
    pub csv: Option<PathBuf>,
    pub plot: Option<PathBuf>,
}

pub fn run(args: &SimulateArgs) -> Result<(), CliError> {
    let config = Config::load(args.config.as_deref()).map_err(super::config_error)?;
    // The first channel's parameters: `[model]` with its overrides.
    let channel = &config.channels[0];
    let (profile, mut params, title) = match (&args.scenario, &args.profile) {
        (Some(name), None) => {
            let sc = Scenario::by_name(name)?;
            (sc.profile(), sc.params(&channel.model), format!("scenario {name}"))
        }
        (None, Some(path)) => {
            (Profile::from_csv_file(path)?, channel.model.clone(), format!("profile {}", path.display()))
        }
        _ => return Err(CliError::usage("simulate: give exactly one of --scenario NAME or --profile F.csv")),
    };
    for assignment in &args.set {
        params.set_assignment(assignment).map_err(|e| CliError::usage(format!("--set {assignment}: {e}")))?;
    }
    let model = Model::new(&params).map_err(|e| CliError::config(format!("--set / [model]: {e}")))?;
    let rows = simulate(&model, &profile);
    let name = channel.section.name.as_str();
    if let Some(path) = &args.csv {
        write_csv(path, name, &rows)?;
    }
    if let Some(path) = &args.plot {
        write_plot(path, &title, &params, &rows)?;
    }
    if args.csv.is_none() && args.plot.is_none() {
        write_csv(std::path::Path::new("-"), name, &rows)?;
    }
    Ok(())
}

fn write_csv(path: &std::path::Path, channel: &str, rows: &[Row]) -> Result<(), CliError> {
    let fail = |e: std::io::Error| CliError::write(path, &e);
    let mut out = trace::create(path).map_err(fail)?;
    writeln!(out, "{}", trace::HEADER).map_err(fail)?;
    for r in rows {
        trace::write_row(&mut out, channel, r.t_s, r.p_epb_kpa, &r.estimate).map_err(fail)?;
    }
    out.flush().map_err(fail)
}

use std::io::Write;

/// EPB, pipe and chamber pressure above, stroke below, with the threshold
/// and contact pressures as guides.
pub fn write_plot(
    path: &std::path::Path,
    title: &str,
    params: &ModelParams,
    rows: &[Row],
) -> Result<(), CliError> {
    let trace = |f: &dyn Fn(&Row) -> f64| rows.iter().map(|r| (r.t_s, f(r))).collect();
    let traces = PlotTraces {
        epb: trace(&|r| r.p_epb_kpa),
        pipe: trace(&|r| r.estimate.p_pipe_kpa),
        chamber: trace(&|r| r.estimate.p_chamber_kpa),
        stroke: trace(&|r| r.estimate.stroke_mm),
    };
    write_plot_traces(path, title, params, traces)
}

/// The traces of [`write_plot`], as `(t_s, value)` points.
pub struct PlotTraces {
    pub epb: Vec<(f64, f64)>,
    pub pipe: Vec<(f64, f64)>,
    pub chamber: Vec<(f64, f64)>,
    pub stroke: Vec<(f64, f64)>,
}

/// [`write_plot`] of traces kept some other way (`replay` decimates them
/// as it goes).
pub fn write_plot_traces(
    path: &std::path::Path,
    title: &str,
    params: &ModelParams,
    traces: PlotTraces,
) -> Result<(), CliError> {
    let series =
        |name: &str, color, points| plot::Series { name: name.to_string(), color, points, dashed: false };
    let panels = [
        plot::Panel {
            y_label: "pressure (kPa gauge)".into(),
            series: vec![
                series("EPB (input)", plot::EPB, traces.epb),
                series("pipe", plot::PIPE, traces.pipe),
                series("chamber", plot::CHAMBER, traces.chamber),
            ],
            guides: vec![
                (params.threshold_kpa, format!("threshold {} kPa", params.threshold_kpa)),
                (params.contact_kpa, format!("contact {} kPa", params.contact_kpa)),
            ],
        },
        plot::Panel {
            y_label: "stroke (mm)".into(),
            series: vec![series("piston stroke", plot::STROKE, traces.stroke)],
            guides: vec![(params.free_stroke_mm, format!("free stroke {} mm", params.free_stroke_mm))],
        },
    ];
    plot::write_svg(path, &format!("epb-estimator: {title}"), "time (s)", &panels).map_err(CliError::io)
}
