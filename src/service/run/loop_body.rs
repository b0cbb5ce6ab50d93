//! The body of the realtime loop thread: per tick, takes each slot's new
//! input frames from the handover, notes an overrun and how late the
//! tick's frames are, steps the engine, and pushes its frames into the
//! output ring with their expiry time. No allocation, no lock, no
//! blocking call.

use std::ops::ControlFlow;
use std::sync::Arc;
use std::sync::atomic::Ordering;

use super::handover::{InputPublisher, InputWindow, SlotOut, first_taker, slot_is_fd, slot_map, slot_pair};
use super::record::{RECORD_RING, RecordTx, Recorded, record};
use super::shared::{Counters, TxFrame};
use crate::plan::{ChannelPlan, Plan};
use crate::rt;
use crate::service::engine::{self, Engine, LoopHealth};

/// The room of the output ring, from the loop to the transmitter.
const OUT_RING: usize = 1024;

/// One tick of `run`'s loop thread, a named type so that the tests can
/// drive it as the loop does (tests/loop_allocates_nothing.rs holds it to
/// zero allocations; tests/record_replay.rs replays what it records):
/// takes each channel's newest input frames from the receive side, applies
/// each at the first tick at or after its kernel stamp, notes an overrun,
/// steps the engine, and hands the frames out with their expiry time.
pub struct LoopBody {
    engine: Engine,
    /// One per channel's input, then one per channel's clamp force request
    /// ([`slot_map`]).
    slots: Vec<SlotOut>,
    /// Per slot: its channel, and whether it carries the request.
    slot_channel: Vec<(usize, bool)>,
    /// Per slot, the sequence number of the newest frame applied, and
    /// the receiver's reject count taken so far.
    applied: Vec<u64>,
    rejected_taken: Vec<u64>,
    /// CLOCK_MONOTONIC of tick 0's deadline, set at tick 0.
    base_ns: u64,
    period_ns: u64,
    overrun_after_ns: u64,
    counters: Arc<Counters>,
    out_tx: rtrb::Producer<TxFrame>,
    rec_tx: Option<RecordTx>,
    /// CLOCK_REALTIME − CLOCK_MONOTONIC, for record timestamps.
    realtime_offset_ns: i128,
    /// How late this tick's frames count as (0 when its wake was on
    /// time), the latest late wake and its last tick (see
    /// `note_lateness`), and the shortest output period of the plan.
    catch_up_late_ns: u64,
    stall_late_ns: u64,
    stall_tick: u64,
    min_message_period_ns: u64,
    /// Per channel, the ID of its EPBE_Pressure as the engine sends it.
    pressure_ids: Vec<u32>,
    #[cfg(feature = "fault-injection")]
    fault: crate::service::fault::Fault,
}

/// The other ends of a [`LoopBody`]'s handovers, for a test that drives it.
pub struct LoopPorts {
    pub inputs: InputPublisher,
    pub out: rtrb::Consumer<TxFrame>,
    pub records: rtrb::Consumer<Recorded>,
    /// The loop's frames that found the record ring full, not yet marked.
    pub record_missing: Arc<std::sync::atomic::AtomicU64>,
    pub counters: Arc<Counters>,
}

impl LoopBody {
    /// A loop body for `plan` with its ports; tick 0's deadline at
    /// `base_ns` on the monotonic clock, records stamped as if the wall
    /// clock were `realtime_offset_ns` ahead of it.
    pub fn new(
        plan: &Plan,
        overrun_after_us: u32,
        base_ns: u64,
        realtime_offset_ns: i128,
    ) -> (LoopBody, LoopPorts) {
        let slot_channel = slot_map(plan);
        let (slot_in, slot_out): (Vec<_>, Vec<_>) =
            slot_channel.iter().map(|&(ch, is_request)| slot_pair(slot_is_fd(plan, ch, is_request))).unzip();
        let (out_tx, out) = rtrb::RingBuffer::<TxFrame>::new(OUT_RING);
        let (rec_tx, records) = rtrb::RingBuffer::<Recorded>::new(RECORD_RING);
        let rec_tx = RecordTx::new(rec_tx);
        let record_missing = rec_tx.missing();
        let counters = Arc::new(Counters::default());
        let body = LoopBody {
            engine: Engine::new(plan.clone()),
            slots: slot_out,
            applied: vec![0; slot_channel.len()],
            rejected_taken: vec![0; slot_channel.len()],
            slot_channel,
            base_ns,
            period_ns: u64::from(plan.period_us) * 1000,
            overrun_after_ns: u64::from(overrun_after_us) * 1000,
            counters: counters.clone(),
            out_tx,
            rec_tx: Some(rec_tx),
            realtime_offset_ns,
            catch_up_late_ns: 0,
            stall_late_ns: 0,
            stall_tick: 0,
            pressure_ids: plan.channels.iter().map(|c| c.pressure.0.id).collect(),
            min_message_period_ns: plan
                .channels
                .iter()
                .flat_map(ChannelPlan::outputs)
                .map(|m| u64::from(m.period_ticks))
                .min()
                .unwrap_or(1)
                * u64::from(plan.period_us)
                * 1000,
            #[cfg(feature = "fault-injection")]
            fault: crate::service::fault::Fault::from_env(),
        };
        let inputs = InputPublisher::new(plan, slot_in);
        (body, LoopPorts { inputs, out, records, record_missing, counters })
    }

    /// Records nothing: the inputs consumed are not handed to a record
    /// writer (there is none without `--record`).
    pub(super) fn without_record(&mut self) {
        self.rec_tx = None;
    }

    /// The engine, for a test's look at its state.
    pub fn engine(&self) -> &Engine {
        &self.engine
    }

    /// One tick: no allocation, no lock, no blocking call.
    pub fn tick(&mut self, tick: rt::LoopTick) -> ControlFlow<()> {
        #[cfg(feature = "fault-injection")]
        self.fault.at_loop_tick(tick.index);
        if tick.index == 0 && self.base_ns == 0 {
            self.base_ns = rt::clock::now_ns().saturating_sub(tick.wake_latency_ns);
        }
        self.take_inputs(tick.index);
        // Overrun: the loop fell behind by more than the configured
        // lateness (one output period by default). Shorter misses are
        // stepped through exactly and counted in EPBE_DeadlineMisses.
        if tick.catch_up && tick.wake_latency_ns >= self.overrun_after_ns {
            self.engine.note_overrun();
        }
        self.note_lateness(&tick);
        let health = self.health(&tick);
        self.step(health);
        ControlFlow::Continue(())
    }

    /// Takes each slot's frames whose time has come at tick `index`.
    fn take_inputs(&mut self, index: u64) {
        let counters = &*self.counters;
        // The tick's time: its deadline on the grid.
        let t_ns = self.base_ns + index * self.period_ns;
        // The same tick on the wall clock, for the record.
        let t_us = ((i128::from(t_ns) + self.realtime_offset_ns).max(0) / 1000) as u64;
        for (slot, out) in self.slots.iter_mut().enumerate() {
            let (ch, is_request) = self.slot_channel[slot];
            let mut take = Take {
                engine: &mut self.engine,
                applied: &mut self.applied[slot],
                rejected_taken: &mut self.rejected_taken[slot],
                rec_tx: &mut self.rec_tx,
                counters,
                ch,
                is_request,
                t_us,
                base_ns: self.base_ns,
                period_ns: self.period_ns,
                tick: index,
            };
            match out {
                SlotOut::Classic(o) => take.window(o.read()),
                SlotOut::Fd(o) => take.window(o.read()),
            }
        }
    }

    /// The stall window: one shortest output period, in ticks.
    fn stall_window_ticks(&self) -> u64 {
        (self.min_message_period_ns / self.period_ns).max(1)
    }

    /// How late this tick's frames count as.
    ///
    /// A wake later than a message's period makes every frame of that
    /// message stale at once: sending them would be a burst of old
    /// estimates just before the current ones. A shorter miss keeps them
    /// (they are less than one period old). After a long stall the loop
    /// may need more than one wake to catch up (stepping through a long
    /// stall's ticks takes milliseconds on a slow CPU): a late wake within
    /// the shortest output period of the stall's last tick counts as late
    /// as the stall, so its frames, which would come out late and back to
    /// back with the next ones, are stale too. Beyond that window a late
    /// wake counts for itself alone: a loop that keeps waking a little
    /// late never stops its output.
    fn note_lateness(&mut self, tick: &rt::LoopTick) {
        let window_ticks = self.stall_window_ticks();
        if tick.wake_latency_ns >= self.period_ns {
            let in_window = tick.index <= self.stall_tick + window_ticks;
            // The ticks of one wake share its latency, so the window ends
            // one shortest output period after the stall's own last tick;
            // the smaller late wakes inside it do not extend it.
            if !in_window || tick.wake_latency_ns >= self.stall_late_ns {
                self.stall_late_ns = tick.wake_latency_ns;
                self.stall_tick = tick.index;
            }
            self.catch_up_late_ns = self.stall_late_ns.max(tick.wake_latency_ns);
        } else {
            self.catch_up_late_ns = 0;
        }
    }

    /// The loop's health as this tick's frames report it.
    ///
    /// An Overrun noted while frames are being dropped is kept through the
    /// stall's window (one shortest output period after its last tick): a
    /// frame emitted then may still be dropped by a transmitter that is
    /// itself catching up, and the first one that gets out must say
    /// Overrun. So one or two frames say it, never none. The window also
    /// lasts until the transmitter has sent an EPBE_Pressure computed
    /// after the stall (all of them say Overrun until then): on a CPU it
    /// shares with this loop (a one-CPU box; the transmitter is one
    /// priority below the loop, or at the normal priority when the loop's
    /// is 1 or refused) it may get to run only after the loop caught up,
    /// and would then drop as stale every frame of the window. (A
    /// transmitter that never sent one, as in tests that drive this body
    /// alone, holds nothing.)
    fn health(&self, tick: &rt::LoopTick) -> LoopHealth {
        let counters = &*self.counters;
        let sent = counters.tx_pressure_tick.load(Ordering::Relaxed);
        let tx_behind = sent != 0 && sent <= self.stall_tick + 1;
        let in_stall_window = self.stall_late_ns >= self.min_message_period_ns
            && (tick.index <= self.stall_tick + self.stall_window_ticks() || tx_behind);
        LoopHealth {
            deadline_misses: tick.missed_total,
            wake_latency_ns: tick.wake_latency_ns,
            catching_up: self.catch_up_late_ns >= self.min_message_period_ns || in_stall_window,
            dropped_frames: counters.dropped_frames_total.load(Ordering::Relaxed),
            dropped_inputs: counters.dropped_inputs_total.load(Ordering::Relaxed),
        }
    }

    /// Steps the engine and pushes the frames it emits into the output
    /// ring, each with the time after which it is stale.
    fn step(&mut self, health: LoopHealth) {
        let counters = &*self.counters;
        let (base_ns, period_ns, out_tx) = (self.base_ns, self.period_ns, &mut self.out_tx);
        let late_ns = self.catch_up_late_ns;
        let pressure_ids = &self.pressure_ids;
        self.engine.step(health, &mut |ch, f| {
            let message_period_ns = u64::from(f.period_ticks) * period_ns;
            let expires_ns = if late_ns >= message_period_ns {
                0
            } else {
                base_ns + f.tick * period_ns + message_period_ns
            };
            // Stale already: counted, and never queued, so that after a
            // long stall of several channels the dead frames cannot fill
            // the ring ahead of the current ones.
            if expires_ns == 0 {
                counters.drop_frames(&counters.tx_stale, 1);
            } else if out_tx
                .push(TxFrame { frame: *f, expires_ns, pressure: pressure_ids.get(ch) == Some(&f.id) })
                .is_err()
            {
                counters.drop_frames(&counters.out_ring_full, 1);
            }
        });
    }
}

/// What the loop needs to take one slot's frames at one tick.
struct Take<'a> {
    engine: &'a mut Engine,
    /// The slot's sequence number of the newest frame applied, and the
    /// receiver's reject count taken so far.
    applied: &'a mut u64,
    rejected_taken: &'a mut u64,
    rec_tx: &'a mut Option<RecordTx>,
    counters: &'a Counters,
    ch: usize,
    is_request: bool,
    /// The tick's time on the wall clock, for the record.
    t_us: u64,
    base_ns: u64,
    period_ns: u64,
    tick: u64,
}

impl Take<'_> {
    /// Counts the slot's rejects, notes a handover loss, and offers each
    /// frame not yet applied whose tick has come, in order.
    fn window<const N: usize>(&mut self, window: &InputWindow<N>) {
        let bus = self.engine.plan().channels[self.ch].input_bus as u8;
        self.take_rejects(window, bus);
        self.note_loss(window, bus);
        self.apply(window, bus);
    }

    /// Frames the receiver rejected (length, checksum): counted at the
    /// tick that sees them (and recorded with it), so that a flood that
    /// never pauses is counted as it comes.
    fn take_rejects<const N: usize>(&mut self, window: &InputWindow<N>, bus: u8) {
        let (ch, is_request, t_us, counters) = (self.ch, self.is_request, self.t_us, self.counters);
        if window.rejected > *self.rejected_taken {
            let n = window.rejected - *self.rejected_taken;
            *self.rejected_taken = window.rejected;
            if is_request {
                self.engine.note_request_rejected(ch, n);
            } else {
                self.engine.note_rejected(ch, n);
            }
            counters.inputs_rejected.fetch_add(n, Ordering::Relaxed);
            // Recorded as frames of this tick, so that a replay of the
            // record rejects them on the same tick (up to the few kept).
            let kept = window.rejected_len.min(usize::try_from(n).unwrap_or(usize::MAX));
            for s in &window.rejected_samples[window.rejected_len - kept..window.rejected_len] {
                if first_taker(self.engine.plan(), bus, s) == Some((ch, is_request)) {
                    record(self.rec_tx, t_us, bus, s, counters);
                }
            }
        }
    }

    /// Sequence numbers are per slot: a gap before the oldest sample not
    /// yet applied is frames the window lost before the loop could take
    /// them, counted and recorded as such.
    fn note_loss<const N: usize>(&mut self, window: &InputWindow<N>, bus: u8) {
        let (t_us, counters) = (self.t_us, self.counters);
        let applied = &mut *self.applied;
        if let Some(first) = window.samples[..window.len].iter().find(|s| s.seq > *applied)
            && first.seq > *applied + 1
        {
            let lost = first.seq - *applied - 1;
            counters.inputs_dropped.fetch_add(lost, Ordering::Relaxed);
            counters.dropped_inputs_total.fetch_add(lost, Ordering::Relaxed);
            *applied = first.seq - 1;
            // The good frame after the gap is not rejected for its
            // counter's step, here and in a replay of the record.
            self.engine.note_inputs_dropped(lost);
            if let Some(rec_tx) = self.rec_tx.as_mut() {
                rec_tx.push(Recorded { t_us, bus, dropped: lost, ..Recorded::default() }, counters);
            }
        }
    }

    /// Each frame at the first tick at or after its stamp, in order: the
    /// newest one at this tick holds.
    fn apply<const N: usize>(&mut self, window: &InputWindow<N>, bus: u8) {
        let (ch, is_request, t_us, counters) = (self.ch, self.is_request, self.t_us, self.counters);
        let applied = &mut *self.applied;
        for s in &window.samples[..window.len] {
            if s.seq <= *applied {
                continue;
            }
            if engine::tick_of(s.rx_ns, self.base_ns, self.period_ns) > self.tick {
                break;
            }
            *applied = s.seq;
            if is_request {
                if self.engine.offer_request(ch, s.payload()).is_err() {
                    counters.inputs_rejected.fetch_add(1, Ordering::Relaxed);
                }
                if first_taker(self.engine.plan(), bus, s) == Some((ch, true)) {
                    record(self.rec_tx, t_us, bus, s, counters);
                }
                continue;
            }
            let lost_before = self.engine.lost_inputs(ch);
            if self.engine.offer(ch, s.payload()).is_err() {
                counters.inputs_rejected.fetch_add(1, Ordering::Relaxed);
            }
            let lost = self.engine.lost_inputs(ch) - lost_before;
            if lost > 0 {
                counters.inputs_lost.fetch_add(lost, Ordering::Relaxed);
            }
            if first_taker(self.engine.plan(), bus, s) == Some((ch, false)) {
                record(self.rec_tx, t_us, bus, s, counters);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The loop body of the bundled configuration, its deadline at 1 s,
    /// with one input of 500 kPa published at tick 0.
    struct Rig {
        body: LoopBody,
        ports: LoopPorts,
        period_ns: u64,
    }

    impl Rig {
        fn new() -> Rig {
            let cfg = crate::config::Config::load_with_env(None, std::iter::empty()).expect("config");
            let plan = Plan::compile(&cfg).expect("plan");
            let (body, mut ports) = LoopBody::new(&plan, cfg.rt.overrun_after_us, 1_000_000_000, 0);
            let mut frame = [0u8; 64];
            let n = plan.channels[0].input_frame(500.0, 0, &mut frame);
            let (id, ext) = (plan.channels[0].route.id, plan.channels[0].route.extended);
            ports.inputs.publish(0, 1_000_000_000, id, ext, &frame[..n]);
            Rig { body, ports, period_ns: u64::from(plan.period_us) * 1000 }
        }
    }

    /// Tick `index`, a catch-up one or not, woken `wake_latency_ns` late.
    fn tick(index: u64, catch_up: bool, wake_latency_ns: u64) -> rt::LoopTick {
        rt::LoopTick { index, catch_up, wake_latency_ns, missed_total: 0 }
    }

    #[test]
    fn a_wake_later_than_a_period_makes_the_caught_up_frames_stale_at_once() {
        let Rig { mut body, mut ports, period_ns } = Rig::new();
        for k in 0..100 {
            let _ = body.tick(tick(k, false, 20_000));
        }
        let normal: Vec<TxFrame> = std::iter::from_fn(|| ports.out.pop().ok()).collect();
        assert!(
            normal.iter().all(|f| f.expires_ns
                == 1_000_000_000 + (f.frame.tick + u64::from(f.frame.period_ticks)) * period_ns)
        );
        // A 600 ms late wake: ticks 100..700 stepped through, then 700 on time.
        for k in 100..700 {
            let _ = body.tick(tick(k, true, 600_000_000));
        }
        // The wake's own tick (due, and not a catch-up one), then: stepping
        // them took 4 ms, so the next wake catches up 4 more ticks.
        let _ = body.tick(tick(700, false, 600_000_000));
        for k in 701..704 {
            let _ = body.tick(tick(k, true, 4_000_000));
        }
        let _ = body.tick(tick(704, false, 4_000_000));
        let caught_up: Vec<TxFrame> = std::iter::from_fn(|| ports.out.pop().ok()).collect();
        for f in &caught_up {
            let ten_ms = f.frame.period_ticks == 10;
            if f.frame.tick < 704 && ten_ms {
                assert_eq!(f.expires_ns, 0, "tick {}: stale at once", f.frame.tick);
            } else {
                assert!(f.expires_ns > 0, "tick {} (period {}) is kept", f.frame.tick, f.frame.period_ticks);
            }
        }
        for k in 705..=710 {
            let _ = body.tick(tick(k, false, 20_000));
        }
        let current: Vec<TxFrame> = std::iter::from_fn(|| ports.out.pop().ok()).collect();
        assert!(current.iter().any(|f| f.frame.tick == 710 && f.expires_ns > 0), "the current frames go out");
        // The first current EPBE_Pressure says Overrun (status 4), the
        // frames before it having been dropped.
        let first =
            current.iter().find(|f| f.frame.id == 0x0CFF_3080 && f.expires_ns > 0).expect("a pressure frame");
        assert_eq!((first.frame.tick, first.frame.data[4] >> 4), (710, 4));
        // A loop that keeps waking 1.1 ms late after a 12 ms stall: the
        // frames of the stall's window are dropped, then they go out again
        // and the Overrun is cleared by the first one sent.
        let mut k = 720;
        let _ = body.tick(tick(k, true, 12_000_000));
        let _ = body.tick(tick(k + 1, false, 12_000_000));
        k += 2;
        let _ = std::iter::from_fn(|| ports.out.pop().ok()).count();
        for _ in 0..100 {
            let _ = body.tick(tick(k, false, 1_100_000));
            k += 1;
        }
        let later: Vec<TxFrame> = std::iter::from_fn(|| ports.out.pop().ok()).collect();
        let sent: Vec<&TxFrame> =
            later.iter().filter(|f| f.frame.id == 0x0CFF_3080 && f.expires_ns > 0).collect();
        assert!(sent.len() >= 8, "output goes on while the loop wakes a little late: {} frames", sent.len());
        assert_eq!(sent[0].frame.data[4] >> 4, 4, "the first one sent says Overrun");
        // (The input of this test is stale by now: InputStale, not Overrun.)
        assert!(sent[1..].iter().all(|f| f.frame.data[4] >> 4 == 1), "then no Overrun");
        // A 1.5 ms late wake keeps its caught-up frames: less than a period old.
        let _ = body.tick(tick(k, false, 20_000));
        let start = k + 1;
        for j in start..start + 10 {
            let _ = body.tick(tick(j, true, 1_500_000));
        }
        let short: Vec<TxFrame> = std::iter::from_fn(|| ports.out.pop().ok()).collect();
        assert!(short.iter().any(|f| f.frame.period_ticks == 10 && f.expires_ns > 0), "{short:?}");
    }

    #[test]
    fn a_stall_keeps_its_overrun_until_the_transmitter_has_sent_a_pressure_frame_after_it() {
        let Rig { mut body, mut ports, .. } = Rig::new();
        // A transmitter that has sent tick 0's EPBE_Pressure, before the stall.
        ports.counters.tx_pressure_tick.store(1, Ordering::Relaxed);
        for k in 0..100 {
            let _ = body.tick(tick(k, false, 20_000));
        }
        let _ = std::iter::from_fn(|| ports.out.pop().ok()).count();
        // A 600 ms late wake, then on-time ticks far past the stall's
        // 10-tick window, the transmitter not having sent a frame since:
        // every EPBE_Pressure says Overrun (it may drop any of them).
        for k in 100..700 {
            let _ = body.tick(tick(k, true, 600_000_000));
        }
        for k in 700..=760 {
            let _ = body.tick(tick(k, false, 20_000));
        }
        let status = |f: &TxFrame| f.frame.data[4] >> 4;
        let pressure = |v: Vec<TxFrame>| -> Vec<TxFrame> {
            v.into_iter().filter(|f| f.frame.id == 0x0CFF_3080 && f.expires_ns > 0).collect()
        };
        let held = pressure(std::iter::from_fn(|| ports.out.pop().ok()).collect());
        assert!(held.len() >= 5, "{} frames", held.len());
        assert!(held.iter().all(|f| status(f) == 4), "{:?}", held.iter().map(status).collect::<Vec<_>>());
        // The transmitter sends one of them (an older EPBE_Pressure, of
        // the stall's own tick 699, holds nothing): the next frame says
        // Overrun and clears it.
        ports.counters.tx_pressure_tick.store(699 + 1, Ordering::Relaxed);
        for k in 761..=770 {
            let _ = body.tick(tick(k, false, 20_000));
        }
        let still = pressure(std::iter::from_fn(|| ports.out.pop().ok()).collect());
        assert!(!still.is_empty() && still.iter().all(|f| status(f) == 4));
        assert!(held.iter().all(|f| f.pressure) && still.iter().all(|f| f.pressure));
        ports.counters.tx_pressure_tick.store(held[0].frame.tick + 1, Ordering::Relaxed);
        for k in 771..=830 {
            let _ = body.tick(tick(k, false, 20_000));
        }
        let after = pressure(std::iter::from_fn(|| ports.out.pop().ok()).collect());
        assert!(after.len() >= 5, "{} frames", after.len());
        assert_eq!(status(&after[0]), 4);
        // (The input of this test is stale by now: InputStale, not Overrun.)
        assert!(
            after[1..].iter().all(|f| status(f) == 1),
            "{:?}",
            after.iter().map(status).collect::<Vec<_>>()
        );
    }
}
