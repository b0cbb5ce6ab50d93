//! What the estimator says about itself, pinned at the engine (the code
//! that runs inside the loop of `run`, `latency` and `replay`):
//!
//! - every output frame carries the tick it was computed for and its
//!   message's period, so a transmitter can drop it once it is stale;
//! - after a stall the Overrun is kept through the catch-up, so the first
//!   current frame says Overrun;
//! - status precedence InputLost > InputInvalid > Overrun > InputStale > Valid;
//! - EPBE_MaxLatency covers exactly the wakes since that channel's previous
//!   EPBE_Health frame, wherever the cadence is anchored;
//! - output counters wrap at 2^length, and a checksum byte of either byte
//!   order is computed over the other bytes.

use std::path::Path;

use epb_estimator::can::codec::{Database, crc8_j1850};
use epb_estimator::config::Config;
use epb_estimator::plan::Plan;
use epb_estimator::service::engine::{Engine, LoopHealth, OutFrame, Status};

const PRESSURE_ID: u32 = 0x0CFF_3080;
const HEALTH_ID: u32 = 0x18FF_3280;

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn bundled() -> Engine {
    let cfg = Config::load_with_env(None, std::iter::empty()).expect("bundled config");
    Engine::new(Plan::compile(&cfg).expect("bundled plan"))
}

/// Drives an engine tick by tick: a good input frame every 10 ticks while
/// `feed` says so, frames collected with the tick they were emitted at.
struct Bench {
    engine: Engine,
    counter: u64,
    frames: Vec<(u64, OutFrame)>,
}

impl Bench {
    fn new(engine: Engine) -> Bench {
        Bench { engine, counter: 0, frames: Vec::new() }
    }

    fn input(&mut self, p_kpa: f64) {
        let mut data = [0u8; 64];
        let n = self.engine.plan().channels[0].input_frame(p_kpa, self.counter, &mut data);
        self.counter += 1;
        self.engine.offer(0, &data[..n]).expect("a good frame");
    }

    fn tick(&mut self, feed: bool, health: LoopHealth) {
        if feed && self.engine.tick().is_multiple_of(10) {
            self.input(500.0);
        }
        let tick = self.engine.tick();
        let frames = &mut self.frames;
        self.engine.step(health, &mut |_, f| frames.push((tick, *f)));
    }

    fn status_of(f: &OutFrame) -> u8 {
        (f.data[4] >> 4) & 0x0F
    }

    /// Statuses of the EPBE_Pressure frames emitted in `ticks`.
    fn statuses(&self, ticks: std::ops::Range<u64>) -> Vec<u8> {
        self.frames
            .iter()
            .filter(|(k, f)| ticks.contains(k) && f.id == PRESSURE_ID)
            .map(|(_, f)| Bench::status_of(f))
            .collect()
    }
}

#[test]
fn every_output_frame_carries_its_tick_and_period() {
    let mut b = Bench::new(bundled());
    for _ in 0..2001 {
        b.tick(true, LoopHealth::default());
    }
    assert!(b.frames.len() > 400);
    for (k, f) in &b.frames {
        assert_eq!(f.tick, *k, "0x{:08X}", f.id);
        let period = if [PRESSURE_ID, 0x0CFF_3180, 0x0CFF_3480].contains(&f.id) { 10 } else { 1000 };
        assert_eq!(f.period_ticks, period, "0x{:08X}", f.id);
    }
}

#[test]
fn overrun_is_kept_through_a_catch_up_for_the_first_current_frame() {
    let mut b = Bench::new(bundled());
    for _ in 0..100 {
        b.tick(true, LoopHealth::default());
    }
    // A 600 ms stall: the loop wakes 600 ms late and steps through the
    // missed ticks back to back (catching up), noting the overrun on each.
    // The last missed tick (700) has a frame due: the catch-up ends on an
    // emission, the hard case.
    let late = LoopHealth { wake_latency_ns: 600_000_000, catching_up: true, ..LoopHealth::default() };
    for _ in 100..=700 {
        b.engine.note_overrun();
        b.tick(true, late);
    }
    // The wake's own tick, then normal ticks again.
    for _ in 701..800 {
        b.tick(true, LoopHealth::default());
    }
    assert!(b.statuses(0..100).iter().all(|&s| s == Status::Valid as u8));
    // Frames computed during the catch-up are stale (the transmitter drops
    // them); they say Overrun too.
    assert!(b.statuses(100..701).iter().all(|&s| s == Status::Overrun as u8));
    // The first current frame (tick 710) says Overrun, the next ones Valid.
    let after = b.statuses(701..800);
    assert_eq!(after[0], Status::Overrun as u8, "{after:?}");
    assert!(after[1..].iter().all(|&s| s == Status::Valid as u8), "{after:?}");
}

#[test]
fn status_precedence_is_lost_invalid_overrun_stale_valid() {
    // Stale plus overrun: Overrun.
    let mut b = Bench::new(bundled());
    b.tick(true, LoopHealth::default());
    for _ in 1..150 {
        b.tick(false, LoopHealth::default());
    }
    assert_eq!(b.engine.view(0).status, Status::InputStale);
    b.engine.note_overrun();
    for _ in 150..160 {
        b.tick(false, LoopHealth::default());
    }
    assert_eq!(b.statuses(150..160), [Status::Overrun as u8]);
    // Invalid plus overrun: InputInvalid.
    let mut bad = [0u8; 64];
    let n = b.engine.plan().channels[0].input_frame(500.0, b.counter, &mut bad);
    bad[7] ^= 0xFF;
    assert!(b.engine.offer(0, &bad[..n]).is_err());
    b.engine.note_overrun();
    for _ in 160..170 {
        b.tick(false, LoopHealth::default());
    }
    assert_eq!(b.statuses(160..170), [Status::InputInvalid as u8]);
    // Lost (no valid input for more than lost_after_ms) beats a recent
    // invalid frame: InputLost, with nothing estimated.
    for _ in 170..1010 {
        b.tick(false, LoopHealth::default());
    }
    assert!(b.engine.offer(0, &bad[..n]).is_err());
    for _ in 1010..1020 {
        b.tick(false, LoopHealth::default());
    }
    let lost: Vec<&OutFrame> = b
        .frames
        .iter()
        .filter(|(k, f)| (1010..1020).contains(k) && f.id == PRESSURE_ID)
        .map(|(_, f)| f)
        .collect();
    assert_eq!(lost.len(), 1);
    assert_eq!(Bench::status_of(lost[0]), Status::InputLost as u8);
    assert_eq!(lost[0].data[..4], [0xFF; 4], "pressures not available");
}

#[test]
fn max_latency_covers_exactly_the_wakes_since_the_previous_health_frame() {
    let mut b = Bench::new(bundled());
    // No input until tick 500: the cadence is anchored there, health frames
    // go out at 500, 1500, 2500, 3500.
    let wake = |k: u64| match k {
        1_600 => 300_000, // 300 µs, after the 1500 frame
        2_499 => 40_000,  // the last wake before the 2500 frame
        2_500 => 90_000,  // the 2500 frame's own wake, in its window
        3_500 => 70_000,  // the 3500 frame's own wake
        _ => 5_000,
    };
    for k in 0..3501u64 {
        let health = LoopHealth { wake_latency_ns: wake(k), ..LoopHealth::default() };
        b.tick(k >= 500, health);
    }
    let health: Vec<(u64, u16)> = b
        .frames
        .iter()
        .filter(|(_, f)| f.id == HEALTH_ID)
        .map(|(k, f)| (*k, u16::from_le_bytes([f.data[2], f.data[3]])))
        .collect();
    let ticks: Vec<u64> = health.iter().map(|h| h.0).collect();
    assert_eq!(ticks, [0, 500, 1500, 2500, 3500]);
    // 1500 covers 501..=1500; 2500 covers 1501..=2500, with the 300 µs
    // wake at 1600; 3500 covers 2501..=3500, its own 70 µs wake included.
    assert_eq!(health.iter().map(|h| h.1).collect::<Vec<_>>(), [5, 5, 5, 300, 70], "{health:?}");
}

#[test]
fn output_counters_wrap_at_their_length_and_checksums_may_be_motorola() {
    // The bundled DBC with EPBE_Pressure's counter widened to 6 bits and
    // its checksum written big-endian (start bit 63).
    let text = std::fs::read_to_string(root().join("dbc/epb-estimator.dbc")).expect("bundled DBC");
    let pressure = text.find("BO_ 2365534336 EPBE_Pressure").expect("EPBE_Pressure");
    let end = pressure + text[pressure..].find("\n\n").expect("end of message");
    let edited = text[pressure..end]
        .replace("EPBE_Counter : 48|4@1+ (1,0) [0|15]", "EPBE_Counter : 48|6@1+ (1,0) [0|63]")
        .replace("EPBE_Checksum : 56|8@1+", "EPBE_Checksum : 63|8@0+");
    assert_ne!(edited, text[pressure..end]);
    let text = format!("{}{edited}{}", &text[..pressure], &text[end..]);
    let dir = tempfile::tempdir().expect("temp dir");
    let dbc = dir.path().join("wide.dbc");
    std::fs::write(&dbc, &text).expect("write DBC");
    let db = Database::load_file(&dbc).expect("DBC");
    assert!(db.left_out().is_empty(), "{:?}", db.left_out());
    let cfg_path = dir.path().join("wide.toml");
    std::fs::write(&cfg_path, format!("[can]\ndbc = [\"{}\"]\n", dbc.display())).expect("write config");
    let cfg = Config::load_with_env(Some(&cfg_path), std::iter::empty()).expect("config");
    let mut b = Bench::new(Engine::new(Plan::compile(&cfg).expect("plan")));
    for _ in 0..700 {
        b.tick(true, LoopHealth::default());
    }
    let frames: Vec<&OutFrame> =
        b.frames.iter().filter(|(_, f)| f.id == PRESSURE_ID).map(|(_, f)| f).collect();
    assert_eq!(frames.len(), 70);
    for (n, f) in frames.iter().enumerate() {
        assert_eq!(u64::from(f.data[6] & 0x3F), n as u64 % 64, "frame {n}: a 6-bit counter");
        assert_eq!(f.data[7], crc8_j1850(&f.data[..7]), "frame {n}: CRC in byte 7");
    }
}

/// Steps `b` without input until the engine's tick is `until`.
fn idle_until(b: &mut Bench, until: u64) {
    while b.engine.tick() < until {
        b.tick(false, LoopHealth::default());
    }
}

#[test]
fn freshness_turns_exactly_at_stale_after_and_lost_after() {
    let mut b = Bench::new(bundled());
    let (stale, lost) = {
        let ch = &b.engine.plan().channels[0];
        (ch.stale_after_ticks, ch.lost_after_ticks)
    };
    idle_until(&mut b, 1000);
    b.input(500.0);
    let at = b.engine.tick();
    let status_at = |b: &mut Bench, tick: u64| {
        idle_until(b, tick);
        b.engine.view(0).status
    };
    assert_eq!(status_at(&mut b, at + stale), Status::Valid, "{stale} ticks old: still fresh");
    assert_eq!(status_at(&mut b, at + stale + 1), Status::InputStale);
    assert_eq!(status_at(&mut b, at + lost), Status::InputStale, "{lost} ticks old: not lost yet");
    assert_eq!(status_at(&mut b, at + lost + 1), Status::InputLost);
}

#[test]
fn an_invalid_frame_counts_for_stale_after_from_its_own_tick() {
    let mut b = Bench::new(bundled());
    let stale = b.engine.plan().channels[0].stale_after_ticks;
    idle_until(&mut b, 1000);
    b.input(500.0);
    b.tick(false, LoopHealth::default());
    // Nothing rejected: no change.
    b.engine.note_rejected(0, 0);
    assert_eq!((b.engine.view(0).status, b.engine.rejected(0)), (Status::Valid, 0));
    // Two frames rejected at the receiver, at tick 1001.
    let at = b.engine.tick();
    b.engine.note_rejected(0, 2);
    assert_eq!((b.engine.view(0).status, b.engine.rejected(0)), (Status::InputInvalid, 2));
    idle_until(&mut b, at + stale);
    assert_eq!(b.engine.view(0).status, Status::InputInvalid, "{stale} ticks after the invalid frame");
    // Past stale_after of the invalid frame: the valid one's age decides.
    idle_until(&mut b, at + stale + 1);
    assert_eq!(b.engine.view(0).status, Status::InputStale);
}

#[test]
fn a_clock_step_loses_the_input_at_once() {
    let mut b = Bench::new(bundled());
    b.input(500.0);
    b.tick(false, LoopHealth::default());
    assert_eq!(b.engine.view(0).status, Status::Valid);
    b.engine.restart_inputs();
    assert_eq!(b.engine.view(0).status, Status::InputLost);
}

#[test]
fn an_input_exactly_lost_after_the_previous_one_continues_the_model() {
    // At rest at 100 kPa, then 800 kPa: the chamber fills. The next frame
    // comes exactly lost_after_ms later: not lost, so the model goes on
    // (a twin that got no frame has the same state); one tick later it
    // would start again at rest at 800 kPa.
    let fill = |gap_extra: u64| {
        let mut b = Bench::new(bundled());
        let lost = b.engine.plan().channels[0].lost_after_ticks;
        for k in 0..300 {
            b.input(100.0);
            idle_until(&mut b, 10 * (k + 1));
        }
        b.input(800.0);
        let at = b.engine.tick();
        idle_until(&mut b, at + lost + gap_extra);
        let twin = b.engine.view(0).estimate.map(|e| e.p_chamber_kpa);
        b.input(800.0);
        let after = b.engine.view(0).estimate.expect("estimating").p_chamber_kpa;
        (twin, after)
    };
    let (twin, after) = fill(0);
    let twin = twin.expect("not lost: estimating");
    // Within a second the chamber is near 800 kPa, but not at rest there.
    assert!(twin < 800.0 - 1e-6, "the chamber is still filling: {twin} kPa");
    assert_eq!(after, twin, "exactly lost_after_ms: the model goes on");
    let (lost, restarted) = fill(1);
    assert_eq!(lost, None, "lost: nothing estimated");
    assert_eq!(restarted, 800.0, "one tick later: at rest at the new input");
}
