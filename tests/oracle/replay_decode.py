#!/usr/bin/env python3
"""Decode a candump -L log with cantools, for tests/replay.rs.

Usage: replay_decode.py DBC LOG [--any-source-address]

Reads LOG with cantools' log reader and decodes every frame of a message of
DBC with cantools' decode_message; frames of other IDs (the unrelated bus
traffic) are skipped. With --any-source-address, J1939 frames are matched
to DBC messages by everything but the source address (the ID's last byte),
as a second channel's outputs carry their own.

Prints one JSON line per decoded frame:
  {"t_us": T, "id": ID, "message": NAME, "data": HEX,
   "raw": {SIGNAL: INT}, "phys": {SIGNAL: FLOAT}, "crc_ok": BOOL or null}
or {"t_us": T, "id": ID, "message": NAME, "data": HEX, "error": TEXT} when
cantools refuses the frame. T is the timestamp in whole microseconds, read
from the line's text so that no float rounding moves it. crc_ok is the
CRC-8 SAE J1850 (polynomial 0x1D, initial 0xFF, final XOR 0xFF) of the
bytes before the last, computed here bit by bit, compared with the last
byte, for messages whose *_Checksum signal is that byte; null otherwise.
"""

import json
import re
import sys

import cantools
from cantools import logreader

TIMESTAMP = re.compile(r"^\s*\((\d+)\.(\d{6})\)")


def crc8_j1850(data):
    """CRC-8 SAE J1850, bit by bit: independent of the Rust table."""
    crc = 0xFF
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ 0xFF


def checksum_in_last_byte(message):
    for signal in message.signals:
        if signal.name.endswith("_Checksum"):
            return signal.start == 8 * (message.length - 1) and signal.length == 8
    return False


def main():
    args = [a for a in sys.argv[1:] if not a.startswith("--")]
    any_sa = "--any-source-address" in sys.argv[1:]
    dbc_path, log_path = args
    if any_sa:
        db = cantools.database.load_file(dbc_path, frame_id_mask=0x1FFFFF00)
    else:
        db = cantools.database.load_file(dbc_path)
    out = sys.stdout
    with open(log_path, encoding="ascii") as f:
        for line, frame in logreader.Parser(f).iterlines():
            if frame is None or frame.is_remote_frame:
                continue
            try:
                message = db.get_message_by_frame_id(frame.frame_id)
            except KeyError:
                continue
            stamp = TIMESTAMP.match(line)
            if stamp is None:
                raise SystemExit("no timestamp in line: %r" % line)
            record = {
                "t_us": int(stamp.group(1)) * 1_000_000 + int(stamp.group(2)),
                "id": frame.frame_id,
                "message": message.name,
                "data": frame.data.hex().upper(),
            }
            try:
                raw = message.decode(frame.data, decode_choices=False, scaling=False)
                phys = message.decode(frame.data, decode_choices=False, scaling=True)
            except Exception as e:  # the Rust side reports it with the frame
                record["error"] = "%s: %s" % (type(e).__name__, e)
                out.write(json.dumps(record) + "\n")
                continue
            record["raw"] = {k: int(v) for k, v in raw.items()}
            record["phys"] = {k: float(v) for k, v in phys.items()}
            if checksum_in_last_byte(message) and len(frame.data) == message.length:
                record["crc_ok"] = crc8_j1850(frame.data[:-1]) == frame.data[-1]
            else:
                record["crc_ok"] = None
            out.write(json.dumps(record) + "\n")


if __name__ == "__main__":
    main()
