#!/usr/bin/env python3
"""What cantools makes of real DBC files, for tests/real_dbc.rs.

Usage: real_dbc_oracle.py CASES.json

CASES.json holds {"dbcs": [{"path": ..., "frames": [{"message": NAME,
"data": HEX}, ...]}]}. Each DBC is loaded with strict=False; then every
message is checked as strict loading would check it (Message.refresh with
strict=True: overlapping signals, signals outside the frame), so the
messages cantools refuses one by one are known even when strict loading
would stop at the first.

Prints one JSON line per DBC, then one per frame, in order:
- {"dbc": i, "kind": "dbc", "accepted": [NAME...], "refused": [NAME...]},
  or {"dbc": i, "kind": "dbc", "error": TEXT} when cantools refuses the file;
- {"dbc": i, "kind": "frame", "case": j, "phys": {SIGNAL: P}} with only the
  signals present in the frame (multiplexing applied), P as "i:DECIMAL" or
  "f:HEXBITS", or "error": TEXT when cantools refuses the frame.
"""

import json
import struct
import sys

import cantools


def number(value):
    if isinstance(value, bool):
        value = int(value)
    if isinstance(value, int):
        return "i:%d" % value
    return "f:%016x" % struct.unpack("<Q", struct.pack("<d", float(value)))[0]


def main():
    with open(sys.argv[1], encoding="utf-8") as f:
        cases = json.load(f)
    out = sys.stdout
    for i, spec in enumerate(cases["dbcs"]):
        try:
            db = cantools.database.load_file(spec["path"], strict=False)
        except Exception as e:
            out.write(json.dumps({"dbc": i, "kind": "dbc", "error": str(e)}) + "\n")
            continue
        accepted, refused = [], []
        for m in db.messages:
            try:
                m.refresh(strict=True)
                accepted.append(m.name)
            except Exception:
                refused.append(m.name)
            # Back to the lenient state for decoding.
            m.refresh(strict=False)
        out.write(json.dumps({"dbc": i, "kind": "dbc", "accepted": accepted, "refused": refused}) + "\n")
        for j, case in enumerate(spec["frames"]):
            line = {"dbc": i, "kind": "frame", "case": j}
            try:
                m = db.get_message_by_name(case["message"])
                phys = m.decode(bytes.fromhex(case["data"]), decode_choices=False, scaling=True)
                line["phys"] = {k: number(v) for k, v in phys.items()}
            except Exception as e:
                line["error"] = "%s: %s" % (type(e).__name__, e)
            out.write(json.dumps(line) + "\n")


if __name__ == "__main__":
    main()
