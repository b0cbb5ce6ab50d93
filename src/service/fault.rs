//! Fault injection for the supervision tests: kills the loop or the
//! receive thread on request, so that tests/supervision.rs (and the VM)
//! can see the daemon notice and exit 70. Compiled only with the cargo
//! feature `fault-injection`, which release builds and packages never
//! enable: `cfg(test)` would not reach the binary that integration tests
//! spawn.
//!
//! `EPB_ESTIMATOR_FAULT` holds one fault:
//! - `loop-panic-at-tick=N`: the loop thread panics at tick N;
//! - `rx-panic-after-ms=N`: the receive thread panics N ms after it starts.

/// The fault asked for, if any.
#[derive(Clone, Copy, Debug, Default)]
pub struct Fault {
    loop_panic_at_tick: Option<u64>,
    rx_panic_after_ms: Option<u64>,
}

impl Fault {
    pub fn from_env() -> Fault {
        let mut f = Fault::default();
        if let Ok(spec) = std::env::var("EPB_ESTIMATOR_FAULT") {
            let value = |prefix: &str| spec.strip_prefix(prefix).and_then(|v| v.parse().ok());
            f.loop_panic_at_tick = value("loop-panic-at-tick=");
            f.rx_panic_after_ms = value("rx-panic-after-ms=");
        }
        f
    }

    /// Called by the loop body at every tick.
    #[inline]
    pub fn at_loop_tick(&self, index: u64) {
        if self.loop_panic_at_tick == Some(index) {
            panic!("fault injection: loop thread killed at tick {index}");
        }
    }

    /// Called by the receive thread as it starts.
    pub fn at_rx_start(&self) {
        if let Some(ms) = self.rx_panic_after_ms {
            std::thread::sleep(std::time::Duration::from_millis(ms));
            panic!("fault injection: receive thread killed after {ms} ms");
        }
    }
}
