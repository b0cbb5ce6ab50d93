//! One replay's streaming pass: every frame of the log at its tick,
//! segments where the log's clock steps, and the summary of what was read.

use std::io::BufRead;

use super::clock::LogClock;
use super::interfaces::Interfaces;
use super::observer::Observer;
use super::summary::ReplaySummary;
use crate::can::log::{LogFrame, LogReader, MAX_INTERFACES};
use crate::error::CliError;
use crate::plan::Plan;
use crate::service::engine::{Engine, LoopHealth, Offered, OutFrame, tick_of};

/// Clamp force requests logged before the first input frame that replay
/// keeps (the newest), to offer at its tick.
const EARLY_REQUESTS_KEPT: usize = 64;

/// Clock steps warned one by one; a log of more (a corrupt one, stamps
/// at random) has the rest counted in the summary.
const WARNED_STEPS: u64 = 20;

/// A stretch of the log on one clock: its first tick and that tick's stamp.
/// Tick k of the segment is at `t_us + (k − tick) · period`.
#[derive(Clone, Copy, Debug)]
struct Segment {
    t_us: u64,
    tick: u64,
}

/// Replays the log of `reader` through the engine, writing output frames
/// to `out` under the channel's interface name. `progress` is called about
/// every MiB of log with the bytes read so far. The log's clock is read by
/// [`LogClock::default`]; [`replay_log_with`] takes another, and gives the
/// summary of what was read also when the replay ends in an error.
pub fn replay_log<R: BufRead>(
    plan: Plan,
    interfaces: &Interfaces,
    reader: &mut LogReader<R>,
    out: &mut dyn FnMut(u64, &str, &OutFrame) -> std::io::Result<()>,
    observer: &mut dyn Observer,
    progress: &mut dyn FnMut(u64),
) -> Result<ReplaySummary, CliError> {
    let (summary, result) =
        replay_log_with(LogClock::default(), plan, interfaces, reader, out, observer, progress);
    result.map(|()| summary)
}

/// As [`replay_log`], on `clock`; the summary is of what was read up to
/// the end or the error.
pub fn replay_log_with<R: BufRead>(
    clock: LogClock,
    plan: Plan,
    interfaces: &Interfaces,
    reader: &mut LogReader<R>,
    out: &mut dyn FnMut(u64, &str, &OutFrame) -> std::io::Result<()>,
    observer: &mut dyn Observer,
    progress: &mut dyn FnMut(u64),
) -> (ReplaySummary, Result<(), CliError>) {
    let mut r = Replay::new(clock, plan, interfaces, reader.name());
    let mut sinks = Sinks { out, observer };
    let result = r.pass(reader, &mut sinks, progress);
    let summary = r.summary(reader);
    (summary, result)
}

/// Where a replay's output goes.
struct Sinks<'a> {
    out: &'a mut dyn FnMut(u64, &str, &OutFrame) -> std::io::Result<()>,
    observer: &'a mut dyn Observer,
}

/// One replay's state between frames.
struct Replay<'a> {
    clock: LogClock,
    engine: Engine,
    interfaces: &'a Interfaces,
    period_us: u64,
    summary: ReplaySummary,
    /// The current segment; None before the first input frame.
    segment: Option<Segment>,
    /// The stamp of the frame before, of any interface.
    prev_t_us: Option<u64>,
    early_requests: Vec<(u64, usize, Vec<u8>)>,
    write_error: Option<std::io::Error>,
    /// Per interface of the reader, the buses it is read as (a bit set),
    /// looked up again whenever it meets a new name (a handful of times
    /// per log).
    bus_of: Vec<u64>,
    /// Input frames on the other interfaces, by the reader's index (the
    /// last slot for names past its table).
    elsewhere: Vec<u64>,
    hint_bus: Option<usize>,
    /// Frames a DROPCOUNT line said the capture (or `run`'s handover, in a
    /// record) lost, not yet told to the engine: told before the next input
    /// or request frame is offered, as `run` does.
    dropped: u64,
}

impl<'a> Replay<'a> {
    fn new(clock: LogClock, plan: Plan, interfaces: &'a Interfaces, name: &str) -> Replay<'a> {
        Replay {
            clock,
            period_us: u64::from(plan.period_us).max(1),
            engine: Engine::new(plan),
            interfaces,
            summary: ReplaySummary {
                name: name.to_string(),
                interface: interfaces.input_names(),
                ..Default::default()
            },
            segment: None,
            prev_t_us: None,
            early_requests: Vec::new(),
            write_error: None,
            bus_of: Vec::new(),
            elsewhere: Vec::new(),
            hint_bus: None,
            dropped: 0,
        }
    }

    /// Every frame of the log, then the tick of the last one.
    fn pass<R: BufRead>(
        &mut self,
        reader: &mut LogReader<R>,
        sinks: &mut Sinks<'_>,
        progress: &mut dyn FnMut(u64),
    ) -> Result<(), CliError> {
        let mut next_progress = 0u64;
        // CAN FD frames are read too: a CAN FD message takes them as `run`'s
        // FD socket does, and those with a classic message's ID are counted.
        reader.set_fd_frames(true);
        while let Some(frame) = reader.next_frame()? {
            self.summary.frames_in += 1;
            self.dropped += reader.take_dropped();
            if let Some(prev) = self.prev_t_us.replace(frame.t_us)
                && let Some(size_us) = self.clock.step(prev, frame.t_us)
            {
                self.clock_step(reader.line(), prev, size_us, &frame, sinks);
            }
            if reader.interfaces().len() != self.bus_of.len() {
                self.bus_of = reader.interfaces().iter().map(|n| self.buses_of(n)).collect();
            }
            self.frame(&frame, sinks);
            if reader.position() >= next_progress {
                progress(reader.position());
                next_progress = reader.position() + (1 << 20);
            }
            if let Some(e) = self.write_error.take() {
                return Err(CliError::write_named("the output", &e));
            }
        }
        if self.segment.is_none() {
            return Err(self.no_input(reader));
        }
        // The tick of the last frame is stepped too, so its outputs are sent.
        self.step(sinks);
        if let Some(e) = self.write_error.take() {
            return Err(CliError::write_named("the output", &e));
        }
        progress(reader.position());
        Ok(())
    }

    /// The buses a logged interface name is read as, a bit set.
    fn buses_of(&self, name: &str) -> u64 {
        let logged = self.interfaces.logged.iter().enumerate();
        logged.filter(|(_, l)| l.iter().any(|n| n == name)).fold(0u64, |m, (b, _)| m | 1 << b)
    }

    /// The log's clock stepped at `frame` (line `line`) by `size_us` from
    /// the frame before, stamped `prev_us`: warned once, counted, and a new
    /// segment begins. The old one ends with the tick of that frame before
    /// (stepped, so its outputs are sent); the frame that stepped lands on
    /// the next tick, every channel's input lost there, and the ticks from
    /// there on follow the log's new clock.
    fn clock_step(
        &mut self,
        line: usize,
        prev_us: u64,
        size_us: i64,
        frame: &LogFrame,
        sinks: &mut Sinks<'_>,
    ) {
        let (dir, count) = if size_us < 0 {
            ("back", &mut self.summary.clock_steps_back)
        } else {
            ("forward", &mut self.summary.clock_steps_forward)
        };
        *count += 1;
        let steps = self.summary.clock_steps_back + self.summary.clock_steps_forward;
        if steps <= WARNED_STEPS {
            let more =
                if steps == WARNED_STEPS { "; further steps are only counted in the summary" } else { "" };
            eprintln!(
                "epb-estimator: {}:{line}: the log's clock steps {dir} {:.3} s: a new segment from this frame \
                 (every channel's input restarts at rest at its next frame; clamp force requests held are \
                 dropped){more}",
                self.summary.name,
                size_us.unsigned_abs() as f64 * 1e-6,
            );
        }
        let Some(seg) = self.segment else {
            // Before the first input: the requests kept are of unknown age.
            self.early_requests.clear();
            return;
        };
        let last = seg.tick + tick_of(prev_us, seg.t_us, self.period_us);
        while self.engine.tick() <= last {
            self.step(sinks);
        }
        self.engine.restart_inputs();
        sinks.observer.segment(self.engine.tick(), line);
        self.segment = Some(Segment { t_us: frame.t_us, tick: self.engine.tick() });
    }

    /// One frame: counted if on no input interface; kept if a request
    /// before the first input; else used at its tick.
    fn frame(&mut self, frame: &LogFrame, sinks: &mut Sinks<'_>) {
        let on = self.bus_of.get(usize::from(frame.iface)).copied().unwrap_or(0);
        let plan = self.engine.plan();
        // An input of a channel whose input bus this frame is on. A
        // classic message takes only classic frames and a CAN FD one only
        // FD frames, as `run` does.
        let kind = |ch: &usize| plan.channels[*ch].input_fd == frame.fd;
        let request_kind = |ch: &usize| plan.channels[*ch].request.as_ref().is_some_and(|r| r.fd == frame.fd);
        let on_input_bus = |ch: &usize| on & (1 << plan.channels[*ch].input_bus) != 0;
        let routed = plan.routes(frame.id, frame.extended).any(|ch| on_input_bus(&ch) && kind(&ch));
        let request =
            plan.request_routes(frame.id, frame.extended).any(|ch| on_input_bus(&ch) && request_kind(&ch));
        if routed || request {
            self.summary.fd_inputs += u64::from(frame.fd);
        } else if plan
            .routes(frame.id, frame.extended)
            .chain(plan.request_routes(frame.id, frame.extended))
            .any(|ch| on_input_bus(&ch))
        {
            // An input's ID in the other frame kind: another message.
            if frame.fd {
                self.summary.fd_frames_of_classic += 1;
            } else {
                self.summary.classic_frames_of_fd += 1;
            }
        }
        if on & self.interfaces.inputs == 0 {
            self.count_elsewhere(frame);
            return;
        }
        if self.segment.is_none() {
            if !routed {
                self.keep_early_request(frame, on);
                return;
            }
            self.start(frame.t_us);
        }
        let Some(seg) = self.segment else { return };
        // Step every tick before the one this frame belongs to.
        let due_tick = seg.tick + tick_of(frame.t_us, seg.t_us, self.period_us);
        while self.engine.tick() < due_tick {
            self.step(sinks);
        }
        sinks.observer.frame(frame, self.engine.tick());
        if self.dropped > 0 {
            self.engine.note_inputs_dropped(std::mem::take(&mut self.dropped));
        }
        self.offer_request(frame, on);
        if routed {
            self.offer_input(frame, on);
        }
    }

    /// Not an interface any channel reads: an input frame here is counted,
    /// for the summary and the --map hint.
    fn count_elsewhere(&mut self, frame: &LogFrame) {
        let plan = self.engine.plan();
        if let Some(ch) =
            plan.routes(frame.id, frame.extended).find(|ch| plan.channels[*ch].input_fd == frame.fd)
        {
            // The --map hint names the input bus of the channel whose
            // input was found elsewhere first.
            self.hint_bus.get_or_insert(plan.channels[ch].input_bus);
            let slot = usize::from(frame.iface).min(MAX_INTERFACES);
            if self.elsewhere.len() <= slot {
                self.elsewhere.resize(slot + 1, 0);
            }
            self.elsewhere[slot] += 1;
        }
    }

    /// Before the first input frame: a clamp force request is kept, to be
    /// offered at its tick with its age, as `run` would have held it.
    fn keep_early_request(&mut self, frame: &LogFrame, on: u64) {
        for (ch, c) in self.engine.plan().channels.iter().enumerate() {
            if on & (1 << c.input_bus) != 0
                && c.request
                    .as_ref()
                    .is_some_and(|r| r.fd == frame.fd && r.route.matches(frame.id, frame.extended))
            {
                // The newest few are enough: only the last request can
                // still be fresh at the first input.
                if self.early_requests.len() == EARLY_REQUESTS_KEPT {
                    self.early_requests.remove(0);
                }
                self.early_requests.push((frame.t_us, ch, frame.payload().to_vec()));
            }
        }
    }

    /// Model time starts at the first input frame, stamped `t_us`; the
    /// requests kept from before it are offered at its tick, aged.
    fn start(&mut self, t_us: u64) {
        self.segment = Some(Segment { t_us, tick: 0 });
        // (A loss a DROPCOUNT line told of before the first input is told
        // to the engine before the requests kept from then.)
        if self.dropped > 0 {
            self.engine.note_inputs_dropped(std::mem::take(&mut self.dropped));
        }
        for (t, ch, data) in std::mem::take(&mut self.early_requests) {
            let age = (t_us - t.min(t_us)) / self.period_us;
            if self.engine.offer_request_aged(ch, &data, age).is_err() {
                self.summary.rejected += 1;
            }
        }
    }

    /// A brake controller's clamp force request (docs/model.md §12), by
    /// the same rule as run's receive thread.
    fn offer_request(&mut self, frame: &LogFrame, on: u64) {
        for ch in 0..self.engine.plan().channels.len() {
            let c = &self.engine.plan().channels[ch];
            if on & (1 << c.input_bus) != 0
                && c.request
                    .as_ref()
                    .is_some_and(|r| r.fd == frame.fd && r.route.matches(frame.id, frame.extended))
                && self.engine.offer_request(ch, frame.payload()).is_err()
            {
                self.summary.rejected += 1;
            }
        }
    }

    /// The channels whose input this is, by the same InputRoute::matches
    /// as Plan::routes, which `run`'s receive thread uses.
    fn offer_input(&mut self, frame: &LogFrame, on: u64) {
        self.summary.input_frames += 1;
        for ch in 0..self.engine.plan().channels.len() {
            let c = &self.engine.plan().channels[ch];
            if !c.route.matches(frame.id, frame.extended)
                || on & (1 << c.input_bus) == 0
                || c.input_fd != frame.fd
            {
                continue;
            }
            match self.engine.offer(ch, frame.payload()) {
                Ok(Offered::Used) => {}
                Ok(Offered::NotSelected) => self.summary.not_selected += 1,
                Err(_) => self.summary.rejected += 1,
            }
        }
    }

    /// Steps the current tick: its status counted, its frames written.
    fn step(&mut self, sinks: &mut Sinks<'_>) {
        let Some(seg) = self.segment else { return };
        let engine = &mut self.engine;
        let t_us = seg.t_us + (engine.tick() - seg.tick) * self.period_us;
        sinks.observer.tick(t_us, engine);
        for ch in 0..engine.plan().channels.len() {
            self.summary.status_ticks[engine.status_of(ch) as usize] += 1;
        }
        let (summary, write_error, devices) =
            (&mut self.summary, &mut self.write_error, &self.interfaces.buses);
        let out = &mut *sinks.out;
        engine.step(LoopHealth::default(), &mut |_, f| {
            // Once on each of its buses, under the bus's name, as `run` sends it.
            for (b, device) in devices.iter().enumerate() {
                if f.buses & (1 << b) == 0 {
                    continue;
                }
                summary.frames_out += 1;
                if write_error.is_none()
                    && let Err(e) = out(t_us, device, f)
                {
                    *write_error = Some(e);
                }
            }
        });
    }

    /// The end of a log that gave no input.
    fn no_input<R: BufRead>(&self, reader: &LogReader<R>) -> CliError {
        let l = reader.counts();
        let candump = l.data + l.remote + l.error + l.fd + l.xl + l.drop_notices + l.record_gaps;
        if candump == 0 && l.malformed > 0 {
            return CliError::data(format!(
                "no line of {} is a candump -L line: {} lines skipped",
                self.summary.name, l.malformed
            ));
        }
        let appears = self.bus_of.iter().any(|m| m & self.interfaces.inputs != 0);
        let plan = self.engine.plan();
        let bus = self.hint_bus.unwrap_or(plan.channels[0].input_bus);
        let mut summary = self.summary.clone();
        summary.other_interface_inputs = self.other_interface_inputs(reader);
        no_input_error(&summary, self.interfaces, plan, appears, bus)
    }

    fn other_interface_inputs<R: BufRead>(&self, reader: &LogReader<R>) -> Vec<(String, u64)> {
        let each = self.elsewhere.iter().enumerate().filter(|(_, n)| **n > 0);
        each.map(|(i, n)| (reader.interface(i as u16).to_string(), *n)).collect()
    }

    /// What was read and produced, so far.
    fn summary<R: BufRead>(&self, reader: &LogReader<R>) -> ReplaySummary {
        let mut s = self.summary.clone();
        s.lines = reader.counts().clone();
        s.other_interface_inputs = self.other_interface_inputs(reader);
        s.ticks = self.engine.tick();
        s.channels = self.engine.plan().channels.len();
        s.log_span_us = s.ticks * self.period_us;
        s
    }
}

/// The end of a log that gave no input: say where the input frames were,
/// if anywhere, and the `--map` that would read them.
fn no_input_error(
    summary: &ReplaySummary,
    interfaces: &Interfaces,
    plan: &Plan,
    appears: bool,
    hint_bus: usize,
) -> CliError {
    let name = &summary.name;
    let mut others = summary.other_interface_inputs.clone();
    if others.is_empty() {
        let kinds = summary.wrong_kind().map_or(String::new(), |k| format!(": read {k}"));
        return CliError::data(format!("{name}: no input frame of any channel in the log{kinds}"));
    }
    // The interface with the most input frames first: the likely one.
    others.sort_by_key(|o| std::cmp::Reverse(o.1));
    let messages: Vec<&str> = plan.channels.iter().map(|c| c.input_message.as_str()).collect();
    let listed: Vec<String> = others
        .iter()
        .take(8)
        .map(|(d, n)| format!("{d} ({n} frame{})", if *n == 1 { "" } else { "s" }))
        .collect();
    let more = if others.len() > 8 { format!(" and {} more", others.len() - 8) } else { String::new() };
    let where_ = if appears { "has no input frame" } else { "does not appear in the log" };
    let first_input = &interfaces.buses[hint_bus];
    CliError::data(format!(
        "{name}: {} {where_}, but input frames ({}) were logged on {}{more}: \
         --map {}={} reads them as {}",
        interfaces.describe_logged(),
        messages.join(", "),
        listed.join(", "),
        first_input,
        others[0].0,
        first_input,
    ))
}
