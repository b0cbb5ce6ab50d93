//! The fuzz targets' regressions, on stable Rust: every input that made a
//! target of fuzz/ crash is kept here, one file each, under the target's
//! name (`replay_log/`, `config_dbc/`), and replayed through the same target
//! body (fuzz/src/lib.rs). Then a seeded smoke run of each target on
//! mutations of real inputs (the bundled demo log, configuration and DBC),
//! so that `cargo test` fuzzes a little on every machine.
//!
//! `cargo +nightly fuzz run replay_log` (or `config_dbc`) in fuzz/ runs
//! the real fuzzer; copy a crash from fuzz/artifacts/ here to keep it.

#[path = "../../fuzz/src/lib.rs"]
mod targets;

use std::path::{Path, PathBuf};

use epb_estimator::config::{BUNDLED_CONFIG, BUNDLED_DBC};
use epb_estimator::service::replay::DEMO_LOG;

/// The inputs kept for `target` (none yet is no directory: git keeps none).
fn kept(target: &str) -> Vec<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/regressions").join(target);
    let Ok(entries) = std::fs::read_dir(&dir) else { return Vec::new() };
    let mut files: Vec<PathBuf> =
        entries.map(|e| e.expect("directory entry").path()).filter(|p| p.is_file()).collect();
    files.sort();
    files
}

#[test]
fn kept_replay_log_crashes_no_longer_crash() {
    let files = kept("replay_log");
    for path in files {
        let data = std::fs::read(&path).expect("read a kept input");
        eprintln!("replay_log {}", path.display());
        targets::replay_log_bytes(&data);
    }
}

#[test]
fn kept_config_dbc_crashes_no_longer_crash() {
    let files = kept("config_dbc");
    for path in files {
        let data = std::fs::read(&path).expect("read a kept input");
        eprintln!("config_dbc {}", path.display());
        targets::config_dbc_bytes(&data);
    }
}

/// xorshift64*: seeded, the same on every machine.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }
}

/// Tokens that a candump line, a TOML file or a DBC holds, and their
/// troublemakers, for mutations that get past the first parser.
const TOKENS: &[&str] = &[
    "#",
    "##",
    "##1",
    "#R",
    "R8",
    "(",
    ")",
    ".",
    " ",
    "\n",
    "\r\n",
    "0",
    "FFFFFFFF",
    "1FFFFFFF",
    "7FF",
    "FE",
    "FF",
    "(9999999999.999999)",
    "(0.000000)",
    "18FF102D#",
    "-",
    "=",
    "[",
    "]",
    "\"",
    "0x",
    "1e308",
    "-1e308",
    "nan",
    "inf",
    "-0",
    "4294967296",
    "18446744073709551616",
    "[[channels]]",
    "[model]",
    "[rt]",
    "[can]",
    "|",
    "@0+",
    "@1-",
    "(0,0)",
    "[0|0]",
    "BO_ ",
    " SG_ ",
    "VAL_ ",
    "BA_ ",
    ":",
    ";",
    "64",
    "65",
    "0|64@1+",
    "63|64@0-",
    "\u{feff}",
    "\u{fffd}",
    "\0",
    "_9",
    "_F",
    "R8_",
    "##F",
    ":00:",
    "#80:00:00000000#",
    "000000",
    "  ",
    "\t",
    "DROPCOUNT: ",
    "20000004#",
];

fn mutate(rng: &mut Rng, input: &[u8]) -> Vec<u8> {
    let mut data = input.to_vec();
    for _ in 0..1 + rng.below(8) {
        let at = rng.below(data.len() + 1);
        match rng.below(7) {
            0 if !data.is_empty() => {
                let i = rng.below(data.len());
                data[i] ^= 1 << rng.below(8);
            }
            1 => data.insert(at, rng.next() as u8),
            2 if at < data.len() => {
                let n = 1 + rng.below(16.min(data.len() - at));
                data.drain(at..at + n);
            }
            3 => {
                let token = TOKENS[rng.below(TOKENS.len())].as_bytes();
                data.splice(at..at, token.iter().copied());
            }
            4 if at < data.len() => {
                // Replace a run with a token.
                let n = 1 + rng.below(8.min(data.len() - at));
                let token = TOKENS[rng.below(TOKENS.len())].as_bytes();
                data.splice(at..at + n, token.iter().copied());
            }
            5 if !data.is_empty() => {
                // Duplicate a slice elsewhere.
                let from = rng.below(data.len());
                let n = 1 + rng.below(64.min(data.len() - from));
                let piece: Vec<u8> = data[from..from + n].to_vec();
                data.splice(at..at, piece);
            }
            _ => {
                // Change a digit: numbers are where the limits are.
                if let Some(i) = (0..32).map(|_| rng.below(data.len())).find(|&i| data[i].is_ascii_digit()) {
                    data[i] = b"0123456789"[rng.below(10)];
                }
            }
        }
    }
    data
}

/// Lines `from..from + n` of the demo log.
fn demo_lines(from: usize, n: usize) -> Vec<u8> {
    DEMO_LOG.lines().skip(from).take(n).flat_map(|l| l.bytes().chain(*b"\n")).collect()
}

#[test]
fn replay_log_survives_mutated_demo_logs() {
    let mut rng = Rng(0x5EED_0001);
    let seeds: Vec<Vec<u8>> = (0..8).map(|i| demo_lines(i * 2500, 120)).collect();
    for _ in 0..1500 {
        let seed = &seeds[rng.below(seeds.len())];
        targets::replay_log_bytes(&mutate(&mut rng, seed));
    }
}

#[test]
fn config_dbc_survives_mutated_bundled_files() {
    let mut rng = Rng(0x5EED_0002);
    let two_channels = format!(
        "{BUNDLED_CONFIG}\n[[channels]]\nname = \"front\"\ninput_match = \"pgn\"\ninput_source_address = 0x2E\n\
         output_source_address = 0x81\n[channels.model]\npipe_length_m = 12\n"
    );
    let configs = [BUNDLED_CONFIG.to_string(), two_channels];
    for i in 0..400 {
        let config = configs[i % 2].as_bytes();
        // Mutate the configuration, the DBC, or both.
        let (c, d) = match rng.below(3) {
            0 => (mutate(&mut rng, config), BUNDLED_DBC.as_bytes().to_vec()),
            1 => (config.to_vec(), mutate(&mut rng, BUNDLED_DBC.as_bytes())),
            _ => (mutate(&mut rng, config), mutate(&mut rng, BUNDLED_DBC.as_bytes())),
        };
        let mut data = c;
        data.retain(|&b| b != 0);
        data.push(0);
        data.extend_from_slice(&d);
        targets::config_dbc_bytes(&data);
    }
}

/// What one line is, to our reader or to socketcan's.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
enum Kind {
    Data,
    Remote,
    Error,
    Fd,
    Xl,
    DropNotice,
    Blank,
    Bad,
}

/// Our reader and socketcan's dump reader on every line, mutated or not:
/// they must read it alike (the same frame, the same kind of skipped
/// frame, or an error), except where ours follows can-utils and socketcan
/// does not, each of which is named here:
/// - forms socketcan does not know: raw DLC suffixes (`#…_9`, `#R8_9`),
///   CAN XL, `DROPCOUNT:` notices, nanosecond stamps (`candump -N`),
///   interface names padded with blanks as candump aligns them (and
///   canplayer's any-blank separators), lowercase `r`;
/// - forms candump never writes that socketcan takes: a `+` in a number
///   (Rust's integer parsing takes a sign), an error-frame ID above
///   0x3FFFFFFF, a remote length of more than one digit;
/// - CAN FD frames, which socketcan returns and we skip (as `run`'s classic
///   socket never receives them).
#[test]
fn the_log_reader_reads_each_line_as_socketcan_does() {
    use epb_estimator::can::log::LogReader;
    use socketcan::dump::Reader;
    use socketcan::{CanAnyFrame, EmbeddedFrame, Id};

    let mut rng = Rng(0x5EED_0003);
    let lines: Vec<&str> = DEMO_LOG.lines().take(4000).collect();
    let extra = [
        "(1.000000) can0 123#R",
        "(1.000000) can0 123#R5",
        "(1.000000) can0 123#R8_9",
        "(1.000000) can0 123#r3",
        "(1.000000) can0 18FF102D##1AABB",
        "(1.000000) can0 18FF102D#00 T",
        "(1.000000) can0 18FF102D#6842C0204EFFF014_A",
        "(1.000000) can0 20000004#0000000000000000",
        "(1.000000) can0 20000004#0000000000000000 R",
        "(1.000000) can0 01123#81:00:00000000#11223344",
        "(1.000000123)  can0 123#0011",
        "DROPCOUNT: dropped 3 CAN frames on 'can0' socket (total drops 3)",
    ];
    let mut seen = std::collections::BTreeMap::<(Kind, Kind), usize>::new();
    for i in 0..8000 {
        let seed = if i % 8 == 0 { extra[rng.below(extra.len())] } else { lines[rng.below(lines.len())] };
        let line = if i % 3 == 0 { seed.as_bytes().to_vec() } else { mutate(&mut rng, seed.as_bytes()) };
        let line: Vec<u8> = line.split(|&b| b == b'\n').next().unwrap_or(&[]).to_vec();
        let mut reader = LogReader::new("l", &line[..]);
        let ours = reader.next_frame();
        let c = reader.counts();
        let our_kind = match &ours {
            Ok(Some(_)) => Kind::Data,
            Err(_) => Kind::Bad,
            Ok(None) if c.remote == 1 => Kind::Remote,
            Ok(None) if c.error == 1 => Kind::Error,
            Ok(None) if c.fd == 1 => Kind::Fd,
            Ok(None) if c.xl == 1 => Kind::Xl,
            Ok(None) if c.drop_notices == 1 => Kind::DropNotice,
            Ok(None) => Kind::Blank,
        };
        let theirs = Reader::from_reader(&line[..]).next_record();
        let their_kind = match &theirs {
            Ok(Some(r)) => match r.frame {
                CanAnyFrame::Normal(_) => Kind::Data,
                CanAnyFrame::Remote(_) => Kind::Remote,
                CanAnyFrame::Error(_) => Kind::Error,
                CanAnyFrame::Fd(_) => Kind::Fd,
            },
            Ok(None) => Kind::Blank,
            Err(_) => Kind::Bad,
        };
        let text = String::from_utf8_lossy(&line);
        let fields: Vec<&str> = text.split_ascii_whitespace().collect();
        let frame = fields.get(2).copied().unwrap_or("");
        let (id, body) = frame.split_once('#').unwrap_or(("", ""));
        // Separated otherwise than by single spaces (socketcan splits on ' ').
        let blanks = text.trim() != fields.join(" ");
        let ns_stamp = fields.first().and_then(|t| t.split_once('.')).is_some_and(|(_, f)| f.len() == 10);
        let ours_only = blanks || ns_stamp;
        let allowed = match (our_kind, their_kind) {
            (a, b) if a == b => true,
            (Kind::Data | Kind::Error | Kind::Fd, Kind::Bad) => ours_only || c.raw_dlc == 1,
            (Kind::Remote, Kind::Bad) => ours_only || body.contains('_') || body.starts_with('r'),
            (Kind::Xl | Kind::DropNotice, Kind::Bad) => true,
            (Kind::Blank, Kind::Bad) => text.trim().is_empty(),
            (Kind::Bad, Kind::Error) => u32::from_str_radix(id, 16).is_ok_and(|v| v > 0x3FFF_FFFF),
            (Kind::Bad, Kind::Remote) => body.len() > 2,
            (Kind::Bad, _) => text.contains('+'),
            _ => false,
        };
        assert!(allowed, "`{text}`: ours {our_kind:?} {ours:?}, socketcan {their_kind:?} {theirs:?}");
        *seen.entry((our_kind, their_kind)).or_default() += 1;
        if let (Kind::Data, Kind::Data, Ok(Some(f)), Ok(Some(r))) = (our_kind, their_kind, &ours, &theirs) {
            let (id, payload): (Id, &[u8]) = match &r.frame {
                CanAnyFrame::Normal(x) => (x.id(), x.data()),
                other => panic!("`{text}`: not a data frame: {other:?}"),
            };
            let (id, extended) = match id {
                Id::Standard(s) => (u32::from(s.as_raw()), false),
                Id::Extended(x) => (x.as_raw(), true),
            };
            assert_eq!((f.t_us, f.id, f.extended, f.payload()), (r.t_us, id, extended, payload), "`{text}`");
        }
    }
    // The comparison saw every kind, alike and where ours reads more.
    eprintln!("{seen:?}");
    let count = |k| seen.get(&k).copied().unwrap_or(0);
    assert!(count((Kind::Data, Kind::Data)) > 2500, "{seen:?}");
    assert!(count((Kind::Bad, Kind::Bad)) > 1000, "{seen:?}");
    for k in [Kind::Remote, Kind::Error, Kind::Fd] {
        assert!(count((k, k)) > 20, "{k:?}: {seen:?}");
    }
    for k in [Kind::Data, Kind::Remote, Kind::Xl, Kind::DropNotice] {
        assert!(count((k, Kind::Bad)) > 20, "{k:?} that socketcan refuses: {seen:?}");
    }
}

/// A whole libFuzzer corpus through the targets in the test profile, whose
/// overflow checks and debug assertions `cargo fuzz run -O` leaves out:
/// `EPB_FUZZ_CORPUS=fuzz/corpus cargo test --test regressions -- --ignored corpus`
/// (the folder holds one folder per target, as cargo fuzz leaves it).
#[test]
#[ignore = "needs a fuzz corpus: EPB_FUZZ_CORPUS=DIR"]
fn fuzz_corpus_runs_clean_with_overflow_checks() {
    let root = PathBuf::from(std::env::var("EPB_FUZZ_CORPUS").expect("EPB_FUZZ_CORPUS=DIR"));
    let mut count = 0;
    for (target, body) in
        [("replay_log", targets::replay_log_bytes as fn(&[u8])), ("config_dbc", targets::config_dbc_bytes)]
    {
        let Ok(entries) = std::fs::read_dir(root.join(target)) else { continue };
        for entry in entries {
            let path = entry.expect("directory entry").path();
            body(&std::fs::read(&path).expect("read a corpus file"));
            count += 1;
        }
    }
    assert!(count > 0, "no corpus under {}", root.display());
    eprintln!("{count} corpus inputs ran clean");
}
