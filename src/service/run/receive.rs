//! The receive thread: a current-thread runtime one SCHED_FIFO step above
//! the loop when permitted, one task per input bus, each reading its
//! interface (reopened with backoff while it is missing) and publishing
//! every input frame, on the loop's clock, to the channels that read it.

use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Duration;

use super::handover::InputPublisher;
use super::shared::{BACKOFF_MAX, BACKOFF_MIN, Counters, Placed, rx_priority};
use crate::can::socket::{self, OpenError, Received, RxFrame, RxSocket};
use crate::plan::Plan;
use crate::rt::{self, LoopShared};

/// The receive thread: pinned to `cpu` if given, one SCHED_FIFO step
/// above the loop when permitted, with its own current-thread runtime;
/// one task per input bus, each opening its interface (and reopening it
/// with backoff when it goes away) until the loop is asked to stop. One
/// bus lost leaves the others reading.
pub(super) fn receive_thread(
    plan: Plan,
    publisher: InputPublisher,
    cpu: Option<usize>,
    shared: Arc<LoopShared>,
    counters: Arc<Counters>,
) {
    #[cfg(feature = "fault-injection")]
    crate::service::fault::Fault::from_env().at_rx_start();
    if let Some(c) = cpu {
        pin(c);
    }
    raise_above_loop(&shared, &counters);
    let Ok(runtime) = tokio::runtime::Builder::new_current_thread().enable_all().build() else {
        tracing::error!("receive thread: cannot start its runtime; no input will be read");
        return;
    };
    // The tasks share the publisher on this one thread, never across an await.
    let publisher = std::rc::Rc::new(std::cell::RefCell::new(publisher));
    let local = tokio::task::LocalSet::new();
    for bus in 0..plan.buses.len() {
        if !plan.channels.iter().any(|c| c.input_bus == bus) {
            continue;
        }
        let (plan, publisher, shared, counters) =
            (plan.clone(), publisher.clone(), shared.clone(), counters.clone());
        local.spawn_local(async move { receive_bus(&plan, bus, &publisher, &shared, &counters).await });
    }
    runtime.block_on(local);
}

/// Pins the receive thread to CPU `cpu` (`[rt] rx_cpu`), or says why not.
fn pin(cpu: usize) {
    if let Err(errno) = rt::thread::pin_to_cpu(cpu) {
        tracing::warn!(
            "[rt] rx_cpu = {cpu}: cannot pin the receive thread: {}",
            std::io::Error::from_raw_os_error(errno)
        );
    }
}

/// Raises the receive thread one step above the priority the loop got
/// (an RLIMIT_RTPRIO ceiling may have lowered it); where the ceiling is
/// the loop's own priority, to that: still above everything but the loop.
/// It stays under the normal scheduler when the loop does.
fn raise_above_loop(shared: &LoopShared, counters: &Counters) {
    let setup = shared.loop_setup(Duration::from_secs(2));
    let Some(setup) = setup else {
        tracing::warn!(
            "receive thread: the loop was not set up within 2 s; the receive thread stays under the normal \
             scheduler, and inputs that arrive while the loop catches up after a stall will be applied late"
        );
        counters.placement.record(Placed::Receiver, None, None);
        return;
    };
    let rt::Scheduling::Fifo(lp) = setup.scheduling else {
        counters.placement.record(Placed::Receiver, None, Some(setup));
        return;
    };
    let p = rx_priority(lp);
    let got = match rt::thread::set_fifo(p) {
        Ok(()) => Some(p),
        Err(errno) => {
            let at_loop = p != lp && rt::thread::set_fifo(lp).is_ok();
            tracing::warn!(
                "receive thread: SCHED_FIFO {p} not permitted ({}); {}",
                std::io::Error::from_raw_os_error(errno),
                if at_loop {
                    format!(
                        "running at the loop's priority {lp}: inputs that arrive while the loop catches up \
                         after a stall may be applied late"
                    )
                } else {
                    "inputs that arrive while the loop catches up after a stall will be applied late"
                        .to_string()
                }
            );
            at_loop.then_some(lp)
        }
    };
    counters.placement.record(Placed::Receiver, got, Some(setup));
}

/// One input bus: reads its frames into the publisher, reopening the
/// interface with backoff while it is missing, until the stop.
async fn receive_bus(
    plan: &Plan,
    bus: usize,
    publisher: &std::cell::RefCell<InputPublisher>,
    shared: &LoopShared,
    counters: &Counters,
) {
    let interface = plan.buses[bus].as_str();
    let filters = socket::input_filters(plan, bus);
    let fd = plan.fd_buses & (1 << bus) != 0;
    let mut backoff = BACKOFF_MIN;
    let mut check = tokio::time::interval(Duration::from_millis(50));
    while !shared.stop.load(Ordering::Acquire) {
        let socket = match RxSocket::open(interface, &filters, fd) {
            Ok(s) => {
                tracing::info!(interface, fd, "CAN interface open for input");
                backoff = BACKOFF_MIN;
                s
            }
            Err(e) => {
                if backoff == BACKOFF_MIN {
                    match e {
                        OpenError::ClassicMtu(mtu) => {
                            tracing::warn!(interface, "{}", classic_mtu(plan, bus, mtu))
                        }
                        OpenError::Io(e) => tracing::warn!(
                            interface,
                            "cannot open the CAN interface ({e}); retrying with backoff"
                        ),
                    }
                }
                tokio::time::sleep(backoff).await;
                backoff = (backoff * 2).min(BACKOFF_MAX);
                continue;
            }
        };
        let reason = loop {
            tokio::select! {
                r = socket.read() => match r {
                    Ok((frame, stamp)) => {
                        counters.rx_frames.fetch_add(1, Ordering::Relaxed);
                        let rx_ns = monotonic_of(stamp);
                        on_frame(plan, bus, &frame, rx_ns, &mut publisher.borrow_mut(), counters);
                    }
                    Err(e) => break Some(e),
                },
                _ = check.tick() => {
                    if shared.stop.load(Ordering::Acquire) {
                        break None;
                    }
                    if socket.vanished(interface) {
                        break Some(std::io::Error::from_raw_os_error(libc::ENODEV));
                    }
                    if socket.lost_fd(interface) {
                        break Some(std::io::Error::other("its MTU is classic now: no CAN FD frame"));
                    }
                }
            }
        };
        let Some(reason) = reason else { break };
        tracing::warn!(interface, "CAN interface lost ({reason}); reopening");
        tokio::time::sleep(BACKOFF_MIN).await;
    }
}

/// The one line that says why a CAN FD bus is not read: its interface's
/// MTU is classic, so the kernel would hand the socket no FD frame.
fn classic_mtu(plan: &Plan, bus: usize, mtu: u32) -> String {
    let interface = &plan.buses[bus];
    let fd_messages: Vec<String> = plan
        .channels
        .iter()
        .filter(|c| c.input_bus == bus)
        .flat_map(|c| {
            let input = c.input_fd.then(|| format!("{} (channel {})", c.input_message, c.name));
            let request = c
                .request
                .as_ref()
                .filter(|r| r.fd)
                .map(|r| format!("{} (channel {})", r.rule.message, c.name));
            input.into_iter().chain(request)
        })
        .collect();
    format!(
        "{interface} has MTU {mtu}, classic CAN only, but {} is CAN FD: no input is read from {interface} \
         until it carries CAN FD: `ip link set {interface} mtu {}` (with the link down); retrying",
        fd_messages.join(", "),
        socket::CANFD_MTU
    )
}

/// The kernel's CLOCK_REALTIME receive stamp on the loop's CLOCK_MONOTONIC
/// time base ([`monotonic_at`] with the clocks read now).
fn monotonic_of(stamp: std::time::SystemTime) -> u64 {
    monotonic_at(stamp, std::time::SystemTime::now(), rt::clock::now_ns())
}

/// A CLOCK_REALTIME stamp on the monotonic time base, given both clocks
/// read at one moment just after it: the frame is as far behind `now_mono`
/// as its stamp is behind `now_wall`, never later than now.
///
/// SocketCAN stamps received frames with CLOCK_REALTIME only (SO_TIMESTAMP
/// and SO_TIMESTAMPING's software stamps alike), so a step of the wall
/// clock must not move the ticks frames land on. The offset between the
/// clocks is therefore read at each frame, microseconds after its stamp,
/// not once at start: with an offset measured at start, every frame after
/// a step forward of the wall clock would land that far in the future and
/// wait for it, and after a step back land in the past. Read per frame, a
/// step moves only a frame stamped before it and converted after: one
/// stamped before a step back lands now (at most its few µs of delay
/// late), one before a step forward lands in the past and is used at the
/// tick the loop is at. The record's stamps do not come from here: they
/// are the loop's ticks (and the transmitter's monotonic reads) plus the
/// offset read once at start, so they never step.
fn monotonic_at(stamp: std::time::SystemTime, now_wall: std::time::SystemTime, now_mono: u64) -> u64 {
    let behind = now_wall.duration_since(stamp).unwrap_or_default().as_nanos() as u64;
    now_mono.saturating_sub(behind)
}

/// Publishes an input frame of bus `bus`, with the channel's few before
/// it, to every channel that reads it from that bus.
/// A classic message takes only classic frames and a CAN FD one only FD
/// frames, as in `replay`.
fn on_frame(
    plan: &Plan,
    bus: usize,
    frame: &RxFrame,
    rx_ns: u64,
    publisher: &mut InputPublisher,
    counters: &Counters,
) {
    let (id, extended, fd, data) = match socket::parts(frame) {
        Received::Data { id, extended, fd, data } => (id, extended, fd, data),
        Received::Error => {
            counters.bus_errors.fetch_add(1, Ordering::Relaxed);
            return;
        }
        Received::Remote => return,
    };
    for ch in plan.routes(id, extended) {
        let c = &plan.channels[ch];
        if c.input_bus == bus && c.input_fd == fd {
            publisher.publish(ch, rx_ns, id, extended, data);
        }
    }
    for ch in plan.request_routes(id, extended) {
        let c = &plan.channels[ch];
        if c.input_bus == bus && c.request.as_ref().is_some_and(|r| r.fd == fd) {
            publisher.publish_request(ch, rx_ns, id, extended, data);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Frames received 100 µs before the conversion, before and after the
    /// wall clock steps by ±30 s: the same monotonic time as without the
    /// step; one stamped before the step and converted after lands no later
    /// than now.
    #[test]
    fn kernel_stamps_map_to_the_monotonic_clock_across_a_wall_clock_step() {
        use std::time::{Duration, SystemTime};
        let wall0 = SystemTime::UNIX_EPOCH + Duration::from_secs(1_765_000_000);
        let mono0 = 5_000_000_000u64;
        let delay = Duration::from_micros(100);
        for step_s in [-30i64, 30] {
            let step = |t: SystemTime| {
                if step_s < 0 { t - Duration::from_secs(30) } else { t + Duration::from_secs(30) }
            };
            for k in 0..5u64 {
                // 1 ms apart on the monotonic clock; the wall clock stepped
                // from k = 2 on.
                let mono = mono0 + k * 1_000_000;
                let wall = wall0 + Duration::from_millis(k);
                let wall = if k >= 2 { step(wall) } else { wall };
                let got = monotonic_at(wall - delay, wall, mono);
                assert_eq!(got, mono - 100_000, "frame {k}, step {step_s} s");
            }
            // Stamped just before the step, converted just after.
            let (stamp, now_mono) = (wall0, mono0 + 100_000);
            let got = monotonic_at(stamp, step(wall0 + delay), now_mono);
            assert!(got <= now_mono, "step {step_s} s: {got} after now");
        }
    }
}
