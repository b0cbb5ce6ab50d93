//! Units (docs/can.md "Units"): the DBC's unit text decides how a signal's value
//! becomes the model's gauge kPa, mm and N, for the input and for every
//! output, by one table.
//!
//! Pinned here, on variants of the bundled DBC written into a temporary
//! folder:
//!
//! - the same pressure profile (a release and an apply, 0 → 850 → 50 kPa
//!   with ramps, 10 ms frames with counter and CRC) sent as EPB_DeliveryPressure
//!   in bar, psi and Pa gives the held input and the chamber and pipe
//!   pressure, stroke and clamp force of the kPa DBC, to within what the
//!   coarser signal's resolution can move them;
//! - the input read as an absolute pressure (`input_pressure = "absolute"`)
//!   gives the estimates of the gauge input, shifted by `atmosphere_kpa`;
//! - outputs in bar and kN carry the estimate in bar and kN, as cantools
//!   (the oracle) decodes them;
//! - an input without a unit, an unknown unit, a pressure output in a
//!   length unit, and `input_pressure = "gauge"` on a "psia" signal are
//!   refused by `check-config` (exit 78) naming the key or the signal.
//!
//! The test frames are built here by their own arithmetic from each DBC's
//! factor (raw = round(value / factor)) and their own CRC-8 SAE J1850, not
//! by the plan's encoder, so that a conversion wrong on both sides cannot
//! agree with itself.

mod common;
#[path = "common/python.rs"]
mod python;

use std::path::{Path, PathBuf};
use std::process::Command;

use epb_estimator::config::Config;
use epb_estimator::model::Estimate;
use epb_estimator::plan::Plan;
use epb_estimator::service::engine::{Engine, OutFrame};
use serde_json::{Value, json};

/// The bundled DBC's input signal line, which the variants replace.
const INPUT_SG: &str = " SG_ EPB_DeliveryPressure : 0|16@1+ (0.05,0) [0|3212.75] \"kPa\" EPBE";
const PIPE_SG: &str = " SG_ EPBE_PipePressure : 0|16@1+ (0.05,0) [0|3212.75] \"kPa\" Vector__XXX";
const CHAMBER_SG: &str = " SG_ EPBE_ChamberPressure : 16|16@1+ (0.05,0) [0|3212.75] \"kPa\" Vector__XXX";
const FORCE_SG: &str = " SG_ EPBE_ClampForce : 16|16@1+ (1,0) [0|64255] \"N\" Vector__XXX";

const PRESSURE_ID: u32 = 0x0CFF_3080;
const MECHANICS_ID: u32 = 0x0CFF_3180;

/// 1 psi in kPa, as defined (0.45359237 kg · 9.80665 m/s² / (0.0254 m)²),
/// written out here rather than taken from the crate.
const KPA_PER_PSI: f64 = 0.453_592_37 * 9.806_65 / (0.0254 * 0.0254) / 1000.0;

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// An input encoding: the DBC unit, its size in kPa and the factor.
#[derive(Clone, Copy, Debug)]
struct InputUnit {
    unit: &'static str,
    kpa_per_unit: f64,
    factor: f64,
}

impl InputUnit {
    /// One raw step in kPa.
    fn step_kpa(&self) -> f64 {
        self.factor * self.kpa_per_unit
    }
}

const KPA: InputUnit = InputUnit { unit: "kPa", kpa_per_unit: 1.0, factor: 0.05 };
/// 0.0005 bar = 0.05 kPa: the kPa signal's resolution.
const BAR: InputUnit = InputUnit { unit: "bar", kpa_per_unit: 100.0, factor: 0.0005 };
/// 0.01 psi = 0.0689 kPa: coarser than the kPa signal's 0.05 kPa.
const PSI: InputUnit = InputUnit { unit: "psi", kpa_per_unit: KPA_PER_PSI, factor: 0.01 };
/// 50 Pa = 0.05 kPa.
const PA: InputUnit = InputUnit { unit: "Pa", kpa_per_unit: 0.001, factor: 50.0 };

/// The bundled DBC's text with each `(from, to)` line replaced.
fn dbc_text(replace: &[(&str, String)]) -> String {
    let mut text = std::fs::read_to_string(root().join("dbc/epb-estimator.dbc")).expect("bundled DBC");
    for (from, to) in replace {
        assert!(text.contains(from), "the bundled DBC has no line `{from}`");
        text = text.replace(from, to);
    }
    text
}

/// The input signal line in `u`, its range the 16-bit signal's.
fn input_line(u: InputUnit) -> String {
    format!(
        " SG_ EPB_DeliveryPressure : 0|16@1+ ({},0) [0|{}] \"{}\" EPBE",
        u.factor,
        u.factor * 64255.0,
        u.unit
    )
}

/// Writes `dbc` and a one-channel config using it (with `extra` keys of
/// the channel, and `model` keys of [model]) into `dir`; the config's path.
fn write_setup(dir: &Path, name: &str, dbc: &str, extra: &str, model: &str) -> PathBuf {
    let dbc_path = dir.join(format!("{name}.dbc"));
    std::fs::write(&dbc_path, dbc).expect("write DBC");
    let cfg = dir.join(format!("{name}.toml"));
    std::fs::write(
        &cfg,
        format!(
            "[can]\ndbc = [\"{}\"]\n[model]\n{model}\n[[channels]]\nname = \"rear_axle\"\n\
             input_counter_signal = \"EPB_Counter\"\ninput_checksum_signal = \"EPB_Checksum\"\n{extra}",
            dbc_path.display()
        ),
    )
    .expect("write config");
    cfg
}

fn engine(cfg: &Path) -> Engine {
    let cfg = Config::load_with_env(Some(cfg), std::iter::empty()).expect("config");
    Engine::new(Plan::compile(&cfg).expect("plan"))
}

/// The gauge pressure profile at tick `k` (1 ms): at rest, a release ramp
/// to 850 kPa, held, an apply ramp down to 50 kPa, held.
fn profile_kpa(k: u64) -> f64 {
    let t = k as f64 * 1e-3;
    let ramp = |t0: f64, t1: f64, a: f64, b: f64| a + (b - a) * ((t - t0) / (t1 - t0)).clamp(0.0, 1.0);
    if t < 1.6 { ramp(0.2, 0.5, 0.0, 850.0) } else { ramp(1.6, 1.9, 850.0, 50.0) }
}

const TICKS: u64 = 3200;

/// CRC-8 SAE J1850 (poly 0x1D, init 0xFF, xor-out 0xFF), bit by bit.
fn crc8(data: &[u8]) -> u8 {
    let mut crc = 0xFFu8;
    for &b in data {
        crc ^= b;
        for _ in 0..8 {
            crc = if crc & 0x80 != 0 { (crc << 1) ^ 0x1D } else { crc << 1 };
        }
    }
    crc ^ 0xFF
}

/// An EPB_Status frame carrying `value` (in the signal's unit, factor
/// `factor`): bytes 0-1 the raw value little-endian, the other signals as
/// the bundled frames carry them, the counter in bits 48..52, the CRC of
/// bytes 0..=6 in byte 7.
fn input_frame(value: f64, factor: f64, counter: u64) -> [u8; 8] {
    let raw = (value / factor).round();
    assert!((0.0..=64255.0).contains(&raw), "raw {raw} outside the signal");
    let raw = raw as u16;
    let mut d = [raw as u8, (raw >> 8) as u8, 0xC0, 0x20, 0x4E, 0xFF, 0xF0 | (counter % 16) as u8, 0];
    d[7] = crc8(&d[..7]);
    d
}

/// What a run gives at each tick: the held input, the estimate the frames
/// of that tick carry, and every frame sent.
struct Run {
    p_epb_kpa: Vec<f64>,
    estimates: Vec<Estimate>,
    frames: Vec<OutFrame>,
}

/// Runs the profile through `engine`, each frame's value made by `encode`
/// from the gauge kPa of the profile, a frame every 10 ms.
fn run(mut engine: Engine, factor: f64, encode: impl Fn(f64) -> f64) -> Run {
    let mut r = Run { p_epb_kpa: Vec::new(), estimates: Vec::new(), frames: Vec::new() };
    for k in 0..TICKS {
        if k.is_multiple_of(10) {
            let f = input_frame(encode(profile_kpa(k)), factor, k / 10);
            engine.offer(0, &f).expect("a good frame");
        }
        // The tick's frames carry the state the tick starts from.
        let view = engine.view(0);
        r.p_epb_kpa.push(view.p_epb_kpa);
        r.estimates.push(view.estimate.expect("an estimate from the first frame on"));
        let frames = &mut r.frames;
        engine.step(Default::default(), &mut |_, f| frames.push(*f));
    }
    r
}

/// The profile through a DBC whose input is in `u` (gauge).
fn run_in(dir: &Path, u: InputUnit) -> Run {
    let cfg = write_setup(dir, u.unit, &dbc_text(&[(INPUT_SG, input_line(u))]), "", "");
    run(engine(&cfg), u.factor, |p| p / u.kpa_per_unit)
}

/// The largest differences between two runs, tick by tick: input, pipe,
/// chamber (kPa), stroke (mm), clamp force (N).
#[derive(Debug, Default, Clone, Copy)]
struct Diff {
    input: f64,
    pipe: f64,
    chamber: f64,
    stroke: f64,
    force: f64,
}

fn diff(a: &Run, b: &Run) -> Diff {
    let mut d = Diff::default();
    for k in 0..a.estimates.len() {
        let (x, y) = (&a.estimates[k], &b.estimates[k]);
        d.input = d.input.max((a.p_epb_kpa[k] - b.p_epb_kpa[k]).abs());
        d.pipe = d.pipe.max((x.p_pipe_kpa - y.p_pipe_kpa).abs());
        d.chamber = d.chamber.max((x.p_chamber_kpa - y.p_chamber_kpa).abs());
        d.stroke = d.stroke.max((x.stroke_mm - y.stroke_mm).abs());
        d.force = d.force.max((x.clamp_force_n - y.clamp_force_n).abs());
    }
    d
}

/// How far the estimates move when every input frame of the kPa DBC is
/// off by `steps` raw steps, up and down, against the unshifted run. The
/// model is monotone in its input (a higher input at every frame gives
/// higher pressures and a smaller clamp force at every tick), so an input
/// that stays within `steps` raw steps of the kPa DBC's at every frame
/// moves the estimates no further than this.
fn sensitivity(dir: &Path, reference: &Run, steps: f64) -> Diff {
    let cfg = write_setup(dir, "shifted", &dbc_text(&[]), "", "");
    let step = KPA.step_kpa();
    let mut worst = Diff::default();
    for sign in [1.0, -1.0] {
        // Below raw 0 the signal cannot go; the other DBCs send 0 there too.
        let shifted =
            run(engine(&cfg), KPA.factor, |p| ((p / step).round() * step + sign * steps * step).max(0.0));
        let d = diff(&shifted, reference);
        worst = Diff {
            input: worst.input.max(d.input),
            pipe: worst.pipe.max(d.pipe),
            chamber: worst.chamber.max(d.chamber),
            stroke: worst.stroke.max(d.stroke),
            force: worst.force.max(d.force),
        };
    }
    worst
}

/// The input tolerance between the kPa DBC and `u`: each frame is within
/// half a raw step of the profile in either DBC, so the two within the sum
/// of the half steps (1e-9 kPa for rounding of the factors themselves).
fn input_tolerance(u: InputUnit) -> f64 {
    (KPA.step_kpa() + u.step_kpa()) / 2.0 + 1e-9
}

#[test]
fn an_input_in_bar_psi_or_pa_gives_the_estimates_of_the_kpa_dbc_within_its_resolution() {
    let dir = tempfile::tempdir().expect("temp dir");
    let reference = run_in(dir.path(), KPA);
    // The profile reaches 850 kPa and comes back to 50: the model moved.
    let most = |f: fn(&Estimate) -> f64| reference.estimates.iter().map(f).fold(f64::MIN, f64::max);
    let least = |f: fn(&Estimate) -> f64| reference.estimates.iter().map(f).fold(f64::MAX, f64::min);
    let stroke_span = most(|e| e.stroke_mm) - least(|e| e.stroke_mm);
    let (chamber_top, force_top) = (most(|e| e.p_chamber_kpa), most(|e| e.clamp_force_n));
    assert!(
        stroke_span > 20.0 && chamber_top > 840.0 && force_top > 5000.0,
        "stroke span {stroke_span} mm, chamber top {chamber_top} kPa, force top {force_top} N"
    );

    // The coarsest of the three (psi) sets the bound for the estimates: its
    // input stays within `steps` raw steps of the kPa DBC's.
    let coarsest = input_tolerance(PSI);
    let steps = (coarsest / KPA.step_kpa()).ceil();
    let bound = sensitivity(dir.path(), &reference, steps);
    eprintln!("units: estimates moved by {steps} raw steps ({coarsest:.4} kPa needed): {bound:?}");
    // The bound measured a response, and a small one: a fraction of a kPa,
    // of a hundredth of a millimetre, a few newtons (about the piston area,
    // 194 cm², times the pressure's).
    assert!(bound.chamber > 0.0 && bound.stroke > 0.0 && bound.force > 0.0, "{bound:?}");
    assert!(
        bound.pipe < 0.5 && bound.chamber < 0.5 && bound.stroke < 0.02 && bound.force < 10.0,
        "{bound:?}"
    );
    for u in [BAR, PSI, PA] {
        let d = diff(&run_in(dir.path(), u), &reference);
        eprintln!("units: {} ({} {}) against kPa: {d:?}", u.unit, u.factor, u.unit);
        assert!(d.input <= input_tolerance(u), "{}: input off by {} kPa", u.unit, d.input);
        // bar and Pa at these factors share the kPa DBC's raw steps: the
        // same input to a float's rounding, and so the same estimates.
        if (u.step_kpa() - KPA.step_kpa()).abs() < 1e-12 {
            assert!(d.input <= 1e-6 && d.chamber <= 1e-6 && d.force <= 1e-6, "{}: {d:?}", u.unit);
        }
        // Within the estimates' response to the input's tolerance, with
        // 1 % and a float's worth for the comparison of two runs.
        let within = |got: f64, most: f64| got <= most * 1.01 + 1e-9;
        assert!(within(d.pipe, bound.pipe), "{}: pipe {} > {}", u.unit, d.pipe, bound.pipe);
        assert!(within(d.chamber, bound.chamber), "{}: chamber {} > {}", u.unit, d.chamber, bound.chamber);
        assert!(within(d.stroke, bound.stroke), "{}: stroke {} > {}", u.unit, d.stroke, bound.stroke);
        assert!(within(d.force, bound.force), "{}: force {} > {}", u.unit, d.force, bound.force);
    }
}

#[test]
fn an_absolute_input_gives_the_estimates_of_the_gauge_input_shifted_by_atmosphere_kpa() {
    let dir = tempfile::tempdir().expect("temp dir");
    // Not the default 101.3, so that the shift is the configured one; and
    // a multiple of the factor, so that both DBCs carry the same raw steps.
    let atmosphere = "atmosphere_kpa = 95.0";
    let gauge = write_setup(dir.path(), "gauge", &dbc_text(&[]), "", atmosphere);
    let absolute =
        write_setup(dir.path(), "absolute", &dbc_text(&[]), "input_pressure = \"absolute\"\n", atmosphere);
    let g = run(engine(&gauge), KPA.factor, |p| p);
    let a = run(engine(&absolute), KPA.factor, |p| p + 95.0);
    let d = diff(&a, &g);
    eprintln!("units: absolute against gauge: {d:?}");
    // The same raw steps, 1900 apart: the same values to a float's rounding.
    for (what, got) in [
        ("input", d.input),
        ("pipe", d.pipe),
        ("chamber", d.chamber),
        ("stroke", d.stroke),
        ("force", d.force),
    ] {
        assert!(got <= 1e-6, "{what}: {got}");
    }
    // Not both read as gauge: the held input is the gauge pressure.
    assert!((a.p_epb_kpa[1000] - 850.0).abs() <= KPA.step_kpa() / 2.0, "{}", a.p_epb_kpa[1000]);
}

/// cantools' text form of a number (tests/oracle/real_dbc_oracle.py), as f64.
fn oracle_number(v: &Value) -> f64 {
    let text = v.as_str().expect("a number's text");
    if let Some(i) = text.strip_prefix("i:") {
        return i.parse::<i128>().expect("integer") as f64;
    }
    f64::from_bits(u64::from_str_radix(text.strip_prefix("f:").expect("f:"), 16).expect("hex bits"))
}

/// cantools' decode of `frames` (message name, data) by `dbc`, in order.
fn cantools_decode(python: &str, dir: &Path, dbc: &Path, frames: &[(&str, Vec<u8>)]) -> Vec<Value> {
    let hex = |d: &[u8]| d.iter().map(|b| format!("{b:02X}")).collect::<String>();
    let cases = json!({"dbcs": [{
        "path": dbc.display().to_string(),
        "frames": frames.iter().map(|(m, d)| json!({"message": m, "data": hex(d)})).collect::<Vec<_>>(),
    }]});
    let path = dir.join("cases.json");
    std::fs::write(&path, cases.to_string()).expect("write cases");
    let script = root().join("tests/oracle/real_dbc_oracle.py");
    let out = Command::new(python).arg(&script).arg(&path).output().expect("run the oracle");
    assert!(out.status.success(), "{}: {}", script.display(), String::from_utf8_lossy(&out.stderr));
    let lines: Vec<Value> = String::from_utf8(out.stdout)
        .expect("UTF-8")
        .lines()
        .map(|l| serde_json::from_str(l).expect("JSON line"))
        .filter(|v: &Value| v["kind"] == "frame")
        .collect();
    assert_eq!(lines.len(), frames.len(), "one decode per frame");
    lines.into_iter().map(|v| v["phys"].clone()).collect()
}

#[test]
fn outputs_in_bar_and_kn_carry_the_estimates_as_cantools_decodes_them() {
    let Some(python) = python::with_cantools("outputs in bar and kN") else { return };
    let dir = tempfile::tempdir().expect("temp dir");
    let bar = |name: &str, start: u32| {
        format!(" SG_ {name} : {start}|16@1+ (0.0005,0) [0|32.1275] \"bar\" Vector__XXX")
    };
    let force_kn = " SG_ EPBE_ClampForce : 16|16@1+ (0.001,0) [0|64.255] \"kN\" Vector__XXX".to_string();
    let dbc = dbc_text(&[
        (PIPE_SG, bar("EPBE_PipePressure", 0)),
        (CHAMBER_SG, bar("EPBE_ChamberPressure", 16)),
        (FORCE_SG, force_kn),
    ]);
    let cfg = write_setup(dir.path(), "out-bar", &dbc, "", "");
    let r = run(engine(&cfg), KPA.factor, |p| p);

    // Every EPBE_Pressure and EPBE_Mechanics frame, with the estimate of its tick.
    let mut sent: Vec<(&str, Vec<u8>, Estimate)> = Vec::new();
    for f in &r.frames {
        let name = match f.id {
            PRESSURE_ID => "EPBE_Pressure",
            MECHANICS_ID => "EPBE_Mechanics",
            _ => continue,
        };
        sent.push((name, f.payload().to_vec(), r.estimates[f.tick as usize]));
    }
    assert!(sent.len() > 600, "{} frames", sent.len());
    let frames: Vec<(&str, Vec<u8>)> = sent.iter().map(|(m, d, _)| (*m, d.clone())).collect();
    let decoded = cantools_decode(&python, dir.path(), &dir.path().join("out-bar.dbc"), &frames);
    let (mut worst_p, mut worst_f) = (0.0f64, 0.0f64);
    for ((name, data, e), phys) in sent.iter().zip(&decoded) {
        let value = |sig: &str| oracle_number(&phys[sig]);
        if *name == "EPBE_Pressure" {
            // 0.0005 bar = 0.05 kPa: the frame holds the estimate to half of it.
            for (sig, model) in
                [("EPBE_PipePressure", e.p_pipe_kpa), ("EPBE_ChamberPressure", e.p_chamber_kpa)]
            {
                let err = (value(sig) * 100.0 - model).abs();
                worst_p = worst_p.max(err);
                assert!(err <= 0.025 + 1e-9, "{sig} {} bar vs {model} kPa ({data:02X?})", value(sig));
            }
        } else {
            // 0.001 kN = 1 N.
            let err = (value("EPBE_ClampForce") * 1000.0 - e.clamp_force_n).abs();
            worst_f = worst_f.max(err);
            assert!(
                err <= 0.5 + 1e-9,
                "EPBE_ClampForce {} kN vs {} N",
                value("EPBE_ClampForce"),
                e.clamp_force_n
            );
        }
    }
    eprintln!("units: {} frames in bar and kN: worst {worst_p:.4} kPa, {worst_f:.4} N", sent.len());
    // The frames carried the brake's movement, not a constant.
    let most = sent.iter().map(|(_, _, e)| e.clamp_force_n).fold(0.0, f64::max);
    assert!(most > 5000.0, "the largest clamp force sent: {most} N");
}

/// Runs `check-config` on `cfg` without the caller's overrides.
fn check_config(cfg: &Path) -> std::process::Output {
    let mut cmd = common::binary();
    cmd.arg("check-config").arg("--config").arg(cfg);
    cmd.output().expect("run epb-estimator")
}

/// A refused variant: its name, the DBC line replaced, the channel's extra
/// keys, and what the error line must hold.
type Refusal<'a> = (&'a str, (&'a str, String), &'a str, &'a [&'a str]);

#[test]
fn inputs_and_outputs_in_no_unknown_or_wrong_units_are_refused_naming_the_signal() {
    let dir = tempfile::tempdir().expect("temp dir");
    let input = |unit: &str| (INPUT_SG, INPUT_SG.replace("\"kPa\"", &format!("\"{unit}\"")));
    let cases: Vec<Refusal> = vec![
        ("no-unit", input(""), "", &["EPB_Status.EPB_DeliveryPressure", "has no unit", "input_unit"]),
        (
            "furlong",
            input("furlong"),
            "",
            &[
                "EPB_Status.EPB_DeliveryPressure",
                "\"furlong\"",
                "input_unit",
                // The pressure units by their first names, and no other.
                "(pa, hpa, kpa, mpa, mbar, bar, psi, kpag, barg, psig, mmhg, inh2o)",
            ],
        ),
        (
            "unknown-override",
            input(""),
            "input_unit = \"furlong\"\n",
            &["input_unit", "EPB_Status.EPB_DeliveryPressure", "\"furlong\""],
        ),
        (
            "chamber-mm",
            (CHAMBER_SG, CHAMBER_SG.replace("\"kPa\"", "\"mm\"")),
            "",
            &["EPBE_Pressure.EPBE_ChamberPressure", "\"mm\"", "a length unit"],
        ),
        (
            "gauge-psia",
            input("psia"),
            "input_pressure = \"gauge\"\n",
            &["input_pressure = \"gauge\"", "EPB_Status.EPB_DeliveryPressure", "\"psia\"", "absolute"],
        ),
    ];
    for (name, replace, extra, needles) in cases {
        let cfg = write_setup(dir.path(), name, &dbc_text(&[replace]), extra, "");
        let out = check_config(&cfg);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(78), "{name}: exit status; stderr:\n{stderr}");
        assert!(!stderr.contains("panicked"), "{name}: {stderr}");
        eprintln!("units: {name}: {}", stderr.trim());
        for needle in needles {
            assert!(stderr.contains(needle), "{name}: `{needle}` not in:\n{stderr}");
        }
    }
    // The same signal without a unit, named by input_unit: taken.
    let cfg = write_setup(dir.path(), "named", &dbc_text(&[input("")]), "input_unit = \"bar\"\n", "");
    let out = check_config(&cfg);
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
}

#[test]
fn check_config_shows_each_conversion_with_its_sign() {
    use epb_estimator::can::units::Quantity;
    let dir = tempfile::tempdir().expect("temp dir");
    let plan = |name: &str, unit: InputUnit, extra: &str| {
        let cfg = write_setup(dir.path(), name, &dbc_text(&[(INPUT_SG, input_line(unit))]), extra, "");
        let cfg = Config::load_with_env(Some(&cfg), std::iter::empty()).expect("config");
        Plan::compile(&cfg).expect("plan")
    };
    let kpa = plan("kpa", KPA, "");
    assert_eq!(kpa.channels[0].input.value.describe(Quantity::Pressure), "in kPa");
    let bar = plan("bar", BAR, "");
    assert_eq!(bar.channels[0].input.value.describe(Quantity::Pressure), "in \"bar\": kPa = value x 100");
    // Absolute to gauge: the atmosphere is subtracted, and says so.
    let abs = plan("abs", BAR, "input_pressure = \"absolute\"\n");
    assert_eq!(
        abs.channels[0].input.value.describe(Quantity::Pressure),
        "in \"bar\": kPa = value x 100 - 101.3 (absolute to gauge)"
    );
    // The largest value the input carries, in kPa: the DBC's maximum in bar.
    let largest = bar.channels[0].input.value.largest_value().expect("a range");
    assert!((largest - 0.0005 * 64255.0 * 100.0).abs() < 1e-6, "{largest}");
}
