//! README.md's commands, run as `cargo test` runs doc examples, so that the
//! README cannot rot.
//!
//! Every code block of README.md is fenced: ```` ```sh ```` blocks are
//! commands, ```` ```text ````, ```` ```toml ```` and the like are shown,
//! not run; an indented (4-space) code block or a fence without a language
//! fails the test, so no block escapes it. The `sh` blocks run in order,
//! each with `bash -euo pipefail`, in one temporary copy of the repository's
//! tracked files (a fresh clone) with the folder of the `epb-estimator`
//! built for this test first on PATH, so that a bare `epb-estimator` works
//! as after the README's `cargo install`. A block that fails stops the test,
//! naming its line in README.md, its status and its stderr.
//!
//! - `<!-- readme-test: skip (REASON) -->` on the line before a fence skips
//!   that block (root, the network, changes to the system, builds, commands
//!   that run forever); it is printed as `skipped: REASON`, never counted as
//!   passed.
//! - A block that mentions cantools runs with the Python the cantools tests
//!   use (tests/common/python.rs: $EPB_PYTHON, else the repository's
//!   .venv/bin/python, else python3), reached in the copy as
//!   `.venv/bin/python`; when that Python cannot import cantools the block is
//!   printed as skipped.
//! - The one `cargo run --release --example make-calibration-logs -- DIR`
//!   block runs the example's own `write_logs` in this process (the example
//!   is compiled into this test): a nested `cargo` would build the release
//!   profile and the dev-dependencies from within `cargo test`.

mod common;

#[allow(dead_code)] // its `main`: the test calls `write_logs` only
#[path = "../examples/make-calibration-logs.rs"]
mod make_calibration_logs;
#[path = "common/python.rs"]
mod python;

use std::os::unix::fs::PermissionsExt as _;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// One fenced block of README.md.
#[derive(Debug)]
struct Block {
    /// 1-based line of the opening fence.
    line: usize,
    /// The fence's language (`sh`, `text`, …).
    lang: String,
    /// The reason of a `<!-- readme-test: skip (REASON) -->` before it.
    skip: Option<String>,
    text: String,
}

/// The README's fenced blocks; an indented code block, a fence without a
/// language, an unclosed fence or a malformed marker is an error.
fn blocks(readme: &str) -> Result<Vec<Block>, String> {
    let mut out = Vec::new();
    let mut previous = ""; // the last line before this one that is not blank
    let mut blank_before = true;
    let mut lines = readme.lines().enumerate();
    while let Some((i, line)) = lines.next() {
        if let Some(lang) = line.strip_prefix("```") {
            let lang = lang.trim();
            if lang.is_empty() {
                return Err(format!(
                    "README.md:{}: a fence without a language: use ```sh (run) or ```text",
                    i + 1
                ));
            }
            let skip = match previous.trim().strip_prefix("<!-- readme-test:") {
                None => None,
                Some(rest) => {
                    let reason = rest
                        .trim()
                        .strip_suffix("-->")
                        .and_then(|r| r.trim().strip_prefix("skip ("))
                        .and_then(|r| r.strip_suffix(')'))
                        .ok_or_else(|| {
                            format!("README.md: before line {}: write the marker as <!-- readme-test: skip (REASON) -->", i + 1)
                        })?;
                    Some(reason.to_owned())
                }
            };
            let mut text = String::new();
            loop {
                let Some((_, l)) = lines.next() else {
                    return Err(format!("README.md:{}: the fence is never closed", i + 1));
                };
                if l.starts_with("```") {
                    break;
                }
                text.push_str(l);
                text.push('\n');
            }
            out.push(Block { line: i + 1, lang: lang.to_owned(), skip, text });
            previous = "```";
            blank_before = false;
            continue;
        }
        if line.starts_with("    ") && blank_before && !previous.trim_start().starts_with(['-', '*', '|']) {
            return Err(format!(
                "README.md:{}: an indented code block: fence it as ```sh (commands, run by tests/readme.rs) \
                 or ```text (output)",
                i + 1
            ));
        }
        blank_before = line.trim().is_empty();
        if !blank_before {
            previous = line;
        }
    }
    Ok(out)
}

/// Copies the repository's tracked files, as a fresh clone has them, to
/// `to`; returns their paths.
fn copy_repository(to: &Path) -> Vec<PathBuf> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let listed = Command::new("git").arg("-C").arg(root).args(["ls-files", "-z"]).output();
    let files: Vec<PathBuf> = match listed {
        Ok(o) if o.status.success() => o
            .stdout
            .split(|&b| b == 0)
            .filter(|p| !p.is_empty())
            .map(|p| PathBuf::from(String::from_utf8_lossy(p).into_owned()))
            .collect(),
        _ => panic!("git ls-files failed in {}: the README test copies the tracked files", root.display()),
    };
    for rel in &files {
        let from = root.join(rel);
        let Ok(meta) = std::fs::symlink_metadata(&from) else { continue }; // deleted, not yet committed
        let dest = to.join(rel);
        std::fs::create_dir_all(dest.parent().unwrap()).unwrap();
        if meta.file_type().is_symlink() {
            std::os::unix::fs::symlink(std::fs::read_link(&from).unwrap(), &dest).unwrap();
        } else {
            std::fs::copy(&from, &dest).unwrap_or_else(|e| panic!("copy {}: {e}", from.display()));
        }
    }
    files
}

/// Whether `python` imports cantools.
fn has_cantools(python: &str) -> bool {
    Command::new(python).args(["-c", "import cantools"]).output().is_ok_and(|o| o.status.success())
}

/// Runs `script` with bash -euo pipefail in `dir`; Err with the status and
/// stderr when it fails or takes longer than `limit`.
fn run_block(script: &str, dir: &Path, path: &str, limit: Duration) -> Result<(), String> {
    let mut cmd = Command::new("bash");
    cmd.args(["-euo", "pipefail", "-c", script])
        .current_dir(dir)
        .env("PATH", path)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    // The user's overrides would change what the bundled configuration says.
    for (key, _) in std::env::vars_os() {
        if key.to_string_lossy().starts_with("EPB_ESTIMATOR__") {
            cmd.env_remove(key);
        }
    }
    let mut child = cmd.spawn().map_err(|e| format!("cannot start bash: {e}"))?;
    // Drain the pipes on threads, so that a chatty block cannot block on them.
    let mut stdout = child.stdout.take().unwrap();
    let mut stderr = child.stderr.take().unwrap();
    let out = std::thread::spawn(move || {
        let mut s = Vec::new();
        std::io::Read::read_to_end(&mut stdout, &mut s).ok();
        s
    });
    let err = std::thread::spawn(move || {
        let mut s = Vec::new();
        std::io::Read::read_to_end(&mut stderr, &mut s).ok();
        s
    });
    let start = Instant::now();
    let status = loop {
        if let Some(status) = child.try_wait().unwrap() {
            break Some(status);
        }
        if start.elapsed() > limit {
            child.kill().ok();
            child.wait().ok();
            break None;
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let stdout = String::from_utf8_lossy(&out.join().unwrap()).into_owned();
    let stderr = String::from_utf8_lossy(&err.join().unwrap()).into_owned();
    match status {
        Some(s) if s.success() => Ok(()),
        Some(s) => Err(format!("exited with {s}\n--- stderr:\n{stderr}--- stdout:\n{stdout}")),
        None => {
            Err(format!("still running after {limit:?}, killed\n--- stderr:\n{stderr}--- stdout:\n{stdout}"))
        }
    }
}

#[test]
fn readme_commands_run_on_a_fresh_clone() {
    let started = Instant::now();
    let readme = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("README.md")).unwrap();
    let blocks = blocks(&readme).unwrap_or_else(|e| panic!("{e}"));

    let work = tempfile::tempdir().unwrap();
    let dir = work.path();
    let tracked = copy_repository(dir);

    // The binary's folder (or, cross-testing, a script that starts it
    // through the runner) first on PATH.
    let bin_work = tempfile::tempdir().unwrap();
    let bin_dir = common::binary_dir(bin_work.path());
    let path = format!("{}:{}", bin_dir.display(), std::env::var("PATH").unwrap_or_default());

    // The copy's .venv/bin/python: the interpreter the cantools tests use.
    let python = python::python();
    let cantools = has_cantools(&python);
    if cantools {
        let venv_bin = dir.join(".venv/bin");
        std::fs::create_dir_all(&venv_bin).unwrap();
        let wrapper = venv_bin.join("python");
        std::fs::write(&wrapper, format!("#!/bin/sh\nexec '{}' \"$@\"\n", python.replace('\'', r"'\''")))
            .unwrap();
        std::fs::set_permissions(&wrapper, std::fs::Permissions::from_mode(0o755)).unwrap();
    }

    let (mut ran, mut skipped) = (0, Vec::new());
    let mut in_process = 0;
    for block in blocks.iter().filter(|b| b.lang == "sh") {
        let at = format!("README.md:{}", block.line);
        if let Some(reason) = &block.skip {
            println!("skipped: {at}: {reason}");
            skipped.push(format!("{at}: {reason}"));
            continue;
        }
        let t = Instant::now();
        let command = block.text.trim();
        if let Some(out) = command.strip_prefix("cargo run --release --example make-calibration-logs -- ") {
            // The example's own code, compiled into this test: `cargo run
            // --release` from within `cargo test` would build the release
            // profile and the dev-dependencies (a minute and more) here.
            assert!(!out.contains(char::is_whitespace), "{at}: one argument, the folder, in this block");
            make_calibration_logs::write_logs(&dir.join(out)).unwrap_or_else(|e| panic!("{at}: {e}"));
            println!("ran in-process: {at}: `{command}` ({:.1} s)", t.elapsed().as_secs_f64());
            in_process += 1;
            continue;
        }
        assert!(
            !command.contains("cargo "),
            "{at}: a block that runs cargo must be skipped with its reason (or handled here)"
        );
        if command.contains("cantools") && !cantools {
            let reason = format!("cantools: {python} cannot import it (run scripts/install-cantools)");
            println!("skipped: {at}: {reason}");
            skipped.push(format!("{at}: {reason}"));
            continue;
        }
        if let Err(e) = run_block(&block.text, dir, &path, Duration::from_secs(90)) {
            panic!("{at}: the README block\n{}{e}", block.text);
        }
        println!("ran: {at} ({:.1} s)", t.elapsed().as_secs_f64());
        ran += 1;
    }

    // Nothing the blocks wrote may land on a tracked file.
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    for rel in &tracked {
        if let (Ok(before), Ok(after)) = (std::fs::read(root.join(rel)), std::fs::read(dir.join(rel))) {
            assert!(before == after, "a README block changed the tracked file {}", rel.display());
        }
    }

    println!(
        "README: {ran} blocks run, {in_process} run in-process, {} skipped, in {:.1} s",
        skipped.len(),
        started.elapsed().as_secs_f64()
    );
    assert!(ran > 0, "no README block ran");
}

#[test]
fn the_block_parser_refuses_what_it_cannot_run() {
    assert!(blocks("text\n\n    epb-estimator replay\n").unwrap_err().contains("indented code block"));
    assert!(blocks("```\nls\n```\n").unwrap_err().contains("without a language"));
    assert!(blocks("```sh\nls\n").unwrap_err().contains("never closed"));
    assert!(blocks("<!-- readme-test: skip -->\n```sh\nls\n```\n").unwrap_err().contains("marker"));
    let b = blocks(
        "a\n\n<!-- readme-test: skip (needs root) -->\n```sh\nsystemd/install\n```\n\n```text\nout\n```\n",
    )
    .unwrap();
    assert_eq!(b.len(), 2);
    assert_eq!((b[0].line, b[0].lang.as_str(), b[0].skip.as_deref()), (4, "sh", Some("needs root")));
    assert_eq!(b[0].text, "systemd/install\n");
    assert_eq!((b[1].lang.as_str(), b[1].skip.as_deref()), ("text", None));
    // A list item's continuation is not a code block.
    assert!(blocks("- item\n\n    more of the item\n").is_ok());
}
