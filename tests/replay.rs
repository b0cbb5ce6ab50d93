//! `replay`, end to end: synthetic bus logs
//! (EPB_Status every 10 ms among 2000 unrelated frames per second) go
//! through `service::replay::replay_log` with a real plan compiled from a
//! real configuration and dbc/epb-estimator.dbc; the estimator's candump log
//! is decoded by cantools (tests/oracle/replay_decode.py) and held against
//! `model::profile::simulate`.
//!
//! The profile `simulate` runs on is the one the estimator saw: the
//! EPB_Status frames of the input log, decoded by cantools, each used from
//! the first tick at or after its timestamp, with model time starting at the
//! first input frame (docs/logs.md). The test also checks that this is
//! the nominal profile moved by at most one tick, which is all the sub-ms
//! placement of the frames can do.
//!
//! Tolerances: pressures within the signal resolution (0.05 kPa) plus
//! 0.5 kPa; stroke within its resolution (0.01 mm), clamp force within 1 N.
//!
//! cantools must be installed (scripts/install-cantools); without it the
//! cantools tests fail, unless EPB_SKIP_CANTOOLS=1. The interpreter is
//! $EPB_PYTHON, else .venv/bin/python, else python3 (tests/common/python.rs).

#[path = "common/python.rs"]
mod python;

mod common;

use std::collections::BTreeMap;
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::process::Command;

use epb_estimator::can::codec::Database;
use epb_estimator::can::log::{LogReader, write_frame};
use epb_estimator::config::{BUNDLED_DBC, BUNDLED_DBC_NAME, Config};
use epb_estimator::model::profile::{Profile, simulate};
use epb_estimator::model::{Estimate, Model, ModelParams};
use epb_estimator::plan::Plan;
use epb_estimator::service::replay::{DEMO_LOG, Interfaces, ReplaySummary, replay_log};
use epb_estimator::synth::{SynthOptions, demo_options, demo_profile, synth_log};
use serde_json::Value;

const PERIOD_US: u64 = 1000;
const STALE_AFTER_TICKS: u64 = 100;
const LOST_AFTER_TICKS: u64 = 1000;
const VALID_MIN_KPA: f64 = -50.0;
const VALID_MAX_KPA: f64 = 1600.0;
/// EPB_DeliveryPressure's largest valid raw value (DBC range 0–3212.75 kPa).
const INPUT_RAW_MAX: i64 = 0xFAFF;

const PRESSURE_TOL_KPA: f64 = 0.05 + 0.5;
const STROKE_TOL_MM: f64 = 0.01 + 1e-9;
const FORCE_TOL_N: f64 = 1.0 + 1e-9;

const STATUS_VALID: i64 = 0;
const STATUS_STALE: i64 = 1;
const STATUS_LOST: i64 = 2;
const STATUS_INVALID: i64 = 3;

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn project_dbc() -> PathBuf {
    root().join("dbc/epb-estimator.dbc")
}

fn database() -> Database {
    Database::from_str(BUNDLED_DBC, BUNDLED_DBC_NAME).expect("the bundled DBC loads")
}

/// The bundled configuration, without the caller's environment.
fn bundled_plan() -> Plan {
    let cfg = Config::load_with_env(None, std::iter::empty()).expect("bundled config");
    Plan::compile(&cfg).expect("bundled plan")
}

fn plan_from_file(path: &Path) -> Plan {
    let cfg = Config::load_with_env(Some(path), std::iter::empty()).expect("test config");
    Plan::compile(&cfg).expect("test plan")
}

/// Replays `log` and returns the estimator's candump log.
fn replay(plan: Plan, log: &str) -> (String, ReplaySummary) {
    let mut out = Vec::new();
    let summary = {
        let mut sink = |t_us: u64, device: &str, f: &epb_estimator::service::engine::OutFrame| {
            write_frame(&mut out, t_us, device, f.id, f.extended, f.payload())
        };
        let mut reader = LogReader::new("test.log", log.as_bytes());
        replay_log(plan, &Interfaces::same("can0"), &mut reader, &mut sink, &mut (), &mut |_| {})
            .expect("replay")
    };
    (String::from_utf8(out).expect("ASCII log"), summary)
}

/// The timestamp of a candump line in µs.
fn line_t_us(line: &str) -> u64 {
    let stamp = line.split(' ').next().expect("timestamp");
    let (s, us) = stamp.trim_matches(['(', ')']).split_once('.').expect("sec.usec");
    s.parse::<u64>().expect("seconds") * 1_000_000 + us.parse::<u64>().expect("microseconds")
}

/// Merges candump logs (and loose lines) into one, ordered by timestamp;
/// equal timestamps keep their order.
fn merge(logs: &[&str]) -> String {
    let mut lines: Vec<&str> = logs.iter().flat_map(|l| l.lines()).filter(|l| !l.is_empty()).collect();
    lines.sort_by_key(|l| line_t_us(l));
    let mut text = lines.join("\n");
    text.push('\n');
    text
}

// ---------------------------------------------------------------- cantools

/// One frame as cantools decoded it.
#[derive(Debug, Clone)]
struct Decoded {
    t_us: u64,
    id: u32,
    message: String,
    data: Vec<u8>,
    /// None when cantools refused the frame (e.g. a wrong length).
    raw: Option<BTreeMap<String, i64>>,
    phys: BTreeMap<String, f64>,
    crc_ok: Option<bool>,
}

impl Decoded {
    fn raw(&self, signal: &str) -> i64 {
        self.raw
            .as_ref()
            .and_then(|r| r.get(signal).copied())
            .unwrap_or_else(|| panic!("{signal} in {self:?}"))
    }
    fn phys(&self, signal: &str) -> f64 {
        *self.phys.get(signal).unwrap_or_else(|| panic!("{signal} in {self:?}"))
    }
}

/// Decodes every frame of a DBC message in `log` with cantools.
fn cantools_decode(python: &str, log: &str, any_source_address: bool) -> Vec<Decoded> {
    let dir = tempfile::tempdir().expect("temp dir");
    let path = dir.path().join("decode.log");
    std::fs::write(&path, log).expect("write log");
    let script = root().join("tests/oracle/replay_decode.py");
    let mut cmd = Command::new(python);
    cmd.arg(&script).arg(project_dbc()).arg(&path);
    if any_source_address {
        cmd.arg("--any-source-address");
    }
    let output = cmd.output().expect("run tests/oracle/replay_decode.py");
    assert!(output.status.success(), "replay_decode.py failed: {}", String::from_utf8_lossy(&output.stderr));
    let text = String::from_utf8(output.stdout).expect("UTF-8");
    text.lines()
        .map(|line| {
            let v: Value = serde_json::from_str(line).expect("a JSON line from replay_decode.py");
            let map_i = |v: &Value| {
                v.as_object().map(|m| m.iter().map(|(k, x)| (k.clone(), x.as_i64().expect("int"))).collect())
            };
            let map_f = |v: &Value| {
                v.as_object()
                    .map(|m| m.iter().map(|(k, x)| (k.clone(), x.as_f64().expect("float"))).collect())
            };
            let data = v["data"].as_str().expect("data");
            Decoded {
                t_us: v["t_us"].as_u64().expect("t_us"),
                id: v["id"].as_u64().expect("id") as u32,
                message: v["message"].as_str().expect("message").to_owned(),
                data: (0..data.len() / 2)
                    .map(|i| u8::from_str_radix(&data[2 * i..2 * i + 2], 16).unwrap())
                    .collect(),
                raw: map_i(&v["raw"]),
                phys: map_f(&v["phys"]).unwrap_or_default(),
                crc_ok: v["crc_ok"].as_bool(),
            }
        })
        .collect()
}

// ---------------------------------------------------- what the engine saw

/// One EPB_Status frame of a channel: the tick it is used from, and its
/// value if the estimator must accept it (the input rules: right length, no J1939
/// error or not-available value, inside the DBC and the valid range).
#[derive(Debug, Clone, Copy)]
struct Input {
    tick: u64,
    p_kpa: Option<f64>,
}

/// The first tick at or after `t_us`, model time starting at `t0_us`.
fn tick_of(t_us: u64, t0_us: u64) -> u64 {
    (t_us - t0_us).div_ceil(PERIOD_US)
}

fn inputs_of(decoded: &[Decoded], t0_us: u64, source_address: Option<u8>) -> Vec<Input> {
    decoded
        .iter()
        .filter(|d| d.message == "EPB_Status" && source_address.is_none_or(|sa| d.id & 0xFF == u32::from(sa)))
        .map(|d| {
            let p_kpa = match &d.raw {
                Some(raw) if d.data.len() == 8 && raw["EPB_DeliveryPressure"] <= INPUT_RAW_MAX => {
                    let p = d.phys("EPB_DeliveryPressure");
                    (VALID_MIN_KPA..=VALID_MAX_KPA).contains(&p).then_some(p)
                }
                _ => None,
            };
            Input { tick: tick_of(d.t_us, t0_us), p_kpa }
        })
        .collect()
}

/// What a channel's frame at a tick must carry.
#[derive(Debug, Clone, Copy)]
struct Expected {
    estimate: Option<Estimate>,
    status: i64,
    rejected: u64,
    input_age_ticks: Option<u64>,
}

/// The input rules, applied tick by tick to the channel's inputs; the
/// estimate from `simulate` on each stretch of input between losses (after
/// InputLost the model starts again at rest at the returning pressure).
fn expected(inputs: &[Input], model: &Model, end_tick: u64) -> Vec<Expected> {
    let mut estimates: Vec<Option<Estimate>> = vec![None; end_tick as usize + 1];
    let valid: Vec<(u64, f64)> = inputs.iter().filter_map(|i| i.p_kpa.map(|p| (i.tick, p))).collect();
    let mut start = 0;
    while start < valid.len() {
        let mut end = start;
        while end + 1 < valid.len() && valid[end + 1].0 - valid[end].0 <= LOST_AFTER_TICKS {
            end += 1;
        }
        let s = valid[start].0;
        let last = (valid[end].0 + LOST_AFTER_TICKS).min(end_tick);
        let profile = Profile {
            breakpoints: valid[start..=end].iter().map(|&(t, p)| ((t - s) as f64 / 1000.0, p)).collect(),
            end_s: (last - s) as f64 / 1000.0,
        };
        let rows = simulate(model, &profile);
        assert_eq!(rows.len() as u64, last - s + 1);
        for (k, row) in rows.iter().enumerate() {
            estimates[s as usize + k] = Some(row.estimate);
        }
        start = end + 1;
    }
    let mut out = Vec::with_capacity(estimates.len());
    let (mut next, mut newest, mut last_valid, mut rejected) = (0, None::<Input>, None::<u64>, 0u64);
    for (k, estimate) in estimates.into_iter().enumerate() {
        let k = k as u64;
        while next < inputs.len() && inputs[next].tick <= k {
            let i = inputs[next];
            match i.p_kpa {
                Some(_) => last_valid = Some(i.tick),
                None => rejected += 1,
            }
            newest = Some(i);
            next += 1;
        }
        let age = last_valid.map(|t| k - t);
        // Precedence: InputLost > InputInvalid > Overrun > InputStale > Valid
        // (a replay never overruns).
        let status = if age.is_none_or(|a| a > LOST_AFTER_TICKS) {
            STATUS_LOST
        } else if newest.is_some_and(|n| n.p_kpa.is_none() && k - n.tick <= STALE_AFTER_TICKS) {
            STATUS_INVALID
        } else if age.is_some_and(|a| a > STALE_AFTER_TICKS) {
            STATUS_STALE
        } else {
            STATUS_VALID
        };
        out.push(Expected { estimate, status, rejected, input_age_ticks: age });
    }
    out
}

/// What [`check_channel`] saw, for the assertions of each test.
#[derive(Debug, Default)]
struct ChannelReport {
    pressure_frames: usize,
    mechanics_frames: usize,
    health_frames: usize,
    /// (tick, status) of every EPBE_Pressure frame.
    statuses: Vec<(u64, i64)>,
    max_pressure_error_kpa: f64,
    max_stroke_error_mm: f64,
    max_force_error_n: f64,
}

impl ChannelReport {
    fn status_at(&self, tick: u64) -> i64 {
        self.statuses.iter().find(|s| s.0 == tick).unwrap_or_else(|| panic!("no frame at tick {tick}")).1
    }
    /// The status of the first frame at or after `tick`.
    fn status_from(&self, tick: u64) -> (u64, i64) {
        *self.statuses.iter().find(|s| s.0 >= tick).unwrap_or_else(|| panic!("no frame from tick {tick}"))
    }
    fn count(&self, status: i64, ticks: std::ops::Range<u64>) -> usize {
        self.statuses.iter().filter(|s| s.1 == status && ticks.contains(&s.0)).count()
    }
}

/// Checks one channel's output frames (IDs `ids`: pressure, mechanics,
/// health) against its inputs: timing, counters, checksums, status, values.
fn check_channel(
    label: &str,
    out: &[Decoded],
    ids: [u32; 4],
    inputs: &[Input],
    model: &Model,
    t0_us: u64,
    end_tick: u64,
) -> ChannelReport {
    let expect = expected(inputs, model, end_tick);
    let first_input = inputs.iter().find(|i| i.p_kpa.is_some()).expect("a valid input").tick;
    let mut report = ChannelReport::default();
    for (n, id) in ids.into_iter().enumerate() {
        let frames: Vec<&Decoded> = out.iter().filter(|d| d.id == id).collect();
        assert!(!frames.is_empty(), "{label}: no frames with ID 0x{id:08X}");
        let (period, name) =
            [(10, "EPBE_Pressure"), (10, "EPBE_Mechanics"), (1000, "EPBE_Health"), (1000, "EPBE_LinkHealth")]
                [n];
        let mut previous: Option<(u64, i64)> = None;
        for f in &frames {
            let at = || format!("{label}: {name} at {} µs ({:02X?})", f.t_us, f.data);
            assert_eq!(f.message, name, "{}", at());
            assert!(f.raw.is_some(), "{}: cantools refused it", at());
            assert_eq!((f.t_us - t0_us) % PERIOD_US, 0, "{}: not on the tick grid", at());
            let k = (f.t_us - t0_us) / PERIOD_US;
            let e = expect[k as usize];
            if k >= first_input {
                // Every 10 ms (1000 ms for health), from the channel's first input.
                assert_eq!((k - first_input) % period, 0, "{}: off the cadence", at());
                if let Some((k_prev, _)) = previous.filter(|p| p.0 >= first_input) {
                    assert_eq!(f.t_us - (t0_us + k_prev * PERIOD_US), period * PERIOD_US, "{}: period", at());
                }
            } else {
                assert_eq!(e.status, STATUS_LOST, "{}: before the first input", at());
            }
            if n != 2 {
                let counter = f.raw("EPBE_Counter");
                if let Some((_, c_prev)) = previous {
                    assert_eq!(counter, (c_prev + 1) % 16, "{}: counter", at());
                }
                assert_eq!(f.crc_ok, Some(true), "{}: CRC-8 SAE J1850", at());
                previous = Some((k, counter));
            } else {
                previous = Some((k, 0));
            }
            match (n, e.estimate) {
                (0, estimate) => {
                    report.pressure_frames += 1;
                    let status = f.raw("EPBE_Status");
                    assert_eq!(status, e.status, "{}: EPBE_Status (expected {e:?})", at());
                    report.statuses.push((k, status));
                    match estimate {
                        Some(est) => {
                            for (signal, want) in [
                                ("EPBE_PipePressure", est.p_pipe_kpa),
                                ("EPBE_ChamberPressure", est.p_chamber_kpa),
                            ] {
                                let err = (f.phys(signal) - want).abs();
                                assert!(
                                    err <= PRESSURE_TOL_KPA,
                                    "{}: {signal} {} kPa, simulate {want} kPa",
                                    at(),
                                    f.phys(signal)
                                );
                                report.max_pressure_error_kpa = report.max_pressure_error_kpa.max(err);
                            }
                            assert_eq!(
                                f.raw("EPBE_PistonPhase"),
                                i64::from(est.phase.code()),
                                "{}: phase",
                                at()
                            );
                        }
                        None => {
                            assert_eq!(f.raw("EPBE_PipePressure"), 0xFFFF, "{}: not available", at());
                            assert_eq!(f.raw("EPBE_ChamberPressure"), 0xFFFF, "{}: not available", at());
                            assert_eq!(f.raw("EPBE_PistonPhase"), 7, "{}: phase not available", at());
                        }
                    }
                }
                (1, estimate) => {
                    report.mechanics_frames += 1;
                    match estimate {
                        Some(est) => {
                            let err = (f.phys("EPBE_Stroke") - est.stroke_mm).abs();
                            assert!(err <= STROKE_TOL_MM, "{}: stroke, simulate {} mm", at(), est.stroke_mm);
                            report.max_stroke_error_mm = report.max_stroke_error_mm.max(err);
                            let err = (f.phys("EPBE_ClampForce") - est.clamp_force_n).abs();
                            assert!(
                                err <= FORCE_TOL_N,
                                "{}: clamp force, simulate {} N",
                                at(),
                                est.clamp_force_n
                            );
                            report.max_force_error_n = report.max_force_error_n.max(err);
                        }
                        None => {
                            assert_eq!(f.raw("EPBE_Stroke"), 0xFFFF, "{}: not available", at());
                            assert_eq!(f.raw("EPBE_ClampForce"), 0xFFFF, "{}: not available", at());
                        }
                    }
                }
                (3, _) => {
                    // A replay's virtual clock drops nothing.
                    assert_eq!(f.raw("EPBE_DroppedFrames"), 0, "{}: dropped frames", at());
                    assert_eq!(f.raw("EPBE_DroppedInputs"), 0, "{}: dropped inputs", at());
                }
                _ => {
                    report.health_frames += 1;
                    assert_eq!(f.raw("EPBE_RejectedFrames") as u64, e.rejected, "{}: rejected frames", at());
                    let age = e.input_age_ticks.map_or(0xFFFF, |a| a as i64);
                    assert_eq!(f.raw("EPBE_InputAge"), age, "{}: input age (ms)", at());
                }
            }
        }
    }
    let ticks_from_first = end_tick - first_input;
    assert_eq!(
        report.pressure_frames as u64,
        ticks_from_first / 10 + 1 + first_input.div_ceil(10),
        "{label}: frames"
    );
    assert_eq!(report.mechanics_frames, report.pressure_frames, "{label}");
    report
}

/// The output IDs of a channel whose J1939 source address is `sa`.
fn output_ids(sa: u8) -> [u32; 4] {
    [0x0CFF_3000, 0x0CFF_3100, 0x18FF_3200, 0x18FF_3300].map(|id| id | u32::from(sa))
}

/// How many 10 ms frames (on ticks 0, 10, 20, …) fall in `ticks`.
fn frames_in(ticks: std::ops::Range<u64>) -> usize {
    (ticks.end.div_ceil(10) - ticks.start.div_ceil(10)) as usize
}

/// The tick of the log's last frame: replay steps it too.
fn last_tick(log: &str, t0_us: u64) -> u64 {
    tick_of(line_t_us(log.lines().last().expect("a line")), t0_us)
}

/// The valid inputs of a channel are the nominal profile, every 10 ms, each
/// moved by at most the one tick that its sub-ms timestamp can give.
fn assert_inputs_follow(label: &str, inputs: &[Input], nominal: &Profile) {
    let samples: Vec<f64> = nominal.samples().collect();
    let first = inputs[0].tick;
    for (n, i) in inputs.iter().enumerate() {
        let k = 10 * n as u64;
        assert!(
            i.tick.abs_diff(first + k) <= 1,
            "{label}: input {n} at tick {} for nominal {}",
            i.tick,
            first + k
        );
        if let Some(p) = i.p_kpa {
            assert!(
                (p - samples[k as usize]).abs() < 1e-9,
                "{label}: input {n} is {p} kPa, nominal {}",
                samples[k as usize]
            );
        }
    }
}

// -------------------------------------------------------------------- tests

/// Must show 1: the estimates of a replayed log, as cantools decodes them,
/// are `simulate`'s on the same profile; every 10 ms; counters step by one
/// modulo 16; every CRC-8 verifies.
#[test]
fn replayed_frames_decoded_by_cantools_agree_with_simulate() {
    let Some(python) = python::with_cantools("replay through cantools") else { return };
    let db = database();
    // A full release and re-apply.
    let profile = Profile { breakpoints: vec![(0.0, 850.0), (0.5, 50.0), (5.0, 850.0)], end_s: 10.0 };
    let opts = SynthOptions { other_fps: 2000, seed: 7, ..SynthOptions::default() };
    let log = synth_log(&db, &profile, &opts).expect("synth");
    let epb_lines = log.lines().filter(|l| l.contains(" 18FF102D#")).count();
    let others = log.lines().count() - epb_lines;
    assert_eq!(epb_lines, 1001, "EPB_Status every 10 ms over 10 s");
    assert!(others >= 19_000, "{others} unrelated frames in 10 s");

    let (out, summary) = replay(bundled_plan(), &log);
    assert_eq!(summary.rejected, 0);
    let decoded_in = cantools_decode(&python, &log, false);
    let t0 = decoded_in.iter().find(|d| d.message == "EPB_Status").expect("an EPB frame").t_us;
    assert_eq!(t0, line_t_us(log.lines().find(|l| l.contains(" 18FF102D#")).unwrap()));
    let inputs = inputs_of(&decoded_in, t0, None);
    assert_inputs_follow("rear_axle", &inputs, &profile);

    let decoded_out = cantools_decode(&python, &out, false);
    assert_eq!(decoded_out.len(), out.lines().count(), "cantools decodes every output frame");
    let model = Model::new(&ModelParams::default()).unwrap();
    let end = last_tick(&log, t0);
    let r = check_channel("rear_axle", &decoded_out, output_ids(0x80), &inputs, &model, t0, end);
    assert_eq!(r.pressure_frames, 1001);
    assert_eq!(r.health_frames, 11);
    assert_eq!(r.count(STATUS_VALID, 0..u64::MAX), r.pressure_frames, "all Valid");
    // The release went through the free stroke into clamping, and back.
    let phases: std::collections::BTreeSet<i64> = decoded_out
        .iter()
        .filter(|d| d.message == "EPBE_Pressure")
        .map(|d| d.raw("EPBE_PistonPhase"))
        .collect();
    assert_eq!(phases.into_iter().collect::<Vec<_>>(), vec![0, 1, 2], "Released, FreeStroke, Clamping");
    let _ = writeln!(
        std::io::stderr(),
        "replay vs simulate: {} pressure frames, max errors {:.4} kPa, {:.4} mm, {:.3} N",
        r.pressure_frames,
        r.max_pressure_error_kpa,
        r.max_stroke_error_mm,
        r.max_force_error_n
    );
}

/// Must show 2: gaps give InputStale (estimate goes on) after 100 ms and
/// InputLost (all ones, phase 7) after 1000 ms, Valid again as soon as the
/// input returns; J1939 not-available and out-of-range input give
/// InputInvalid; a wrong-length frame is rejected and counted.
#[test]
fn stale_lost_and_invalid_input_set_the_status() {
    let Some(python) = python::with_cantools("replay through cantools") else { return };
    let db = database();
    let profile = Profile {
        // 5.8 s falls in the second gap: the input returns at another
        // pressure, where the model starts again at rest.
        breakpoints: vec![
            (0.0, 850.0),
            (1.0, 50.0),
            (4.0, 850.0),
            (5.8, 300.0),
            (7.0, 850.0),
            (9.0, 1700.0),
            (9.3, 850.0),
            (10.5, 300.0),
        ],
        end_s: 12.0,
    };
    let opts = SynthOptions {
        other_fps: 2000,
        seed: 11,
        gaps: vec![(2.0, 0.35), (5.0, 1.6)],
        not_available: vec![(8.0, 0.25)],
        ..SynthOptions::default()
    };
    let synth = synth_log(&db, &profile, &opts).expect("synth");
    // Frames the estimator must reject: two of the wrong length, one with a
    // J1939 error value (raw 0xFE00), between the regular ones.
    let at = |t_us: u64| {
        let t = opts.start_us + t_us;
        format!("({}.{:06}) can0 ", t / 1_000_000, t % 1_000_000)
    };
    let injected = [
        format!("{}18FF102D#0040FF20", at(10_005_000)),
        format!("{}18FF102D#0040FF204EFFF0", at(10_605_000)),
        format!("{}18FF102D#00FEC0204EFFF014", at(11_205_000)),
    ]
    .join("\n");
    let log = merge(&[&synth, &injected]);

    let (out, summary) = replay(bundled_plan(), &log);
    let decoded_in = cantools_decode(&python, &log, false);
    let t0 = decoded_in.iter().find(|d| d.message == "EPB_Status").expect("an EPB frame").t_us;
    let inputs = inputs_of(&decoded_in, t0, None);
    let rejected = inputs.iter().filter(|i| i.p_kpa.is_none()).count();
    // 25 not available, 30 above 1600 kPa, 2 wrong lengths, 1 error value.
    assert_eq!(rejected, 25 + 30 + 3, "rejected inputs in the log");
    assert_eq!(summary.rejected, rejected as u64, "the replay counted them");

    let decoded_out = cantools_decode(&python, &out, false);
    let model = Model::new(&ModelParams::default()).unwrap();
    let end = last_tick(&log, t0);
    let r = check_channel("rear_axle", &decoded_out, output_ids(0x80), &inputs, &model, t0, end);

    // The inputs around each event, in ticks.
    let last_before = |tick: u64| inputs.iter().rfind(|i| i.p_kpa.is_some() && i.tick < tick).unwrap().tick;
    let first_from = |tick: u64| inputs.iter().find(|i| i.p_kpa.is_some() && i.tick >= tick).unwrap().tick;

    // Gap of 350 ms: Stale from 100 ms after the last input, with the
    // estimate going on (check_channel compared it with simulate), and Valid
    // from the first frame at or after the returning input.
    let (before, back) = (last_before(2000), first_from(2000));
    assert!(back - before > 300);
    let stale_from = before + STALE_AFTER_TICKS + 1;
    assert_eq!(r.count(STATUS_STALE, before..back), frames_in(stale_from..back));
    assert_eq!(r.status_from(before + STALE_AFTER_TICKS + 1).1, STATUS_STALE);
    assert_eq!(r.status_from(back).1, STATUS_VALID, "Valid again as soon as input returns");
    let stale = decoded_out
        .iter()
        .find(|d| d.message == "EPBE_Pressure" && d.raw("EPBE_Status") == STATUS_STALE)
        .expect("a stale frame");
    assert!(stale.raw("EPBE_ChamberPressure") < 0xFF00, "the estimate goes on while stale");

    // Gap of 1.6 s: Stale, then Lost after 1000 ms with all ones and phase 7;
    // Valid from the returning input.
    let (before, back) = (last_before(5000), first_from(5000));
    assert!(back - before > 1500);
    let lost_from = before + LOST_AFTER_TICKS + 1;
    assert_eq!(r.count(STATUS_LOST, before..back), frames_in(lost_from..back));
    assert_eq!(r.count(STATUS_STALE, before..back), frames_in(before + STALE_AFTER_TICKS + 1..lost_from));
    assert!(r.count(STATUS_LOST, before..back) >= 50);
    for d in
        decoded_out.iter().filter(|d| d.message == "EPBE_Pressure" && d.raw("EPBE_Status") == STATUS_LOST)
    {
        assert_eq!(
            (d.raw("EPBE_PipePressure"), d.raw("EPBE_ChamberPressure"), d.raw("EPBE_PistonPhase")),
            (0xFFFF, 0xFFFF, 7)
        );
        let mech = decoded_out
            .iter()
            .find(|m| m.message == "EPBE_Mechanics" && m.t_us == d.t_us)
            .expect("mechanics");
        assert_eq!((mech.raw("EPBE_Stroke"), mech.raw("EPBE_ClampForce")), (0xFFFF, 0xFFFF));
    }
    assert_eq!(r.status_from(back).1, STATUS_VALID, "Valid again as soon as input returns");

    // J1939 not available from 8.0 s for 250 ms, then values above
    // valid_max_kpa from 9.0 s for 300 ms: InputInvalid.
    for (from, to) in [(8000, 8250), (9000, 9300)] {
        let first_bad = inputs.iter().find(|i| i.p_kpa.is_none() && i.tick >= from - 5).unwrap().tick;
        let back = first_from(to - 5);
        assert!(r.count(STATUS_INVALID, first_bad..back) >= 24, "InputInvalid {from}..{to}");
        assert_eq!(r.count(STATUS_VALID, first_bad..back), 0);
        assert_eq!(r.count(STATUS_STALE, first_bad..back) + r.count(STATUS_LOST, first_bad..back), 0);
        assert_eq!(r.status_from(back).1, STATUS_VALID);
    }
    // One regular frame and the health frames count every reject.
    assert_eq!(r.status_at(10_000), STATUS_VALID);
    let last_health = decoded_out.iter().rfind(|d| d.message == "EPBE_Health").unwrap();
    assert_eq!(last_health.raw("EPBE_RejectedFrames"), 25 + 30 + 3);
}

/// Must show 3: two channels on one log, matched by J1939 PGN and source
/// address, each with its own model parameters and output source address,
/// each follow their own input.
#[test]
fn two_channels_follow_their_own_input() {
    let Some(python) = python::with_cantools("replay through cantools") else { return };
    let dir = tempfile::tempdir().expect("temp dir");
    let config = dir.path().join("two.toml");
    std::fs::write(
        &config,
        format!(
            r#"[can]
dbc = ["{}"]

[[channels]]
name = "left"
input_match = "pgn"
input_source_address = 0x2D

[[channels]]
name = "right"
input_match = "pgn"
input_source_address = 0x2E
output_source_address = 0x81

[channels.model]
pipe_length_m = 12.0
nozzle2_area_mm2 = 6.0
"#,
            project_dbc().display()
        ),
    )
    .expect("write config");
    let plan = plan_from_file(&config);
    assert_eq!(plan.channels.len(), 2);

    let db = database();
    let left = Profile { breakpoints: vec![(0.0, 850.0), (0.5, 50.0), (4.0, 850.0)], end_s: 8.0 };
    let right =
        Profile { breakpoints: vec![(0.0, 600.0), (1.2, 850.0), (3.0, 0.0), (6.0, 450.0)], end_s: 8.0 };
    let log_left =
        synth_log(&db, &left, &SynthOptions { other_fps: 2000, seed: 3, ..SynthOptions::default() })
            .expect("synth left");
    let log_right = synth_log(
        &db,
        &right,
        &SynthOptions { other_fps: 0, seed: 4, epb_source_address: Some(0x2E), ..SynthOptions::default() },
    )
    .expect("synth right");
    let log = merge(&[&log_left, &log_right]);

    let (out, summary) = replay(plan, &log);
    assert_eq!(summary.rejected, 0);
    assert_eq!(summary.input_frames, 2 * 801);
    let decoded_in = cantools_decode(&python, &log, true);
    let t0 = decoded_in.iter().find(|d| d.message == "EPB_Status").expect("an EPB frame").t_us;
    let decoded_out = cantools_decode(&python, &out, true);
    assert_eq!(decoded_out.len(), out.lines().count(), "every output frame is a DBC message");
    let ids: std::collections::BTreeSet<u32> = decoded_out.iter().map(|d| d.id).collect();
    // EPBE_Prediction (0x0CFF34xx) too: tests/predictions.rs checks its content.
    let mut want: Vec<u32> =
        output_ids(0x80).into_iter().chain(output_ids(0x81)).chain([0x0CFF_3480, 0x0CFF_3481]).collect();
    want.sort();
    assert_eq!(ids.into_iter().collect::<Vec<_>>(), want, "each channel sends its own IDs");

    let end = last_tick(&log, t0);
    let mut right_params = ModelParams::default();
    right_params.set("pipe_length_m", 12.0).unwrap();
    right_params.set("nozzle2_area_mm2", 6.0).unwrap();
    let mut reports = Vec::new();
    for (label, sa_in, sa_out, params, nominal) in
        [("left", 0x2D, 0x80, ModelParams::default(), &left), ("right", 0x2E, 0x81, right_params, &right)]
    {
        let inputs = inputs_of(&decoded_in, t0, Some(sa_in));
        assert_eq!(inputs.len(), 801, "{label}");
        assert_inputs_follow(label, &inputs, nominal);
        let model = Model::new(&params).unwrap();
        let r = check_channel(label, &decoded_out, output_ids(sa_out), &inputs, &model, t0, end);
        assert!(r.count(STATUS_VALID, 0..u64::MAX) >= 801, "{label}");
        reports.push(r);
    }
    // The channels differ where their inputs do: not one estimate twice.
    let chamber = |sa: u8| -> Vec<i64> {
        decoded_out
            .iter()
            .filter(|d| d.id == output_ids(sa)[0] && d.raw("EPBE_Status") == STATUS_VALID)
            .map(|d| d.raw("EPBE_ChamberPressure"))
            .collect()
    };
    let (a, b) = (chamber(0x80), chamber(0x81));
    let differ = a.iter().zip(&b).filter(|(x, y)| x != y).count();
    assert!(differ > a.len() / 2, "{differ} of {} frames differ", a.len());
}

/// The same input gives the same output, byte for byte: two library runs,
/// and two runs of the binary on the bundled demo log, which also equal the
/// library's replay of it.
#[test]
fn the_same_input_gives_the_same_output_byte_for_byte() {
    let db = database();
    let opts = SynthOptions {
        gaps: vec![(1.0, 0.2), (2.0, 1.5)],
        not_available: vec![(4.0, 0.1)],
        ..demo_options()
    };
    let log = synth_log(&db, &demo_profile(), &opts).expect("synth");
    let (first, _) = replay(bundled_plan(), &log);
    let (second, _) = replay(bundled_plan(), &log);
    assert!(first.lines().count() > 2000);
    assert_eq!(first, second);

    let run = || {
        let mut cmd = common::binary();
        cmd.args(["replay", "-o", "-"]);
        let out = cmd.output().expect("run epb-estimator replay");
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        out.stdout
    };
    let (a, b) = (run(), run());
    assert!(!a.is_empty());
    assert_eq!(a, b, "two runs of `replay -o -` on the bundled demo log");
    let (library, _) = replay(bundled_plan(), DEMO_LOG);
    assert_eq!(String::from_utf8(a).expect("ASCII"), library, "the binary and the library agree");
}

/// logs/demo.log is what `cargo run --example make-demo-log` prints, and
/// what the binary bundles.
#[test]
fn committed_demo_log_is_what_make_demo_log_prints() {
    let made = synth_log(&database(), &demo_profile(), &demo_options()).expect("synth");
    let committed = std::fs::read_to_string(root().join("logs/demo.log")).expect("logs/demo.log");
    assert!(made == committed, "logs/demo.log is stale: cargo run --example make-demo-log > logs/demo.log");
    assert!(DEMO_LOG == committed, "the bundled demo log is logs/demo.log");
    // A realistic bus: EPB_Status every 10 ms among a few thousand frames/s.
    let epb = committed.lines().filter(|l| l.contains(" 18FF102D#")).count();
    let seconds = demo_profile().end_s;
    assert_eq!(epb as f64, seconds * 100.0 + 1.0);
    assert!((committed.lines().count() - epb) as f64 / seconds >= 2000.0);
}
