//! systemd notification: READY=1 after the loop's
//! first tick, WATCHDOG=1 only while the loop advances, STOPPING=1 at
//! shutdown, and a STATUS line for `systemctl status`.
//!
//! The messages go over `$NOTIFY_SOCKET` through the sd-notify crate;
//! without that variable (not started by systemd) every call is a no-op.
//! The watchdog is fed by a supervisor thread of its own, not by the loop
//! (which must not make system calls other than its sleep) and not by the
//! async runtime (which would keep pinging while the loop is wedged): the
//! supervisor pings only if the loop's tick counter,
//! [`LoopShared::progress`], moved since its last look, so systemd restarts
//! a daemon whose loop has stopped even though the rest of it is alive.

use std::io;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use sd_notify::NotifyState;

use crate::rt::LoopShared;

/// How often the supervisor looks at the stop flag and the first tick.
const POLL: Duration = Duration::from_millis(5);

/// Feeds the watchdog (WatchdogSec=).
pub fn watchdog() -> io::Result<()> {
    sd_notify::notify(&[NotifyState::Watchdog])
}

/// Tells systemd the service is shutting down.
pub fn stopping() -> io::Result<()> {
    sd_notify::notify(&[NotifyState::Stopping])
}

/// A one-line status for `systemctl status`.
pub fn status(line: &str) -> io::Result<()> {
    sd_notify::notify(&[NotifyState::Status(line)])
}

/// The watchdog timeout systemd expects pings within, if it set one for
/// this process (WATCHDOG_USEC, and WATCHDOG_PID naming this process).
pub fn watchdog_interval() -> Option<Duration> {
    sd_notify::watchdog_enabled()
}

/// Runs [`supervise`] on a thread of its own, with the watchdog interval
/// from the environment. Join it after setting `shared.stop`.
pub fn spawn_supervisor(shared: Arc<LoopShared>) -> io::Result<JoinHandle<()>> {
    let interval = watchdog_interval();
    std::thread::Builder::new()
        .name("epb-notify".into())
        .stack_size(crate::rt::thread::HELPER_STACK_BYTES)
        .spawn(move || supervise(&shared, interval))
}

/// The supervisor: sends READY=1 once the loop has run its first tick;
/// then, every `watchdog_timeout / 2`, WATCHDOG=1 if the loop's progress counter
/// advanced since the previous look (and nothing if it did not); a STATUS
/// line with the latency statistics as the loop publishes them; and
/// STOPPING=1 when `shared.stop` is set, after which it returns.
///
/// Failures to send are logged once each, never fatal: the loop matters
/// more than the notification.
pub fn supervise(shared: &LoopShared, watchdog_timeout: Option<Duration>) {
    let mut warned = false;
    let mut send = |what: &str, r: io::Result<()>| {
        if let Err(e) = r
            && !warned
        {
            tracing::warn!("cannot notify systemd ({what}): {e}");
            warned = true;
        }
    };

    // READY=1 after the first tick, or nothing if stopped before.
    while shared.progress.load(Ordering::Acquire) == 0 {
        if shared.stop.load(Ordering::Acquire) {
            send("STOPPING=1", stopping());
            return;
        }
        std::thread::sleep(POLL);
    }
    send("READY=1", sd_notify::notify(&[NotifyState::Ready, NotifyState::Status("running")]));

    let ping_every = watchdog_timeout.map(|w| w / 2);
    let mut last_progress = shared.progress.load(Ordering::Acquire);
    // The first look is one interval after READY: the loop has just
    // ticked, and a look at once would find no progress since.
    let mut next_ping = Instant::now() + ping_every.unwrap_or_default();
    let mut stalled = false;
    let mut last_samples = 0;
    loop {
        if shared.stop.load(Ordering::Acquire) {
            send("STOPPING=1", sd_notify::notify(&[NotifyState::Stopping, NotifyState::Status("stopping")]));
            return;
        }
        let now = Instant::now();
        if let Some(every) = ping_every
            && now >= next_ping
        {
            let progress = shared.progress.load(Ordering::Acquire);
            if progress != last_progress {
                send("WATCHDOG=1", watchdog());
                if stalled {
                    tracing::info!("the loop advances again; watchdog pings resumed");
                    stalled = false;
                }
            } else if !stalled {
                tracing::error!("the loop has not ticked for {every:?}; withholding WATCHDOG=1");
                stalled = true;
            }
            last_progress = progress;
            next_ping = now + every;
        }
        let snap = shared.stats.snapshot();
        if snap.samples != last_samples {
            last_samples = snap.samples;
            let line = format!(
                "running: wake latency p99 {:.1} µs, max {:.1} µs, {} deadlines missed",
                snap.p99_ns as f64 / 1e3,
                snap.max_ns as f64 / 1e3,
                snap.missed
            );
            send("STATUS", status(&line));
        }
        std::thread::sleep(POLL);
    }
}
