//! The `epb-estimator` command line: parses arguments, calls the service and
//! maps errors to SPEC.md's exit statuses. Nothing else lives here.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use epb_estimator::error::{CliError, exit};
use epb_estimator::service;

#[derive(Parser)]
#[command(
    name = "epb-estimator",
    version,
    about = "Real-time estimate of the pressure in a truck's spring brake chamber"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// The model alone on an EPB pressure profile.
    Simulate {
        /// Configuration file (default: the bundled one).
        #[arg(long)]
        config: Option<PathBuf>,
        /// A reference scenario (docs/model.md §9): full-release, partial-release, full-cycle,
        /// two-step, partial-cycle, full-release-long-pipe.
        #[arg(long, conflicts_with = "profile", required_unless_present = "profile")]
        scenario: Option<String>,
        /// A `t_s,p_epb_kpa` CSV of breakpoints, each held until the next.
        #[arg(long)]
        profile: Option<PathBuf>,
        /// Override a model key, e.g. `--set pipe_length_m=10`.
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
        /// Write the trace CSV here (`-`: standard output).
        #[arg(long)]
        csv: Option<PathBuf>,
        /// Write an SVG plot here.
        #[arg(long)]
        plot: Option<PathBuf>,
        /// Write the predictions CSV here (the look-ahead of EPBE_Prediction every 10 ms; `-`: stdout).
        #[arg(long)]
        predictions: Option<PathBuf>,
    },
    /// The daemon: SocketCAN in, estimates out, 1 ms loop.
    Run {
        /// Configuration file (default: the bundled one).
        #[arg(long)]
        config: Option<PathBuf>,
        /// SocketCAN interface (default: [can] interface).
        #[arg(long)]
        interface: Option<String>,
        /// Record the input frames with the tick that used them, as a
        /// candump -L log that `replay` reproduces exactly.
        #[arg(long)]
        record: Option<PathBuf>,
    },
    /// The estimator on a candump -L log, in virtual time, as fast as it can;
    /// prints a summary of what it read, used, skipped and wrote on stderr.
    Replay {
        /// Configuration file (default: the bundled one).
        #[arg(long)]
        config: Option<PathBuf>,
        /// candump -L log to replay, streamed: `.gz` and `.zst` are
        /// decompressed, `-` is standard input (default: the bundled demo log).
        input: Option<PathBuf>,
        /// Write the estimator's frames here as a candump -L log (`-`: stdout).
        #[arg(short = 'o', long = "output")]
        output: Option<PathBuf>,
        /// Write the trace CSV here (`-`: standard output).
        #[arg(long)]
        csv: Option<PathBuf>,
        /// Write an SVG plot of the first channel here.
        #[arg(long)]
        plot: Option<PathBuf>,
        /// Write the predictions CSV here: each channel's EPBE_Prediction look-ahead, one row per frame.
        #[arg(long)]
        predictions: Option<PathBuf>,
        /// Report residuals against a measured pressure, MESSAGE.SIGNAL
        /// (e.g. EPB_TestRig.TR_ChamberPressure).
        #[arg(long, value_name = "MESSAGE.SIGNAL")]
        measured: Option<String>,
        #[command(flatten)]
        log: LogArgs,
    },
    /// The real 1 ms loop on synthetic input, no CAN; reports wake latency
    /// percentiles and misses as cyclictest does.
    Latency {
        /// Configuration file (default: the bundled one).
        #[arg(long)]
        config: Option<PathBuf>,
        /// How long to run.
        #[arg(long, default_value_t = 10.0)]
        seconds: f64,
        /// Also write the figures as JSON (samples, p50_us, p99_us, p999_us, max_us, missed).
        #[arg(long)]
        json: Option<PathBuf>,
    },
    /// Fit model parameters to logs that also carry a measured chamber pressure.
    Calibrate {
        /// Configuration file (default: the bundled one); the fit starts
        /// from its first channel's parameters.
        #[arg(long)]
        config: Option<PathBuf>,
        /// The measured pressure, MESSAGE.SIGNAL.
        #[arg(long, value_name = "MESSAGE.SIGNAL", default_value = "EPB_TestRig.TR_ChamberPressure")]
        measured: String,
        /// Keys to fit, comma-separated (default: threshold_kpa, contact_kpa,
        /// hysteresis_kpa, nozzle1_area_mm2, nozzle2_area_mm2).
        #[arg(long, value_name = "KEY,KEY...")]
        fit: Option<String>,
        /// Write the fitted `[model]` TOML fragment here.
        #[arg(short = 'o', long = "output")]
        output: Option<PathBuf>,
        /// Write an SVG of measured against estimated pressure, before and after.
        #[arg(long)]
        plot: Option<PathBuf>,
        /// candump -L logs of the manoeuvres (`.gz`, `.zst` too).
        #[arg(required = true)]
        logs: Vec<PathBuf>,
        #[command(flatten)]
        log: LogArgs,
    },
    /// Load the configuration and DBC, print the resolved plan.
    CheckConfig {
        /// Configuration file (default: the bundled one).
        #[arg(long)]
        config: Option<PathBuf>,
    },
}

/// How `replay` and `calibrate` read logs.
#[derive(clap::Args)]
struct LogArgs {
    /// The channel's interface: input is taken only from frames logged on
    /// it, and output frames carry it (default: [can] interface).
    #[arg(long, value_name = "IF")]
    interface: Option<String>,
    /// Read the log's LOGGED interface as CONF, the channel's (canplayer's
    /// form, e.g. --map can0=can1); repeatable. Then only mapped interfaces
    /// are read.
    #[arg(long, value_name = "CONF=LOGGED", value_parser = service::replay::parse_map)]
    map: Vec<(String, String)>,
    /// Skip and count lines that are not candump -L instead of stopping.
    #[arg(long)]
    lenient: bool,
}

impl LogArgs {
    fn options(self) -> service::replay::LogOptions {
        service::replay::LogOptions { interface: self.interface, map: self.map, lenient: self.lenient }
    }
}

fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) => {
            if !e.use_stderr() {
                // --help and --version: clap's full text on stdout.
                let _ = e.print();
                return ExitCode::SUCCESS;
            }
            if e.kind() == clap::error::ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand {
                eprintln!("epb-estimator: no command given (see epb-estimator --help)");
                return ExitCode::from(exit::USAGE as u8);
            }
            // A usage error is one line, as every error is (SPEC.md).
            let text = e.render().to_string();
            let message: Vec<&str> = text
                .lines()
                .map(str::trim)
                .take_while(|l| !l.starts_with("Usage:") && !l.starts_with("For more information"))
                .filter(|l| !l.is_empty())
                .collect();
            let message = message.join(" ");
            let message = message.trim_start_matches("error: ");
            eprintln!("epb-estimator: {message} (see epb-estimator --help)");
            return ExitCode::from(exit::USAGE as u8);
        }
    };
    match dispatch(cli.command) {
        Ok(()) => ExitCode::SUCCESS,
        // A broken pipe on standard output: the reader has what it wanted.
        Err(e) if e.is_quiet() => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("epb-estimator: {e}");
            ExitCode::from(e.status as u8)
        }
    }
}

fn dispatch(command: Command) -> Result<(), CliError> {
    match command {
        Command::Simulate { config, scenario, profile, set, csv, plot, predictions } => {
            service::simulate::run(&service::simulate::SimulateArgs {
                config,
                scenario,
                profile,
                set,
                csv,
                plot,
                predictions,
            })
        }
        Command::Replay { config, input, output, csv, plot, predictions, measured, log } => {
            let args = service::replay::ReplayArgs {
                config,
                input,
                output,
                csv,
                plot,
                predictions,
                measured,
                log: log.options(),
            };
            let summary = service::replay::run(&args)?;
            eprintln!("epb-estimator: replay of {summary}");
            Ok(())
        }
        Command::CheckConfig { config } => service::check_config(config.as_deref()),
        Command::Calibrate { config, measured, fit, output, plot, logs, log } => {
            service::calibrate::run(&service::calibrate::CalibrateArgs {
                config,
                measured,
                fit,
                output,
                plot,
                logs,
                log: log.options(),
            })
        }
        Command::Latency { config, seconds, json } => {
            service::latency::run(&service::latency::LatencyArgs { config, seconds, json })
        }
        Command::Run { config, interface, record } => {
            service::init_daemon_logging();
            service::run::run(&service::run::RunArgs { config, interface, record })
        }
    }
}
