//! What a log reader gives: data frames and the count of every line, and
//! the bounds it keeps to.

/// The longest line read; the rest of a longer one is skipped unread. A
/// CAN XL frame of 2048 bytes, the longest candump writes, is about 4.2 kB.
pub const MAX_LINE: usize = 64 * 1024;

/// Interface names told apart; frames of any further name share one slot
/// ([`OTHER_INTERFACES`]), so a corrupt log cannot grow the table.
pub const MAX_INTERFACES: usize = 256;

/// The interface index of frames beyond [`MAX_INTERFACES`] names.
pub const OTHER_INTERFACES: u16 = u16::MAX;

/// One data frame of a log, classic or CAN FD.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LogFrame {
    pub t_us: u64,
    pub id: u32,
    pub extended: bool,
    /// A CAN FD frame (`##`), whose payload may be up to 64 bytes.
    pub fd: bool,
    /// Payload length, 0..=8 (CAN FD: 0..=64).
    pub len: u8,
    /// The raw DLC: `len`, or 9..=15 when the line carried the `_X` suffix
    /// (eight data bytes sent with a DLC above 8).
    pub dlc: u8,
    /// The interface the frame was logged on: an index into
    /// [`LogReader::interfaces`](super::reader::LogReader::interfaces), or
    /// [`OTHER_INTERFACES`].
    pub iface: u16,
    pub data: [u8; 64],
}

impl LogFrame {
    pub fn payload(&self) -> &[u8] {
        &self.data[..usize::from(self.len)]
    }
}

/// What the reader has seen, line by line: each line is counted once.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct LineCounts {
    /// Classic data frames, returned by
    /// [`LogReader::next_frame`](super::reader::LogReader::next_frame).
    pub data: u64,
    /// Of those, the ones with a raw DLC suffix (`_9` to `_F`).
    pub raw_dlc: u64,
    /// Remote frames (`#R`, `#R5`, `#R8_9`), skipped.
    pub remote: u64,
    /// Error frames (ID with `CAN_ERR_FLAG`, 0x20000000), skipped.
    pub error: u64,
    /// CAN FD frames (`##`): skipped, or returned by a reader that asked for
    /// them ([`LogReader::set_fd_frames`](super::reader::LogReader::set_fd_frames)).
    pub fd: u64,
    /// CAN XL frames, skipped.
    pub xl: u64,
    /// `DROPCOUNT:` notices of `candump -d`, and the frames they say the
    /// capture lost.
    pub drop_notices: u64,
    pub dropped_frames: u64,
    /// `RECORDGAP:` notices of `run --record`, the frames they say the
    /// record lacks, and the line of the first.
    pub record_gaps: u64,
    pub not_recorded: u64,
    pub first_record_gap: Option<usize>,
    /// Empty or all-blank lines.
    pub blank: u64,
    /// Lines that are not candump `-L`, skipped by a lenient reader (a
    /// strict one stops at the first), and the number of the first.
    pub malformed: u64,
    pub first_malformed: Option<usize>,
}
