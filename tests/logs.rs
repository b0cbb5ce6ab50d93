//! Logs as they come (docs/logs.md): every kind of candump `-L` line
//! read, skipped and counted; raw-DLC frames used; malformed lines an error
//! naming the file and line, or skipped with `--lenient`; `.gz` and `.zst`
//! logs giving byte for byte the output of the plain log; input taken only
//! from the channel's interface, `--interface`, `--map`, and the error that
//! names where the input was; the summary; `replay --measured` in one pass.
//!
//! Most checks run the binary (as tests/cli_errors.rs does) and compare its
//! output with that of a plain log carrying the same input, so they hold
//! whatever the engine does with the input; the counts are checked exactly,
//! through the library and in the printed summary.

mod common;

use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::process::Output;

use epb_estimator::can::codec::Database;
use epb_estimator::can::log::{LineCounts, LogReader, write_frame};
use epb_estimator::config::{BUNDLED_DBC, BUNDLED_DBC_NAME, Config};
use epb_estimator::model::ModelParams;
use epb_estimator::model::profile::Profile;
use epb_estimator::plan::Plan;
use epb_estimator::service::engine::OutFrame;
use epb_estimator::service::replay::{Interfaces, ReplaySummary, replay_log};
use epb_estimator::synth::{SynthOptions, synth_log};

const OK: i32 = 0;
const USAGE: i32 = 2;
const DATA: i32 = 65;
const NO_INPUT: i32 = 66;

/// The input message's ID in the logs (EPB_Status from 0x2D).
const INPUT: &str = " 18FF102D#";

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// A 4 s log on can0: a release and apply among 300 unrelated frames/s.
fn base_log() -> String {
    let db = Database::from_str(BUNDLED_DBC, BUNDLED_DBC_NAME).expect("bundled DBC");
    let profile = Profile { breakpoints: vec![(0.0, 850.0), (0.5, 50.0), (2.5, 850.0)], end_s: 4.0 };
    synth_log(&db, &profile, &SynthOptions { other_fps: 300, ..SynthOptions::default() }).expect("synth")
}

fn lines(text: &str) -> Vec<String> {
    text.lines().map(str::to_string).collect()
}

fn join(lines: &[String]) -> String {
    let mut t = lines.join("\n");
    t.push('\n');
    t
}

fn stamp(line: &str) -> &str {
    line.split(' ').next().expect("a timestamp")
}

fn is_input(line: &str) -> bool {
    line.contains(INPUT)
}

/// The log with every line's interface renamed.
fn on(device: &str, text: &str) -> String {
    join(&text.lines().map(|l| l.replacen(" can0 ", &format!(" {device} "), 1)).collect::<Vec<_>>())
}

/// An input line carrying 400 kPa instead (its checksum no longer fits,
/// which does not matter where it must not be used at all).
fn altered(line: &str) -> String {
    let (head, data) = line.split_once(INPUT).expect("an input line");
    format!("{head}{INPUT}401F{}", &data[4..])
}

/// Runs the binary in `dir` without the caller's EPB_ESTIMATOR__ overrides.
fn run_in(dir: &Path, args: &[&str], env: &[(&str, &str)]) -> Output {
    let mut cmd = common::binary();
    cmd.args(args).current_dir(dir);
    for (k, v) in env {
        cmd.env(k, v);
    }
    cmd.output().expect("run epb-estimator")
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// A summary line of `replay` or `calibrate`.
fn is_summary(line: &str) -> bool {
    line.starts_with("epb-estimator: replay of ") || line.starts_with("epb-estimator: calibrate: ")
}

/// Asserts the status; on an error, one stderr line holding every needle.
#[track_caller]
fn expect(out: &Output, status: i32, needles: &[&str], what: &str) {
    let err = stderr(out);
    assert!(!err.contains("panicked"), "{what}: panicked:\n{err}");
    assert_eq!(out.status.code(), Some(status), "{what}: exit status; stderr:\n{err}");
    // A data error comes after the summary of what was read up to it.
    let lines: Vec<&str> = err.lines().filter(|l| status == OK || !is_summary(l)).collect();
    assert_eq!(lines.len(), 1, "{what}: one line on stderr besides the summary, got:\n{err}");
    for needle in needles {
        assert!(lines[0].contains(needle), "{what}: `{needle}` not in `{}`", lines[0]);
    }
}

/// Replays `name` (in `dir`) with `extra` arguments; returns the candump
/// output and the summary line.
#[track_caller]
fn replay_file(dir: &Path, name: &str, extra: &[&str]) -> (String, String) {
    let out_name = format!("{name}.out");
    let mut args = vec!["replay", name, "-o", out_name.as_str()];
    args.extend_from_slice(extra);
    let out = run_in(dir, &args, &[]);
    expect(&out, OK, &["replay of", "frames read"], name);
    (std::fs::read_to_string(dir.join(&out_name)).expect("the output"), stderr(&out))
}

fn bundled_plan() -> Plan {
    let cfg = Config::load_with_env(None, std::iter::empty()).expect("bundled config");
    Plan::compile(&cfg).expect("bundled plan")
}

/// The library's replay of `text`, as the channel's interface `can0`.
fn summary_of(text: &str, lenient: bool) -> ReplaySummary {
    let mut reader = LogReader::new("t.log", text.as_bytes()).lenient(lenient);
    let mut sink = |_: u64, _: &str, _: &OutFrame| Ok(());
    replay_log(bundled_plan(), &Interfaces::same("can0"), &mut reader, &mut sink, &mut (), &mut |_| {})
        .expect("replay")
}

fn write(dir: &Path, name: &str, bytes: impl AsRef<[u8]>) -> PathBuf {
    let path = dir.join(name);
    std::fs::write(&path, bytes).expect("write a test file");
    path
}

#[test]
fn every_kind_of_candump_line_is_skipped_and_counted() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let base = base_log();
    let mut mixed = Vec::new();
    let every = base.lines().count() / 10;
    let mut n = 0u64;
    for (i, original) in base.lines().enumerate() {
        // The plain lines in the other forms candump writes: a direction
        // (-x), a name padded beside a longer one, nanoseconds (-N).
        let line = match i % 4 {
            1 => format!("{original} R"),
            2 => original.replacen(") can0 ", ")  can0 ", 1),
            3 => original.replacen(") ", "000) ", 1),
            _ => original.to_string(),
        };
        let ts = stamp(original);
        mixed.push(line);
        if i % every == every / 2 {
            n += 1;
            for extra in [
                format!("{ts} can0 18FF102D#R"),
                format!("{ts} can0 18FF102D#R8"),
                format!("{ts} can0 123#R8_9"),
                format!("{ts} can0 20000004#000C000000000000"),
                format!("{ts} can0 20000004#000C000000000000 R"),
                format!("{ts} can0 18FF102D##1{}", "6842C0204EFFF014"),
                format!("{ts} can0 18FF102D##5{} T", "00".repeat(64)),
                format!("{ts} can0 01123#80:00:00000000#1122"),
                "DROPCOUNT: dropped 2 CAN frames on 'can0' socket (total drops 2)".to_string(),
                String::new(),
                format!("{ts} vcan0 18FF102D#401F2000E0FFF014"),
            ] {
                mixed.push(extra);
            }
        }
    }
    write(d, "base.log", &base);
    write(d, "mixed.log", join(&mixed));
    let (plain, _) = replay_file(d, "base.log", &[]);
    let (out, summary) = replay_file(d, "mixed.log", &[]);
    assert!(plain.lines().count() > 500);
    assert_eq!(out, plain, "the skipped lines change nothing");

    assert!(n >= 10);
    let s = summary_of(&join(&mixed), false);
    let b = summary_of(&base, false);
    assert_eq!(
        s.lines,
        LineCounts {
            data: b.frames_in + n,
            raw_dlc: 0,
            remote: 3 * n,
            error: 2 * n,
            fd: 2 * n,
            xl: n,
            drop_notices: n,
            dropped_frames: 2 * n,
            record_gaps: 0,
            not_recorded: 0,
            first_record_gap: None,
            blank: n,
            malformed: 0,
            first_malformed: None,
        }
    );
    // The CAN FD frames are read too (a CAN FD input takes them); these
    // carry the classic EPB_Status's ID, so they are counted, not input.
    assert_eq!(s.frames_in, b.frames_in + n + 2 * n);
    assert_eq!(s.fd_frames_of_classic, 2 * n);
    assert_eq!(
        (s.input_frames, s.rejected, s.ticks, s.frames_out),
        (b.input_frames, 0, b.ticks, b.frames_out)
    );
    assert_eq!(s.input_frames, base.lines().filter(|l| is_input(l)).count() as u64);
    assert_eq!(s.other_interface_inputs, [("vcan0".to_string(), n)]);
    // The printed paragraph says the same.
    for needle in [
        format!(
            "mixed.log: {} frames read, {} input frames used on can0 (0 rejected)",
            s.frames_in, s.input_frames
        ),
        format!("{} ticks, {} frames written", s.ticks, s.frames_out),
        format!("skipped {} remote, {} error, {} CAN FD, {} CAN XL frames", 3 * n, 2 * n, 2 * n, n),
        format!(
            "{n} input frames on other interfaces (vcan0 {n}); {} CAN FD frames with the ID of a classic \
             input message, not input (a classic message takes classic frames only), 0 malformed lines",
            2 * n
        ),
        format!("candump reported {} frames dropped by the capture ({n} DROPCOUNT lines)", 2 * n),
    ] {
        assert!(summary.contains(&needle), "`{needle}` not in {summary}");
    }
}

#[test]
fn raw_dlc_frames_are_used_as_their_eight_bytes() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let base = base_log();
    let mut count = 0;
    let raw: Vec<String> = base
        .lines()
        .map(|l| {
            if is_input(l) {
                count += 1;
                format!("{l}_{}", ["9", "C", "F", "a"][count % 4])
            } else {
                l.to_string()
            }
        })
        .collect();
    write(d, "base.log", &base);
    write(d, "raw.log", join(&raw));
    let (plain, _) = replay_file(d, "base.log", &[]);
    let (out, summary) = replay_file(d, "raw.log", &[]);
    assert_eq!(out, plain);
    let s = summary_of(&join(&raw), false);
    assert_eq!((s.lines.raw_dlc, s.input_frames, s.rejected), (count as u64, count as u64, 0));
    assert!(summary.contains(&format!("{count} frames read had a raw DLC above 8")), "{summary}");
}

#[test]
fn a_malformed_line_is_exit_65_naming_file_and_line_or_skipped_with_lenient() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let base = base_log();
    let mut bad = lines(&base);
    bad.insert(100, "not a candump line".into());
    bad.insert(200, format!("{} can0 18FF102D#6842C0204EFFF0G4", stamp(&bad[199])));
    write(d, "base.log", &base);
    write(d, "bad.log", join(&bad));
    let out = run_in(d, &["replay", "bad.log", "-o", "out.log"], &[]);
    expect(&out, DATA, &["bad.log:101:", "expected a timestamp"], "strict");
    let (plain, _) = replay_file(d, "base.log", &[]);
    let (out, summary) = replay_file(d, "bad.log", &["--lenient"]);
    assert_eq!(out, plain, "the malformed lines skipped");
    assert!(summary.contains("2 malformed lines (--lenient; the first at bad.log:101)"), "{summary}");
    let s = summary_of(&join(&bad), true);
    assert_eq!((s.lines.malformed, s.lines.first_malformed), (2, Some(101)));
}

/// Real candump logs (cantools' test material, tests/fixtures/real/):
/// each line read as its kind, and the malformed ones named or skipped.
#[test]
fn real_logs_are_read_line_by_line() {
    let real = root().join("tests/fixtures/real/cantools-cantools");
    let count = |name: &str, lenient: bool| {
        let text = std::fs::read(real.join(name)).expect("a fixture");
        let mut r = LogReader::new(name, &text[..]).lenient(lenient);
        let mut frames = Vec::new();
        loop {
            match r.next_frame() {
                Ok(Some(f)) => frames.push((f.id, f.len)),
                Ok(None) => return Ok((frames, r.counts().clone(), r.interfaces().to_vec())),
                Err(e) => return Err(e),
            }
        }
    };
    let (frames, c, ifaces) = count("test_plot.frame_kinds.log", false).expect("reads");
    assert_eq!(frames, [(0x343, 8), (0x343, 8)]);
    assert_eq!((c.fd, c.error, c.remote), (1, 1, 1));
    assert_eq!(ifaces, ["vcan0"]);
    let (frames, c, ifaces) = count("logreader.can2_can3.log", false).expect("reads");
    assert_eq!(frames, [(0x486, 8)]);
    assert_eq!((c.fd, c.remote), (3, 1));
    assert_eq!(ifaces, ["can2"]);
    // Ten data bytes and `vcan0 ERROR` are not candump -L.
    let e = count("test_command_line.decode_log_format.log", false).unwrap_err();
    assert_eq!(e.line, 4);
    assert!(e.what.contains("at most 8"), "{e}");
    let (frames, c, _) = count("test_command_line.decode_log_format.log", true).expect("lenient");
    assert_eq!(frames.len(), 5);
    assert_eq!((c.malformed, c.first_malformed, c.blank), (2, Some(4), 1));
}

#[test]
fn compressed_logs_give_the_plain_logs_output_byte_for_byte() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let base = base_log();
    write(d, "base.log", &base);
    let gz = |bytes: &[u8]| {
        let mut e = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::default());
        e.write_all(bytes).unwrap();
        e.finish().unwrap()
    };
    write(d, "base.log.gz", gz(base.as_bytes()));
    // Two gzip members one after the other, as `cat a.gz b.gz` leaves them.
    let half = base.len() / 2;
    let mut members = gz(&base.as_bytes()[..half]);
    members.extend(gz(&base.as_bytes()[half..]));
    write(d, "members.log.gz", &members);
    let zst = zstd::encode_all(base.as_bytes(), 3).unwrap();
    write(d, "base.log.zst", &zst);
    write(d, "BASE.LOG.ZST", &zst);
    let run = |name: &str| {
        let out =
            run_in(d, &["replay", name, "-o", &format!("{name}.out"), "--csv", &format!("{name}.csv")], &[]);
        expect(&out, OK, &[], name);
        let read = |ext: &str| std::fs::read(d.join(format!("{name}.{ext}"))).expect("an output");
        // The summary, without the time the replay took.
        let summary = stderr(&out).replace(name, "LOG");
        let summary = summary.split(" s of log").next().unwrap_or_default().to_string();
        (read("out"), read("csv"), summary)
    };
    let plain = run("base.log");
    assert!(plain.0.len() > 10_000 && plain.1.len() > 10_000);
    for name in ["base.log.gz", "members.log.gz", "base.log.zst", "BASE.LOG.ZST"] {
        assert!(run(name) == plain, "{name}: not the plain log's output");
    }
    // A damaged or mislabelled compressed log is bad data, a missing one
    // is missing.
    write(d, "cut.log.zst", &zst[..zst.len() - 50]);
    write(d, "cut.log.gz", &members[..members.len() - 50]);
    write(d, "text.log.gz", &base);
    let mut flipped = gz(base.as_bytes());
    let mid = flipped.len() / 2;
    flipped[mid] ^= 0x55;
    write(d, "flipped.log.gz", &flipped);
    for name in ["cut.log.zst", "cut.log.gz", "text.log.gz"] {
        let out = run_in(d, &["replay", name, "-o", "out.log"], &[]);
        expect(&out, DATA, &[&format!("{name}:"), "cannot decompress"], name);
    }
    // A flipped bit may make a bad line before the CRC at the end says so.
    let out = run_in(d, &["replay", "flipped.log.gz", "-o", "out.log"], &[]);
    expect(&out, DATA, &["flipped.log.gz:"], "flipped");
    let out = run_in(d, &["replay", "missing.log.gz", "-o", "out.log"], &[]);
    expect(&out, NO_INPUT, &["missing.log.gz", "cannot read"], "missing");
}

#[test]
fn input_on_another_interface_is_not_used() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let base = base_log();
    // The same bus, and a second one whose EPB_Status frames say 400 kPa.
    let mut two = Vec::new();
    let mut n = 0;
    for l in base.lines() {
        two.push(l.to_string());
        if is_input(l) {
            two.push(altered(l).replacen(" can0 ", " can1 ", 1));
            n += 1;
        }
    }
    write(d, "base.log", &base);
    write(d, "two.log", join(&two));
    let (plain, _) = replay_file(d, "base.log", &[]);
    let (out, summary) = replay_file(d, "two.log", &[]);
    assert_eq!(out, plain, "can1's input frames are not used");
    assert!(summary.contains(&format!("{n} input frames on other interfaces (can1 {n})")), "{summary}");
    let s = summary_of(&join(&two), false);
    assert_eq!(s.other_interface_inputs, [("can1".to_string(), n)]);
    // The altered frames do change the output where they are the input:
    // with the channel on can1.
    let (on_can1, _) = replay_file(d, "two.log", &["--interface", "can1"]);
    assert_ne!(on_can1.replace(" can1 ", " can0 "), plain);
}

#[test]
fn map_reads_the_logged_interface_as_the_channels() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let base = base_log();
    // The real input on can1, and 400 kPa frames on can0.
    let mut swapped = Vec::new();
    for l in base.lines() {
        swapped.push(l.replacen(" can0 ", " can1 ", 1));
        if is_input(l) {
            swapped.push(altered(l));
        }
    }
    write(d, "base.log", &base);
    write(d, "swapped.log", join(&swapped));
    let (plain, _) = replay_file(d, "base.log", &[]);
    let (mapped, summary) = replay_file(d, "swapped.log", &["--map", "can0=can1"]);
    assert_eq!(mapped, plain, "can1 read as can0, written as can0");
    assert!(summary.contains("input frames on other interfaces (can0 "), "{summary}");
    let (unmapped, _) = replay_file(d, "swapped.log", &[]);
    assert_ne!(unmapped, plain, "without --map, the log's own can0");
    // --interface and the environment name the channel's interface.
    write(d, "vcan0.log", on("vcan0", &base));
    let vcan0 = plain.replace(" can0 ", " vcan0 ");
    assert_eq!(replay_file(d, "vcan0.log", &["--interface", "vcan0"]).0, vcan0);
    let out =
        run_in(d, &["replay", "vcan0.log", "-o", "env.out"], &[("EPB_ESTIMATOR__CAN__INTERFACE", "vcan0")]);
    expect(&out, OK, &[], "environment");
    assert_eq!(std::fs::read_to_string(d.join("env.out")).unwrap(), vcan0);
    // Mapped onto --interface: vcan0's log read as the channel's can7.
    let (can7, _) = replay_file(d, "vcan0.log", &["--interface", "can7", "--map", "can7=vcan0"]);
    assert_eq!(can7, plain.replace(" can0 ", " can7 "));
}

#[test]
fn a_log_without_the_channels_input_names_where_the_input_is() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let base = base_log();
    let mut elsewhere = lines(&on("can1", &base));
    let inputs = base.lines().filter(|l| is_input(l)).count();
    // (Stamped at the end, so that the log's clock does not step back.)
    let last = stamp(elsewhere.last().expect("lines")).to_string();
    for l in base.lines().filter(|l| is_input(l)).take(5) {
        let (_, rest) = l.split_once(' ').expect("a candump line");
        elsewhere.push(format!("{last} {}", rest.replacen("can0 ", "vcan0 ", 1)));
    }
    write(d, "elsewhere.log", join(&elsewhere));
    let out = run_in(d, &["replay", "elsewhere.log", "-o", "out.log"], &[]);
    expect(
        &out,
        DATA,
        &[
            "elsewhere.log: interface can0 does not appear in the log",
            "input frames (EPB_Status) were logged on",
            &format!("can1 ({inputs} frames), vcan0 (5 frames)"),
            "--map can0=can1 reads them as can0",
        ],
        "input elsewhere",
    );
    // can0 there with other traffic only: it has no input frame.
    let mut some_can0 = elsewhere.clone();
    some_can0.insert(0, format!("{} can0 0CF00400#0011223344556677", stamp(&elsewhere[0])));
    write(d, "some-can0.log", join(&some_can0));
    let out = run_in(d, &["replay", "some-can0.log", "-o", "out.log"], &[]);
    expect(&out, DATA, &["interface can0 has no input frame", "--map can0=can1"], "can0 without input");
    // As --map names it.
    let out = run_in(d, &["replay", "elsewhere.log", "--map", "can0=can9", "-o", "out.log"], &[]);
    expect(&out, DATA, &["interface can9 (read as can0 by --map) does not appear"], "mapped");
    // And when the input is nowhere, the old message.
    write(d, "none.log", join(&lines(&base).into_iter().filter(|l| !is_input(l)).collect::<Vec<_>>()));
    let out = run_in(d, &["replay", "none.log", "-o", "out.log"], &[]);
    expect(&out, DATA, &["none.log: no input frame of any channel in the log"], "no input");
    // calibrate says the same.
    let out = run_in(d, &["calibrate", "--lenient", "elsewhere.log"], &[]);
    expect(&out, DATA, &["elsewhere.log: interface can0 does not appear", "--map can0=can1"], "calibrate");
}

#[test]
fn bad_interface_arguments_exit_2() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    write(d, "base.log", base_log());
    for (args, needle) in [
        (vec!["--map", "can0"], "CONF=LOGGED"),
        (vec!["--map", "=can1"], "CONF=LOGGED"),
        (vec!["--map", "can0=a b"], "CONF=LOGGED"),
        (vec!["--map", "vcan1=can1"], "vcan1 is not the channel's interface can0"),
        (vec!["--interface", "can 0"], "--interface `can 0`"),
    ] {
        let mut all = vec!["replay", "base.log", "-o", "out.log"];
        all.extend_from_slice(&args);
        let out = run_in(d, &all, &[]);
        expect(&out, USAGE, &[needle], &format!("{args:?}"));
    }
}

/// With no output named, `replay` says so (exit 2) before it reads the
/// log: a missing log is not even opened.
#[test]
fn replay_without_outputs_is_a_usage_error_before_the_log_is_read() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    write(d, "base.log", base_log());
    for log in ["base.log", "missing.log"] {
        let out = run_in(d, &["replay", log], &[]);
        expect(&out, USAGE, &["no output named", "-o FILE", "--csv", "--plot", "--measured"], log);
        assert!(out.stdout.is_empty());
    }
}

/// The summary line on stderr: what was read, used and written, the
/// channels, the statuses seen and the time.
#[test]
fn replay_prints_the_summary_line() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let base = base_log();
    write(d, "base.log", &base);
    let out = run_in(d, &["replay", "base.log", "-o", "out.log"], &[]);
    expect(&out, OK, &[], "-o out.log");
    assert!(out.stdout.is_empty());
    let s = summary_of(&base, false);
    let data_lines = base.lines().count() as u64;
    let inputs = base.lines().filter(|l| is_input(l)).count() as u64;
    assert_eq!((s.frames_in, s.input_frames), (data_lines, inputs));
    // 4 s of ticks from the first input frame, and the outputs of each.
    assert!((3900..=4001).contains(&s.ticks), "{}", s.ticks);
    assert!(s.frames_out > 2 * s.ticks / 10);
    // One channel: its ticks are each in one status.
    assert_eq!(s.status_ticks.iter().sum::<u64>(), s.ticks);
    let text = stderr(&out);
    let expected = format!(
        "epb-estimator: replay of base.log: {data_lines} frames read, {inputs} input frames used on can0 \
         (0 rejected), {} ticks, {} frames written; skipped 0 remote, 0 error, 0 CAN FD, 0 CAN XL frames, \
         0 input frames on other interfaces, 0 malformed lines; 1 channel, channel-ticks by status: Valid {}; \
         {:.3} s of log in ",
        s.ticks,
        s.frames_out,
        s.status_ticks[0],
        s.ticks as f64 * 1e-3
    );
    assert!(text.starts_with(&expected), "{text}\nexpected to start with\n{expected}");
    assert!(text.trim_end().ends_with(" s.") && text.lines().count() == 1, "{text}");
}

/// `replay --measured` accumulates its residuals tick by tick in the one
/// replay pass; the figures are those of the residual report on the whole
/// manoeuvre (as calibrate builds it), to the last digit printed.
#[test]
fn measured_residuals_in_one_pass_are_the_residual_report() {
    use epb_estimator::calibrate::residual_report;
    use epb_estimator::service::calibrate::{Measured, load_manoeuvres};

    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let db = Database::from_str(BUNDLED_DBC, BUNDLED_DBC_NAME).expect("bundled DBC");
    let truck = ModelParams { threshold_kpa: 560.0, contact_kpa: 430.0, ..ModelParams::default() };
    let profile = Profile { breakpoints: vec![(0.0, 850.0), (0.5, 30.0), (4.0, 850.0)], end_s: 7.0 };
    let opts =
        SynthOptions { measured: Some((truck, 2.0)), other_fps: 100, seed: 5, ..SynthOptions::default() };
    let log = write(d, "measured.log", synth_log(&db, &profile, &opts).expect("synth"));
    let spec = "EPB_TestRig.TR_ChamberPressure";
    let out = run_in(d, &["replay", "measured.log", "--measured", spec], &[]);
    assert_eq!(out.status.code(), Some(OK), "{}", stderr(&out));
    let plan = bundled_plan();
    let measured = Measured::lookup(&plan, spec).expect("the signal");
    let data = load_manoeuvres(&plan, &measured, &[log], &Interfaces::same("can0"), false).expect("loads");
    let mut report = residual_report(&plan.channels[0].params, &data);
    report.per_manoeuvre[0].0 = "measured.log".into();
    assert!(report.overall.count > 600, "{report}");
    assert_eq!(String::from_utf8_lossy(&out.stdout), report.to_string());
    // A log without the signal is bad data.
    write(d, "plain.log", base_log());
    let out = run_in(d, &["replay", "plain.log", "--measured", spec], &[]);
    expect(&out, DATA, &["plain.log: no valid TR_ChamberPressure"], "no measurement");
}

/// What `write_frame` writes, the reader reads back, on every interface name.
#[test]
fn output_is_written_under_the_channels_interface() {
    let mut log = Vec::new();
    write_frame(
        &mut log,
        1_000_000,
        "can0",
        0x18FF102D,
        true,
        &[0x68, 0x42, 0xC0, 0x20, 0x4E, 0xFF, 0xF0, 0x14],
    )
    .unwrap();
    let mut reader = LogReader::new("one.log", &log[..]);
    let mut names = Vec::new();
    let mut sink = |_: u64, device: &str, _: &OutFrame| {
        names.push(device.to_string());
        Ok(())
    };
    let interfaces = Interfaces { buses: vec!["out7".into()], logged: vec![vec!["can0".into()]], inputs: 1 };
    let s = replay_log(bundled_plan(), &interfaces, &mut reader, &mut sink, &mut (), &mut |_| {})
        .expect("replay");
    assert_eq!(s.input_frames, 1);
    assert!(!names.is_empty() && names.iter().all(|n| n == "out7"), "{names:?}");
}

/// `-` reads the log from standard input (`zcat drive.log.gz | replay -`).
#[test]
fn a_log_on_standard_input() {
    use std::process::Stdio;

    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let base = base_log();
    write(d, "base.log", &base);
    let (plain, _) = replay_file(d, "base.log", &[]);
    let mut child = common::binary()
        .args(["replay", "-", "-o", "stdin.out"])
        .current_dir(d)
        .env_remove("EPB_ESTIMATOR__CAN__INTERFACE")
        .stdin(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn");
    let mut stdin = child.stdin.take().expect("stdin");
    let writer = std::thread::spawn(move || stdin.write_all(base.as_bytes()));
    let out = child.wait_with_output().expect("wait");
    writer.join().expect("writer thread").expect("write the log");
    expect(&out, OK, &["replay of -: "], "stdin");
    assert_eq!(std::fs::read_to_string(d.join("stdin.out")).unwrap(), plain);
}

#[test]
fn a_record_gap_is_counted_and_replay_says_where_the_record_is_incomplete() {
    let dir = tempfile::tempdir().unwrap();
    let mut l = lines(&base_log());
    let at = l.len() / 2;
    l.insert(at, "RECORDGAP: 12 frames not recorded (the record writer fell behind)".to_string());
    write(dir.path(), "gap.log", join(&l));
    let (with_gap, err) = replay_file(dir.path(), "gap.log", &[]);
    assert!(
        err.contains(&format!(
            "the record lacks 12 frames its run used or sent (1 RECORDGAP lines, the first at gap.log:{})",
            at + 1
        )),
        "{err}"
    );
    // The line itself changes nothing: the same output as without it.
    l.remove(at);
    write(dir.path(), "plain.log", join(&l));
    let (plain, err) = replay_file(dir.path(), "plain.log", &[]);
    assert_eq!(with_gap, plain);
    assert!(!err.contains("RECORDGAP"), "{err}");
    // A RECORDGAP line without its count is bad data, naming the line.
    write(dir.path(), "bad.log", "RECORDGAP: some\n");
    let out = run_in(dir.path(), &["replay", "bad.log", "-o", "bad.out"], &[]);
    expect(&out, 65, &["bad.log:1", "a RECORDGAP line without a count of frames"], "bad.log");
}
