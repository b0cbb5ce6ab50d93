//! The line grammar of candump `-L` (the module's doc): a fast path for
//! the plain data frames that make up a log, and every other form.

use super::frame::LogFrame;

/// What one line is, before the reader counts it.
pub(super) enum Parsed<'a> {
    Frame(&'a str, LogFrame),
    FdFrame(&'a str, LogFrame),
    Skip(Skip),
    Blank,
    DropNotice(u64),
    RecordGap(u64),
}

#[derive(Clone, Copy)]
pub(super) enum Skip {
    Remote,
    Error,
    Xl,
}

/// The common line, parsed without allocating: `(SEC.USEC) IFACE ID#HEX`
/// with a printable ASCII interface name, a 3-digit 11-bit or 8-digit
/// 29-bit ID, 0–8 data bytes, single spaces and nothing else. [`parse_line`]
/// reads such a line the same way (a unit test checks it on mutated lines);
/// every other line (remote, FD, XL and error frames, raw DLCs, direction
/// fields, padded names, faults) goes there. Kept apart because it is most
/// of a log's lines and the replay's cost: it does a line in about a tenth
/// of a model tick.
pub(super) fn parse_plain(line: &[u8]) -> Option<(&str, LogFrame)> {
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
    if !hex.len().is_multiple_of(2) || hex.len() > 16 {
        return None;
    }
    let mut data = [0u8; 64];
    for (i, pair) in hex.chunks_exact(2).enumerate() {
        data[i] = (nibble(pair[0])? << 4 | nibble(pair[1])?) as u8;
    }
    let device = std::str::from_utf8(device).ok()?;
    let len = (hex.len() / 2) as u8;
    Some((device, LogFrame { t_us, id: id_value, extended, fd: false, len, dlc: len, iface: 0, data }))
}

fn hex_value(s: &str) -> Option<u32> {
    // from_str_radix takes a sign; a candump field never has one.
    if s.is_empty() || s.len() > 8 || !s.bytes().all(|b| b.is_ascii_hexdigit()) {
        return None;
    }
    u32::from_str_radix(s, 16).ok()
}

/// `hex` as bytes, at most `max` of them, into `out` (when given).
fn hex_bytes(hex: &str, max: usize, kind: &str, out: Option<&mut [u8]>) -> Result<usize, String> {
    if !hex.bytes().all(|b| b.is_ascii_hexdigit()) {
        return Err(format!("bad hex in frame data `{hex}`"));
    }
    if !hex.len().is_multiple_of(2) {
        return Err(format!("frame data `{hex}` has an odd number of hex digits"));
    }
    let n = hex.len() / 2;
    if n > max {
        return Err(format!("frame data is {n} bytes: a {kind} frame carries at most {max}"));
    }
    if let Some(out) = out {
        for (i, pair) in hex.as_bytes().chunks_exact(2).enumerate() {
            // Both digits are hex (checked above).
            let d = |b: u8| (b as char).to_digit(16).unwrap_or(0) as u8;
            out[i] = d(pair[0]) << 4 | d(pair[1]);
        }
    }
    Ok(n)
}

/// A raw-DLC nibble `9`..`F`, as candump writes after `_`.
fn raw_dlc(s: &str) -> Option<u8> {
    let v = hex_value(s)?;
    (s.len() == 1 && (9..=15).contains(&v)).then_some(v as u8)
}

/// Any line, by the grammar of the module's doc. The error is the fault in
/// words, followed by the line as far as it can be shown.
pub(super) fn parse_line(raw: &[u8]) -> Result<Parsed<'_>, String> {
    let line = raw.strip_suffix(b"\n").unwrap_or(raw);
    let line = line.strip_suffix(b"\r").unwrap_or(line);
    if line.iter().all(u8::is_ascii_whitespace) {
        return Ok(Parsed::Blank);
    }
    let Ok(text) = std::str::from_utf8(line) else {
        // A compressed log under a plain name, or piped in: say so.
        let packed = match line {
            [0x1F, 0x8B, ..] => " (gzip data: name the file .gz)",
            [0x28, 0xB5, 0x2F, 0xFD, ..] => " (Zstandard data: name the file .zst)",
            _ => "",
        };
        return Err(format!(
            "not a candump -L record: the line is not text (bytes that are not UTF-8){packed}"
        ));
    };
    let shown: String = text.chars().take(60).collect();
    parse_text(text).map_err(|why| format!("{why} in `{shown}`"))
}

fn parse_text(text: &str) -> Result<Parsed<'_>, String> {
    if let Some(notice) = text.strip_prefix("DROPCOUNT: ") {
        // candump -d: "DROPCOUNT: dropped 3 CAN frames on 'can0' socket (total drops 7)".
        let n = notice.strip_prefix("dropped ").and_then(|r| r.split(' ').next()?.parse().ok());
        return match n {
            Some(n) => Ok(Parsed::DropNotice(n)),
            None => Err("a DROPCOUNT line without `dropped N`".into()),
        };
    }
    if let Some(notice) = text.strip_prefix("RECORDGAP: ") {
        // run --record: "RECORDGAP: 12 frames not recorded (…)".
        let n = notice.split(' ').next().and_then(|n| n.parse().ok()).filter(|&n| n > 0);
        return match n {
            Some(n) => Ok(Parsed::RecordGap(n)),
            None => Err("a RECORDGAP line without a count of frames".into()),
        };
    }
    // candump separates the fields with one space, but pads interface
    // names to the longest it logs ("(…)  can0 …" beside "(…) vcan0 …");
    // canplayer reads any run of blanks.
    let mut fields = text.split_ascii_whitespace();
    let ts = fields.next().unwrap_or("");
    if !(ts.starts_with('(') && ts.ends_with(')')) || ts.len() < 3 {
        return Err("expected a timestamp `(sec.usec)` first".into());
    }
    let bad_ts = || format!("bad timestamp {ts}: expected (seconds.six-digit-microseconds)");
    let (sec, frac) = ts[1..ts.len() - 1].split_once('.').ok_or_else(bad_ts)?;
    let all_digits = |s: &str| !s.is_empty() && s.bytes().all(|b| b.is_ascii_digit());
    // Six digits are µs; nine are the ns of candump -N, cut to µs as
    // candump's own µs stamp of the same frame would be.
    if !all_digits(sec) || !all_digits(frac) || !(frac.len() == 6 || frac.len() == 9) {
        return Err(bad_ts());
    }
    let t_us = sec
        .parse::<u64>()
        .ok()
        .and_then(|s| s.checked_mul(1_000_000)?.checked_add(frac[..6].parse::<u64>().ok()?))
        .ok_or_else(|| format!("bad timestamp {ts}: beyond any clock"))?;
    let (Some(device), Some(frame)) = (fields.next(), fields.next()) else {
        return Err("truncated line: expected `(sec.usec) iface ID#DATA`".into());
    };
    let rest: Vec<&str> = fields.collect();
    if rest.len() > 1 || (rest.len() == 1 && !matches!(rest[0], "R" | "T" | "r" | "t")) {
        // The direction of candump -x is the only field after the frame;
        // frames are checked first so that a bad frame is named as such.
        parse_frame(t_us, device, frame)?;
        return Err(format!("unexpected trailing field `{}`", rest.join(" ")));
    }
    parse_frame(t_us, device, frame)
}

fn parse_frame<'a>(t_us: u64, device: &'a str, frame: &str) -> Result<Parsed<'a>, String> {
    let Some((id, body)) = frame.split_once('#') else {
        return Err(format!("`{frame}` is not ID#DATA"));
    };
    let Some(id_value) = hex_value(id).filter(|_| matches!(id.len(), 3 | 5 | 8)) else {
        return Err(format!("bad CAN ID `{id}`: 3 hex digits (11-bit) or 8 (29-bit), or 5 (CAN XL)"));
    };
    match id.len() {
        3 if id_value > 0x7FF => return Err(format!("CAN ID `{id}` is beyond 11 bits")),
        5 => return parse_xl(id, id_value, body),
        8 if id_value > 0x3FFF_FFFF => return Err(format!("CAN ID `{id}` is beyond 29 bits")),
        _ => {}
    }
    // An eight-digit ID with CAN_ERR_FLAG is an error frame: candump
    // writes its class bits as the ID and its eight data bytes as data.
    let error = id.len() == 8 && id_value & 0x2000_0000 != 0;
    if let Some(fd) = body.strip_prefix('#') {
        if error {
            return Err(format!("an error frame `{frame}` cannot be CAN FD"));
        }
        let Some(flags) = fd.get(..1).filter(|f| hex_value(f).is_some()) else {
            return Err(format!("CAN FD frame `{frame}` lacks its flags digit after ##"));
        };
        let mut data = [0u8; 64];
        let len = hex_bytes(&fd[flags.len()..], 64, "CAN FD", Some(&mut data))? as u8;
        let extended = id.len() == 8;
        let frame = LogFrame { t_us, id: id_value, extended, fd: true, len, dlc: len, iface: 0, data };
        return Ok(Parsed::FdFrame(device, frame));
    }
    if let Some(rtr) = body.strip_prefix(['R', 'r']) {
        if error {
            // "There are no ERR frames with RTR" (lib.c).
            return Err(format!("an error frame `{frame}` cannot be a remote frame"));
        }
        // `R`, `R0`..`R8`, `R8_9`..`R8_F`.
        let (len, dlc) = rtr.split_once('_').map_or((rtr, None), |(l, d)| (l, Some(d)));
        let len_ok = len.is_empty() || (len.len() == 1 && hex_value(len).is_some_and(|v| v <= 8));
        let dlc_ok = dlc.is_none_or(|d| len == "8" && raw_dlc(d).is_some());
        if !(len_ok && dlc_ok) {
            return Err(format!("bad remote frame length `R{rtr}`"));
        }
        return Ok(Parsed::Skip(Skip::Remote));
    }
    let (hex, dlc) = body.split_once('_').map_or((body, None), |(h, d)| (h, Some(d)));
    let mut data = [0u8; 64];
    let len = hex_bytes(hex, 8, "classic CAN", Some(&mut data))? as u8;
    let dlc = match dlc {
        None => len,
        Some(d) => match raw_dlc(d) {
            // The kernel's error frames have no raw DLC.
            Some(d) if len == 8 && !error => d,
            _ => {
                return Err(format!(
                    "bad raw DLC `_{d}`: candump writes `_9` to `_F` after eight data bytes"
                ));
            }
        },
    };
    if error {
        return Ok(Parsed::Skip(Skip::Error));
    }
    Ok(Parsed::Frame(
        device,
        LogFrame { t_us, id: id_value, extended: id.len() == 8, fd: false, len, dlc, iface: 0, data },
    ))
}

/// `VVPPP#FF:SS:AAAAAAAA#DATA`: VCID and priority, flags, SDT, acceptance
/// field, 1 to 2048 bytes.
fn parse_xl<'a>(id: &str, id_value: u32, body: &str) -> Result<Parsed<'a>, String> {
    let header = body.get(..15);
    let ok = header.is_some_and(|h| {
        let b = h.as_bytes();
        b[2] == b':'
            && b[5] == b':'
            && b[14] == b'#'
            && [&h[..2], &h[3..5], &h[6..14]].iter().all(|f| f.bytes().all(|c| c.is_ascii_hexdigit()))
    });
    if !ok {
        // Five digits are either a CAN XL priority or a mistyped ID.
        let shown: String = body.chars().take(20).collect();
        return Err(format!(
            "bad CAN ID `{id}` or CAN XL header `{shown}`: expected 3 hex digits (11-bit), 8 (29-bit), \
             or VVPPP#FF:SS:AAAAAAAA#DATA (CAN XL)"
        ));
    }
    if id_value & 0xFFF > 0x7FF {
        return Err(format!("CAN XL priority `{}` is beyond 11 bits", &id[2..]));
    }
    let data = &body[15..];
    if data.is_empty() {
        return Err("a CAN XL frame without data: it carries 1 to 2048 bytes".into());
    }
    hex_bytes(data, 2048, "CAN XL", None)?;
    Ok(Parsed::Skip(Skip::Xl))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The fast path and the full grammar read every line the same way:
    /// the same frame, or the fast path leaves it to the grammar.
    #[test]
    fn the_fast_path_agrees_with_the_grammar() {
        let lines = [
            "(1.000000) can0 123#00",
            "(1765000000.000154) can0 18FF102D#6842C0204EFFF014",
            "(1.000000) can0 7FF#",
            "(1.000000) can0 1fffffff#aa",
            "(1.000000) can0 20000000#00",
            "(1.000000) can0 123#0011223344556677_9",
            "(1.000000) can0 123#00 T",
            "(1.000000)  can0 123#00",
            "(1.000000) can0 123#0",
            "(1.000000) can0 12#00",
            "(1.000000) c\u{e9} 123#00",
            "(18446744073709.551615) can0 123#00",
            "(18446744073709.551616) can0 123#00",
        ];
        let mut checked = 0;
        for base in lines {
            for cut in 0..=base.len() {
                let Some(head) = base.get(..cut) else { continue };
                for variant in [head.to_string(), base.to_string(), format!("{base}\r\n")] {
                    let variant = variant.as_str();
                    let Some((device, fast)) = parse_plain(variant.as_bytes()) else { continue };
                    match parse_line(variant.as_bytes()) {
                        Ok(Parsed::Frame(d, full)) => assert_eq!((d, full), (device, fast), "{variant}"),
                        _ => panic!("`{variant}`: the fast path read a frame, the grammar did not"),
                    }
                    checked += 1;
                }
            }
        }
        assert!(checked > 40, "{checked}");
    }
}
