//! The service: wires configuration, CAN and the loop into the commands.

pub mod calibrate;
pub mod check_config;
pub mod controller;
pub mod engine;
#[cfg(feature = "fault-injection")]
pub mod fault;
pub mod latency;
pub mod log;
pub mod notify;
pub mod replay;
pub mod run;
pub mod simulate;
pub mod trace;

use crate::config::ConfigError;
use crate::error::CliError;

/// A configuration error at the edge: 66 for a file that cannot be read,
/// 78 for one that is wrong.
pub fn config_error(e: ConfigError) -> CliError {
    match e {
        ConfigError::Usage(m) => CliError::usage(m),
        e if e.is_unreadable() => CliError::no_input(e.to_string()),
        e => CliError::config(e.to_string()),
    }
}

/// A progress bar on standard error for long inputs, when it is a terminal.
pub fn progress_bar(len: u64, name: &str) -> Option<indicatif::ProgressBar> {
    use std::io::IsTerminal;
    if len < 4 << 20 || !std::io::stderr().is_terminal() {
        return None;
    }
    let bar = indicatif::ProgressBar::new(len);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{msg} [{bar:40}] {bytes}/{total_bytes} {eta}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    bar.set_message(name.to_string());
    Some(bar)
}

/// Loads the configuration (with `--interface` applied, if given) and
/// compiles its plan, so that an environment override that only the plan
/// refuses (a period that makes the model too stiff, an interface that
/// trips the loop guard) is still named as the override.
pub fn load_plan(
    path: Option<&std::path::Path>,
    interface: Option<&str>,
) -> Result<(crate::config::Config, crate::plan::Plan), CliError> {
    let config = load_config(path, interface)?;
    let plan = compile_plan(&config)?;
    Ok((config, plan))
}

/// The configuration of [`load_plan`], checked by compiling its plan.
pub fn load_config(
    path: Option<&std::path::Path>,
    interface: Option<&str>,
) -> Result<crate::config::Config, CliError> {
    let check = |c: &crate::config::Config| -> Result<(), ConfigError> {
        let mut c = c.clone();
        c.override_interface(interface)?;
        crate::plan::Plan::compile(&c).map(drop)
    };
    let mut config =
        crate::config::Config::load_checked(path, std::env::vars(), &check).map_err(config_error)?;
    config.override_interface(interface).map_err(config_error)?;
    Ok(config)
}

/// Compiles the CAN plan of a command-line tool and warns on standard
/// error about what was left out of the DBC files (one line per kind).
pub fn compile_plan(config: &crate::config::Config) -> Result<crate::plan::Plan, CliError> {
    let plan = crate::plan::Plan::compile(config).map_err(config_error)?;
    for w in &plan.warnings {
        eprintln!("epb-estimator: warning: {w}");
    }
    Ok(plan)
}

/// Logging for the daemon through tracing: to journald when systemd
/// connected our output to the journal, else to standard error, written
/// by a thread of its own so that no thread that logs waits on the output
/// (`log.rs`). `RUST_LOG` sets the level (default `info`).
pub fn init_daemon_logging() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    let journald = std::env::var_os("JOURNAL_STREAM").and_then(|_| tracing_journald::layer().ok());
    match journald {
        Some(layer) => log::install(filter, layer),
        // Colour only on a terminal: a redirected stderr gets plain text.
        None => {
            use std::io::IsTerminal;
            let layer = tracing_subscriber::fmt::layer()
                .with_writer(std::io::stderr)
                .with_ansi(std::io::stderr().is_terminal());
            log::install(filter, layer)
        }
    };
}
