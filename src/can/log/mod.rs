//! candump `-L` logs: read as a stream, line by line, from any
//! [`BufRead`](std::io::BufRead) (a file, a `.gz` or `.zst` file, standard
//! input, bytes in memory), and written in the same form, so canplayer
//! replays what we write and cantools decodes it.
//!
//! Every line form that candump `-L` (and `candump -l`, which writes the
//! same lines to a file) can write is understood; the grammar is can-utils'
//! `lib.c` (`snprintf_canframe`) and `candump.c`:
//!
//! ```text
//! line      = "(" sec "." frac ")" SP+ iface SP frame [ SP direction ]
//!           | "DROPCOUNT: dropped N CAN frame(s) on 'IF' socket (total drops M)"
//!           | "RECORDGAP: N frame(s) not recorded" [ SP text ]  ; run --record's own
//! frac      = 6DIGIT | 9DIGIT              ; µs, or ns with candump -N
//! iface     = padded to the longest name   ; candump aligns them: "( ) vcan0" / "(…)  can0"
//! frame     = sff "#" classic | eff "#" classic | err "#" classic
//!           | (sff | eff) "##" HEXDIG data64  ; CAN FD: flags nibble, 0..64 bytes
//!           | xlprio "#" 2HEX ":" 2HEX ":" 8HEX "#" data2048  ; CAN XL
//! classic   = data8 [ "_" dlc ]            ; dlc 9..F only after 8 bytes (raw DLC)
//!           | "R" [ len [ "_" dlc ] ]      ; remote; len 0..8, _dlc only after len 8
//! sff = 3HEX (≤ 7FF); eff = 8HEX (≤ 1FFFFFFF); err = 8HEX with CAN_ERR_FLAG
//! (2xxxxxxx or 3xxxxxxx); xlprio = 2HEX VCID + 3HEX priority; direction = R | T
//! ```
//!
//! Hex digits may be of either case. What the estimator can use are data
//! frames: classic ones, the raw-DLC form included (its payload is the
//! eight bytes written), and CAN FD ones for a reader that asks for them
//! ([`LogReader::set_fd_frames`]; `replay` does, and takes an FD frame only as
//! the input of a CAN FD message, as `run` does); they are returned as
//! [`LogFrame`]s. Remote, error and CAN XL frames, candump's `DROPCOUNT`
//! notices, the `RECORDGAP` notices of `run --record` (frames the record
//! lacks because its writer fell behind) and blank lines are skipped and
//! counted ([`LineCounts`]), as are
//! CAN FD frames for a reader that did not ask for them. Only a line that
//! is not candump `-L` at all is bad data, an error naming the file, the
//! line and the fault; a lenient reader skips and counts even those.
//!
//! Memory is bounded whatever the log's length: the reader parses lines in
//! the input's own buffer and copies only a line that straddles two reads
//! into one reused buffer, lines are cut at [`MAX_LINE`] bytes, and at most
//! [`MAX_INTERFACES`] interface names are told apart.
//!
//! The files: `frame.rs`, the frames and line counts a reader gives and
//! its bounds; `error.rs`, why reading stops; `reader.rs`, the streaming
//! [`LogReader`]; `parse.rs`, the line grammar; `input.rs`, a log file
//! opened to stream ([`open_log`], `.gz` and `.zst` decompressed);
//! `writer.rs`, candump lines written ([`write_frame`]).

mod error;
mod frame;
mod input;
mod parse;
mod reader;
mod writer;

pub use error::{LogError, LogErrorKind};
pub use frame::{LineCounts, LogFrame, MAX_INTERFACES, MAX_LINE, OTHER_INTERFACES};
pub use input::{LogInput, open_log};
pub use reader::LogReader;
pub use writer::{write_fd_frame, write_frame};
