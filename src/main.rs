//! The `epb-estimator` command line: parses arguments, calls the service and
//! maps errors to the documented exit statuses. Nothing else lives here; the
//! definition of the command line is `src/cli.rs`.

use std::process::ExitCode;

use clap::Parser;
use epb_estimator::cli::{Cli, Command, TraceArgs};
use epb_estimator::error::{CliError, exit};
use epb_estimator::service;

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
            // A usage error is one line, as every error is.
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
            // One line, whatever a file or value put into the message.
            let line: String = e
                .message
                .chars()
                .flat_map(|c| {
                    let escaped: Vec<char> =
                        if c.is_control() { c.escape_debug().collect() } else { vec![c] };
                    escaped
                })
                .collect();
            eprintln!("epb-estimator: {line}");
            ExitCode::from(e.status as u8)
        }
    }
}

fn dispatch(command: Command) -> Result<(), CliError> {
    match command {
        Command::Simulate {
            config,
            controller: Some(_),
            target_force,
            from_kpa,
            supply_kpa,
            controller_period_ms,
            set,
            traces: TraceArgs { csv, plot, .. },
            ..
        } => service::controller::simulate(&service::controller::ControllerArgs {
            config,
            set,
            target_force_n: target_force.unwrap_or(0.0),
            from_kpa,
            supply_kpa,
            period_ms: controller_period_ms,
            csv,
            plot,
        }),
        Command::Simulate {
            config,
            scenario,
            profile,
            set,
            traces: TraceArgs { csv, plot, predictions },
            ..
        } => service::simulate::run(&service::simulate::SimulateArgs {
            config,
            scenario,
            profile,
            set,
            csv,
            plot,
            predictions,
        }),
        Command::Replay {
            config,
            input,
            output,
            traces: TraceArgs { csv, plot, predictions },
            measured,
            log,
        } => {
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
        Command::CheckConfig { config } => service::check_config::run(config.as_deref()),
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
            epb_estimator::rt::thread::one_malloc_arena();
            service::latency::run(&service::latency::LatencyArgs { config, seconds, json })
        }
        Command::Run { config, interface, record } => {
            epb_estimator::rt::thread::one_malloc_arena();
            service::init_daemon_logging();
            let result = service::run::run(&service::run::RunArgs { config, interface, record });
            // The last lines before the exit's own message.
            service::log::flush(std::time::Duration::from_secs(2));
            result
        }
    }
}
