//! `calibrate` and `replay --measured`: logs that carry the EPB pressure and
//! a measured chamber pressure become [`Manoeuvre`]s on the model's time base
//! (through the same replay engine), then a fit or a residual report.

use std::path::PathBuf;

use crate::calibrate::{self, Manoeuvre};
use crate::can::codec::{SignalPlan, j1939_pgn};
use crate::can::log::LogFrame;
use crate::can::plan::Plan;
use crate::config::Config;
use crate::error::CliError;
use crate::service::engine::Engine;
use crate::service::replay::{Observer, read_log, replay_log};

pub struct CalibrateArgs {
    pub config: Option<PathBuf>,
    pub measured: String,
    pub fit: Option<String>,
    pub output: Option<PathBuf>,
    pub plot: Option<PathBuf>,
    pub logs: Vec<PathBuf>,
}

/// The measured signal named `MESSAGE.SIGNAL`, and how to recognise its frames.
pub struct Measured {
    id: u32,
    extended: bool,
    signal: SignalPlan,
}

impl Measured {
    pub fn lookup(plan: &Plan, spec: &str) -> Result<Measured, CliError> {
        let (message, signal) = spec
            .split_once('.')
            .ok_or_else(|| CliError::usage(format!("--measured {spec}: expected MESSAGE.SIGNAL")))?;
        let msg = plan.database.message(message).ok_or_else(|| {
            CliError::usage(format!(
                "--measured {spec}: no message {message} in {}",
                plan.dbc_names.join(", ")
            ))
        })?;
        let signal = msg.signal(signal).ok_or_else(|| {
            CliError::usage(format!("--measured {spec}: message {message} has no signal {signal}"))
        })?;
        Ok(Measured { id: msg.id, extended: msg.extended, signal: signal.clone() })
    }

    /// By J1939 PGN for 29-bit messages (any source address), else by ID.
    fn matches(&self, f: &LogFrame) -> bool {
        f.extended == self.extended
            && if self.extended { j1939_pgn(f.id) == j1939_pgn(self.id) } else { f.id == self.id }
    }
}

/// Collects the first channel's input and the measured signal per tick.
struct Collector<'a> {
    measured: &'a Measured,
    m: Manoeuvre,
}

impl Observer for Collector<'_> {
    fn tick(&mut self, _t_us: u64, engine: &Engine) {
        self.m.epb_kpa.push(engine.view(0).p_epb_kpa);
        if self.m.measured_kpa.len() < self.m.epb_kpa.len() {
            self.m.measured_kpa.push(None);
        }
    }

    fn frame(&mut self, f: &LogFrame, tick: u64) {
        if self.measured.matches(f)
            && let Ok(v) = self.measured.signal.decode_checked(f.payload())
        {
            let k = tick as usize;
            if self.m.measured_kpa.len() <= k {
                self.m.measured_kpa.resize(k + 1, None);
            }
            self.m.measured_kpa[k] = Some(v);
        }
    }
}

/// Replays each log and returns its manoeuvre.
pub fn load_manoeuvres(
    plan: &Plan,
    measured: &Measured,
    logs: &[PathBuf],
) -> Result<Vec<Manoeuvre>, CliError> {
    let mut out = Vec::with_capacity(logs.len());
    for path in logs {
        let (name, bytes) = read_log(Some(path))?;
        let mut c = Collector {
            measured,
            m: Manoeuvre { name: name.clone(), epb_kpa: Vec::new(), measured_kpa: Vec::new() },
        };
        replay_log(plan.clone(), &name, &bytes, &mut |_, _, _| Ok(()), &mut c, &mut |_| {})?;
        c.m.measured_kpa.truncate(c.m.epb_kpa.len());
        if c.m.measured_count() == 0 {
            return Err(CliError::data(format!("{name}: no valid {} in the log", measured.signal.name())));
        }
        out.push(c.m);
    }
    Ok(out)
}

fn spinner() -> Option<indicatif::ProgressBar> {
    use std::io::IsTerminal;
    if !std::io::stderr().is_terminal() {
        return None;
    }
    let bar = indicatif::ProgressBar::new_spinner();
    bar.enable_steady_tick(std::time::Duration::from_millis(120));
    Some(bar)
}

pub fn run(args: &CalibrateArgs) -> Result<(), CliError> {
    let config = Config::load(args.config.as_deref()).map_err(super::config_error)?;
    let plan = super::compile_plan(&config)?;
    if args.logs.is_empty() {
        return Err(CliError::usage("calibrate: give at least one LOG"));
    }
    let measured = Measured::lookup(&plan, &args.measured)?;
    let data = load_manoeuvres(&plan, &measured, &args.logs)?;
    let keys = match &args.fit {
        Some(list) => list.split(',').map(|k| k.trim().to_string()).filter(|k| !k.is_empty()).collect(),
        None => calibrate::default_fit_keys(),
    };
    let base = plan.channels[0].params.clone();
    let bar = spinner();
    let mut progress = |p: calibrate::FitProgress| {
        if let Some(b) = &bar {
            b.set_message(p.to_string());
        }
    };
    let report = calibrate::fit(&base, &keys, &data, &mut progress)
        .map_err(|e| CliError::new(e.exit_status(), format!("calibrate: {e}")))?;
    if let Some(b) = bar {
        b.finish_and_clear();
    }
    print!("{report}");
    if let Some(path) = &args.output {
        std::fs::write(path, report.toml_fragment())
            .map_err(|e| CliError::io(format!("{}: cannot write: {e}", path.display())))?;
    }
    if let Some(path) = &args.plot {
        calibrate::write_plot(path, &data, &base, &report.params).map_err(CliError::io)?;
    }
    Ok(())
}

/// `replay --measured`: the residuals of the configured model on one log.
pub fn residuals(
    config: Option<&std::path::Path>,
    input: &std::path::Path,
    spec: &str,
) -> Result<(), CliError> {
    let config = Config::load(config).map_err(super::config_error)?;
    let plan = super::compile_plan(&config)?;
    let measured = Measured::lookup(&plan, spec)?;
    let data = load_manoeuvres(&plan, &measured, &[input.to_path_buf()])?;
    print!("{}", calibrate::residual_report(&plan.channels[0].params, &data));
    Ok(())
}
