//! EPBC_Request in, EPBE_Command out (issue 12 item 3, docs/model.md §12):
//! the engine answers a channel's clamp force request with the inverse of
//! its current state, every 10 ms, with counter and CRC; no fresh request,
//! a withdrawn one or a lost input is "not available"; a bad request frame
//! is rejected and counted without touching the estimate's status; `replay`
//! routes request frames as `run` does, and its EPBE_Command frames decode
//! (cantools, when installed) to what the engine computed.

use std::path::{Path, PathBuf};

use epb_estimator::can::codec::{crc8_j1850, crc8_j1850_without};
use epb_estimator::can::plan::Plan;
use epb_estimator::config::Config;
use epb_estimator::model::inverse::Reach;
use epb_estimator::service::engine::{Engine, LoopHealth, Status};

mod common;
#[path = "common/python.rs"]
mod python;

/// The Python that has cantools; None (with a loud SKIPPED) when it is
/// missing and EPB_SKIP_CANTOOLS=1 allows that, as tests/real_dbc.rs.
fn python_with_cantools() -> Option<String> {
    let python = python::python();
    let ok = std::process::Command::new(&python)
        .args(["-c", "import cantools"])
        .output()
        .is_ok_and(|o| o.status.success());
    if ok {
        return Some(python);
    }
    assert!(
        std::env::var("EPB_SKIP_CANTOOLS").as_deref() == Ok("1"),
        "{python} cannot import cantools: run scripts/install-cantools (or EPB_SKIP_CANTOOLS=1 to skip)"
    );
    eprintln!(
        "SKIPPED: the cantools oracle ({python} cannot import cantools); EPBE_Command checked by count only"
    );
    None
}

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
    let mut f = r.template.clone();
    match force {
        Some(v) => r.force.encode(v, &mut f),
        None => r.force.encode_not_available(&mut f),
    }
    let b = r.checksum_byte.expect("EPBC_Checksum is checked");
    f[b] = crc8_j1850_without(&f, b);
    f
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
            assert_eq!(sig.pressure.extract_raw(data), 0xFFFF, "tick {k}");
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
    let path = config_file(dir.path(), "request_signal = \"EPBE_TimeToContact\"\n");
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
    let Some(python) = python_with_cantools() else { return };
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
