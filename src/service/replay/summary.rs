//! What a replay read and produced, and the paragraph `replay` prints.

use crate::can::log::LineCounts;
use crate::service::engine::Status;

/// What a replay read and produced: the summary `replay` prints, and what
/// the tests check.
#[derive(Debug, Default, Clone)]
pub struct ReplaySummary {
    /// The log's name.
    pub name: String,
    /// Data frames read from the log, classic and CAN FD, on every interface.
    pub frames_in: u64,
    /// Input frames of the channel's interface offered to the engine.
    pub input_frames: u64,
    /// Of those, rejected by a channel.
    pub rejected: u64,
    /// Of those, frames of a multiplexed input message whose multiplexor
    /// did not select the input signal (neither input nor rejects).
    pub not_selected: u64,
    pub ticks: u64,
    pub frames_out: u64,
    /// Every line of the log by kind, skipped ones included.
    pub lines: LineCounts,
    /// CAN FD frames used as the input or request of a CAN FD message.
    pub fd_inputs: u64,
    /// Frames on a channel's interface whose ID is its input's or its
    /// request's, but of the other kind, so not its input: CAN FD frames
    /// with a classic message's ID, and classic frames with an FD one's.
    pub fd_frames_of_classic: u64,
    pub classic_frames_of_fd: u64,
    /// Input frames logged on interfaces that are not the channel's, not
    /// used: per interface, in the order they appeared.
    pub other_interface_inputs: Vec<(String, u64)>,
    /// The channel's interface.
    pub interface: String,
    /// The channels replayed.
    pub channels: usize,
    /// Channel-ticks spent in each status, indexed by its value.
    pub status_ticks: [u64; 5],
    /// From the first input frame to the last tick, in log time (µs).
    pub log_span_us: u64,
    /// How long the replay took (set by `replay::run`; zero otherwise).
    pub elapsed: std::time::Duration,
    /// Steps of the log's clock, back and forward, each a new segment
    /// (`LogClock`).
    pub clock_steps_back: u64,
    pub clock_steps_forward: u64,
}

impl ReplaySummary {
    /// Input frames on other interfaces, all together.
    pub fn other_interface_total(&self) -> u64 {
        self.other_interface_inputs.iter().map(|(_, n)| n).sum()
    }

    /// The frames that carried an input's ID in the other frame kind, in
    /// words, when there were any.
    pub(super) fn wrong_kind(&self) -> Option<String> {
        let mut parts = Vec::new();
        if self.fd_frames_of_classic > 0 {
            parts.push(format!(
                "{} CAN FD frames with the ID of a classic input message, not input (a classic message \
                 takes classic frames only)",
                self.fd_frames_of_classic
            ));
        }
        if self.classic_frames_of_fd > 0 {
            parts.push(format!(
                "{} classic frames with the ID of a CAN FD input message, not input (a CAN FD message \
                 takes CAN FD frames only)",
                self.classic_frames_of_fd
            ));
        }
        (!parts.is_empty()).then(|| parts.join("; "))
    }
}

impl std::fmt::Display for ReplaySummary {
    /// One paragraph: what was read, used and written, and every kind of
    /// line skipped, each with its count.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let l = &self.lines;
        write!(
            f,
            "{}: {} frames read, {} input frames used on {} ({} rejected{}), {} ticks, {} frames written; \
             skipped {} remote, {} error, {} CAN FD, {} CAN XL frames, {} input frames on other interfaces",
            self.name,
            self.frames_in,
            self.input_frames,
            self.interface,
            self.rejected,
            match self.not_selected {
                0 => String::new(),
                n => format!(", {n} not selected by their multiplexor"),
            },
            self.ticks,
            self.frames_out,
            l.remote,
            l.error,
            l.fd.saturating_sub(self.fd_inputs),
            l.xl,
            self.other_interface_total(),
        )?;
        if !self.other_interface_inputs.is_empty() {
            let each: Vec<String> =
                self.other_interface_inputs.iter().map(|(d, n)| format!("{d} {n}")).collect();
            write!(f, " ({})", each.join(", "))?;
        }
        if let Some(kinds) = self.wrong_kind() {
            write!(f, "; {kinds}")?;
        }
        write!(f, ", {} malformed lines", l.malformed)?;
        if let Some(line) = l.first_malformed {
            write!(f, " (--lenient; the first at {}:{line})", self.name)?;
        }
        if l.raw_dlc > 0 {
            write!(f, "; {} frames read had a raw DLC above 8", l.raw_dlc)?;
        }
        let steps = self.clock_steps_back + self.clock_steps_forward;
        if steps > 0 {
            write!(
                f,
                "; the log's clock stepped {steps} time{} ({} back, {} forward), each a new segment",
                if steps == 1 { "" } else { "s" },
                self.clock_steps_back,
                self.clock_steps_forward
            )?;
        }
        if l.drop_notices > 0 {
            write!(
                f,
                "; candump reported {} frames dropped by the capture ({} DROPCOUNT lines)",
                l.dropped_frames, l.drop_notices
            )?;
        }
        if let Some(line) = l.first_record_gap {
            write!(
                f,
                "; the record lacks {} frames its run used or sent ({} RECORDGAP lines, the first at {}:{line}): \
                 from there this replay may differ from the run",
                l.not_recorded, l.record_gaps, self.name
            )?;
        }
        let seen: Vec<String> = Status::ALL
            .iter()
            .filter(|s| self.status_ticks[**s as usize] > 0)
            .map(|s| format!("{} {}", s.name(), self.status_ticks[*s as usize]))
            .collect();
        write!(
            f,
            "; {} channel{}, channel-ticks by status: {}; {:.3} s of log",
            self.channels,
            if self.channels == 1 { "" } else { "s" },
            if seen.is_empty() { "none".to_string() } else { seen.join(", ") },
            self.log_span_us as f64 * 1e-6
        )?;
        if !self.elapsed.is_zero() {
            write!(f, " in {:.3} s", self.elapsed.as_secs_f64())?;
        }
        write!(f, ".")
    }
}
