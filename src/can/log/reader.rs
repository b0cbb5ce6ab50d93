//! The streaming reader: lines parsed in the input's own buffer, counted
//! by kind, data frames returned.

use std::io::{self, BufRead};

use super::error::{LogError, LogErrorKind};
use super::frame::{LineCounts, LogFrame, MAX_INTERFACES, MAX_LINE, OTHER_INTERFACES};
use super::parse::{Parsed, Skip, parse_line, parse_plain};

/// The reader's state apart from its input, so that a line can be parsed
/// while it still lies in the input's buffer.
struct State {
    name: String,
    line: usize,
    position: u64,
    lenient: bool,
    /// CAN FD frames are returned, not skipped.
    fd_frames: bool,
    counts: LineCounts,
    interfaces: Vec<String>,
    last_iface: u16,
}

impl State {
    fn iface(&mut self, device: &str) -> u16 {
        // Logs are mostly of one interface: the last one is checked first.
        if self.interfaces.get(usize::from(self.last_iface)).is_some_and(|d| d == device) {
            return self.last_iface;
        }
        let i = match self.interfaces.iter().position(|d| d == device) {
            Some(i) => i as u16,
            None if self.interfaces.len() < MAX_INTERFACES => {
                self.interfaces.push(device.to_string());
                (self.interfaces.len() - 1) as u16
            }
            None => return OTHER_INTERFACES,
        };
        self.last_iface = i;
        i
    }

    fn error(&self, what: String, kind: LogErrorKind) -> LogError {
        LogError { file: self.name.clone(), line: self.line, what, kind }
    }

    /// Counts one line and returns its frame, if it is a data frame the
    /// reader returns.
    fn handle(&mut self, raw: &[u8], overlong: bool) -> Result<Option<LogFrame>, LogError> {
        self.line += 1;
        let parsed = if overlong {
            Err(format!("line longer than {MAX_LINE} bytes: not a candump -L record"))
        } else if let Some((device, frame)) = parse_plain(raw) {
            // The plain data frames that make up a log, parsed in place.
            Ok(Parsed::Frame(device, frame))
        } else {
            parse_line(raw)
        };
        let c = &mut self.counts;
        match parsed {
            Ok(Parsed::Frame(device, mut frame)) => {
                c.data += 1;
                c.raw_dlc += u64::from(frame.dlc > 8);
                frame.iface = self.iface(device);
                return Ok(Some(frame));
            }
            Ok(Parsed::FdFrame(device, mut frame)) => {
                c.fd += 1;
                if self.fd_frames {
                    frame.iface = self.iface(device);
                    return Ok(Some(frame));
                }
            }
            Ok(Parsed::Skip(Skip::Remote)) => c.remote += 1,
            Ok(Parsed::Skip(Skip::Error)) => c.error += 1,
            Ok(Parsed::Skip(Skip::Xl)) => c.xl += 1,
            Ok(Parsed::Blank) => c.blank += 1,
            Ok(Parsed::DropNotice(n)) => {
                c.drop_notices += 1;
                c.dropped_frames = c.dropped_frames.saturating_add(n);
            }
            Ok(Parsed::RecordGap(n)) => {
                c.record_gaps += 1;
                c.not_recorded = c.not_recorded.saturating_add(n);
                c.first_record_gap.get_or_insert(self.line);
            }
            Err(_) if self.lenient => {
                c.malformed += 1;
                c.first_malformed.get_or_insert(self.line);
            }
            Err(why) => return Err(self.error(why, LogErrorKind::BadData)),
        }
        Ok(None)
    }
}

/// Reads a candump `-L` log record by record, from any [`BufRead`].
pub struct LogReader<R> {
    input: R,
    /// A line that straddles two of the input's reads, reused.
    spill: Vec<u8>,
    /// The line being read is longer than [`MAX_LINE`]: its rest is dropped.
    overlong: bool,
    st: State,
    /// The frames of `DROPCOUNT` lines already handed out by
    /// [`LogReader::take_dropped`].
    dropped_taken: u64,
}

impl<R: BufRead> LogReader<R> {
    /// A strict reader: a line that is not candump `-L` is an error.
    pub fn new(name: &str, input: R) -> LogReader<R> {
        LogReader {
            input,
            spill: Vec::new(),
            overlong: false,
            st: State {
                name: name.to_string(),
                line: 0,
                position: 0,
                lenient: false,
                fd_frames: false,
                counts: LineCounts::default(),
                interfaces: Vec::new(),
                last_iface: 0,
            },
            dropped_taken: 0,
        }
    }

    /// `--lenient`: malformed lines are skipped and counted, not an error.
    pub fn lenient(mut self, lenient: bool) -> LogReader<R> {
        self.st.lenient = lenient;
        self
    }

    /// Whether CAN FD frames are returned by [`LogReader::next_frame`]
    /// (with [`LogFrame::fd`] set) rather than skipped; they are counted
    /// in [`LineCounts::fd`] either way.
    pub fn set_fd_frames(&mut self, fd: bool) {
        self.st.fd_frames = fd;
    }

    /// The log's name in messages.
    pub fn name(&self) -> &str {
        &self.st.name
    }

    /// The frames that `DROPCOUNT` lines read since the last call say were
    /// lost: called after [`LogReader::next_frame`], those lost before the
    /// frame it returned.
    pub fn take_dropped(&mut self) -> u64 {
        let n = self.st.counts.dropped_frames - self.dropped_taken;
        self.dropped_taken = self.st.counts.dropped_frames;
        n
    }

    /// The number of the line read last.
    pub fn line(&self) -> usize {
        self.st.line
    }

    /// Bytes of (decompressed) log consumed so far.
    pub fn position(&self) -> u64 {
        self.st.position
    }

    /// Every line so far, by kind.
    pub fn counts(&self) -> &LineCounts {
        &self.st.counts
    }

    /// The interface names of the data frames so far, in the order they
    /// first appeared; [`LogFrame::iface`] indexes this.
    pub fn interfaces(&self) -> &[String] {
        &self.st.interfaces
    }

    /// The name of interface `i`.
    pub fn interface(&self, i: u16) -> &str {
        self.st.interfaces.get(usize::from(i)).map_or("(other interfaces)", String::as_str)
    }

    /// The index of interface `name`, if a data frame of it was read.
    pub fn interface_index(&self, name: &str) -> Option<u16> {
        self.st.interfaces.iter().position(|d| d == name).map(|i| i as u16)
    }

    fn read_error(&self, e: &io::Error) -> LogError {
        // Decompressors report a corrupt or truncated stream as InvalidData
        // or UnexpectedEof ([`open_log`] makes zstd's say so too): bad data.
        // Anything else is the file itself failing.
        let mut st = self.st.error(String::new(), LogErrorKind::Unreadable);
        st.line += 1;
        match e.kind() {
            io::ErrorKind::InvalidData | io::ErrorKind::InvalidInput | io::ErrorKind::UnexpectedEof => {
                st.what = format!("cannot decompress: {e}");
                st.kind = LogErrorKind::BadData;
            }
            _ => st.what = format!("cannot read: {e}"),
        }
        st
    }

    /// The next data frame (classic, or CAN FD when asked for). Every other line is counted and
    /// skipped; a malformed one is an error naming the line and the fault
    /// (unless the reader is lenient), as is a failing input.
    pub fn next_frame(&mut self) -> Result<Option<LogFrame>, LogError> {
        loop {
            let avail = match self.input.fill_buf() {
                Ok(b) => b,
                Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
                Err(e) => return Err(self.read_error(&e)),
            };
            if avail.is_empty() {
                // The end: a last line without its newline, or nothing.
                if self.spill.is_empty() && !self.overlong {
                    return Ok(None);
                }
                let line = std::mem::take(&mut self.spill);
                let result = self.st.handle(&line, self.overlong);
                self.spill = line;
                self.spill.clear();
                self.overlong = false;
                match result? {
                    Some(f) => return Ok(Some(f)),
                    None => continue,
                }
            }
            let newline = avail.iter().position(|&b| b == b'\n');
            match newline {
                // The whole line lies in the input's buffer: no copy.
                Some(n) if self.spill.is_empty() && !self.overlong => {
                    let result = self.st.handle(&avail[..=n], n >= MAX_LINE);
                    self.input.consume(n + 1);
                    self.st.position += n as u64 + 1;
                    if let Some(f) = result? {
                        return Ok(Some(f));
                    }
                }
                Some(n) => {
                    spill(&mut self.spill, &mut self.overlong, &avail[..=n]);
                    self.input.consume(n + 1);
                    self.st.position += n as u64 + 1;
                    let result = self.st.handle(&self.spill, self.overlong);
                    self.spill.clear();
                    self.overlong = false;
                    if let Some(f) = result? {
                        return Ok(Some(f));
                    }
                }
                None => {
                    let n = avail.len();
                    spill(&mut self.spill, &mut self.overlong, avail);
                    self.input.consume(n);
                    self.st.position += n as u64;
                }
            }
        }
    }
}

/// Appends a piece of a line to the spill buffer, up to [`MAX_LINE`].
fn spill(buf: &mut Vec<u8>, overlong: &mut bool, piece: &[u8]) {
    if *overlong {
        return;
    }
    if buf.len() + piece.len() > MAX_LINE {
        *overlong = true;
        buf.clear();
        return;
    }
    buf.extend_from_slice(piece);
}

#[cfg(test)]
mod tests {
    use super::*;

    fn reader(text: &str) -> LogReader<&[u8]> {
        LogReader::new("t.log", text.as_bytes())
    }

    fn read_all(text: &str) -> Result<Vec<LogFrame>, LogError> {
        let mut r = reader(text);
        let mut v = Vec::new();
        while let Some(f) = r.next_frame()? {
            v.push(f);
        }
        Ok(v)
    }

    #[test]
    fn malformed_lines_name_line_and_fault() {
        let good = "(1.000000) can0 123#00\n";
        let cases = [
            ("(1.000000) can0 123#0G\n", "bad hex"),
            ("(1.000000) can0 123#000102030405060708\n", "at most 8"),
            ("(1.000000) can0\n", "truncated"),
            ("(1.0) can0 123#00\n", "bad timestamp"),
            ("(1.0000000) can0 123#00\n", "bad timestamp"),
            ("(99999999999999999.000000) can0 123#00\n", "bad timestamp"),
            ("1.000000 can0 123#00\n", "timestamp"),
            ("(1.000000) can0 12345#00\n", "CAN XL header"),
            ("(1.000000) can0 1234#00\n", "bad CAN ID"),
            ("(1.000000) can0 +12#00\n", "bad CAN ID"),
            ("(1.000000) can0 800#00\n", "beyond 11 bits"),
            ("(1.000000) can0 40000000#00\n", "beyond 29 bits"),
            ("(1.000000) can0 123#001\n", "odd number"),
            ("(1.000000) can0 123#R9\n", "bad remote frame length"),
            ("(1.000000) can0 123#R7_9\n", "bad remote frame length"),
            ("(1.000000) can0 123#R8_8\n", "bad remote frame length"),
            ("(1.000000) can0 123#00112233445566_9\n", "bad raw DLC `_9`"),
            ("(1.000000) can0 123#0011223344556677_8\n", "bad raw DLC `_8`"),
            ("(1.000000) can0 123#0011223344556677_10\n", "bad raw DLC"),
            ("(1.000000) can0 123##\n", "flags digit"),
            (&format!("(1.000000) can0 123##1{}\n", "00".repeat(65)), "at most 64"),
            ("(1.000000) can0 20000004##100\n", "cannot be CAN FD"),
            ("(1.000000) can0 20000004#R\n", "cannot be a remote frame"),
            ("(1.000000) can0 20000004#0011223344556677_9\n", "bad raw DLC"),
            ("(1.000000) can0 12345#80:00#00\n", "CAN XL header"),
            ("(1.000000) can0 00800#80:00:00000000#00\n", "priority"),
            ("(1.000000) can0 00123#80:00:00000000#\n", "without data"),
            ("(1.000000) can0 123#00 X\n", "trailing field `X`"),
            ("(1.000000) can0 123#00 T T\n", "trailing field `T T`"),
            ("DROPCOUNT: lost some\n", "DROPCOUNT"),
            ("\u{1}\n", "timestamp"),
        ];
        for (bad, expected) in cases {
            let e = read_all(&format!("{good}{bad}")).unwrap_err();
            assert_eq!((e.line, e.kind), (2, LogErrorKind::BadData), "{bad}");
            assert!(e.to_string().starts_with("t.log:2: ") && e.to_string().contains(expected), "{bad}: {e}");
            assert!(!e.to_string().contains('\n'), "{e}");
        }
        let e = read_all("(1.000000) can0 123#00\n(1.000000) \u{0} \u{0}#\n").unwrap_err();
        assert_eq!(e.line, 2);
    }

    #[test]
    fn bytes_that_are_not_text_are_bad_data() {
        let mut r = LogReader::new("t.log", &b"(1.000000) can0 123#00\n\xff\xfe binary\n"[..]);
        assert!(r.next_frame().unwrap().is_some());
        let e = r.next_frame().unwrap_err();
        assert_eq!(e.line, 2);
        assert!(e.what.contains("not text"), "{e}");
        let e = read_all_bytes(b"\x1f\x8b\x08\x00\xff\xfe\n").unwrap_err();
        assert!(e.what.contains("gzip data: name the file .gz"), "{e}");
        let e = read_all_bytes(b"\x28\xb5\x2f\xfd\xff\xfe\n").unwrap_err();
        assert!(e.what.contains("Zstandard data"), "{e}");
    }

    fn read_all_bytes(bytes: &[u8]) -> Result<usize, LogError> {
        let mut r = LogReader::new("t.log", bytes);
        let mut n = 0;
        while r.next_frame()?.is_some() {
            n += 1;
        }
        Ok(n)
    }

    /// Every line form of candump -L, each counted as its kind.
    #[test]
    fn every_kind_of_candump_line_is_counted() {
        let log = "\
(0000000001.000000) can0 123#11223344
(0000000001.000100) can0 18FF102D#6842C0204EFFF014
(0000000001.000200) can0 7ff#aabb
(0000000001.000300) can0 123#0011223344556677_9
(0000000001.000400) can0 12345678#0011223344556677_F
(0000000001.000500) can0 123#R
(0000000001.000600) can0 123#R5
(0000000001.000700) can0 12345678#R8_A
(0000000001.000800) can0 123#r0
(0000000001.000900) can0 20000004#000C000000000000
(0000000001.001000) can0 20000080#0000000000000000
(0000000001.001100) can0 123##1
(0000000001.001200) can0 18FF102D##50011223344556677889900AABBCCDDEEFF
(0000000001.001300) can0 12345678##F00112233445566778899AABBCCDDEEFF00112233445566778899AABBCCDDEEFF00112233445566778899AABBCCDDEEFF00112233445566778899AABBCCDDEEFF
(0000000001.001400) can0 01123#81:00:00000000#11223344
(0000000001.001500) can0 FF7FF#80:FF:FFFFFFFF#00
(0000000001.001600) can0 123#00 T
(0000000001.001700) can0 123#R R
(0000000001.001800) can0 20000004#000C000000000000 R
(0000000001.001900) can0 123##200 T
(0000000001.002000)  can0 456#01
(0000000001.002100) vcan0 456#02
(0000000001.002200) can0 456#03\r
(0000000001.002300456) can0 456#04
DROPCOUNT: dropped 3 CAN frames on 'can0' socket (total drops 3)
DROPCOUNT: dropped 1 CAN frame on 'can0' socket (total drops 4)
RECORDGAP: 7 frames not recorded (the record writer fell behind)


(0000000001.002400) can0 456#
";
        let mut r = reader(log);
        let mut frames = Vec::new();
        while let Some(f) = r.next_frame().unwrap() {
            frames.push(f);
        }
        let c = r.counts().clone();
        assert_eq!(
            c,
            LineCounts {
                data: 11,
                raw_dlc: 2,
                remote: 5,
                error: 3,
                fd: 4,
                xl: 2,
                drop_notices: 2,
                dropped_frames: 4,
                record_gaps: 1,
                not_recorded: 7,
                first_record_gap: Some(27),
                blank: 2,
                malformed: 0,
                first_malformed: None,
            }
        );
        let ids: Vec<(u32, bool, u8, u8)> = frames.iter().map(|f| (f.id, f.extended, f.len, f.dlc)).collect();
        assert_eq!(
            ids,
            [
                (0x123, false, 4, 4),
                (0x18FF102D, true, 8, 8),
                (0x7FF, false, 2, 2),
                (0x123, false, 8, 9),
                (0x12345678, true, 8, 15),
                (0x123, false, 1, 1),
                (0x456, false, 1, 1),
                (0x456, false, 1, 1),
                (0x456, false, 1, 1),
                (0x456, false, 1, 1),
                (0x456, false, 0, 0),
            ]
        );
        assert_eq!(frames[2].payload(), [0xAA, 0xBB]);
        assert_eq!(frames[3].payload(), [0, 0x11, 0x22, 0x33, 0x44, 0x55, 0x66, 0x77]);
        // The padded name is the same interface; vcan0 is another.
        assert_eq!(r.interfaces(), ["can0", "vcan0"]);
        let ifaces: Vec<u16> = frames.iter().map(|f| f.iface).collect();
        assert_eq!(ifaces, [0, 0, 0, 0, 0, 0, 0, 1, 0, 0, 0]);
        // Nanoseconds are cut to microseconds.
        assert_eq!(frames[9].t_us, 1_002_300);
        assert_eq!(frames[9].payload(), [4]);
        assert_eq!(r.line(), 30);
        assert_eq!(r.position(), log.len() as u64);
    }

    #[test]
    fn a_lenient_reader_skips_and_counts_malformed_lines() {
        let log = "(1.000000) can0 123#00\nnonsense\n(2.000000) can0 123#0G\n(3.000000) can0 123#01\n";
        let mut r = reader(log).lenient(true);
        let mut n = 0;
        while r.next_frame().unwrap().is_some() {
            n += 1;
        }
        assert_eq!(n, 2);
        assert_eq!((r.counts().malformed, r.counts().first_malformed), (2, Some(2)));
        let e = read_all(log).unwrap_err();
        assert_eq!(e.line, 2);
    }

    /// Lines that straddle the input's buffer, and one too long to keep.
    #[test]
    fn lines_across_reads_and_overlong_lines() {
        let mut log = String::new();
        for k in 0..500 {
            log.push_str(&format!("({k}.000000) can0 18FF102D#6842C0204EFFF0{:02X}\n", k % 256));
        }
        let long = format!("(9.000000) can0 123#{}\n", "0".repeat(MAX_LINE + 10));
        let tiny = std::io::BufReader::with_capacity(7, log.as_bytes());
        let mut r = LogReader::new("t.log", tiny);
        let mut n = 0;
        while let Some(f) = r.next_frame().unwrap() {
            assert_eq!(f.data[7], (n % 256) as u8);
            n += 1;
        }
        assert_eq!(n, 500);
        let text = format!("{log}{long}(10.000000) can0 123#01");
        let mut r = LogReader::new("t.log", std::io::BufReader::with_capacity(64, text.as_bytes()));
        while let Ok(Some(_)) = r.next_frame() {}
        assert_eq!(r.line(), 501);
        let mut r =
            LogReader::new("t.log", std::io::BufReader::with_capacity(64, text.as_bytes())).lenient(true);
        let mut last = None;
        while let Some(f) = r.next_frame().unwrap() {
            last = Some(f);
        }
        assert_eq!(r.counts().malformed, 1);
        assert_eq!(last.map(|f| (f.t_us, f.payload()[0])), Some((10_000_000, 1)));
        let e = read_all(&text).unwrap_err();
        assert!(e.what.contains("longer than"), "{e}");
    }

    #[test]
    fn interface_table_is_bounded() {
        let mut log = String::new();
        for k in 0..MAX_INTERFACES + 10 {
            log.push_str(&format!("(1.000000) if{k} 123#00\n"));
        }
        let mut r = reader(&log);
        let mut last = 0;
        while let Some(f) = r.next_frame().unwrap() {
            last = f.iface;
        }
        assert_eq!(r.interfaces().len(), MAX_INTERFACES);
        assert_eq!(last, OTHER_INTERFACES);
        assert_eq!(r.interface(OTHER_INTERFACES), "(other interfaces)");
        assert_eq!(r.interface_index("if3"), Some(3));
    }
}
