"""Reads a run folder of `float up` without any of the project's code: `run.mcap` with
PyPI's `mcap` reader and the standard `json` module, every CSV file with the standard `csv`
module. Prints one JSON object with what it found; exits 1 with the reason on the first
problem (the Rust test that runs it asserts on the JSON).

Usage: python check_run.py RUN_DIR
"""

import csv
import glob
import json
import os
import sys

from mcap.reader import make_reader


def fail(msg):
    print(msg, file=sys.stderr)
    sys.exit(1)


def main(run):
    channels = {}
    with open(os.path.join(run, "run.mcap"), "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        if summary is None:
            fail("run.mcap has no summary (not finished)")
        for schema, channel, message in reader.iter_messages():
            c = channels.get(channel.topic)
            if c is None:
                if schema is None or schema.encoding != "jsonschema":
                    fail(f"{channel.topic}: schema encoding is not jsonschema")
                if channel.message_encoding != "json":
                    fail(f"{channel.topic}: message encoding {channel.message_encoding}")
                js = json.loads(schema.data)
                c = channels[channel.topic] = {
                    "schema": schema.name,
                    "properties": sorted(js.get("properties", {})),
                    "required": sorted(js.get("required", [])),
                    "messages": 0,
                    "ticks": set(),
                }
            d = json.loads(message.data)
            keys = sorted(d)
            if keys != c["properties"]:
                fail(f"{channel.topic}: message keys {keys} != schema {c['properties']}")
            missing = [k for k in c["required"] if k not in d]
            if missing:
                fail(f"{channel.topic}: required {missing} missing")
            c["messages"] += 1
            stamp = d.get("stamp")
            tick = stamp["tick"] if stamp is not None else d.get("tick")
            if tick is not None:
                c["ticks"].add(tick)
    out = {"channels": {}, "csv": {}, "declared": sorted(c.topic for c in summary.channels.values())}
    for topic, c in channels.items():
        out["channels"][topic] = {
            "schema": c["schema"],
            "messages": c["messages"],
            "distinct_ticks": len(c["ticks"]),
            "min_tick": min(c["ticks"]) if c["ticks"] else None,
            "max_tick": max(c["ticks"]) if c["ticks"] else None,
        }
    for path in sorted(glob.glob(os.path.join(run, "*.csv"))):
        with open(path, newline="") as f:
            rows = list(csv.reader(f))
        if not rows:
            fail(f"{path}: empty")
        width = len(rows[0])
        bad = [i + 1 for i, r in enumerate(rows) if len(r) != width]
        if bad:
            fail(f"{path}: lines {bad[:5]} do not have the header's {width} fields")
        out["csv"][os.path.basename(path)] = {"header": rows[0], "rows": len(rows) - 1}
    print(json.dumps(out))


if __name__ == "__main__":
    main(sys.argv[1])
