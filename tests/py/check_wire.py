"""What the `float_rig` Python package makes of the rig's wire types, for
`tests/driver.rs`: their layouts (`layout`), and the records of a boundary log written by
Rust, decoded (`decode LOG`). Prints JSON."""

import ctypes
import json
import sys

from float_rig import log, wire


def plain(v):
    """A ctypes value as JSON: structures as objects (padding left out), arrays as lists."""
    if isinstance(v, ctypes.Structure):
        return {f: plain(getattr(v, f)) for f, _ in v._fields_ if not f.startswith("_")}
    if isinstance(v, ctypes.Array):
        return [plain(x) for x in v]
    return v


if sys.argv[1] == "layout":
    print(
        json.dumps(
            {
                t.__name__: {
                    "type_name": t.type_name(),
                    "size": ctypes.sizeof(t),
                    "align": ctypes.alignment(t),
                    "offsets": {f: getattr(t, f).offset for f, _ in t._fields_},
                }
                for t in wire.BOUNDARY_TYPES
            }
        )
    )
elif sys.argv[1] == "limits":
    from float_rig import boundary

    print(json.dumps(boundary._LIMITS))
elif sys.argv[1] == "constants":
    names = ["MAX_BULBS", "JOINTS", "NOZZLES", "HW_PSD", "HW_ENCODERS", "HW_VALVES", "HW_SERVOS",
             "SUBSCRIBER_BUFFER", "HISTORY"]
    print(json.dumps({n: getattr(wire, n) for n in names}))
else:
    print(json.dumps([{type(r).__name__: plain(r)} for r in log.read(sys.argv[2])]))
