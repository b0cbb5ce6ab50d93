//! The transmitter: every period, answers the J1939 network management
//! of each output bus and makes its address claims, then sends what the
//! loop produced on each frame's buses, each through a socket of its own,
//! dropping (and counting) what is stale or cannot be queued.

use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use super::record::{RecordTx, Recorded};
use super::shared::{BACKOFF_MAX, BACKOFF_MIN, Counters, Placed, TxFrame, report_counters, tx_priority};
use crate::can::j1939;
use crate::can::socket::{Sent, TxSocket};
use crate::plan::Plan;
use crate::rt::{self, LoopShared};

/// One output bus of the transmitter: its socket while it has one, when
/// to try to open it again, and the address claims made on it.
struct TxBus {
    socket: Option<TxSocket>,
    backoff: Duration,
    retry_at: Instant,
    claims: Vec<j1939::Claimer>,
}

/// What the transmitter needs beyond its ring.
struct TxContext<'a> {
    plan: &'a Plan,
    counters: &'a Counters,
    realtime_offset_ns: i128,
}

impl TxContext<'_> {
    /// A record of a frame seen or sent at monotonic `t_ns` on `bus`.
    fn record(
        &self,
        sent: &mut Option<RecordTx>,
        t_ns: u64,
        bus: usize,
        id: u32,
        extended: bool,
        payload: &[u8],
    ) {
        let Some(sent) = sent.as_mut() else { return };
        let wall = i128::from(t_ns) + self.realtime_offset_ns;
        let mut data = [0u8; 8];
        let n = payload.len().min(8);
        data[..n].copy_from_slice(&payload[..n]);
        let r = Recorded {
            t_us: (wall.max(0) / 1000) as u64,
            bus: bus as u8,
            id,
            extended,
            len: n as u8,
            data,
            ..Recorded::default()
        };
        sent.push(r, self.counters);
    }

    /// Whether the outputs of source address `from` may move to `to`: no
    /// other claim holds it and no input route would take them there.
    fn usable(&self, from: u8, to: u8, others: &[u8]) -> bool {
        if others.contains(&to) {
            return false;
        }
        let ids: Vec<u32> = self
            .plan
            .output_ids()
            .into_iter()
            .filter(|(id, ext)| *ext && (*id & 0xFF) as u8 == from)
            .map(|(id, _)| (id & !0xFF) | u32::from(to))
            .collect();
        !ids.iter().any(|&id| self.plan.channels.iter().any(|c| c.route.matches(id, true)))
    }
}

/// Raises the calling thread, the transmitter from then on, one step
/// below the priority the loop got (which the RLIMIT_RTPRIO ceiling may
/// have lowered), so that it never keeps the loop waiting. At the normal
/// priority it would share what the realtime threads leave with every
/// other process, and on a busy one-CPU box run so late that estimates
/// the loop computed in time go out stale or are dropped (docs/service.md
/// "The daemon's threads"). A loop refused SCHED_FIFO has said so; the
/// transmitter then stays under the normal scheduler too.
pub(super) fn raise_below_loop(shared: &LoopShared, counters: &Counters) {
    let setup = shared.loop_setup(Duration::from_secs(2));
    if setup.is_none() {
        tracing::warn!(
            "transmitter: the loop was not set up within 2 s; the transmitter stays under the normal scheduler, \
             and on a busy CPU estimates may go out late or be dropped as stale"
        );
    }
    let loop_priority = setup.and_then(|s| match s.scheduling {
        rt::Scheduling::Fifo(p) => Some(p),
        rt::Scheduling::Normal => None,
    });
    let got = match loop_priority.and_then(tx_priority) {
        Some(p) => match rt::thread::set_fifo(p) {
            Ok(()) => Some(p),
            Err(errno) => {
                tracing::warn!(
                    "transmitter: SCHED_FIFO {p} not permitted ({}); on a busy CPU estimates may go out late \
                     or be dropped as stale",
                    std::io::Error::from_raw_os_error(errno)
                );
                None
            }
        },
        None => None,
    };
    counters.placement.record(Placed::Transmitter, got, setup);
}

/// The claims of bus `b` on a newly opened socket: made at the first
/// opening; after a reopen the addresses held are claimed again (a lost
/// one stays lost).
fn start_claims(ctx: &TxContext, b: usize, bus: &mut TxBus) {
    if !bus.claims.is_empty() {
        bus.claims.iter_mut().for_each(j1939::Claimer::reclaim);
        return;
    }
    let now_us = rt::clock::now_ns() / 1000;
    for k in ctx.plan.claims.iter().filter(|k| k.buses & (1 << b) != 0) {
        tracing::info!(
            interface = ctx.plan.buses[b].as_str(),
            "J1939: claiming source address {} with NAME 0x{:016X}",
            k.address,
            k.name.0
        );
        bus.claims.push(j1939::Claimer::start(k.name, k.address, ctx.plan.claim_range, now_us));
    }
}

/// Sends the claims not yet out (each one's wait starts when it is) and
/// the Cannot Claim Address answers that are due.
fn send_pending_claims(ctx: &TxContext, b: usize, bus: &mut TxBus, sent: &mut Option<RecordTx>) {
    let Some(socket) = &bus.socket else { return };
    for c in bus.claims.iter_mut() {
        if let Some(f) = c.pending_claim()
            && send_nm(ctx, socket, b, f, sent)
        {
            c.claim_sent(rt::clock::now_ns() / 1000);
        }
        if let Some(f) = c.due_answer(rt::clock::now_ns() / 1000)
            && send_nm(ctx, socket, b, f, sent)
        {
            c.answer_sent();
        }
    }
}

/// Sends a network-management frame; whether it went out.
fn send_nm(
    ctx: &TxContext,
    socket: &TxSocket,
    b: usize,
    f: j1939::NmFrame,
    sent: &mut Option<RecordTx>,
) -> bool {
    if let Ok(Sent::Sent) = socket.try_send(f.id, true, f.payload()) {
        ctx.record(sent, rt::clock::now_ns(), b, f.id, true, f.payload());
        return true;
    }
    false
}

/// Reads and answers the network-management frames waiting on bus `b`.
fn handle_nm(ctx: &TxContext, b: usize, state: &mut [TxBus], sent: &mut Option<RecordTx>) {
    for _ in 0..64 {
        let Some(socket) = &state[b].socket else { return };
        let Some((id, data, n)) = socket.try_receive() else { return };
        let now_ns = rt::clock::now_ns();
        ctx.record(sent, now_ns, b, id, true, &data[..n]);
        let Some(nm) = j1939::parse(id, &data[..n]) else { continue };
        let answers = on_nm(ctx, b, state, nm, now_ns / 1000);
        let Some(socket) = &state[b].socket else { return };
        for f in answers {
            send_nm(ctx, socket, b, f, sent);
        }
    }
}

/// A network-management message received on bus `b` at `now_us`, given
/// to each claim of that bus; returns the frames to send on it at once.
/// An arbitrary-address-capable claim that loses its address never moves
/// to one our other NAMEs hold on a bus whose frames meet this one's
/// (the same bus, or one a declared bridge joins to it), nor to one
/// another node's claim on this bus holds. A claim with one of our NAMEs
/// that a bridge may have copied here from another of our buses is our
/// own; from anywhere else it is another unit with our identity.
fn on_nm(ctx: &TxContext, b: usize, state: &mut [TxBus], nm: j1939::Nm, now_us: u64) -> Vec<j1939::NmFrame> {
    let (held, echo_of) = ours_where_met(ctx.plan, b, state, nm);
    let interface = ctx.plan.buses[b].as_str();
    let mut answers = Vec::new();
    for c in state[b].claims.iter_mut() {
        if echo_of == Some(c.name) {
            continue;
        }
        let configured = c.configured;
        let others: Vec<u8> = held.iter().filter(|(n, _)| *n != c.name).map(|&(_, a)| a).collect();
        let usable = |to: u8| ctx.usable(configured, to, &others);
        let event = c.on_message(nm, now_us, &usable, &mut |f| answers.push(f));
        if let Some(event) = event {
            report_claim(interface, c.name, event);
        }
    }
    answers
}

/// Our NAMEs' addresses where their frames meet bus `b`'s, and the NAME
/// whose own claim `nm` may be (sent on another bus that reaches this
/// one, from an address that claimer claimed there).
fn ours_where_met(
    plan: &Plan,
    b: usize,
    state: &[TxBus],
    nm: j1939::Nm,
) -> (Vec<(j1939::Name, u8)>, Option<j1939::Name>) {
    let mut held: Vec<(j1939::Name, u8)> = Vec::new();
    let mut echo_of: Option<j1939::Name> = None;
    for (x, bus) in state.iter().enumerate() {
        let meets = plan.buses_meet(x, b);
        let reaches_here = x != b && plan.reached(1 << x) & (1 << b) != 0;
        for c in &bus.claims {
            if meets && let Some(a) = c.address() {
                held.push((c.name, a));
            }
            if reaches_here
                && let j1939::Nm::Claimed { source, name } = nm
                && name == c.name
                && c.claimed_from(source)
            {
                echo_of = Some(name);
            }
        }
    }
    (held, echo_of)
}

/// Logs what happened to the claim of NAME `name` on `interface`, and
/// puts it in the service's status.
fn report_claim(interface: &str, name: j1939::Name, event: j1939::Event) {
    let line = match event {
        j1939::Event::Lost { address, by } => {
            let line = format!(
                "J1939: source address {address} on {interface} taken by NAME 0x{:016X}: Cannot Claim \
                 Address sent; estimates from it are not transmitted",
                by.0
            );
            tracing::error!("{line}");
            line
        }
        j1939::Event::Moved { from, to, by } => {
            let line = format!(
                "J1939: source address {from} on {interface} taken by NAME 0x{:016X}; claimed {to} instead",
                by.0
            );
            tracing::warn!("{line}");
            line
        }
        j1939::Event::SameName { source } => {
            let line = format!(
                "J1939: another node on {interface} claims source address {source} with this daemon's own \
                 NAME 0x{:016X}: two units share one identity; give each its own [j1939] identity_number",
                name.0
            );
            tracing::warn!("{line}");
            line
        }
    };
    let _ = crate::service::notify::status(&line);
}

/// The transmit task: every period, answers the J1939 network management
/// of each bus and sends what the loop produced on each frame's buses,
/// each through a socket of its own. A bus that is missing or goes away is
/// reopened with backoff (and its addresses claimed again); its frames are
/// dropped and counted meanwhile, and the other buses go on. A frame whose
/// source address is being claimed (the 250 ms wait) or was lost is held
/// back and counted, never sent.
pub(super) async fn transmit(
    plan: &Plan,
    ring: &mut rtrb::Consumer<TxFrame>,
    sent: &mut Option<RecordTx>,
    counters: &Counters,
    realtime_offset_ns: i128,
) {
    let ctx = TxContext { plan, counters, realtime_offset_ns };
    let sends_on = plan.channels.iter().fold(0u64, |m, c| m | c.output_buses)
        | plan.claims.iter().fold(0u64, |m, k| m | k.buses);
    let now = Instant::now();
    let mut state: Vec<TxBus> = plan
        .buses
        .iter()
        .map(|_| TxBus { socket: None, backoff: BACKOFF_MIN, retry_at: now, claims: Vec::new() })
        .collect();
    let mut tick = tokio::time::interval(Duration::from_micros(u64::from(plan.period_us)));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut last_report = Instant::now();
    let mut last_check = Instant::now();
    loop {
        tick.tick().await;
        let now = Instant::now();
        let check = now.duration_since(last_check) >= Duration::from_millis(100);
        if check {
            last_check = now;
        }
        for b in 0..state.len() {
            // Only the buses something is sent on.
            if sends_on & (1 << b) == 0 {
                continue;
            }
            keep_open(&ctx, b, &mut state[b], now, check);
            // The claims of the other buses too: a move must not take an
            // address our other NAMEs hold where the buses meet.
            handle_nm(&ctx, b, &mut state, sent);
            send_pending_claims(&ctx, b, &mut state[b], sent);
        }
        let now_us = rt::clock::now_ns() / 1000;
        while let Some(frame) = next_fresh(ring, rt::clock::now_ns(), counters) {
            send_frame(&ctx, &mut state, frame, now, now_us, sent);
        }
        if last_report.elapsed() >= Duration::from_secs(10) {
            last_report = Instant::now();
            report_counters(counters);
        }
    }
}

/// Keeps output bus `b` open: a socket whose interface has vanished (looked
/// for when `check`) is closed, and a missing one is opened again once its
/// backoff has passed, its claims then made or made again.
fn keep_open(ctx: &TxContext, b: usize, bus: &mut TxBus, now: Instant, check: bool) {
    let interface = ctx.plan.buses[b].as_str();
    if bus.socket.as_ref().is_some_and(|s| check && s.vanished(interface)) {
        tracing::warn!(interface, "CAN interface lost for output; reopening");
        bus.socket = None;
        bus.retry_at = now + BACKOFF_MIN;
    }
    if bus.socket.is_none() && now >= bus.retry_at {
        let claims = ctx.plan.claims.iter().any(|k| k.buses & (1 << b) != 0);
        match TxSocket::open(interface, claims) {
            Ok(s) => {
                tracing::info!(interface, "CAN interface open for output");
                bus.socket = Some(s);
                bus.backoff = BACKOFF_MIN;
                start_claims(ctx, b, bus);
            }
            Err(_) => {
                bus.retry_at = now + bus.backoff;
                bus.backoff = (bus.backoff * 2).min(BACKOFF_MAX);
            }
        }
    }
}

/// Sends one frame of the loop on each of its buses, from the source
/// address its claim holds there at `now_us` (held back and counted while
/// it may not send), and records what went out. A bus without a socket
/// drops the frame (counted); one whose socket fails is closed, to be
/// reopened from `now` on.
fn send_frame(
    ctx: &TxContext,
    state: &mut [TxBus],
    frame: TxFrame,
    now: Instant,
    now_us: u64,
    sent: &mut Option<RecordTx>,
) {
    let counters = ctx.counters;
    let TxFrame { frame: f, expires_ns, pressure } = frame;
    // The time of the tick it was computed for (its expiry less its
    // message's period), as `replay` stamps its outputs.
    let tick_ns = expires_ns.saturating_sub(u64::from(f.period_ticks) * u64::from(ctx.plan.period_us) * 1000);
    for (b, bus) in state.iter_mut().enumerate() {
        if f.buses & (1 << b) == 0 {
            continue;
        }
        // Frames for a missing bus are dropped, and counted.
        let Some(socket) = &bus.socket else {
            counters.drop_frames(&counters.tx_dropped, 1);
            continue;
        };
        // A claimed source address: the one held now, if it may send.
        let mut id = f.id;
        if f.extended
            && let Some(c) = bus.claims.iter().find(|c| c.configured == (f.id & 0xFF) as u8)
        {
            match c.sending_address(now_us) {
                Some(a) => id = (id & !0xFF) | u32::from(a),
                None => {
                    counters.tx_held.fetch_add(1, Ordering::Relaxed);
                    continue;
                }
            }
        }
        match socket.try_send(id, f.extended, f.payload()) {
            Ok(Sent::Sent) => {
                counters.tx_sent.fetch_add(1, Ordering::Relaxed);
                if pressure {
                    counters.tx_pressure_tick.fetch_max(f.tick + 1, Ordering::Relaxed);
                }
                ctx.record(sent, tick_ns, b, id, f.extended, f.payload());
            }
            Ok(Sent::Dropped) => counters.drop_frames(&counters.tx_dropped, 1),
            Err(e) => {
                tracing::warn!(
                    interface = ctx.plan.buses[b].as_str(),
                    "CAN interface lost for output ({e}); reopening"
                );
                counters.drop_frames(&counters.tx_dropped, 1);
                bus.socket = None;
                bus.retry_at = now + BACKOFF_MIN;
            }
        }
    }
}

/// The next frame of the ring that is still current at `now_ns`; the stale
/// ones before it are dropped and counted.
fn next_fresh(ring: &mut rtrb::Consumer<TxFrame>, now_ns: u64, counters: &Counters) -> Option<TxFrame> {
    while let Ok(f) = ring.pop() {
        if now_ns <= f.expires_ns {
            return Some(f);
        }
        counters.drop_frames(&counters.tx_stale, 1);
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::service::engine::OutFrame;

    fn out(tick: u64) -> OutFrame {
        OutFrame { id: 0x0CFF_3080, extended: true, len: 8, data: [0; 8], tick, period_ticks: 10, buses: 1 }
    }

    #[test]
    fn after_a_stall_the_backlog_is_dropped_and_counted_and_the_current_frame_goes_out() {
        // 1 ms ticks from 0 ns: frames of ticks 0, 10, ..., 600 were queued
        // while the transmitter stalled; it wakes at 605 ms.
        let period_ns = 1_000_000;
        let (mut tx, mut rx) = rtrb::RingBuffer::<TxFrame>::new(128);
        for k in (0..=600).step_by(10) {
            let f = out(k);
            let expires_ns = (f.tick + u64::from(f.period_ticks)) * period_ns;
            tx.push(TxFrame { frame: f, expires_ns, pressure: true }).expect("room");
        }
        let counters = Counters::default();
        let now_ns = 605 * period_ns;
        // Ticks 0..=590 expired at 10..=600 ms: 60 stale frames. Tick 600's
        // frame is current until 610 ms: it goes out, and only it.
        let first = next_fresh(&mut rx, now_ns, &counters).expect("a current frame");
        assert_eq!(first.frame.tick, 600);
        assert!(next_fresh(&mut rx, now_ns, &counters).is_none());
        assert_eq!(counters.tx_stale.load(Ordering::Relaxed), 60);
        assert_eq!(counters.dropped_frames_total.load(Ordering::Relaxed), 60);
        // A frame exactly at its expiry time is still current.
        tx.push(TxFrame { frame: out(700), expires_ns: 710 * period_ns, pressure: true }).expect("room");
        assert!(next_fresh(&mut rx, 710 * period_ns, &counters).is_some());
    }

    /// The plan of `body` after a `[can]` section on can0 with the bundled DBC.
    fn plan_of(body: &str) -> Plan {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("c.toml");
        let dbc = concat!(env!("CARGO_MANIFEST_DIR"), "/dbc/epb-estimator.dbc");
        std::fs::write(&path, format!("[can]\ninterface = \"can0\"\ndbc = [\"{dbc}\"]\n{body}"))
            .expect("write");
        let cfg = crate::config::Config::load_with_env(Some(&path), std::iter::empty()).expect("config");
        Plan::compile(&cfg).expect("plan")
    }

    /// The transmitter's buses with their claims started and sent (no sockets).
    fn claimed(ctx: &TxContext) -> Vec<TxBus> {
        let now = std::time::Instant::now();
        let mut state: Vec<TxBus> = ctx
            .plan
            .buses
            .iter()
            .map(|_| TxBus { socket: None, backoff: BACKOFF_MIN, retry_at: now, claims: Vec::new() })
            .collect();
        for (b, bus) in state.iter_mut().enumerate() {
            start_claims(ctx, b, bus);
            bus.claims.iter_mut().for_each(|c| c.claim_sent(0));
        }
        state
    }

    const J1939_AAC: &str = "[j1939]\naddress_claim = true\narbitrary_address_capable = true\n\
                             address_range_min = 128\naddress_range_max = 131\n";

    #[test]
    fn a_move_skips_the_addresses_of_our_other_names_where_the_buses_meet() {
        // Channel a sends from 0x80 on can1, channel b from 0x81 on can2,
        // and a bridge copies can2 onto can1: 0x81 is ours on can1 too.
        let plan = plan_of(&format!(
            "[[can.bridges]]\nfrom = \"can2\"\nto = \"can1\"\n{J1939_AAC}\
             [[channels]]\nname = \"a\"\ninput_match = \"pgn\"\noutput_interfaces = [\"can1\"]\n\
             [[channels]]\nname = \"b\"\ninput_match = \"pgn\"\noutput_source_address = 0x81\n\
             output_interfaces = [\"can2\"]\n"
        ));
        assert_eq!(plan.buses, ["can0", "can1", "can2"]);
        assert!(plan.buses_meet(1, 2) && plan.buses_meet(2, 1) && !plan.buses_meet(0, 1));
        let counters = Counters::default();
        let ctx = TxContext { plan: &plan, counters: &counters, realtime_offset_ns: 0 };
        let mut state = claimed(&ctx);
        let (a, b) = (state[1].claims[0].name, state[2].claims[0].name);
        assert_eq!((state[1].claims.len(), state[2].claims.len()), (1, 1));
        assert_eq!(state[2].claims[0].address(), Some(0x81));
        // Another node claims 0x82 on can1; then a lower NAME takes 0x80:
        // not 0x81 (our b's, bridged here), not 0x82 (the other node's).
        let other = j1939::Nm::Claimed { source: 0x82, name: j1939::Name(5) };
        assert!(on_nm(&ctx, 1, &mut state, other, 100).is_empty());
        let lower = j1939::Nm::Claimed { source: 0x80, name: j1939::Name(1) };
        assert!(on_nm(&ctx, 1, &mut state, lower, 200).is_empty());
        assert_eq!(state[1].claims[0].address(), Some(0x83));
        assert_eq!(state[1].claims[0].pending_claim(), Some(j1939::address_claimed(0x83, a)));
        // The other way round: can1's frames do not reach can2, but they
        // meet can2's on can1: b losing 0x81 on can2 cannot take 0x83
        // (a's now), and 0x82 is free on can2 (claimed on can1 only).
        let lower = j1939::Nm::Claimed { source: 0x81, name: j1939::Name(1) };
        assert!(on_nm(&ctx, 2, &mut state, lower, 300).is_empty());
        assert_eq!(state[2].claims[0].address(), Some(0x82));
        assert_eq!(state[2].claims[0].pending_claim(), Some(j1939::address_claimed(0x82, b)));
    }

    #[test]
    fn our_own_name_from_elsewhere_is_reported_and_its_bridged_copy_is_not() {
        // Channel a sends from 0x80 on can1 and can2; can2 is bridged onto can1.
        let plan = plan_of(&format!(
            "[[can.bridges]]\nfrom = \"can2\"\nto = \"can1\"\n{J1939_AAC}\
             [[channels]]\nname = \"a\"\ninput_match = \"pgn\"\noutput_interfaces = [\"can1\", \"can2\"]\n"
        ));
        let counters = Counters::default();
        let ctx = TxContext { plan: &plan, counters: &counters, realtime_offset_ns: 0 };
        let mut state = claimed(&ctx);
        let ours = state[1].claims[0].name;
        assert_eq!(state[2].claims[0].name, ours);
        let same = |source| j1939::Nm::Claimed { source, name: ours };
        // On can1, our claim from can2 comes back through the bridge: ours.
        assert!(on_nm(&ctx, 1, &mut state, same(0x80), 100).is_empty());
        assert_eq!(state[1].claims[0].address(), Some(0x80));
        // From another address it is another unit: reported (once).
        assert!(on_nm(&ctx, 1, &mut state, same(0x90), 200).is_empty());
        let e = state[1].claims[0].on_message(same(0x91), 300, &|_| true, &mut |_| {});
        assert_eq!(e, None, "reported already");
        // On can2 nothing is bridged in: our NAME from 0x80 is another
        // unit's claim (the claimer reports it; a later one is not).
        assert!(on_nm(&ctx, 2, &mut state, same(0x80), 400).is_empty());
        let e = state[2].claims[0].on_message(same(0x80), 500, &|_| true, &mut |_| {});
        assert_eq!(e, None, "reported already");
        // The bridged copy left can1's report to come: a fresh claimer
        // reports the first claim from elsewhere.
        let mut fresh = claimed(&ctx);
        assert!(on_nm(&ctx, 1, &mut fresh, same(0x80), 100).is_empty());
        let e = fresh[1].claims[0].on_message(same(0x90), 200, &|_| true, &mut |_| {});
        assert_eq!(e, Some(j1939::Event::SameName { source: 0x90 }));
    }
}
