//! Several buses through one gateway (docs/can.md): per-channel
//! `input_interface` and `output_interfaces`, the loop guard that refuses
//! at load any output a bus it reaches would feed back as input (declared
//! bridges counted), `replay` of a two-bus log (each channel's input from
//! its own interface, `--map`, each output under each of its interfaces),
//! and `check-config`'s buses. The real SocketCAN path, with a `cangw`
//! bridge, is the qemu harness's case 18-two-buses.
//!
//! The two-bus replay is checked against one-bus replays of each bus's
//! share of the log: routing by bus must give each channel exactly what
//! a daemon reading only that bus would compute.

mod common;

use std::path::{Path, PathBuf};
use std::process::Output;

use epb_estimator::can::codec::Database;
use epb_estimator::config::{BUNDLED_DBC, BUNDLED_DBC_NAME};
use epb_estimator::model::profile::Profile;
use epb_estimator::synth::{SynthOptions, synth_log};

const OK: i32 = 0;
const USAGE: i32 = 2;
const CONFIG: i32 = 78;

/// EPBE_Pressure and EPBE_Mechanics: sent by every channel.
const PRESSURE: &str = "0CFF3080";
const MECHANICS: &str = "0CFF3180";

fn dbc() -> String {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("dbc/epb-estimator.dbc").display().to_string()
}

fn run_in(dir: &Path, args: &[&str]) -> Output {
    let mut cmd = common::binary();
    cmd.args(args).current_dir(dir);
    cmd.output().expect("run epb-estimator")
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

#[track_caller]
fn expect(out: &Output, status: i32, needles: &[&str], what: &str) {
    let err = stderr(out);
    assert!(!err.contains("panicked"), "{what}: panicked:\n{err}");
    assert_eq!(out.status.code(), Some(status), "{what}: exit status; stderr:\n{err}");
    for n in needles {
        assert!(err.contains(n), "{what}: `{n}` not in:\n{err}");
    }
}

/// A channel of the bundled kind (input EPB_Status by PGN, counter and
/// CRC checked) with `extra` keys.
fn channel(name: &str, extra: &str) -> String {
    format!(
        "[[channels]]\nname = \"{name}\"\ninput_match = \"pgn\"\ninput_counter_signal = \"EPB_Counter\"\n\
         input_checksum_signal = \"EPB_Checksum\"\ninput_checksum = \"crc8-sae-j1850\"\n{extra}\n"
    )
}

fn config(dir: &Path, file: &str, body: &str) -> PathBuf {
    let path = dir.join(file);
    std::fs::write(&path, format!("[can]\ninterface = \"can0\"\ndbc = [\"{}\"]\n{body}", dbc())).unwrap();
    path
}

/// A 4 s log of EPB_Status through `profile` among unrelated traffic, on `iface`.
fn log_on(iface: &str, profile: Vec<(f64, f64)>) -> Vec<String> {
    let db = Database::from_str(BUNDLED_DBC, BUNDLED_DBC_NAME).expect("bundled DBC");
    let profile = Profile { breakpoints: profile, end_s: 4.0 };
    let text =
        synth_log(&db, &profile, &SynthOptions { other_fps: 100, ..SynthOptions::default() }).expect("synth");
    text.lines().map(|l| l.replacen(" can0 ", &format!(" {iface} "), 1)).collect()
}

/// Two logs merged in time order (stable: equal stamps keep `a` first).
fn merge(a: &[String], b: &[String]) -> String {
    let stamp = |l: &String| -> u64 {
        let t = l.split(')').next().unwrap_or("(0").trim_start_matches('(');
        (t.parse::<f64>().unwrap_or(0.0) * 1e6).round() as u64
    };
    let mut all: Vec<(u64, usize, &String)> = a.iter().map(|l| (stamp(l), 0, l)).collect();
    all.extend(b.iter().map(|l| (stamp(l), 1, l)));
    all.sort_by_key(|(t, k, _)| (*t, *k));
    let mut text: String = all.iter().map(|(_, _, l)| format!("{l}\n")).collect();
    if text.is_empty() {
        text.push('\n');
    }
    text
}

/// The output lines of `out` on `iface` with one of `ids`, the interface
/// name dropped (so that two replays on different names compare).
fn frames(out: &str, iface: &str, ids: &[&str]) -> Vec<String> {
    out.lines()
        .filter(|l| l.split(' ').nth(1) == Some(iface))
        .filter(|l| {
            ids.iter().any(|id| l.split(' ').nth(2).is_some_and(|f| f.starts_with(&format!("{id}#"))))
        })
        .map(|l| {
            let mut p = l.split(' ');
            let t = p.next().unwrap_or_default();
            let _ = p.next();
            format!("{t} {}", p.collect::<Vec<_>>().join(" "))
        })
        .collect()
}

fn replay(dir: &Path, cfg: &Path, log: &str, extra: &[&str]) -> String {
    let out_name = format!("{}.out", dir.join(log).file_name().unwrap().to_string_lossy());
    let mut args = vec!["replay", "--config", cfg.to_str().unwrap(), log, "-o", &out_name];
    args.extend_from_slice(extra);
    let out = run_in(dir, &args);
    expect(&out, OK, &["replay of"], log);
    std::fs::read_to_string(dir.join(&out_name)).expect("the output")
}

#[test]
fn a_two_bus_replay_gives_each_channel_its_own_bus() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // Channel a reads can0 and sends on can1; b reads can1 and sends on
    // can0 (the same IDs as a's, on another bus: allowed).
    let two = config(
        d,
        "two.toml",
        &(channel("a", "input_interface = \"can0\"\noutput_interfaces = [\"can1\"]")
            + &channel("b", "input_interface = \"can1\"\noutput_interfaces = [\"can0\"]")),
    );
    let one = config(d, "one.toml", &channel("a", ""));
    let bus0 = log_on("can0", vec![(0.0, 850.0), (0.5, 50.0), (2.5, 850.0)]);
    let bus1 = log_on("can1", vec![(0.0, 850.0), (1.0, 300.0), (3.0, 850.0)]);
    std::fs::write(d.join("two.log"), merge(&bus0, &bus1)).unwrap();
    std::fs::write(d.join("bus0.log"), merge(&bus0, &[])).unwrap();
    let as_can0: Vec<String> = bus1.iter().map(|l| l.replacen(" can1 ", " can0 ", 1)).collect();
    std::fs::write(d.join("bus1.log"), merge(&as_can0, &[])).unwrap();

    let out = replay(d, &two, "two.log", &[]);
    let alone0 = replay(d, &one, "bus0.log", &[]);
    let alone1 = replay(d, &one, "bus1.log", &[]);
    let ids = [PRESSURE, MECHANICS];
    // a's estimates (can0's input) on can1, b's (can1's input) on can0.
    let a = frames(&out, "can1", &ids);
    let b = frames(&out, "can0", &ids);
    assert!(a.len() > 600, "{} frames of a", a.len());
    assert_eq!(a, frames(&alone0, "can0", &ids), "a on can1: the estimates of can0's input alone");
    assert_eq!(b, frames(&alone1, "can0", &ids), "b on can0: the estimates of can1's input alone");
    assert_ne!(a, b, "the two buses carried different inputs");
    // EPBE_Health: the two channels' buses are apart, so each sends its
    // own (the same ID on separate buses), with its own input's figures.
    let health = ["18FF3280"];
    assert!(frames(&out, "can1", &health).len() >= 3);
    assert_eq!(frames(&out, "can1", &health), frames(&alone0, "can0", &health), "a's health on can1");
    assert_eq!(frames(&out, "can0", &health), frames(&alone1, "can0", &health), "b's health on can0");
    // The same log recorded under other names, read with --map.
    let renamed = std::fs::read_to_string(d.join("two.log"))
        .unwrap()
        .replace(" can0 ", " can5 ")
        .replace(" can1 ", " can7 ");
    std::fs::write(d.join("renamed.log"), renamed).unwrap();
    let mapped = replay(d, &two, "renamed.log", &["--map", "can0=can5", "--map", "can1=can7"]);
    assert_eq!(mapped, out, "--map reads each logged name as its bus; outputs keep the configured names");
    // Only mapped names are read (canplayer's rule): can1 without a map
    // gets no input, so b never estimates, and a is as before.
    let half = replay(d, &two, "renamed.log", &["--map", "can0=can5"]);
    assert_eq!(frames(&half, "can1", &ids), a);
    // b's EPBE_Pressure says InputLost (EPBE_Status 2, byte 4's high nibble).
    let b_half = frames(&half, "can0", &[PRESSURE]);
    let status = |l: &String| {
        let hex = l.split('#').nth(1).unwrap_or_default();
        u8::from_str_radix(&hex[8..10], 16).map(|b| b >> 4).unwrap_or(99)
    };
    assert!(
        !b_half.is_empty() && b_half.iter().all(|l| status(l) == 2),
        "{:?}",
        &b_half[..b_half.len().min(3)]
    );
    assert!(a.iter().filter(|l| l.contains(&format!("{PRESSURE}#"))).all(|l| status(l) != 2));
    // A --map to a bus no channel reads is a usage error naming the inputs.
    let out = run_in(
        d,
        &["replay", "--config", two.to_str().unwrap(), "renamed.log", "-o", "x.log", "--map", "can9=can5"],
    );
    expect(&out, USAGE, &["--map can9=can5", "can0, can1"], "map to a non-input");
}

#[test]
fn interface_overrides_and_both_outputs() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let both = config(d, "both.toml", &channel("a", "output_interfaces = [\"can0\", \"vcan9\"]"));
    std::fs::write(d.join("in.log"), merge(&log_on("can0", vec![(0.0, 850.0), (0.5, 50.0)]), &[])).unwrap();
    let out = replay(d, &both, "in.log", &[]);
    let on0 = frames(&out, "can0", &[PRESSURE, MECHANICS]);
    assert!(on0.len() > 600);
    assert_eq!(on0, frames(&out, "vcan9", &[PRESSURE, MECHANICS]), "the same frames on both interfaces");
    // --interface overrides [can] interface, the default of the channel's
    // input; its named output interfaces stay.
    let moved = std::fs::read_to_string(d.join("in.log")).unwrap().replace(" can0 ", " vcan0 ");
    std::fs::write(d.join("moved.log"), moved).unwrap();
    let out2 = replay(d, &both, "moved.log", &["--interface", "vcan0"]);
    assert_eq!(frames(&out2, "vcan9", &[PRESSURE, MECHANICS]), on0);
}

#[test]
fn the_loop_guard_refuses_outputs_that_would_come_back_as_input() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // A channel whose input is the estimator's own EPBE_Pressure (a
    // second-stage consumer, say): sent on the bus it reads, it would read
    // itself.
    let own =
        "input_message = \"EPBE_Pressure\"\ninput_signal = \"EPBE_ChamberPressure\"\ninput_match = \"id\"";
    let plain = |extra: &str| format!("[[channels]]\nname = \"loop\"\n{own}\n{extra}\n");
    let same = config(d, "same.toml", &plain(""));
    let out = run_in(d, &["check-config", "--config", same.to_str().unwrap()]);
    expect(
        &out,
        CONFIG,
        &["same.toml", "EPBE_Pressure", "sent on can0", "would read its own frames"],
        "same bus",
    );
    // On another bus it is fine...
    let apart = config(d, "apart.toml", &plain("output_interfaces = [\"can1\"]"));
    let out = run_in(d, &["check-config", "--config", apart.to_str().unwrap()]);
    expect(&out, OK, &[], "other bus");
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(text.contains("bus can0\n  reads   EPBE_Pressure for channel loop"), "{text}");
    assert!(text.contains("bus can1\n  reads   nothing"), "{text}");
    assert!(text.contains("  sends   EPBE_Pressure 0x0CFF3080 for channel loop"), "{text}");
    // ...unless a declared bridge copies that bus back (cangw).
    let bridged = config(
        d,
        "bridged.toml",
        &format!(
            "[[can.bridges]]\nfrom = \"can1\"\nto = \"can0\"\n{}",
            plain("output_interfaces = [\"can1\"]")
        ),
    );
    let out = run_in(d, &["check-config", "--config", bridged.to_str().unwrap()]);
    expect(&out, CONFIG, &["sent on can1 and bridged to can0", "[can] bridges"], "bridged");
    // Bridges chain: can1 → can2 → can0.
    let chained = config(
        d,
        "chained.toml",
        &format!(
            "[[can.bridges]]\nfrom = \"can1\"\nto = \"can2\"\n[[can.bridges]]\nfrom = \"can2\"\nto = \"can0\"\n{}",
            plain("output_interfaces = [\"can1\"]")
        ),
    );
    let out = run_in(d, &["check-config", "--config", chained.to_str().unwrap()]);
    expect(&out, CONFIG, &["bridged to can0"], "chained");
    // Two channels sending one ID on one bus are refused; on two buses not.
    let clash = config(
        d,
        "clash.toml",
        &(channel("a", "") + &channel("b", "input_interface = \"can1\"\noutput_interfaces = [\"can0\"]")),
    );
    let out = run_in(d, &["check-config", "--config", clash.to_str().unwrap()]);
    expect(&out, CONFIG, &["channels[1] (b)", "0xCFF3080", "on can0"], "one ID twice on a bus");
    let fine = config(d, "fine.toml", &(channel("a", "") + &channel("b", "input_interface = \"can1\"")));
    let out = run_in(d, &["check-config", "--config", fine.to_str().unwrap()]);
    expect(&out, OK, &[], "one ID on two buses");
    // Bad names and lists.
    for (body, needle) in [
        (channel("a", "output_interfaces = []"), "output_interfaces lists no interface"),
        (channel("a", "input_interface = \"can 0\""), "interface `can 0`"),
        ("[[can.bridges]]\nfrom = \"can0\"\nto = \"can0\"\n".to_string(), "bridges[0]"),
    ] {
        let cfg = config(d, "bad.toml", &body);
        let out = run_in(d, &["check-config", "--config", cfg.to_str().unwrap()]);
        expect(&out, CONFIG, &["bad.toml", needle], needle);
    }
}
