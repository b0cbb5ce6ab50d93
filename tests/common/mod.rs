pub mod oracle;

/// A `Command` for the crate's binary. When cross-testing (scripts/cross:
/// an aarch64 test suite under qemu-user, with no binfmt_misc to exec an
/// aarch64 binary directly), the binary is started through the runner:
/// `EPB_TEST_RUNNER`, else cargo's `CARGO_TARGET_<ARCH>_UNKNOWN_LINUX_GNU_RUNNER`
/// for the architecture the tests were built for (words split on spaces).
#[allow(dead_code)]
pub fn binary() -> std::process::Command {
    let bin = env!("CARGO_BIN_EXE_epb-estimator");
    let var = format!("CARGO_TARGET_{}_UNKNOWN_LINUX_GNU_RUNNER", std::env::consts::ARCH.to_uppercase());
    let runner = std::env::var("EPB_TEST_RUNNER").ok().or_else(|| std::env::var(var).ok());
    let mut words = runner.as_deref().unwrap_or("").split_whitespace();
    match words.next() {
        Some(program) => {
            let mut cmd = std::process::Command::new(program);
            cmd.args(words).arg(bin);
            cmd
        }
        None => std::process::Command::new(bin),
    }
}
