#!/usr/bin/env python3
"""Decode one signal of one message through a candump -L log with cantools.

Usage: decode_log.py DBC LOG MESSAGE SIGNAL

An oracle for the Rust codec and log reader, independent of both: the log
lines are parsed here, by the rules of can-utils' lib.c (parse_canframe),
and the frames are decoded by cantools.

Prints one JSON line per frame of LOG whose ID is MESSAGE's, in log order:
  {"line": N, "t_us": T, "iface": IFACE, "value": V}
- N is the 1-based line number in LOG;
- T is the timestamp in whole microseconds, from the line's text (six
  fraction digits; nine, as candump -N writes them, are cut to six), so no
  float rounding moves it;
- V is SIGNAL's value from cantools' Message.decode(data,
  decode_choices=False, scaling=True, allow_truncated=False) (what
  Database.decode_message does once it has found the message; called on the
  message itself so that a standard and an extended frame with the same
  number cannot be confused): a JSON integer or number, the strings "NaN",
  "Infinity" or "-Infinity" for those floats, or null when the frame does
  not carry SIGNAL (its multiplexor selects other signals) or cantools
  refuses the frame (too short, unknown multiplexor value, ...). The reason
  for a refusal goes to standard error, prefixed with the line number.

A frame's ID is MESSAGE's when the number and the kind both agree: three
hex digits are a standard (11-bit) frame, eight an extended (29-bit) one
(lib.c: "3 digits: standard frame format, 8 digits: extendend frame
format"), compared with frame_id and is_extended_frame.

Only classic data frames are read: `(SEC.FRAC) IFACE ID#HEX`, HEX 0 to 8
bytes, optionally followed by candump -x's direction " R" or " T". Every
other line is skipped: remote frames (`ID#R...`), CAN FD (`ID##...`), CAN XL,
error frames (eight digits with CAN_ERR_FLAG 0x20000000 set), classic frames
with a raw DLC suffix (`ID#HEX_D`), more than 8 data bytes, a standard ID
above 0x7FF, text that is no frame at all.

The DBC is loaded with strict=True; if cantools refuses that (overlapping
signals, a signal outside its message), it is loaded with strict=False and a
note goes to standard error. A DBC that cantools refuses either way is an
error (exit status 1), as is a MESSAGE or SIGNAL it does not have.
"""

import json
import math
import re
import sys

import cantools

CAN_ERR_FLAG = 0x20000000
CAN_EFF_MASK = 0x1FFFFFFF
CAN_SFF_MASK = 0x7FF

LINE = re.compile(
    r"^\s*\((?P<sec>\d+)\.(?P<frac>\d{6}|\d{9})\)\s+(?P<iface>\S+)\s+"
    r"(?P<id>[0-9A-Fa-f]{3}|[0-9A-Fa-f]{8})#(?P<data>[0-9A-Fa-f]*)"
    r"(?:\s+[RT])?\s*$"
)


def parse_line(text):
    """(t_us, iface, frame_id, is_extended, data) for a classic data frame,
    or None for anything else."""
    m = LINE.match(text)
    if m is None:
        return None
    hexdata = m.group("data")
    if len(hexdata) % 2 or len(hexdata) > 16:
        return None
    digits = m.group("id")
    can_id = int(digits, 16)
    if len(digits) == 3:
        if can_id > CAN_SFF_MASK:
            return None
        extended = False
    else:
        if can_id & CAN_ERR_FLAG or can_id > CAN_EFF_MASK:
            return None
        extended = True
    t_us = int(m.group("sec")) * 1_000_000 + int(m.group("frac")[:6])
    return t_us, m.group("iface"), can_id, extended, bytes.fromhex(hexdata)


def json_value(value):
    if isinstance(value, bool):
        return int(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "NaN"
        if math.isinf(value):
            return "Infinity" if value > 0 else "-Infinity"
    return value


def load(path):
    try:
        return cantools.database.load_file(path, strict=True)
    except Exception as e:
        sys.stderr.write(
            "note: strict load refused (%s: %s); loading with strict=False\n"
            % (type(e).__name__, e)
        )
    return cantools.database.load_file(path, strict=False)


def main(argv):
    if len(argv) != 5:
        sys.stderr.write("usage: decode_log.py DBC LOG MESSAGE SIGNAL\n")
        return 2
    dbc, log, message_name, signal_name = argv[1:]
    try:
        db = load(dbc)
        message = db.get_message_by_name(message_name)
        message.get_signal_by_name(signal_name)
    except Exception as e:
        sys.stderr.write("error: %s: %s\n" % (type(e).__name__, e))
        return 1
    out = sys.stdout
    with open(log, encoding="utf-8", errors="replace") as f:
        for number, text in enumerate(f, start=1):
            frame = parse_line(text)
            if frame is None:
                continue
            t_us, iface, can_id, extended, data = frame
            if can_id != message.frame_id or extended != message.is_extended_frame:
                continue
            value = None
            try:
                decoded = message.decode(
                    data, decode_choices=False, scaling=True, allow_truncated=False
                )
                if signal_name in decoded:
                    value = json_value(decoded[signal_name])
            except Exception as e:
                sys.stderr.write("%d: %s: %s\n" % (number, type(e).__name__, e))
            line = {"line": number, "t_us": t_us, "iface": iface, "value": value}
            out.write(json.dumps(line) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
