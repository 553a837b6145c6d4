"""Reads a Rerun recording (.rrd) with the Rerun SDK (PyPI rerun-sdk) and prints, as
JSON, what it holds: per entity its rows on the timelines, distinct ticks, components
and whether it has static data; the ground-truth poses logged under /poses/<body> as [tick, x, y, theta]; the
number of recordings and blueprints. The Rust test (tests/view.rs) compares it with the
record folder the recording was made from.

Usage: python check_rrd.py FILE.rrd
"""

import json
import sys

from rerun.experimental import RrdReader


def main() -> None:
    reader = RrdReader(sys.argv[1])
    entities = {}
    poses = {}
    for chunk in reader.stream():
        batch = chunk.to_record_batch()
        names = batch.schema.names
        e = entities.setdefault(
            chunk.entity_path,
            {"rows": 0, "static": False, "components": set(), "ticks": set(), "sim_time": False},
        )
        if chunk.is_static:
            e["static"] = True
        else:
            e["rows"] += chunk.num_rows
        e["components"].update(n for n in names if ":" in n)
        ticks = []
        if "tick" in names:
            ticks = batch.column(names.index("tick")).to_pylist()
            e["ticks"].update(t for t in ticks if t is not None)
        if "sim_time" in names:
            e["sim_time"] = True
        if chunk.entity_path.startswith("/poses/") and "Scalars:scalars" in names:
            values = batch.column(names.index("Scalars:scalars")).to_pylist()
            rows = poses.setdefault(chunk.entity_path[len("/poses/"):], [])
            rows.extend([t] + v for t, v in zip(ticks, values) if v is not None)
    out = {
        "recordings": len(reader.recordings()),
        "blueprints": len(reader.blueprints()),
        "entities": {
            path: {
                "rows": e["rows"],
                "static": e["static"],
                "components": sorted(e["components"]),
                "ticks": len(e["ticks"]),
                "first_tick": min(e["ticks"]) if e["ticks"] else None,
                "last_tick": max(e["ticks"]) if e["ticks"] else None,
                "sim_time": e["sim_time"],
            }
            for path, e in sorted(entities.items())
        },
        "poses": {body: sorted(rows) for body, rows in poses.items()},
    }
    json.dump(out, sys.stdout)


if __name__ == "__main__":
    main()
