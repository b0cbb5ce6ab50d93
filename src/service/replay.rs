//! `replay`: the engine on a candump `-L` log in virtual time, as fast as it
//! can. Model time starts at the first input frame; a frame stamped t is
//! used from the first tick at or after t; an output frame stamped t_k
//! carries the state at t_k. The same input always gives the same output,
//! byte for byte.

use std::io::Write;
use std::path::{Path, PathBuf};

use crate::can::log::{LogFrame, LogReader, write_frame};
use crate::can::plan::Plan;
use crate::config::Config;
use crate::error::CliError;
use crate::service::engine::{Engine, LoopHealth, OutFrame};
use crate::service::trace;

/// The bundled demo log: EPB_Status every 10 ms among unrelated traffic,
/// through a full release and apply (made by `examples/make-demo-log.rs`).
pub const DEMO_LOG: &str = include_str!("../../logs/demo.log");
pub const DEMO_LOG_NAME: &str = "<bundled>/logs/demo.log";

/// The longest gap between frames that `replay` steps through.
const MAX_GAP_US: u64 = 3600 * 1_000_000;

pub struct ReplayArgs {
    pub config: Option<PathBuf>,
    pub input: Option<PathBuf>,
    pub output: Option<PathBuf>,
    pub csv: Option<PathBuf>,
    pub plot: Option<PathBuf>,
    /// `MESSAGE.SIGNAL` of a measured chamber pressure for residuals.
    pub measured: Option<String>,
}

/// What a replay produced, for the caller and the tests.
#[derive(Debug, Default, Clone)]
pub struct ReplaySummary {
    pub frames_in: u64,
    pub input_frames: u64,
    pub rejected: u64,
    pub ticks: u64,
    pub frames_out: u64,
}

/// The per-tick observer of a replay: the engine before each step.
pub trait Observer {
    fn tick(&mut self, t_us: u64, engine: &Engine);
    /// Every frame of the log from the first input on, at the tick `tick`
    /// it is applied at (before [`Observer::tick`] of that tick).
    fn frame(&mut self, _frame: &LogFrame, _tick: u64) {}
}

impl Observer for () {
    fn tick(&mut self, _: u64, _: &Engine) {}
}

/// Replays `log` through the engine, writing output frames to `out`.
pub fn replay_log(
    plan: Plan,
    name: &str,
    log: &[u8],
    out: &mut dyn FnMut(u64, &str, &OutFrame) -> std::io::Result<()>,
    observer: &mut dyn Observer,
    progress: &mut dyn FnMut(usize),
) -> Result<ReplaySummary, CliError> {
    let period_us = u64::from(plan.period_us);
    let mut engine = Engine::new(plan);
    let mut reader = LogReader::new(name, log);
    let mut summary = ReplaySummary::default();
    let mut pending: Option<LogFrame> = None;
    let mut t0: Option<u64> = None;
    let mut write_error: Option<std::io::Error> = None;
    let mut device = String::new();
    let mut next_progress = 0usize;
    loop {
        // Find the first input frame: model time starts there.
        let frame = match pending.take() {
            Some(f) => Some(f),
            None => reader.next_frame().map_err(|e| CliError::data(e.to_string()))?,
        };
        let Some(frame) = frame else { break };
        summary.frames_in += 1;
        let routed = engine.plan().routes(frame.id, frame.extended).next().is_some();
        if t0.is_none() {
            if !routed {
                continue;
            }
            t0 = Some(frame.t_us);
            device = reader.device().unwrap_or("can0").to_string();
        }
        let start = t0.unwrap_or(frame.t_us);
        // Every tick of a gap is stepped: a corrupt timestamp years ahead
        // would never finish, so a jump of more than an hour is bad data.
        let now_us = start + engine.tick() * period_us;
        if frame.t_us > now_us + MAX_GAP_US {
            return Err(CliError::data(format!(
                "{name}:{}: timestamp jumps {:.0} s ahead of the previous frame (at most {} s)",
                reader.line(),
                (frame.t_us - now_us) as f64 * 1e-6,
                MAX_GAP_US / 1_000_000
            )));
        }
        // Step every tick before the one this frame belongs to.
        let due_tick = frame.t_us.saturating_sub(start).div_ceil(period_us);
        while engine.tick() < due_tick {
            step(&mut engine, start, period_us, &device, out, observer, &mut summary, &mut write_error);
        }
        observer.frame(&frame, engine.tick());
        if routed {
            summary.input_frames += 1;
            for ch in 0..engine.plan().channels.len() {
                let matches = engine.plan().channels[ch].route.matches(frame.id, frame.extended);
                if matches && engine.offer(ch, frame.payload()).is_err() {
                    summary.rejected += 1;
                }
            }
        }
        if reader.position() >= next_progress {
            progress(reader.position());
            next_progress = reader.position() + (1 << 20);
        }
        if let Some(e) = write_error.take() {
            return Err(CliError::io(format!("cannot write the output: {e}")));
        }
    }
    let Some(start) = t0 else {
        return Err(CliError::data(format!("{name}: no input frame of any channel in the log")));
    };
    // The tick of the last frame is stepped too, so its outputs are sent.
    step(&mut engine, start, period_us, &device, out, observer, &mut summary, &mut write_error);
    if let Some(e) = write_error {
        return Err(CliError::io(format!("cannot write the output: {e}")));
    }
    progress(log.len());
    summary.ticks = engine.tick();
    Ok(summary)
}

#[allow(clippy::too_many_arguments)]
fn step(
    engine: &mut Engine,
    start: u64,
    period_us: u64,
    device: &str,
    out: &mut dyn FnMut(u64, &str, &OutFrame) -> std::io::Result<()>,
    observer: &mut dyn Observer,
    summary: &mut ReplaySummary,
    write_error: &mut Option<std::io::Error>,
) {
    let t_us = start + engine.tick() * period_us;
    observer.tick(t_us, engine);
    engine.step(LoopHealth::default(), &mut |_, f| {
        summary.frames_out += 1;
        if write_error.is_none()
            && let Err(e) = out(t_us, device, f)
        {
            *write_error = Some(e);
        }
    });
}

/// Writes the trace CSV rows and keeps what the plot needs.
struct TraceObserver {
    csv: Option<Box<dyn Write>>,
    names: Vec<String>,
    t0: Option<u64>,
    rows: Vec<crate::model::profile::Row>,
    keep_rows: bool,
    error: Option<std::io::Error>,
}

impl Observer for TraceObserver {
    fn tick(&mut self, t_us: u64, engine: &Engine) {
        let t0 = *self.t0.get_or_insert(t_us);
        let t_s = (t_us - t0) as f64 * 1e-6;
        for (ch, name) in self.names.iter().enumerate() {
            let view = engine.view(ch);
            let Some(e) = view.estimate else { continue };
            if let Some(out) = self.csv.as_mut()
                && self.error.is_none()
                && let Err(err) = trace::write_row(out, name, t_s, view.p_epb_kpa, &e)
            {
                self.error = Some(err);
            }
            if self.keep_rows && ch == 0 {
                self.rows.push(crate::model::profile::Row { t_s, p_epb_kpa: view.p_epb_kpa, estimate: e });
            }
        }
    }
}

/// Reads a log file, or the bundled demo log when `None`.
pub fn read_log(input: Option<&Path>) -> Result<(String, std::borrow::Cow<'static, [u8]>), CliError> {
    match input {
        None => Ok((DEMO_LOG_NAME.to_string(), std::borrow::Cow::Borrowed(DEMO_LOG.as_bytes()))),
        Some(p) => {
            let bytes = std::fs::read(p)
                .map_err(|e| CliError::no_input(format!("{}: cannot read: {e}", p.display())))?;
            Ok((p.display().to_string(), std::borrow::Cow::Owned(bytes)))
        }
    }
}

pub fn run(args: &ReplayArgs) -> Result<ReplaySummary, CliError> {
    let config = Config::load(args.config.as_deref()).map_err(super::config_error)?;
    let plan = super::compile_plan(&config)?;
    let (name, log) = read_log(args.input.as_deref())?;
    let params0 = plan.channels[0].params.clone();
    let names: Vec<String> = plan.channels.iter().map(|c| c.name.clone()).collect();
    let io_err = |path: &Path| {
        let path = path.display().to_string();
        move |e: std::io::Error| CliError::io(format!("{path}: cannot write: {e}"))
    };
    let mut csv = match &args.csv {
        Some(p) => {
            let mut w = trace::create(p).map_err(io_err(p))?;
            writeln!(w, "{}", trace::HEADER).map_err(io_err(p))?;
            Some(w)
        }
        None => None,
    };
    let mut observer = TraceObserver {
        csv: csv.take(),
        names,
        t0: None,
        rows: Vec::new(),
        keep_rows: args.plot.is_some(),
        error: None,
    };
    let mut output: Option<Box<dyn Write>> = match &args.output {
        Some(p) => Some(trace::create(p).map_err(io_err(p))?),
        None => None,
    };
    let mut out = |t_us: u64, device: &str, f: &OutFrame| -> std::io::Result<()> {
        match output.as_mut() {
            Some(w) => write_frame(w, t_us, device, f.id, f.extended, f.payload()),
            None => Ok(()),
        }
    };
    let bar = super::progress_bar(log.len() as u64, &name);
    let mut progress = |pos: usize| {
        if let Some(b) = &bar {
            b.set_position(pos as u64);
        }
    };
    let summary = replay_log(plan, &name, &log, &mut out, &mut observer, &mut progress)?;
    if let Some(b) = bar {
        b.finish_and_clear();
    }
    if let Some(mut w) = output {
        let p = args.output.as_deref().unwrap_or(Path::new("-"));
        w.flush().map_err(io_err(p))?;
    }
    if let Some(e) = observer.error.take() {
        return Err(CliError::io(format!(
            "{}: cannot write: {e}",
            args.csv.as_deref().unwrap_or(Path::new("-")).display()
        )));
    }
    if let Some(mut w) = observer.csv.take() {
        let p = args.csv.as_deref().unwrap_or(Path::new("-"));
        w.flush().map_err(io_err(p))?;
    }
    if let Some(p) = &args.plot {
        super::simulate::write_plot(p, &format!("replay of {name}"), &params0, &observer.rows)?;
    }
    Ok(summary)
}
