//! `calibrate --plot`: measured against estimated chamber pressure before
//! and after the fit, one panel per log, drawn with the service's plotter.

use std::path::Path;

use super::Manoeuvre;
use super::residuals::{Stats, predict_all};
use crate::model::{Model, ModelParams, TICK_S};
use crate::service::plot::{self, Panel, Series, write_svg};

/// The colour of the estimate before the fit (the fitted one is
/// [`plot::CHAMBER`], the measurement [`plot::MEASURED`]).
const BEFORE: plotters::style::RGBColor = plot::PIPE;

/// Writes one SVG panel per manoeuvre: the EPB input, the measurement, the
/// estimate with `before` and with `after`, and `after`'s threshold and
/// contact pressures as guides.
pub fn write_plot(
    path: &Path,
    data: &[Manoeuvre],
    before: &ModelParams,
    after: &ModelParams,
) -> Result<(), String> {
    // The plan's tick, as the manoeuvres were replayed.
    let tick_s = data.first().map_or(TICK_S, |m| m.tick_s);
    let model = |p: &ModelParams, which: &str| {
        Model::with_tick(p, tick_s)
            .map_err(|e| format!("{}: cannot plot the {which} parameters: {e}", path.display()))
    };
    let (m_before, m_after) = (model(before, "starting")?, model(after, "fitted")?);
    let t = |k: usize| k as f64 * tick_s;
    let mut panels = Vec::with_capacity(data.len());
    for m in data {
        let measured: Vec<(f64, f64)> =
            m.measured_kpa.iter().enumerate().filter_map(|(k, v)| v.map(|v| (t(k), v))).collect();
        let estimate = |model: &Model| -> (Vec<(f64, f64)>, Stats) {
            let est = predict_all(model, m);
            let r: Vec<f64> = m.measured_kpa.iter().zip(&est).filter_map(|(y, e)| y.map(|y| e - y)).collect();
            (est.iter().enumerate().map(|(k, &v)| (t(k), v)).collect(), Stats::of(&r))
        };
        let (before_pts, before_stats) = estimate(&m_before);
        let (after_pts, after_stats) = estimate(&m_after);
        // A log named by its path is labelled by its file name.
        let name =
            Path::new(&m.name).file_name().map_or(m.name.clone(), |f| f.to_string_lossy().into_owned());
        panels.push(Panel {
            y_label: format!("{name} (kPa)"),
            series: vec![
                Series {
                    name: "EPB".into(),
                    color: plot::EPB,
                    points: m.epb_kpa.iter().enumerate().map(|(k, &v)| (t(k), v)).collect(),
                    dashed: true,
                },
                Series { name: "measured".into(), color: plot::MEASURED, points: measured, dashed: false },
                Series {
                    name: format!("before (RMS {:.1} kPa)", before_stats.rms_kpa),
                    color: BEFORE,
                    points: before_pts,
                    dashed: true,
                },
                Series {
                    name: format!("after (RMS {:.1} kPa)", after_stats.rms_kpa),
                    color: plot::CHAMBER,
                    points: after_pts,
                    dashed: false,
                },
            ],
            guides: vec![
                (after.threshold_kpa, format!("threshold {:.0} kPa", after.threshold_kpa)),
                (after.contact_kpa, format!("contact {:.0} kPa", after.contact_kpa)),
            ],
        });
    }
    write_svg(path, "calibrate: measured and estimated chamber pressure", "t (s)", &panels)
}
