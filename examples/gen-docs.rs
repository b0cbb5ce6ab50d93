//! Writes the man pages and shell completions of `epb-estimator` into a
//! folder, from the clap definition in src/cli.rs (scripts/package runs
//! it; the Debian package installs what it writes):
//!
//!     cargo run --example gen-docs -- OUT_DIR
//!
//! OUT_DIR/man/epb-estimator.1 and one page per subcommand
//! (epb-estimator-run.1, ...), OUT_DIR/completions/epb-estimator.bash,
//! _epb-estimator (zsh) and epb-estimator.fish.

use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap_complete::Shell;

/// Sections clap does not know about, appended to the main page.
const EXTRA: &str = r#".SH "EXIT STATUS"
0 ok, 2 bad usage, 65 malformed input data, 66 input file missing or
unreadable, 70 internal failure (a thread of the daemon died), 74 write
error, 78 bad configuration or DBC. Every error is one line on stderr.
.SH ENVIRONMENT
.TP
\fBEPB_ESTIMATOR__\fISECTION\fB__\fIKEY\fR=\fIvalue\fR
overrides a configuration key, e.g. EPB_ESTIMATOR__CAN__INTERFACE=can1.
.TP
\fBRUST_LOG\fR
log filter (tracing-subscriber syntax).
.SH FILES
.TP
\fI/etc/epb-estimator/epb-estimator.toml\fR
the configuration the service runs with (a conffile).
.TP
\fI/usr/share/epb-estimator/epb-estimator.dbc\fR
the DBC that configuration names.
.TP
\fI/usr/lib/systemd/system/epb-estimator.service\fR
the systemd unit: \fBsystemctl start epb-estimator\fR, \fBjournalctl -u epb-estimator\fR.
.TP
\fI/usr/share/doc/epb-estimator/\fR
copyright and changelog.
"#;

fn main() -> ExitCode {
    let Some(out) = std::env::args_os().nth(1).map(PathBuf::from) else {
        eprintln!("gen-docs: usage: gen-docs OUT_DIR");
        return ExitCode::from(2);
    };
    match generate(&out) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("gen-docs: {}: {e}", out.display());
            ExitCode::FAILURE
        }
    }
}

fn generate(out: &Path) -> std::io::Result<()> {
    let man = out.join("man");
    let completions = out.join("completions");
    fs::create_dir_all(&man)?;
    fs::create_dir_all(&completions)?;

    let cmd = epb_estimator::cli::command();
    // One page per subcommand (epb-estimator-run.1, ...), then the main
    // page again with the sections clap has no notion of.
    clap_mangen::generate_to(cmd.clone(), &man)?;
    let mut page = Vec::new();
    clap_mangen::Man::new(cmd.clone()).render(&mut page)?;
    page.write_all(EXTRA.as_bytes())?;
    fs::write(man.join("epb-estimator.1"), page)?;

    for shell in [Shell::Bash, Shell::Zsh, Shell::Fish] {
        clap_complete::generate_to(shell, &mut cmd.clone(), "epb-estimator", &completions)?;
    }
    Ok(())
}
