//! candump `-L` logs: `(sec.usec) iface ID#DATA`, read with socketcan's dump
//! reader and written in the same form, so canplayer replays what we write
//! and cantools decodes it.

use std::io::{BufReader, Write};

use socketcan::dump::{ParseError, Reader};
use socketcan::{CanAnyFrame, EmbeddedFrame, Id};

/// One data frame of a log.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LogFrame {
    pub t_us: u64,
    pub id: u32,
    pub extended: bool,
    pub len: u8,
    pub data: [u8; 64],
}

impl LogFrame {
    pub fn payload(&self) -> &[u8] {
        &self.data[..usize::from(self.len)]
    }
}

/// A line that is not a candump `-L` record: file, line and what is wrong.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{file}:{line}: {what}")]
pub struct LogError {
    pub file: String,
    pub line: usize,
    pub what: String,
}

/// Reads a log held in memory, record by record.
pub struct LogReader<'a> {
    name: String,
    bytes: &'a [u8],
    reader: Reader<BufReader<&'a [u8]>>,
    /// Start of the line the reader reads next, and its number.
    pos: usize,
    line: usize,
    device: Option<String>,
}

impl<'a> LogReader<'a> {
    pub fn new(name: &str, bytes: &'a [u8]) -> LogReader<'a> {
        LogReader { name: name.to_string(), bytes, reader: Reader::from_reader(bytes), pos: 0, line: 0, device: None }
    }

    /// The interface name of the first record.
    pub fn device(&self) -> Option<&str> {
        self.device.as_deref()
    }

    /// Bytes consumed so far (for progress).
    pub fn position(&self) -> usize {
        self.pos
    }

    /// The line the reader just consumed, advancing our own cursor in step.
    fn advance(&mut self) -> &'a str {
        let rest = &self.bytes[self.pos..];
        let end = rest.iter().position(|&b| b == b'\n').map_or(rest.len(), |n| n + 1);
        self.pos += end;
        self.line += 1;
        std::str::from_utf8(&rest[..end]).unwrap_or("")
    }

    /// The next data frame; remote and error frames are skipped, blank lines
    /// too. A malformed line is an error naming the line and the fault.
    pub fn next_frame(&mut self) -> Result<Option<LogFrame>, LogError> {
        loop {
            let record = self.reader.next_record();
            if self.pos >= self.bytes.len() && matches!(record, Ok(None)) {
                return Ok(None);
            }
            let text = self.advance();
            let record = match record {
                Ok(Some(r)) => r,
                Ok(None) => return Ok(None),
                Err(_) if text.trim().is_empty() => continue,
                Err(e) => {
                    return Err(LogError { file: self.name.clone(), line: self.line, what: diagnose(text, &e) });
                }
            };
            if self.device.is_none() {
                self.device = Some(record.device.clone());
            }
            let (id, payload): (Id, &[u8]) = match &record.frame {
                CanAnyFrame::Normal(f) => (f.id(), f.data()),
                CanAnyFrame::Fd(f) => (f.id(), f.data()),
                _ => continue,
            };
            let (id, extended) = match id {
                Id::Standard(s) => (u32::from(s.as_raw()), false),
                Id::Extended(x) => (x.as_raw(), true),
            };
            let mut data = [0u8; 64];
            data[..payload.len()].copy_from_slice(payload);
            return Ok(Some(LogFrame { t_us: record.t_us, id, extended, len: payload.len() as u8, data }));
        }
    }
}

/// What is wrong with a line that socketcan's reader refused, in words.
fn diagnose(line: &str, err: &ParseError) -> String {
    let line = line.trim_end_matches(['\n', '\r']);
    let shown: String = line.chars().take(60).collect();
    let fields: Vec<&str> = line.split(' ').collect();
    let why = (|| {
        let ts = fields.first().copied().unwrap_or("");
        if !(ts.starts_with('(') && ts.ends_with(')')) || ts.len() < 3 {
            return "expected a timestamp `(sec.usec)` first".to_string();
        }
        match ts[1..ts.len() - 1].split_once('.') {
            Some((s, u)) if u.len() == 6 && s.bytes().all(|b| b.is_ascii_digit()) && u.bytes().all(|b| b.is_ascii_digit()) => {}
            _ => return format!("bad timestamp {ts}: expected (seconds.six-digit-microseconds)"),
        }
        let Some(frame) = fields.get(2) else {
            return "truncated line: expected `(sec.usec) iface ID#DATA`".to_string();
        };
        let Some((id, data)) = frame.split_once('#') else {
            return format!("`{frame}` is not ID#DATA");
        };
        if !(id.len() == 3 || id.len() == 8) || !id.bytes().all(|b| b.is_ascii_hexdigit()) {
            return format!("bad CAN ID `{id}`: 3 hex digits (11-bit) or 8 (29-bit)");
        }
        if id.len() == 8 && u32::from_str_radix(id, 16).is_ok_and(|v| v > 0x1FFF_FFFF && v & 0x2000_0000 == 0) {
            return format!("CAN ID `{id}` is beyond 29 bits");
        }
        if id.len() == 3 && u32::from_str_radix(id, 16).is_ok_and(|v| v > 0x7FF) {
            return format!("CAN ID `{id}` is beyond 11 bits");
        }
        let (fd, hex) = match data.strip_prefix('#') {
            Some(rest) => (true, rest.get(1..).unwrap_or("")),
            None => (false, data),
        };
        if let Some(rtr) = hex.strip_prefix('R') {
            return format!("bad remote frame length `R{rtr}`");
        }
        if !hex.bytes().all(|b| b.is_ascii_hexdigit()) {
            return format!("bad hex in frame data `{hex}`");
        }
        if hex.len() % 2 != 0 {
            return format!("frame data `{hex}` has an odd number of hex digits");
        }
        let bytes = hex.len() / 2;
        if !fd && bytes > 8 {
            return format!("frame data is {bytes} bytes: a classic CAN frame carries at most 8");
        }
        if fd && bytes > 64 {
            return format!("frame data is {bytes} bytes: a CAN FD frame carries at most 64");
        }
        if fields.len() > 4 || (fields.len() == 4 && !matches!(fields[3], "R" | "T" | "r" | "t")) {
            return format!("unexpected trailing field `{}`", fields[3..].join(" "));
        }
        format!("{err}")
    })();
    format!("{why} in `{shown}`")
}

/// Writes one frame as a candump `-L` line.
pub fn write_frame(out: &mut impl Write, t_us: u64, device: &str, id: u32, extended: bool, data: &[u8]) -> std::io::Result<()> {
    let mut line = [0u8; 200];
    let mut n = 0;
    let mut push = |b: &[u8]| {
        line[n..n + b.len()].copy_from_slice(b);
        n += b.len();
    };
    const HEX: &[u8; 16] = b"0123456789ABCDEF";
    let head = format_args!("({}.{:06}) {} ", t_us / 1_000_000, t_us % 1_000_000, device).to_string();
    push(head.as_bytes());
    let digits = if extended { 8 } else { 3 };
    for i in (0..digits).rev() {
        push(&[HEX[((id >> (4 * i)) & 0xF) as usize]]);
    }
    push(b"#");
    for b in data {
        push(&[HEX[usize::from(b >> 4)], HEX[usize::from(b & 0xF)]]);
    }
    push(b"\n");
    out.write_all(&line[..n])
}

#[cfg(test)]
mod tests {
    use super::*;

    fn read_all(text: &str) -> Result<Vec<LogFrame>, LogError> {
        let mut r = LogReader::new("t.log", text.as_bytes());
        let mut v = Vec::new();
        while let Some(f) = r.next_frame()? {
            v.push(f);
        }
        Ok(v)
    }

    #[test]
    fn reads_what_it_writes() {
        let mut out = Vec::new();
        write_frame(&mut out, 1_700_000_000_123_456, "vcan0", 0x18FF102D, true, &[1, 2, 0xAB]).unwrap();
        write_frame(&mut out, 1_700_000_000_223_456, "vcan0", 0x123, false, &[]).unwrap();
        let text = String::from_utf8(out).unwrap();
        assert_eq!(text, "(1700000000.123456) vcan0 18FF102D#0102AB\n(1700000000.223456) vcan0 123#\n");
        let frames = read_all(&format!("\n{text}\n")).unwrap();
        assert_eq!(frames.len(), 2);
        assert_eq!((frames[0].id, frames[0].extended, frames[0].payload()), (0x18FF102D, true, &[1u8, 2, 0xAB][..]));
        assert_eq!(frames[1].t_us, 1_700_000_000_223_456);
    }

    #[test]
    fn malformed_lines_name_line_and_fault() {
        let good = "(1.000000) can0 123#00\n";
        let cases = [
            ("(1.000000) can0 123#0G\n", "bad hex"),
            ("(1.000000) can0 123#000102030405060708\n", "at most 8"),
            ("(1.000000) can0\n", "truncated"),
            ("(1.0) can0 123#00\n", "bad timestamp"),
            ("1.000000 can0 123#00\n", "timestamp"),
            ("(1.000000) can0 12345#00\n", "bad CAN ID"),
            ("(1.000000) can0 123#001\n", "odd number"),
        ];
        for (bad, expected) in cases {
            let e = read_all(&format!("{good}{bad}")).unwrap_err();
            assert_eq!(e.line, 2, "{bad}");
            assert!(e.to_string().starts_with("t.log:2: ") && e.to_string().contains(expected), "{bad}: {e}");
        }
    }
}
