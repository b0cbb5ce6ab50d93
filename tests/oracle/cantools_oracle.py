#!/usr/bin/env python3
"""Decode and encode test cases with cantools, for tests/codec_oracle.rs.

Usage: cantools_oracle.py CASES.json

CASES.json holds {"dbcs": [{"path": ..., "decode": [...], "encode": [...]}]}:
- a decode case is {"message": NAME, "data": HEX};
- an encode case is {"message": NAME, "padding": BOOL, "values": {SIGNAL: BITS}}
  where BITS is the IEEE-754 bit pattern of the physical value, in hex, so
  that no value changes on its way through JSON.

Prints one JSON line per case, in order:
- decode: {"dbc": i, "kind": "decode", "case": j,
           "raw": {SIGNAL: R}, "phys": {SIGNAL: P}}
  where R and P are "i:DECIMAL" for an integer and "f:HEXBITS" for a float;
- encode: {"dbc": i, "kind": "encode", "case": j, "data": HEX};
- either may carry "error": TEXT instead, if cantools refused the case.
"""

import json
import struct
import sys

import cantools


def number(value):
    """An exact text form of a cantools value (Python int or float)."""
    if isinstance(value, bool):
        value = int(value)
    if isinstance(value, int):
        return "i:%d" % value
    return "f:%016x" % struct.unpack("<Q", struct.pack("<d", float(value)))[0]


def from_bits(text):
    return struct.unpack("<d", int(text, 16).to_bytes(8, "little"))[0]


def main():
    with open(sys.argv[1], encoding="utf-8") as f:
        cases = json.load(f)
    out = sys.stdout
    for i, spec in enumerate(cases["dbcs"]):
        db = cantools.database.load_file(spec["path"])
        for j, case in enumerate(spec["decode"]):
            line = {"dbc": i, "kind": "decode", "case": j}
            data = bytes.fromhex(case["data"])
            try:
                raw = db.decode_message(
                    case["message"], data, decode_choices=False, scaling=False
                )
                phys = db.decode_message(
                    case["message"], data, decode_choices=False, scaling=True
                )
                line["raw"] = {k: number(v) for k, v in raw.items()}
                line["phys"] = {k: number(v) for k, v in phys.items()}
            except Exception as e:  # the Rust side reports it with the case
                line["error"] = "%s: %s" % (type(e).__name__, e)
            out.write(json.dumps(line) + "\n")
        for j, case in enumerate(spec["encode"]):
            line = {"dbc": i, "kind": "encode", "case": j}
            values = {k: from_bits(v) for k, v in case["values"].items()}
            try:
                data = db.encode_message(
                    case["message"],
                    values,
                    scaling=True,
                    padding=case["padding"],
                    strict=False,
                )
                line["data"] = data.hex()
            except Exception as e:
                line["error"] = "%s: %s" % (type(e).__name__, e)
            out.write(json.dumps(line) + "\n")


if __name__ == "__main__":
    main()
