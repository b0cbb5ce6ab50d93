//! The daemon's logging never makes a thread wait (docs/service.md "Logs"):
//! with `epb-estimator run`'s own logging installed and its standard
//! error a pipe that nobody reads (what a stalled journal is to a
//! synchronous writer), a thread that logs far more than the pipe holds
//! returns, and the events that did not fit are counted and reported once
//! the output drains. A synchronous subscriber blocks that thread on the
//! first full write, and the test fails.

use std::io::Read;
use std::os::fd::FromRawFd;
use std::time::Duration;

#[test]
fn a_stalled_standard_error_never_blocks_a_thread_that_logs() {
    let mut fds = [0i32; 2];
    // SAFETY: a two-element array for pipe(2); dup2 onto fd 2 replaces
    // standard error, which this test binary's only test owns.
    let read_end = unsafe {
        assert_eq!(libc::pipe(fds.as_mut_ptr()), 0, "pipe");
        assert_eq!(libc::dup2(fds[1], 2), 2, "dup2");
        libc::close(fds[1]);
        std::os::fd::OwnedFd::from_raw_fd(fds[0])
    };
    // Standard error is now the pipe's write end: 64 KiB, then writes block.
    epb_estimator::service::init_daemon_logging();

    let (done_tx, done_rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for k in 0..20_000u32 {
            tracing::warn!(frame = k, "input frame rejected: a line long enough to fill a pipe quickly");
        }
        done_tx.send(()).unwrap();
    });
    // Generous: this is a hang detector, not a timing assertion.
    let returned = done_rx.recv_timeout(Duration::from_secs(30));

    // Drain the pipe from here on, so that the writer catches up.
    let mut reader = std::fs::File::from(read_end);
    let (text_tx, text_rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let mut text = Vec::new();
        let mut buf = [0u8; 65536];
        while let Ok(n) = reader.read(&mut buf) {
            if n == 0 {
                break;
            }
            text.extend_from_slice(&buf[..n]);
            let _ = text_tx.send(String::from_utf8_lossy(&text).into_owned());
        }
    });
    assert!(returned.is_ok(), "the logging thread waited on a full standard error");
    let dropped = epb_estimator::service::log::dropped();
    assert!(dropped > 0, "20 000 events into a full pipe and a queue of 1024: some must be dropped");
    epb_estimator::service::log::flush(Duration::from_secs(30));
    let mut text = String::new();
    while let Ok(t) = text_rx.recv_timeout(Duration::from_secs(5)) {
        text = t;
        if text.contains("log event(s) dropped") {
            break;
        }
    }
    assert!(text.contains("input frame rejected"), "the events that fit are written");
    assert!(
        text.contains("log event(s) dropped"),
        "the loss ({dropped} events) is reported once the output drains; stderr ends with: {}",
        &text[text.len().saturating_sub(300)..]
    );
}
