//! EPBC_Request in, EPBE_Command out (docs/model.md §12):
//! the engine answers a channel's clamp force request with the inverse of
//! its current state, every 10 ms, with counter and CRC; no fresh request,
//! a withdrawn one or a lost input is "not available"; a bad request frame
//! is rejected and counted without touching the estimate's status; `replay`
//! routes request frames as `run` does, and its EPBE_Command frames decode
//! (cantools, when installed) to what the engine computed.

use std::path::{Path, PathBuf};

use epb_estimator::can::codec::crc8_j1850;
use epb_estimator::config::Config;
use epb_estimator::model::inverse::Reach;
use epb_estimator::plan::Plan;
use epb_estimator::service::engine::{Engine, LoopHealth, Reject, Status};

mod common;
#[path = "common/python.rs"]
mod python;

const COMMAND_ID: u32 = 0x0CFF_3580;

fn config_file(dir: &Path, extra: &str) -> PathBuf {
    let dbc = Path::new(env!("CARGO_MANIFEST_DIR")).join("dbc/epb-estimator.dbc");
    let path = dir.join("graduated.toml");
    std::fs::write(
        &path,
        format!(
            "[can]\ninterface = \"can0\"\ndbc = [\"{}\"]\n[j1939]\naddress_claim = false\n\
             [[channels]]\nname = \"rear_axle\"\ninput_match = \"pgn\"\n\
             input_counter_signal = \"EPB_Counter\"\ninput_checksum_signal = \"EPB_Checksum\"\n\
             request_message = \"EPBC_Request\"\n{extra}",
            dbc.display()
        ),
    )
    .unwrap();
    path
}

fn engine(extra: &str) -> (tempfile::TempDir, Engine) {
    let dir = tempfile::tempdir().unwrap();
    let path = config_file(dir.path(), extra);
    let cfg = Config::load_with_env(Some(&path), std::iter::empty()).expect("config");
    (dir, Engine::new(Plan::compile(&cfg).expect("plan")))
}

/// A request frame of channel 0 asking for `force` N (None: not available),
/// with its CRC.
fn request(engine: &Engine, force: Option<f64>) -> Vec<u8> {
    let r = engine.plan().channels[0].request.as_ref().expect("a request input");
    // A new counter value per frame, as a live controller sends them.
    let mut f = vec![0u8; r.rule.len];
    r.frame(force, next_counter(), &mut f);
    assert!(
        r.rule.checksum_byte().is_some() && r.rule.counter.is_some(),
        "EPBC_Checksum and EPBC_Counter are checked"
    );
    f
}

thread_local! {
    /// Each test (its own thread) its own controller's counter.
    static REQUEST_COUNTER: std::cell::Cell<u64> = const { std::cell::Cell::new(0) };
}

fn next_counter() -> u64 {
    REQUEST_COUNTER.with(|c| {
        c.set(c.get() + 1);
        c.get()
    })
}

fn input(engine: &mut Engine, p_kpa: f64, counter: u64) {
    let mut data = [0u8; 64];
    let n = engine.plan().channels[0].input_frame(p_kpa, counter, &mut data);
    engine.offer(0, &data[..n]).expect("a good input frame");
}

#[test]
fn the_engine_answers_requests_with_the_inverse_of_its_state() {
    let (_dir, mut engine) = engine("");
    let plan = engine.plan().channels[0].clone();
    let (msg, sig) = plan.command.clone().expect("EPBE_Command");
    assert_eq!((msg.id, msg.period_ticks), (COMMAND_ID, 10));
    let model = plan.model.clone();
    let mut frames = Vec::new();
    let mut counter = 0;
    for k in 0..3000u64 {
        if k % 10 == 0 {
            input(&mut engine, 850.0, counter);
            counter += 1;
        }
        match k {
            500 => engine.offer_request(0, &request(&engine, Some(2000.0))).unwrap(),
            // Repeated every 50 ms until 1500, then silent: stale at 1600.
            k if k > 500 && k < 1500 && k % 50 == 0 => {
                engine.offer_request(0, &request(&engine, Some(2000.0))).unwrap()
            }
            2000 => engine.offer_request(0, &request(&engine, Some(3000.0))).unwrap(),
            2500 => engine.offer_request(0, &request(&engine, None)).unwrap(),
            _ => {}
        }
        engine.step(LoopHealth::default(), &mut |_, f| {
            if f.id == COMMAND_ID {
                frames.push((k, f.data));
            }
        });
    }
    assert!(frames.len() >= 299, "{} EPBE_Command frames", frames.len());
    let mut previous = None;
    for (k, data) in &frames {
        assert_eq!(data[7], crc8_j1850(&data[..7]), "tick {k}: CRC");
        let c = msg.counter.as_ref().unwrap().extract_raw(data);
        if let Some(p) = previous {
            assert_eq!(c, (p + 1) % 16, "tick {k}: counter");
        }
        previous = Some(c);
        let reach = sig.reach.extract_raw(data);
        let fresh = (500..=1550).contains(k) || (2000..2100).contains(k);
        if !fresh {
            assert_eq!(reach, 3, "tick {k}: no fresh request, not available");
            assert_eq!(sig.pressure.signal.extract_raw(data), 0xFFFF, "tick {k}");
            continue;
        }
        assert_eq!(reach, Reach::InReach as u64, "tick {k}");
        // From rest at 850 kPa the command is the closed form; the frame
        // carries it at 0.05 kPa.
        let want = model.command_for_force(
            &model.initial_state(850.0),
            850.0,
            if *k < 2000 { 2000.0 } else { 3000.0 },
        );
        assert!((sig.pressure.decode(data) - want.pressure_kpa).abs() <= 0.05, "tick {k}: {want:?}");
        assert!((sig.target.decode(data) - want.target_n).abs() <= 1.0, "tick {k}");
        let t = sig.time_to_force.decode(data);
        let want_ms = want.time_to_force_s.unwrap() * 1e3;
        assert!((t - want_ms).abs() <= 4.0, "tick {k}: {t} ms vs {want_ms} ms");
    }
    let (_, last) = engine.last_command(0).unwrap();
    assert!(last.is_none(), "a withdrawn request: not available");
}

#[test]
fn a_bad_request_is_rejected_and_counted_without_touching_the_estimate() {
    let (_dir, mut engine) = engine("");
    input(&mut engine, 300.0, 0);
    engine.step(LoopHealth::default(), &mut |_, _| {});
    let mut bad = request(&engine, Some(1000.0));
    bad[0] ^= 1;
    assert!(engine.offer_request(0, &bad).is_err());
    assert!(engine.offer_request(0, &bad[..7]).is_err());
    assert_eq!(engine.status_of(0), Status::Valid);
    let mut rejected = None;
    let health = engine.plan().channels[0].health.clone().unwrap();
    for _ in 0..1000 {
        engine.step(LoopHealth::default(), &mut |_, f| {
            if f.id == health.0.id {
                rejected = Some(health.1.rejected_frames.decode(&f.data));
            }
        });
    }
    assert_eq!(rejected, Some(2.0), "EPBE_RejectedFrames counts both");
}

#[test]
fn a_request_id_that_is_also_an_output_is_refused_and_check_config_shows_the_request() {
    let dir = tempfile::tempdir().unwrap();
    // The request read by ID 0x0CFF3480: EPBE_Prediction's, which the
    // channel sends on the same bus.
    let path = config_file(dir.path(), "request_signal = \"EPBE_SettledClampForce\"\n");
    let text = std::fs::read_to_string(&path).unwrap().replace("\"EPBC_Request\"", "\"EPBE_Prediction\"");
    std::fs::write(&path, text).unwrap();
    let out = common::binary().args(["check-config", "--config"]).arg(&path).output().unwrap();
    assert_eq!(out.status.code(), Some(78), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8_lossy(&out.stderr).contains("would read its own frames"));

    let path = config_file(dir.path(), "");
    let out = common::binary().args(["check-config", "--config"]).arg(&path).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("reads   EPBC_Request for channel rear_axle"), "{text}");
    assert!(text.contains("request EPBC_Request 0x0CFF3827"), "{text}");
    assert!(text.contains("sends   EPBE_Command 0x0CFF3580"), "{text}");
}

/// A log with the EPB releasing and a request arriving: replay's
/// EPBE_Command frames, decoded by cantools, carry the engine's commands.
#[test]
fn replay_routes_requests_and_cantools_decodes_the_commands() {
    let dir = tempfile::tempdir().unwrap();
    let cfg_path = config_file(dir.path(), "");
    let (_d, engine) = engine("");
    let mut log = String::new();
    let plan = engine.plan().channels[0].clone();
    for k in 0..300u64 {
        let mut data = [0u8; 64];
        let n = plan.input_frame(if k < 100 { 850.0 } else { 50.0 }, k, &mut data);
        let hex: String = data[..n].iter().map(|b| format!("{b:02X}")).collect();
        log.push_str(&format!(
            "({}.{:06}) can0 {:08X}#{hex}\n",
            1000 + k / 100,
            (k % 100) * 10_000,
            plan.route.id
        ));
        if k >= 150 && k % 5 == 0 {
            let f = request(&engine, Some(2500.0));
            let hex: String = f.iter().map(|b| format!("{b:02X}")).collect();
            log.push_str(&format!(
                "({}.{:06}) can0 0CFF3827#{hex}\n",
                1000 + k / 100,
                (k % 100) * 10_000 + 5000
            ));
        }
    }
    let log_path = dir.path().join("in.log");
    std::fs::write(&log_path, log).unwrap();
    let out_path = dir.path().join("out.log");
    let out = common::binary()
        .args(["replay", "--config"])
        .arg(&cfg_path)
        .arg(&log_path)
        .arg("-o")
        .arg(&out_path)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = std::fs::read_to_string(&out_path).unwrap();
    let commands: Vec<&str> = text.lines().filter(|l| l.contains(" 0CFF3580#")).collect();
    assert!(commands.len() >= 290, "{} EPBE_Command frames", commands.len());
    let answered =
        commands.iter().filter(|l| !l.ends_with("#FFFFFFFFFFFF") && !l.contains("#FFFFFFFF")).count();
    assert!(answered >= 140, "{answered} commands answered");
    let Some(python) = python::with_cantools("EPBE_Command beyond its count") else { return };
    let script = format!(
        "import cantools,sys\ndb=cantools.database.load_file('{}')\nn=0\n\
         for line in open('{}'):\n    if ' 0CFF3580#' not in line: continue\n    \
         d=bytes.fromhex(line.split('#')[1].strip())\n    m=db.decode_message(0x0CFF3580,d,decode_choices=False)\n    \
         if m['EPBE_ForceReach']==0:\n        assert abs(m['EPBE_TargetForce']-2500)<1, m\n        \
         assert 0 < m['EPBE_PressureForForce'] < 400, m\n        n+=1\nprint(n)\n",
        Path::new(env!("CARGO_MANIFEST_DIR")).join("dbc/epb-estimator.dbc").display(),
        out_path.display()
    );
    let out = std::process::Command::new(python).args(["-c", &script]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let n: usize = String::from_utf8_lossy(&out.stdout).trim().parse().unwrap();
    assert!(n >= 140, "cantools decoded {n} answered commands");
}

/// The engine's commands while the chamber moves: against the model run
/// alongside from the same inputs (the state each frame starts from), as
/// `Model::command_for_force` computes them.
#[test]
fn commands_in_motion_are_the_inverse_of_the_engines_state() {
    let (_dir, mut engine) = engine("");
    let plan = engine.plan().channels[0].clone();
    let (_, sig) = plan.command.clone().expect("EPBE_Command");
    let model = plan.model.clone();
    let (mut state, mut held): (Option<epb_estimator::model::State>, f64) = (None, 0.0);
    let mut checked = 0;
    let mut counter = 0;
    for k in 0..3000u64 {
        if k % 10 == 0 {
            let p = if k < 1000 { 850.0 } else { 120.0 };
            input(&mut engine, p, counter);
            counter += 1;
            held = p;
            state.get_or_insert_with(|| model.initial_state(p));
        }
        if k >= 900 && k % 20 == 0 {
            engine.offer_request(0, &request(&engine, Some(if k < 2000 { 3000.0 } else { 1200.0 }))).unwrap();
        }
        let mut frame = None;
        engine.step(LoopHealth::default(), &mut |_, f| {
            if f.id == COMMAND_ID {
                frame = Some(f.data);
            }
        });
        if let (Some(data), Some(s)) = (frame, state.as_ref())
            && sig.reach.extract_raw(&data) != 3
        {
            let force = if k < 2000 { 3000.0 } else { 1200.0 };
            let want = model.command_for_force(s, held, force);
            assert!((sig.pressure.decode(&data) - want.pressure_kpa).abs() <= 0.05, "tick {k}: {want:?}");
            assert_eq!(sig.reach.extract_raw(&data), want.reach as u64, "tick {k}");
            assert_eq!(sig.branch.extract_raw(&data), want.branch as u64, "tick {k}");
            match want.time_to_force_s {
                Some(t) => assert!((sig.time_to_force.decode(&data) - t * 1e3).abs() <= 4.0, "tick {k}"),
                None => assert_eq!(sig.time_to_force.signal.extract_raw(&data), 0xFFF, "tick {k}"),
            }
            checked += 1;
        }
        if let Some(s) = state.as_mut() {
            model.tick(s, held);
        }
    }
    assert!(checked > 150, "{checked} commands checked");
}

/// A request frame repeated with the same counter (a controller that hangs
/// while its CAN controller re-sends the last frame) is rejected, so the
/// request times out; an error value withdraws it at once; and the
/// commands say how far the state they start from can be trusted
/// (EPBE_Status, InputStale once the input stops).
#[test]
fn a_stuck_or_failed_controller_and_a_stale_input_are_not_answered_as_valid() {
    let (_dir, mut engine) = engine("");
    let (_, sig) = engine.plan().channels[0].command.clone().expect("EPBE_Command");
    let status = sig.status.clone().expect("EPBE_Status in EPBE_Command");
    let stuck = request(&engine, Some(2000.0));
    let mut reach_at = std::collections::BTreeMap::new();
    for k in 0..1500u64 {
        if k % 10 == 0 && k < 1000 {
            input(&mut engine, 300.0, k / 10);
        }
        if (100..600).contains(&k) && k % 20 == 0 {
            // The same frame over and over: the first is taken, the repeats rejected.
            let _ = engine.offer_request(0, &stuck);
        }
        if k == 700 {
            engine.offer_request(0, &request(&engine, Some(2500.0))).unwrap();
        }
        if k == 750 {
            let r = engine.plan().channels[0].request.clone().unwrap();
            let mut f = vec![0u8; r.rule.len];
            r.frame(Some(0.0), next_counter(), &mut f);
            f[0] = 0x00;
            f[1] = 0xFE; // J1939 error indicator
            let b = r.rule.checksum_byte().unwrap();
            f[b] = epb_estimator::can::codec::crc8_j1850_without(&f, b);
            assert!(engine.offer_request(0, &f).is_err(), "an error value is rejected");
        }
        engine.step(LoopHealth::default(), &mut |_, f| {
            if f.id == COMMAND_ID {
                reach_at.insert(k, (sig.reach.extract_raw(&f.data), status.extract_raw(&f.data)));
            }
        });
    }
    let at = |k: u64| reach_at.range(k..).next().map(|(_, v)| *v).unwrap();
    assert_eq!(at(150).0, 0, "answered after the first frame");
    assert_eq!(at(250).0, 3, "the repeats do not keep the request fresh");
    assert_eq!(at(720).0, 0, "a new request in sequence is taken");
    assert_eq!(at(760).0, 3, "an error value withdraws it");
    assert_eq!(at(720).1, Status::Valid as u64);
    assert!(engine.rejected(0) >= 20, "{} rejected", engine.rejected(0));
    // The input stops at tick 1000: InputStale after 100 ms, and the
    // prediction says so too.
    let (p_msg, p_sig) = engine.plan().channels[0].prediction.clone().unwrap();
    let _ = p_msg;
    let mut stale = None;
    for _ in 0..20 {
        engine.step(LoopHealth::default(), &mut |_, f| {
            if f.id == 0x0CFF_3480 {
                stale = p_sig.status.as_ref().map(|s| s.extract_raw(&f.data));
            }
        });
    }
    assert_eq!(stale, Some(Status::InputStale as u64));
}

/// A bad request frame through run's own receive side and tick body: the
/// receiver rejects it, EPBE_RejectedFrames counts it, and the estimate's
/// status stays Valid.
#[test]
fn a_bad_request_through_runs_receiver_leaves_the_estimate_valid() {
    use epb_estimator::service::run::LoopBody;
    let (_dir, engine) = engine("");
    let plan = engine.plan().clone();
    let (mut body, mut ports) = LoopBody::new(&plan, 10_000, 1_000_000_000, 0);
    let r = plan.channels[0].request.clone().unwrap();
    for k in 0..300u64 {
        if k % 10 == 0 {
            let mut frame = [0u8; 64];
            let n = plan.channels[0].input_frame(300.0, k / 10, &mut frame);
            ports.inputs.publish(
                0,
                1_000_000_000 + k * 1_000_000,
                plan.channels[0].route.id,
                true,
                &frame[..n],
            );
        }
        if k % 20 == 5 {
            let mut f = [0u8; 8];
            r.frame(Some(1000.0), k / 20, &mut f);
            f[2] ^= 0x10; // the CRC no longer matches
            ports.inputs.publish_request(0, 1_000_000_000 + k * 1_000_000, r.route.id, true, &f);
        }
        let _ = body.tick(epb_estimator::rt::LoopTick {
            index: k,
            catch_up: false,
            wake_latency_ns: 0,
            missed_total: 0,
        });
        while ports.out.pop().is_ok() {}
        while ports.records.pop().is_ok() {}
    }
    assert_eq!(body.engine().status_of(0), Status::Valid);
    assert!(body.engine().rejected(0) >= 14, "{} rejected", body.engine().rejected(0));
    assert!(body.engine().last_command(0).is_some_and(|(_, c)| c.is_none()), "no bad request answered");
}

/// Request frames lost before the engine saw them (`run`'s handover, a
/// log's DROPCOUNT) widen the next request counter check as they do the
/// input's (tests/input_integrity.rs): the request after the gap is taken.
#[test]
fn a_request_after_frames_the_daemon_lost_is_taken_despite_its_counter_jump() {
    let frame = |engine: &Engine, counter: u64| {
        let r = engine.plan().channels[0].request.as_ref().expect("a request input");
        let mut f = vec![0u8; r.rule.len];
        r.frame(Some(2000.0), counter, &mut f);
        f
    };
    for (lost, expected) in
        [(0, Err(Reject::Counter { step: 7 })), (3, Err(Reject::Counter { step: 7 })), (4, Ok(()))]
    {
        let (_dir, mut engine) = engine("");
        let first = frame(&engine, 1);
        assert_eq!(engine.offer_request(0, &first), Ok(()));
        engine.note_inputs_dropped(lost);
        // 1 -> 8: a step of 7, beyond max_counter_step 3 unless 4 or more were lost.
        let after = frame(&engine, 8);
        assert_eq!(engine.offer_request(0, &after), expected, "{lost} lost");
    }
}
