"""The rig's boundary log (`boundary.bin` of a run folder): every sample that crossed the
hardware boundary, in order.

Format: the 8-byte magic `FLOATBL2`, then records `kind: u8, len: u32 LE, payload,
crc: u32 LE`; the payload is the wire type's bytes (kind 1 `PsdFrame`, 2 `EncoderFrame`,
3 `ValveCommand`, 4 `ServoCommand`) and `crc` the CRC-32 (IEEE) of kind, length and
payload. The send times are zeroed in the log.
"""

import ctypes
import struct
import zlib
from collections import defaultdict

from .wire import EncoderFrame, PsdFrame, ServoCommand, ValveCommand

MAGIC = b"FLOATBL2"
KINDS = {1: PsdFrame, 2: EncoderFrame, 3: ValveCommand, 4: ServoCommand}


class LogError(ValueError):
    """A damaged or foreign log: the message names the record and its offset."""


def read(path):
    """Every record of the log at `path`, as wire-type instances in file order."""
    with open(path, "rb") as f:
        data = f.read()
    if data[:8] != MAGIC:
        raise LogError(f"{path}: not a boundary log (magic {data[:8]!r})")
    out, at, n = [], 8, 0
    while at < len(data):
        if at + 5 > len(data):
            raise LogError(f"{path}: record {n} at offset {at}: truncated header")
        kind, length = struct.unpack_from("<BI", data, at)
        t = KINDS.get(kind)
        if t is None:
            raise LogError(f"{path}: record {n} at offset {at}: unknown kind {kind}")
        end = at + 5 + length
        if length != ctypes.sizeof(t) or end + 4 > len(data):
            raise LogError(f"{path}: record {n} at offset {at}: bad length {length}")
        (crc,) = struct.unpack_from("<I", data, end)
        if zlib.crc32(data[at:end]) != crc:
            raise LogError(f"{path}: record {n} at offset {at}: CRC-32 mismatch")
        out.append(t.from_buffer_copy(data, at + 5))
        at, n = end + 4, n + 1
    return out


def ticks(path):
    """The log's records grouped by tick: `{tick: {"psd": .., "encoders": ..,
    "valves": .., "servos": ..}}` (a missing kind is absent)."""
    names = {PsdFrame: "psd", EncoderFrame: "encoders", ValveCommand: "valves", ServoCommand: "servos"}
    by = defaultdict(dict)
    for r in read(path):
        by[r.stamp.tick][names[type(r)]] = r
    return dict(sorted(by.items()))
