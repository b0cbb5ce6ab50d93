//! The input message's own integrity (docs/can.md "Input integrity"): its
//! CRC-8 SAE J1850 and rolling counter, checked per channel before the
//! value is used, the way opendbc's CANParser and AUTOSAR E2E do.
//!
//! The rule pinned here: the checksum covers every byte but its own, in
//! order; a frame that fails it is rejected and leaves the counter
//! reference alone. Counters wrap at 2^length and are compared with the
//! last frame that passed the counter check: a step of 1..=max_counter_step
//! is accepted (step − 1 frames lost); a repeat, a step back or a larger
//! jump is rejected and starts a re-synchronisation in which each frame
//! that does not step by exactly 1 from the reference replaces it, and the
//! first that does is used again. Every rejected frame counts in
//! EPBE_RejectedFrames, makes the status InputInvalid and is never used.

mod common;
#[path = "common/python.rs"]
mod python;

use std::path::{Path, PathBuf};
use std::process::Command;

use epb_estimator::can::codec::crc8_j1850;
use epb_estimator::config::Config;
use epb_estimator::plan::Plan;
use epb_estimator::service::engine::{Engine, Offered, Reject, Status};

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// The bundled configuration's engine: EPB_Counter (4 bits) and
/// EPB_Checksum (byte 7) checked, max_counter_step 3.
fn bundled() -> Engine {
    let cfg = Config::load_with_env(None, std::iter::empty()).expect("bundled config");
    Engine::new(Plan::compile(&cfg).expect("bundled plan"))
}

/// A well-formed input frame of channel 0.
fn frame(engine: &Engine, p_kpa: f64, counter: u64) -> Vec<u8> {
    let mut data = [0u8; 64];
    let n = engine.plan().channels[0].input_frame(p_kpa, counter, &mut data);
    data[..n].to_vec()
}

/// Offers a well-formed frame with `p_kpa` and `counter`, then steps.
fn send(engine: &mut Engine, p_kpa: f64, counter: u64) -> Result<Offered, Reject> {
    let data = frame(engine, p_kpa, counter);
    offer(engine, &data)
}

/// Offers a frame at the current tick, then steps one tick.
fn offer(engine: &mut Engine, data: &[u8]) -> Result<Offered, Reject> {
    let r = engine.offer(0, data);
    engine.step(Default::default(), &mut |_, _| {});
    r
}

#[test]
fn the_bundled_frame_carries_an_independent_crc_over_bytes_0_to_6() {
    let engine = bundled();
    let f = frame(&engine, 850.0, 5);
    assert_eq!(f.len(), 8);
    // The CRC-8 SAE J1850 check value pins the algorithm (codec unit test);
    // here the coverage: bytes 0..=6, in order, into byte 7.
    assert_eq!(f[7], crc8_j1850(&f[..7]));
    assert_eq!(f[6] & 0x0F, 5, "EPB_Counter in bits 48..52");
}

#[test]
fn a_wrong_checksum_is_rejected_counted_and_leaves_the_counter_alone() {
    let mut e = bundled();
    assert_eq!(send(&mut e, 500.0, 0), Ok(Offered::Used));
    let mut bad = frame(&e, 900.0, 1);
    bad[7] ^= 0x01;
    assert_eq!(offer(&mut e, &bad), Err(Reject::Checksum));
    assert_eq!(e.view(0).p_epb_kpa, 500.0, "a rejected frame is never used");
    assert_eq!(e.view(0).status, Status::InputInvalid);
    assert_eq!(e.rejected(0), 1);
    // A corrupted payload byte with the old CRC is caught the same way.
    let mut bad = frame(&e, 900.0, 1);
    bad[2] ^= 0x40;
    assert_eq!(offer(&mut e, &bad), Err(Reject::Checksum));
    // Counter 1 is still the next expected: the bad frames did not move it.
    assert_eq!(send(&mut e, 900.0, 1), Ok(Offered::Used));
    assert_eq!(e.view(0).p_epb_kpa, 900.0);
    assert_eq!(e.view(0).status, Status::Valid);
    assert_eq!((e.rejected(0), e.lost_inputs(0)), (2, 0));
}

#[test]
fn counter_steps_up_to_the_maximum_are_used_and_the_lost_frames_counted() {
    let mut e = bundled();
    for (counter, p) in [(14, 100.0), (15, 110.0), (1, 120.0), (4, 130.0)] {
        assert_eq!(send(&mut e, p, counter), Ok(Offered::Used), "counter {counter}");
        assert_eq!(e.view(0).p_epb_kpa, p);
    }
    // 15 → 1 wraps at 16 (one lost), 1 → 4 is the largest step (two lost).
    assert_eq!((e.rejected(0), e.lost_inputs(0)), (0, 3));
}

#[test]
fn a_frozen_counter_is_rejected_until_it_steps_by_one_again() {
    let mut e = bundled();
    assert_eq!(send(&mut e, 300.0, 7), Ok(Offered::Used));
    assert_eq!(send(&mut e, 310.0, 8), Ok(Offered::Used));
    for _ in 0..5 {
        assert_eq!(send(&mut e, 999.0, 8), Err(Reject::Counter { step: 0 }));
        assert_eq!(e.view(0).status, Status::InputInvalid);
        assert_eq!(e.view(0).p_epb_kpa, 310.0);
    }
    assert_eq!(send(&mut e, 320.0, 9), Ok(Offered::Used));
    assert_eq!(e.view(0).status, Status::Valid);
    assert_eq!(e.rejected(0), 5);
}

#[test]
fn a_step_back_or_a_jump_rejects_and_resynchronises_on_the_new_sequence() {
    let mut e = bundled();
    assert_eq!(send(&mut e, 200.0, 5), Ok(Offered::Used));
    // Back by one: rejected, 4 becomes the reference.
    assert_eq!(send(&mut e, 201.0, 4), Err(Reject::Counter { step: 15 }));
    // 6 would have been fine before; while re-synchronising only 4 + 1 is.
    assert_eq!(send(&mut e, 202.0, 6), Err(Reject::Counter { step: 2 }));
    // A jump of 4 (more than max_counter_step 3): rejected, reference 10.
    assert_eq!(send(&mut e, 203.0, 10), Err(Reject::Counter { step: 4 }));
    assert_eq!(e.view(0).p_epb_kpa, 200.0);
    assert_eq!(send(&mut e, 204.0, 11), Ok(Offered::Used));
    assert_eq!(e.view(0).p_epb_kpa, 204.0);
    // Back in step: a step of 3 is accepted again.
    assert_eq!(send(&mut e, 205.0, 14), Ok(Offered::Used));
    assert_eq!((e.rejected(0), e.lost_inputs(0)), (3, 2));
}

/// Frames the daemon itself lost before the engine saw them (`run`'s
/// handover overflowed; a capture's or a record's DROPCOUNT in `replay`)
/// widen the next counter check by that many, once, for every channel: the
/// good frame after such a gap is used, the gap is not counted as lost on
/// the bus, and a jump beyond the widened step is still rejected.
#[test]
fn frames_the_daemon_lost_itself_widen_the_next_counter_check_once() {
    let mut e = bundled();
    assert_eq!(send(&mut e, 200.0, 5), Ok(Offered::Used));
    // Without the note, a step of 6 (beyond max_counter_step 3) is rejected.
    let mut control = bundled();
    assert_eq!(send(&mut control, 200.0, 5), Ok(Offered::Used));
    assert_eq!(send(&mut control, 210.0, 11), Err(Reject::Counter { step: 6 }));
    // Five frames lost in the handover: 5 -> 11 is the frame after them.
    e.note_inputs_dropped(5);
    assert_eq!(send(&mut e, 210.0, 11), Ok(Offered::Used));
    assert_eq!(e.view(0).p_epb_kpa, 210.0);
    assert_eq!(e.view(0).status, Status::Valid);
    assert_eq!((e.rejected(0), e.lost_inputs(0)), (0, 0), "the five are the daemon's, not the bus's");
    // Once: the next jump of 6 is the bus's, and rejected.
    assert_eq!(send(&mut e, 220.0, 1), Err(Reject::Counter { step: 6 }));
    // Two lost, a step of 6 = 3 + 2 + 1: one beyond the widened limit.
    let mut e = bundled();
    assert_eq!(send(&mut e, 200.0, 5), Ok(Offered::Used));
    e.note_inputs_dropped(2);
    assert_eq!(send(&mut e, 210.0, 11), Err(Reject::Counter { step: 6 }));
    // Two lost, a step of 4: used, and one frame counted lost on the bus.
    let mut e = bundled();
    assert_eq!(send(&mut e, 200.0, 5), Ok(Offered::Used));
    e.note_inputs_dropped(2);
    assert_eq!(send(&mut e, 210.0, 9), Ok(Offered::Used));
    assert_eq!((e.rejected(0), e.lost_inputs(0)), (0, 1));
    // A repeat needs a step of a whole turn (16 for the 4-bit counter):
    // with 12 lost the widened limit is 3 + 12 = 15, and a repeat is still
    // rejected; with 13 lost it is 16, and it is used.
    let mut e = bundled();
    assert_eq!(send(&mut e, 200.0, 5), Ok(Offered::Used));
    e.note_inputs_dropped(12);
    assert_eq!(send(&mut e, 210.0, 5), Err(Reject::Counter { step: 0 }));
    let mut e = bundled();
    assert_eq!(send(&mut e, 200.0, 5), Ok(Offered::Used));
    e.note_inputs_dropped(13);
    assert_eq!(send(&mut e, 210.0, 5), Ok(Offered::Used));
    // A frame that fails its checksum does not use the widening up.
    let mut e = bundled();
    assert_eq!(send(&mut e, 200.0, 5), Ok(Offered::Used));
    e.note_inputs_dropped(5);
    let mut bad = frame(&e, 900.0, 11);
    bad[7] ^= 0x01;
    assert_eq!(offer(&mut e, &bad), Err(Reject::Checksum));
    assert_eq!(send(&mut e, 210.0, 11), Ok(Offered::Used));
}

/// A DBC whose input has a 6-bit counter in bits 8..14 and its checksum in
/// byte 0, and a config using it (outputs from the bundled DBC).
fn custom_input(dir: &Path, extra: &str) -> PathBuf {
    let message = "BO_ 2566852910 In: 6 EPB\n\
                   SG_ Crc : 0|8@1+ (1,0) [0|255] \"\" Vector__XXX\n\
                   SG_ Cnt : 8|6@1+ (1,0) [0|63] \"\" Vector__XXX\n\
                   SG_ P : 23|16@0+ (0.1,0) [0|6425.5] \"kPa\" Vector__XXX\n";
    input_setup(dir, "in", message, extra)
}

/// Writes `NAME.dbc` with the input message `In` (`message`, its BO_ and
/// SG_ lines) and `NAME.toml`, a channel reading its `P`, counter `Cnt` and
/// checksum `Crc` (with `extra` keys; outputs from the bundled DBC).
fn input_setup(dir: &Path, name: &str, message: &str, extra: &str) -> PathBuf {
    let dbc = dir.join(format!("{name}.dbc"));
    std::fs::write(&dbc, format!("VERSION \"\"\n\nNS_ :\n\nBS_:\n\nBU_: EPB\n\n{message}\n"))
        .expect("write DBC");
    let cfg = dir.join(format!("{name}.toml"));
    std::fs::write(
        &cfg,
        format!(
            "[can]\ndbc = [\"{}\", \"{}\"]\n[[channels]]\nname = \"c\"\ninput_message = \"In\"\n\
             input_signal = \"P\"\ninput_counter_signal = \"Cnt\"\ninput_checksum_signal = \"Crc\"\n{extra}",
            root().join("dbc/epb-estimator.dbc").display(),
            dbc.display()
        ),
    )
    .expect("write config");
    cfg
}

#[test]
fn counters_wrap_at_their_own_length_and_the_checksum_may_be_any_byte() {
    let dir = tempfile::tempdir().expect("temp dir");
    let cfg = Config::load_with_env(Some(&custom_input(dir.path(), "")), std::iter::empty()).expect("config");
    let mut e = Engine::new(Plan::compile(&cfg).expect("plan"));
    let f = frame(&e, 612.3, 62);
    assert_eq!(f[0], crc8_j1850(&f[1..]), "CRC over bytes 1..=5 into byte 0");
    for (counter, p) in [(62, 612.3), (63, 600.0), (0, 590.0), (2, 580.0)] {
        assert_eq!(send(&mut e, p, counter), Ok(Offered::Used), "counter {counter}");
    }
    // A 6-bit counter does not wrap at 16: 2 → 18 is a jump.
    assert_eq!(send(&mut e, 570.0, 18), Err(Reject::Counter { step: 16 }));
    let mut bad = frame(&e, 570.0, 19);
    bad[0] ^= 0x80;
    assert_eq!(offer(&mut e, &bad), Err(Reject::Checksum));
    assert_eq!(e.lost_inputs(0), 1);
}

#[test]
fn integrity_settings_are_checked_at_load_naming_the_key() {
    let dir = tempfile::tempdir().expect("temp dir");
    let cases = [
        (
            "max_counter_step = 40\n",
            "max_counter_step = 40 is too large for the 6-bit counter Cnt of In (at most 31)",
        ),
        ("max_counter_step = 0\n", "max_counter_step must be at least 1"),
    ];
    for (extra, needle) in cases {
        let err = Config::load_with_env(Some(&custom_input(dir.path(), extra)), std::iter::empty())
            .and_then(|c| Plan::compile(&c).map(|_| ()))
            .expect_err(extra);
        assert!(err.to_string().contains(needle), "{extra}: {err}");
    }
    let text = std::fs::read_to_string(custom_input(dir.path(), "")).expect("read");
    for (from, to, needle) in [
        (
            "input_counter_signal = \"Cnt\"",
            "input_counter_signal = \"Nope\"",
            "input_counter_signal = \"Nope\"",
        ),
        ("input_checksum_signal = \"Crc\"", "input_checksum_signal = \"Cnt\"", "must be one whole byte"),
        (
            "input_checksum_signal = \"Crc\"",
            "input_checksum = \"crc8-sae-j1850\"",
            "input_checksum = \"crc8-sae-j1850\" needs input_checksum_signal",
        ),
    ] {
        let path = dir.path().join("edited.toml");
        std::fs::write(&path, text.replace(from, to)).expect("write");
        let err = Config::load_with_env(Some(&path), std::iter::empty())
            .and_then(|c| Plan::compile(&c).map(|_| ()))
            .expect_err(to);
        assert!(err.to_string().contains(needle), "{to}: {err}");
        assert!(err.to_string().contains("edited.toml"), "{err}");
    }
    // "none" switches the checksum off: a wrong byte 0 is then used.
    let path = dir.path().join("none.toml");
    std::fs::write(&path, format!("{text}input_checksum = \"none\"\n")).expect("write");
    let cfg = Config::load_with_env(Some(&path), std::iter::empty()).expect("config");
    let mut e = Engine::new(Plan::compile(&cfg).expect("plan"));
    let mut f = frame(&e, 100.0, 0);
    f[0] ^= 0xFF;
    assert_eq!(offer(&mut e, &f), Ok(Offered::Used));
}

/// EPBE_Status and EPBE_RejectedFrames of a replay's output, per frame, as
/// cantools decodes them (tests/oracle/decode_log.py); None without it.
fn cantools_values(out_log: &Path, message: &str, signal: &str) -> Option<Vec<f64>> {
    let python = python::with_cantools("the decode of the replay output")?;
    let out = Command::new(&python)
        .arg(root().join("tests/oracle/decode_log.py"))
        .arg(root().join("dbc/epb-estimator.dbc"))
        .arg(out_log)
        .args([message, signal])
        .output()
        .expect("run decode_log.py");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    Some(
        String::from_utf8(out.stdout)
            .expect("UTF-8")
            .lines()
            .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok()?["value"].as_f64())
            .collect(),
    )
}

#[test]
fn replay_of_corrupted_input_reports_input_invalid_and_counts_rejects() {
    // 2.5 s of the EPB at 10 ms with frames 50..=59 sent with a bad CRC and
    // frames 120..=129 with a frozen counter: the status says
    // InputInvalid while they come, Valid before and after, and
    // EPBE_RejectedFrames reaches 10 + 1 + 10.
    let engine = bundled();
    let mut log = String::new();
    let mut counter = 0u64;
    for k in 0..250u64 {
        let p = if k < 100 { 200.0 } else { 800.0 };
        let mut f = frame(&engine, p, counter);
        if (50..60).contains(&k) {
            f[7] ^= 0x5A;
        }
        if (120..130).contains(&k) {
            // The ECU repeats counter 3 (120 → 3) for ten frames.
            f = frame(&engine, p, counter - 1);
        } else {
            counter += 1;
        }
        let hex: String = f.iter().map(|b| format!("{b:02X}")).collect();
        log.push_str(&format!("({}.{:06}) can0 18FF102D#{hex}\n", 1000 + k / 100, (k % 100) * 10_000));
    }
    let dir = tempfile::tempdir().expect("temp dir");
    let input = dir.path().join("in.log");
    let output = dir.path().join("out.log");
    std::fs::write(&input, log).expect("write log");
    let status = common::binary()
        .arg("replay")
        .arg(&input)
        .arg("-o")
        .arg(&output)
        .env_remove("EPB_ESTIMATOR__CAN__INTERFACE")
        .status()
        .expect("run replay");
    assert!(status.success());
    let Some(statuses) = cantools_values(&output, "EPBE_Pressure", "EPBE_Status") else { return };
    // EPBE_Pressure every 10 ms from the first input: frame j at tick 10 j.
    assert_eq!(statuses.len(), 250, "one EPBE_Pressure per input frame period");
    let at = |range: std::ops::Range<usize>| statuses[range].iter().map(|&s| s as u8).collect::<Vec<_>>();
    assert!(at(0..50).iter().all(|&s| s == 0), "Valid before: {:?}", at(0..50));
    // Frames 50..=59 fail their CRC; frame 60's counter is then 11 past the
    // last good frame (49), a jump: rejected too, and 61 steps by one.
    assert!(at(50..61).iter().all(|&s| s == 3), "InputInvalid during bad CRCs: {:?}", at(50..61));
    assert!(at(61..120).iter().all(|&s| s == 0), "Valid between: {:?}", at(61..120));
    assert!(
        at(120..130).iter().all(|&s| s == 3),
        "InputInvalid during the frozen counter: {:?}",
        at(120..130)
    );
    assert!(at(130..250).iter().all(|&s| s == 0), "Valid after: {:?}", at(130..250));
    let rejected = cantools_values(&output, "EPBE_Health", "EPBE_RejectedFrames").expect("cantools");
    // EPBE_Health every second from the first input: at 0 s, 1 s, 2 s.
    assert_eq!(rejected, [0.0, 11.0, 21.0]);
}

#[test]
fn the_receivers_precheck_refuses_a_wrong_length_or_checksum_only() {
    let e = bundled();
    let rule = &e.plan().channels[0].input;
    let good = frame(&e, 500.0, 3);
    assert!(rule.well_formed(&good));
    assert!(!rule.well_formed(&good[..good.len() - 1]), "one byte short");
    let mut longer = good.clone();
    longer.push(0);
    assert!(!rule.well_formed(&longer), "one byte long");
    for byte in 0..good.len() {
        let mut bad = good.clone();
        bad[byte] ^= 0x01;
        assert!(!rule.well_formed(&bad), "byte {byte} flipped");
    }
    // Without a checksum, any frame of the right length passes.
    let dir = tempfile::tempdir().expect("temp dir");
    let text = std::fs::read_to_string(custom_input(dir.path(), "")).expect("read");
    let path = dir.path().join("none.toml");
    std::fs::write(&path, format!("{text}input_checksum = \"none\"\n")).expect("write");
    let plan = Plan::compile(&Config::load_with_env(Some(&path), std::iter::empty()).expect("config"))
        .expect("plan");
    let rule = &plan.channels[0].input;
    assert!(rule.well_formed(&[0xFF; 6]));
    assert!(!rule.well_formed(&[0xFF; 5]));
}

#[test]
fn a_counter_of_32_bits_is_checked_and_one_of_33_refused() {
    let dir = tempfile::tempdir().expect("temp dir");
    let with_counter = |bits: u32| {
        let message = format!(
            "BO_ 2566852910 In: 8 EPB\n\
             SG_ Crc : 0|8@1+ (1,0) [0|255] \"\" Vector__XXX\n\
             SG_ Cnt : 8|{bits}@1+ (1,0) [0|0] \"\" Vector__XXX\n\
             SG_ P : 48|16@1+ (0.1,0) [0|6425.5] \"kPa\" Vector__XXX\n"
        );
        let cfg = input_setup(dir.path(), &format!("c{bits}"), &message, "");
        Config::load_with_env(Some(&cfg), std::iter::empty()).and_then(|c| Plan::compile(&c).map(|_| ()))
    };
    assert!(with_counter(32).is_ok(), "{:?}", with_counter(32).err().map(|e| e.to_string()));
    // The largest step a 6-bit counter can tell from a step back, 31, is
    // allowed; 32 is not.
    let at_most =
        Config::load_with_env(Some(&custom_input(dir.path(), "max_counter_step = 31\n")), std::iter::empty())
            .and_then(|c| Plan::compile(&c).map(|_| ()));
    assert!(at_most.is_ok(), "{:?}", at_most.err().map(|e| e.to_string()));
    let over =
        Config::load_with_env(Some(&custom_input(dir.path(), "max_counter_step = 32\n")), std::iter::empty())
            .and_then(|c| Plan::compile(&c).map(|_| ()));
    assert!(over.is_err(), "a step of 32 on a 6-bit counter");
    let err = with_counter(33).expect_err("a 33-bit counter").to_string();
    assert!(err.contains("too large for the 33-bit counter Cnt of In"), "{err}");
}
