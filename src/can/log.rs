//! candump `-L` logs: `(sec.usec) iface ID#DATA`, read with socketcan's dump
//! reader and written in the same form, so canplayer replays what we write
//! and cantools decodes it.

use std::io::Write;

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
    /// Start of the line the reader reads next, and its number.
    pos: usize,
    line: usize,
    device: Option<String>,
}

impl<'a> LogReader<'a> {
    pub fn new(name: &str, bytes: &'a [u8]) -> LogReader<'a> {
        LogReader { name: name.to_string(), bytes, pos: 0, line: 0, device: None }
    }

    /// The interface name of the first record.
    pub fn device(&self) -> Option<&str> {
        self.device.as_deref()
    }

    /// The number of the line read last.
    pub fn line(&self) -> usize {
        self.line
    }

    /// Bytes consumed so far (for progress).
    pub fn position(&self) -> usize {
        self.pos
    }

    /// The next line, with its newline, advancing the cursor.
    fn advance(&mut self) -> &'a [u8] {
        let rest = &self.bytes[self.pos..];
        let end = rest.iter().position(|&b| b == b'\n').map_or(rest.len(), |n| n + 1);
        self.pos += end;
        self.line += 1;
        &rest[..end]
    }

    fn error(&self, what: String) -> LogError {
        LogError { file: self.name.clone(), line: self.line, what }
    }

    /// The next data frame; remote and error frames are skipped, blank lines
    /// too. A malformed line is an error naming the line and the fault.
    pub fn next_frame(&mut self) -> Result<Option<LogFrame>, LogError> {
        loop {
            if self.pos >= self.bytes.len() {
                return Ok(None);
            }
            let raw = self.advance();
            // The plain data frames that make up a log, parsed in place; the
            // rest by socketcan's reader, one line at a time.
            if let Some((device, frame)) = parse_plain(raw) {
                if self.device.is_none() {
                    self.device = Some(device.to_string());
                }
                return Ok(Some(frame));
            }
            let record = Reader::from_reader(raw).next_record();
            let Ok(text) = std::str::from_utf8(raw) else {
                return Err(self.error(
                    "not a candump -L record: the line is not text (bytes that are not UTF-8)".into(),
                ));
            };
            let record = match record {
                Ok(Some(r)) => r,
                Ok(None) => continue,
                Err(_) if text.trim().is_empty() => continue,
                Err(e) => return Err(self.error(diagnose(text, &e))),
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

/// The common line, parsed without allocating: `(SEC.USEC) IFACE ID#HEX`
/// with a printable ASCII interface name, a 3-digit 11-bit or 8-digit
/// 29-bit ID, 0–8 data bytes, and nothing else. socketcan's reader gives the
/// same frame for such a line (tests/regressions checks it on mutated
/// logs); every other line (remote, FD and error frames, direction fields,
/// odd spacing, faults) goes to it. Parsing every line with it costs about
/// 1 µs, three times what the model's tick does.
fn parse_plain(line: &[u8]) -> Option<(&str, LogFrame)> {
    let line = line.strip_suffix(b"\n").unwrap_or(line);
    let line = line.strip_suffix(b"\r").unwrap_or(line);
    if line.len() > 200 || line.first() != Some(&b'(') {
        return None;
    }
    let close = line.iter().position(|&b| b == b')')?;
    let (sec, usec) = line[1..close].split_at(line[1..close].iter().position(|&b| b == b'.')?);
    let usec = &usec[1..];
    let digits = |d: &[u8]| {
        d.iter().try_fold(0u64, |v, &b| {
            b.is_ascii_digit().then(|| v.checked_mul(10)?.checked_add(u64::from(b - b'0')))?
        })
    };
    if sec.is_empty() || usec.len() != 6 {
        return None;
    }
    let t_us = digits(sec)?.checked_mul(1_000_000)?.checked_add(digits(usec)?)?;
    let rest = line[close + 1..].strip_prefix(b" ")?;
    let space = rest.iter().position(|&b| b == b' ')?;
    let (device, frame) = (&rest[..space], &rest[space + 1..]);
    if device.is_empty() || !device.iter().all(u8::is_ascii_graphic) {
        return None;
    }
    let hash = frame.iter().position(|&b| b == b'#')?;
    let (id, hex) = (&frame[..hash], &frame[hash + 1..]);
    let nibble = |b: u8| (b as char).to_digit(16);
    let id_value = id.iter().try_fold(0u32, |v, &b| Some(v << 4 | nibble(b)?))?;
    let extended = match id.len() {
        3 if id_value <= 0x7FF => false,
        8 if id_value <= 0x1FFF_FFFF => true,
        _ => return None,
    };
    if hex.len() % 2 != 0 || hex.len() > 16 {
        return None;
    }
    let mut data = [0u8; 64];
    for (i, pair) in hex.chunks_exact(2).enumerate() {
        data[i] = (nibble(pair[0])? << 4 | nibble(pair[1])?) as u8;
    }
    let device = std::str::from_utf8(device).ok()?;
    Some((device, LogFrame { t_us, id: id_value, extended, len: (hex.len() / 2) as u8, data }))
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
            Some((s, u))
                if u.len() == 6
                    && s.bytes().all(|b| b.is_ascii_digit())
                    && u.bytes().all(|b| b.is_ascii_digit()) => {}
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
        if id.len() == 8 && u32::from_str_radix(id, 16).is_ok_and(|v| v > 0x1FFF_FFFF && v & 0x2000_0000 == 0)
        {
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
pub fn write_frame(
    out: &mut impl Write,
    t_us: u64,
    device: &str,
    id: u32,
    extended: bool,
    data: &[u8],
) -> std::io::Result<()> {
    // The device name comes from the input log and may be of any length:
    // it goes straight to `out`, the rest through a buffer that fits.
    write!(out, "({}.{:06}) {} ", t_us / 1_000_000, t_us % 1_000_000, device)?;
    const HEX: &[u8; 16] = b"0123456789ABCDEF";
    let mut line = [0u8; 8 + 1 + 2 * 64 + 1];
    let mut n = 0;
    let digits = if extended { 8 } else { 3 };
    for i in (0..digits).rev() {
        line[n] = HEX[((id >> (4 * i)) & 0xF) as usize];
        n += 1;
    }
    line[n] = b'#';
    n += 1;
    for chunk in data.chunks(64) {
        for b in chunk {
            line[n] = HEX[usize::from(b >> 4)];
            line[n + 1] = HEX[usize::from(b & 0xF)];
            n += 2;
        }
        out.write_all(&line[..n])?;
        n = 0;
    }
    line[n] = b'\n';
    out.write_all(&line[..n + 1])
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
        assert_eq!(
            (frames[0].id, frames[0].extended, frames[0].payload()),
            (0x18FF102D, true, &[1u8, 2, 0xAB][..])
        );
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
