//! `run`: the daemon. SocketCAN in, estimates out, one engine tick per
//! period on the realtime loop thread.
//!
//! ```text
//!  SocketCAN ──rx thread──▶ triple buffer per channel ──▶ loop thread (rt)
//!  (kernel filters:         (the newest frames, with         Engine::offer/step
//!   input IDs only)          kernel receive stamps)             │
//!  SocketCAN ◀──tx task──── rtrb ring of OutFrame ◀─────────────┘
//!  record file ◀─writer──── rtrb ring of consumed inputs ◀──────┘
//! ```
//!
//! The receive side (tokio on a thread of its own, one SCHED_FIFO step
//! above the loop when permitted) matches frames to channels and publishes,
//! per channel, the newest frame together with the few before it, each
//! with its kernel receive stamp. The loop applies each frame at the first
//! tick whose time is at or after that stamp, in order, so the newest frame
//! at a tick holds. Receiving above the loop's priority means that after a
//! stall (a VM descheduled, an SMI) the frames that came in meanwhile are
//! handed over before the loop steps through the missed ticks, and land on
//! their own ticks, as `replay` of a capture puts them. The loop then emits
//! what is due and pushes frames into the output ring;
//! if the ring is full the frame is counted and dropped. The transmit task
//! never blocks on the socket either: a frame the kernel will not queue is
//! counted and dropped. A missing or vanished interface is reopened with
//! backoff while the loop and the status frames go on. SIGTERM or SIGINT
//! stop the loop within a period, flush the record file and exit 0.
//!
//! The parts, each in a file of its own: `handover` (from the receive
//! thread to the loop), `loop_body` (the loop's tick), `receive` (the
//! receive thread), `transmit` (the transmitter and its J1939 address
//! claims), `record` (`--record`), and `shared` (what the others share:
//! the counters, the output ring's frame). This file starts the threads
//! and supervises them.

mod handover;
mod loop_body;
mod receive;
mod record;
mod shared;
mod transmit;

pub use handover::{InputPublisher, InputWindow};
pub use loop_body::{LoopBody, LoopPorts};
pub use record::Recorded;
pub use shared::{Counters, TxFrame};

use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;

use crate::error::CliError;
use crate::plan::Plan;
use crate::rt::{self, LoopShared};
use record::RECORD_RING;
use shared::report_counters;

/// What `epb-estimator run` is given: the configuration file, the
/// interface that overrides its own, and the `--record` file.
pub struct RunArgs {
    pub config: Option<PathBuf>,
    pub interface: Option<String>,
    pub record: Option<PathBuf>,
}

/// Runs the daemon until SIGTERM or SIGINT (`Ok`), or until one of its
/// threads dies (exit 70, so that the service restarts).
pub fn run(args: &RunArgs) -> Result<(), CliError> {
    let config = super::load_config(args.config.as_deref(), args.interface.as_deref())?;
    let plan = Plan::compile(&config).map_err(super::config_error)?;
    for w in &plan.warnings {
        tracing::warn!("{w}");
    }
    let interfaces = plan.buses.join(",");
    let record = create_record(args.record.as_deref())?;
    tracing::info!(
        interfaces,
        channels = plan.channels.len(),
        period_us = plan.period_us,
        config = %config.origin,
        "epb-estimator starting"
    );

    let shared = Arc::new(LoopShared::new());
    let recording = record.is_some();
    let realtime_offset_ns = realtime_offset_ns();
    // Tick 0's deadline is taken when the loop starts (base 0).
    let (mut body, ports) = LoopBody::new(&plan, config.rt.overrun_after_us, 0, realtime_offset_ns);
    if !recording {
        body.without_record();
    }
    let LoopPorts { inputs: publisher, out: mut out_rx, records: rec_rx, record_missing, counters } = ports;
    let loop_shared = shared.clone();
    let rt_section = config.rt.clone();
    let loop_thread = std::thread::Builder::new()
        .name("epb-loop".into())
        .stack_size(rt::thread::LOOP_STACK_BYTES)
        .spawn(move || rt::run_loop(&rt_section, &loop_shared, |tick| body.tick(tick)))
        .map_err(|e| software("loop thread", &e))?;
    let supervisor = super::notify::spawn_supervisor(shared.clone()).map_err(|e| software("notifier", &e))?;

    // The receive thread: one step above the loop, so that what arrived
    // during a stall is handed over before the loop catches up.
    let rx_cpu = config.rt.rx_cpu;
    let rx = {
        let (plan, shared, counters) = (plan.clone(), shared.clone(), counters.clone());
        std::thread::Builder::new()
            .name("epb-rx".into())
            .stack_size(rt::thread::RECEIVE_STACK_BYTES)
            .spawn(move || receive::receive_thread(plan, publisher, rx_cpu, shared, counters))
            .map_err(|e| software("receive thread", &e))?
    };
    // What the transmitter sent, for the record.
    let (sent_tx, sent_rx) = rtrb::RingBuffer::<Recorded>::new(RECORD_RING);
    let sent_tx = record::RecordTx::new(sent_tx);
    let rings =
        record::RecordRings { consumed: rec_rx, sent: sent_rx, missing: [record_missing, sent_tx.missing()] };
    let mut sent_tx = recording.then_some(sent_tx);
    let writer_done = Arc::new(AtomicBool::new(false));
    let writer = spawn_record_writer(record, &plan, rings, realtime_offset_ns, &writer_done)?;
    let threads = Threads { loop_thread, supervisor, rx, writer, writer_done };

    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(|e| software("async runtime", &e))?;
    // The transmitter is this thread from here on. It sleeps every
    // period, as the loop does. The threads spawned above keep their own
    // scheduling; none is spawned after this.
    transmit::raise_below_loop(&shared, &counters);
    let io_result: Result<(), CliError> = runtime.block_on(async {
        let mut sigterm = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())
            .map_err(|e| software("SIGTERM handler", &e))?;
        let transmit = transmit::transmit(&plan, &mut out_rx, &mut sent_tx, &counters, realtime_offset_ns);
        tokio::select! {
            _ = transmit => Ok(()),
            died = threads.supervise() => Err(died),
            interrupted = tokio::signal::ctrl_c() => stop_on("SIGINT", interrupted.map(Some)),
            terminated = sigterm.recv() => stop_on("SIGTERM", Ok(terminated)),
        }
    });
    shared.request_stop();
    let (report, result) = threads.join(io_result);
    if let Err(e) = &result {
        tracing::error!("{e}");
        let _ = super::notify::status(&e.message);
    }
    if let Some(report) = report {
        log_stop(&report, &counters);
    }
    result
}

/// The end of `run` on a signal: `Ok` for the signal itself; exit 70
/// when its handler could not be registered or its stream ended, which
/// leaves the daemon unable to hear the signal and is no clean stop.
fn stop_on(signal: &str, received: std::io::Result<Option<()>>) -> Result<(), CliError> {
    let failed =
        |why: String| CliError::new(crate::error::exit::SOFTWARE, format!("{signal} handler: {why}"));
    match received {
        Ok(Some(())) => {
            tracing::info!("{signal}: stopping");
            Ok(())
        }
        Ok(None) => Err(failed("the signal stream ended".into())),
        Err(e) => Err(failed(format!("cannot be registered: {e}"))),
    }
}

/// The error for a part of the daemon that could not be started.
fn software(what: &str, e: &dyn std::fmt::Display) -> CliError {
    CliError::new(crate::error::exit::SOFTWARE, format!("cannot start the {what}: {e}"))
}

/// The `--record` file, created (with its directory) before anything
/// starts, and its path for the writer's errors. An earlier record of
/// that name is kept: the records before it move one number up
/// (`F` → `F.1` → `F.2` …, [`record::KEEP_RECORDS`] kept), so a restart
/// after a crash never overwrites the evidence of the crash.
fn create_record(path: Option<&Path>) -> Result<Option<(BufWriter<File>, PathBuf)>, CliError> {
    let Some(p) = path else { return Ok(None) };
    crate::error::create_parent(p)?;
    record::keep_earlier(p)
        .map_err(|e| CliError::io(format!("{}: cannot keep the earlier record: {e}", p.display())))?;
    let file = File::create(p).map_err(|e| CliError::io(format!("{}: cannot create: {e}", p.display())))?;
    Ok(Some((BufWriter::new(file), p.to_path_buf())))
}

/// CLOCK_REALTIME − CLOCK_MONOTONIC now, for record timestamps.
fn realtime_offset_ns() -> i128 {
    let wall = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap_or_default();
    wall.as_nanos() as i128 - i128::from(rt::clock::now_ns())
}

/// The record writer, when recording: a thread of its own, so that a slow
/// disk delays neither the transmitter nor the loop; the pushes into its
/// bounded rings (what the loop consumed, what the transmitter sent) fail,
/// counted, when it falls behind. It writes the rest and ends once `done`
/// is set.
fn spawn_record_writer(
    file: Option<(BufWriter<File>, PathBuf)>,
    plan: &Plan,
    mut rings: record::RecordRings,
    realtime_offset_ns: i128,
    done: &Arc<AtomicBool>,
) -> Result<Option<JoinHandle<Result<(), String>>>, CliError> {
    let Some((mut w, path)) = file else { return Ok(None) };
    let (done, buses) = (done.clone(), plan.buses.clone());
    let thread = std::thread::Builder::new()
        .name("epb-record".into())
        .stack_size(rt::thread::HELPER_STACK_BYTES)
        .spawn(move || -> Result<(), String> {
            record::write_record(&mut w, &path, &buses, &mut rings, realtime_offset_ns, &done)
        })
        .map_err(|e| software("record writer", &e))?;
    Ok(Some(thread))
}

/// The threads `run` starts besides the transmitter, which is its own.
struct Threads {
    loop_thread: JoinHandle<rt::LoopReport>,
    supervisor: JoinHandle<()>,
    rx: JoinHandle<()>,
    writer: Option<JoinHandle<Result<(), String>>>,
    /// Set at the stop: the record writer then writes the rest and ends.
    writer_done: Arc<AtomicBool>,
}

impl Threads {
    /// Resolves when the loop, receive or record thread has ended while
    /// the daemon runs; none of them ends on its own unless something went
    /// wrong. Polled every 20 ms: a dead loop is noticed well within a
    /// second, before the systemd watchdog (which also fires, since the
    /// loop stopped advancing) would have to.
    async fn supervise(&self) -> CliError {
        let mut every = tokio::time::interval(Duration::from_millis(20));
        loop {
            every.tick().await;
            let dead = if self.loop_thread.is_finished() {
                "loop thread"
            } else if self.rx.is_finished() {
                "receive thread"
            } else if self.writer.as_ref().is_some_and(JoinHandle::is_finished) {
                "record writer"
            } else {
                continue;
            };
            return died(dead, None);
        }
    }

    /// Joins the threads once the loop was asked to stop: the loop's
    /// report, if it did not panic, and the run's result, `io_result`
    /// being the transmitter's. A thread that panicked is the first thing
    /// to tell, with its message; then a thread that ended, a write error,
    /// anything else.
    fn join(self, io_result: Result<(), CliError>) -> (Option<rt::LoopReport>, Result<(), CliError>) {
        let report = self.loop_thread.join();
        let _ = self.supervisor.join();
        // The receive thread notices the stop within 50 ms, but nothing
        // waits for it (what it would still read has no loop left to go
        // to), unless it has already ended: then how it ended is worth
        // telling.
        let rx_panic = if self.rx.is_finished() { self.rx.join().err() } else { None };
        self.writer_done.store(true, Ordering::Release);
        let record_result = match self.writer.map(JoinHandle::join) {
            None | Some(Ok(Ok(()))) => Ok(()),
            Some(Ok(Err(e))) => Err(CliError::io(e)),
            Some(Err(panic)) => Err(died("record writer", Some(panic))),
        };
        let (report, loop_panic) = match report {
            Ok(r) => (Some(r), None),
            Err(panic) => (None, Some(died("loop thread", Some(panic)))),
        };
        let result = match (loop_panic, rx_panic) {
            (Some(e), _) => Err(e),
            (None, Some(panic)) => Err(died("receive thread", Some(panic))),
            // The record writer's own error says more than "it ended".
            (None, None) => match (record_result, io_result) {
                (Err(e), _) => Err(e),
                (Ok(()), r) => r,
            },
        };
        (report, result)
    }
}

/// The error for a thread that ended while the daemon still needed it:
/// exit 70, so that systemd's `Restart=on-failure` brings the daemon back.
fn died(what: &str, panic: Option<Box<dyn std::any::Any + Send>>) -> CliError {
    let why = match panic {
        None => "it ended".to_string(),
        Some(p) => {
            match p.downcast_ref::<&str>().copied().or_else(|| p.downcast_ref::<String>().map(String::as_str))
            {
                Some(text) => format!("it panicked: {text}"),
                None => "it panicked".to_string(),
            }
        }
    };
    CliError::new(
        crate::error::exit::SOFTWARE,
        format!("the {what} died ({why}); stopping so that the service restarts"),
    )
}

/// The last lines of a run whose loop stopped as asked: the counters that
/// grew, and the loop's own figures.
fn log_stop(report: &rt::LoopReport, counters: &Counters) {
    report_counters(counters);
    let s = report.snapshot();
    tracing::info!(
        ticks = report.ticks,
        missed = s.missed,
        p99_us = s.p99_ns as f64 / 1e3,
        max_us = s.max_ns as f64 / 1e3,
        frames_received = counters.rx_frames.load(Ordering::Relaxed),
        frames_sent = counters.tx_sent.load(Ordering::Relaxed),
        "loop stopped"
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_signal_handler_that_fails_is_exit_70_not_a_clean_stop() {
        assert!(stop_on("SIGTERM", Ok(Some(()))).is_ok());
        let ended = stop_on("SIGTERM", Ok(None)).unwrap_err();
        assert_eq!((ended.status, ended.message.as_str()), (70, "SIGTERM handler: the signal stream ended"));
        let refused = stop_on("SIGINT", Err(std::io::Error::other("no"))).unwrap_err();
        assert_eq!(
            (refused.status, refused.message.as_str()),
            (70, "SIGINT handler: cannot be registered: no")
        );
    }
}
