//! systemd notification against a fake NOTIFY_SOCKET (docs/service.md):
//! READY=1 only after the loop's first tick, WATCHDOG=1 only while the
//! loop advances, STOPPING=1 at shutdown.
//!
//! The environment is process-global, so this binary holds one test that
//! sets it before starting any thread of its own and runs the steps in
//! order. No timing assertion: every wait is for a message to arrive
//! (with a generous limit) or counts what arrived in a window.

use std::ops::ControlFlow;
use std::os::unix::net::UnixDatagram;
use std::sync::Arc;
use std::sync::atomic::{AtomicU8, Ordering};
use std::time::{Duration, Instant};

use epb_estimator::config::RtSection;
use epb_estimator::rt::{LoopShared, run_loop};
use epb_estimator::service::notify;

/// The body's modes: hold the first tick, run, stall.
const HOLD: u8 = 0;
const RUN: u8 = 1;
const STALL: u8 = 2;

/// WATCHDOG_USEC: pings are considered every 50 ms.
const WATCHDOG: Duration = Duration::from_millis(100);

struct FakeSystemd {
    socket: UnixDatagram,
}

impl FakeSystemd {
    /// Every line received within `window`.
    fn collect(&self, window: Duration) -> Vec<String> {
        let end = Instant::now() + window;
        let mut lines = Vec::new();
        let mut buf = [0u8; 4096];
        while Instant::now() < end {
            if let Ok(n) = self.socket.recv(&mut buf) {
                let text = String::from_utf8_lossy(&buf[..n]).into_owned();
                lines.extend(text.lines().map(str::to_owned));
            }
        }
        lines
    }

    /// Lines up to and including the first `line`; panics after `limit`.
    fn wait_for(&self, line: &str, limit: Duration) -> Vec<String> {
        let end = Instant::now() + limit;
        let mut lines = Vec::new();
        let mut buf = [0u8; 4096];
        while Instant::now() < end {
            if let Ok(n) = self.socket.recv(&mut buf) {
                for l in String::from_utf8_lossy(&buf[..n]).lines() {
                    lines.push(l.to_owned());
                    if l == line {
                        return lines;
                    }
                }
            }
        }
        panic!("no {line} within {limit:?}; got {lines:?}");
    }
}

/// Every log event of the process, as text, from here on.
fn capture_logs() -> Arc<std::sync::Mutex<Vec<u8>>> {
    let logged = Arc::new(std::sync::Mutex::new(Vec::new()));
    let sink = logged.clone();
    let writer = move || Sink(sink.clone());
    tracing_subscriber::fmt().with_ansi(false).with_writer(writer).init();
    logged
}

struct Sink(Arc<std::sync::Mutex<Vec<u8>>>);

impl std::io::Write for Sink {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.0.lock().unwrap().extend_from_slice(buf);
        Ok(buf.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

fn count(lines: &[String], line: &str) -> usize {
    lines.iter().filter(|l| *l == line).count()
}

#[test]
fn ready_after_the_first_tick_watchdog_only_while_ticking_stopping_at_shutdown() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("notify.sock");
    let socket = UnixDatagram::bind(&path).unwrap();
    socket.set_read_timeout(Some(Duration::from_millis(10))).unwrap();
    let systemd = FakeSystemd { socket };
    // SAFETY: set before this test starts any thread; the harness runs no
    // other test in this binary.
    unsafe {
        std::env::set_var("NOTIFY_SOCKET", &path);
        std::env::set_var("WATCHDOG_USEC", WATCHDOG.as_micros().to_string());
        std::env::set_var("WATCHDOG_PID", std::process::id().to_string());
    }
    assert_eq!(notify::watchdog_interval(), Some(WATCHDOG));
    let logged = capture_logs();

    let shared = Arc::new(LoopShared::new());
    let mode = Arc::new(AtomicU8::new(HOLD));
    let supervisor = notify::spawn_supervisor(shared.clone()).unwrap();
    let looper = {
        let (shared, mode) = (shared.clone(), mode.clone());
        std::thread::spawn(move || {
            let rt = RtSection {
                period_us: 1000,
                priority: 0,
                cpu: None,
                lock_memory: false,
                ..RtSection::default()
            };
            run_loop(&rt, &shared, |_| {
                // HOLD and STALL block inside the tick: progress stops.
                while mode.load(Ordering::Acquire) != RUN && !shared.stop.load(Ordering::Acquire) {
                    std::thread::sleep(Duration::from_millis(1));
                }
                ControlFlow::Continue(())
            })
        })
    };

    // 1. The first tick has not completed: nothing, not even READY.
    let before = systemd.collect(Duration::from_millis(300));
    assert!(before.is_empty(), "before the first tick: {before:?}");

    // 2. The first tick completes: READY=1, before any ping.
    mode.store(RUN, Ordering::Release);
    let up_to_ready = systemd.wait_for("READY=1", Duration::from_secs(5));
    assert!(shared.progress.load(Ordering::Acquire) >= 1);
    assert_eq!(count(&up_to_ready, "WATCHDOG=1"), 0, "{up_to_ready:?}");

    // 3. Ticking: pings every WATCHDOG/2 (about ten in 500 ms).
    let running = systemd.collect(Duration::from_millis(500));
    assert!(count(&running, "WATCHDOG=1") >= 3, "{running:?}");

    // A clean start logs no stall: the supervisor's first look comes one
    // interval after READY, not at once.
    let text = String::from_utf8_lossy(&logged.lock().unwrap()).into_owned();
    assert!(!text.contains("has not ticked"), "a stall logged at a clean start: {text}");

    // 4. Stalled: after one ping that may already be on its way (progress
    //    moved since the supervisor's previous look), nothing.
    mode.store(STALL, Ordering::Release);
    systemd.collect(Duration::from_millis(150));
    let stalled = systemd.collect(Duration::from_millis(500));
    assert!(count(&stalled, "WATCHDOG=1") <= 1, "pinged while the loop was stalled: {stalled:?}");

    // 5. Ticking again: pings resume.
    let text = String::from_utf8_lossy(&logged.lock().unwrap()).into_owned();
    assert_eq!(text.matches("has not ticked").count(), 1, "the stall logged once: {text}");
    mode.store(RUN, Ordering::Release);
    systemd.wait_for("WATCHDOG=1", Duration::from_secs(5));

    // 6. Shutdown: STOPPING=1, and both threads end.
    shared.request_stop();
    systemd.wait_for("STOPPING=1", Duration::from_secs(5));
    supervisor.join().unwrap();
    let report = looper.join().unwrap();
    assert_eq!(report.ticks, shared.progress.load(Ordering::Acquire));
}
