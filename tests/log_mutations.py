"""Byte-level mutations of real binary logs (PX4 ULog, ArduPilot DataFlash) for the bad-input
tests and benchmarks/docs_bad_input.py: a copy of the log with chosen fields of chosen
samples overwritten, or chosen messages left out, and every other byte as it was.

ulog_mutate(src, dst, topic, set={(field, sample): value}, drop=predicate) and
dataflash_mutate(src, dst, message, set=..., drop=...): `sample` counts the messages of
that topic (ULog: of its instance; DataFlash: of that message name) from 0 in file order,
as the readers number them; drop(sample, fields) -> True leaves the message out (fields:
a dict of the message's decoded values, for a time window).
"""
from __future__ import annotations

import struct
from pathlib import Path
from typing import Callable

# --- ULog ----------------------------------------------------------------------------------------
_ULOG_TYPES = {"int8_t": "b", "uint8_t": "B", "int16_t": "h", "uint16_t": "H", "int32_t": "i",
               "uint32_t": "I", "int64_t": "q", "uint64_t": "Q", "float": "f", "double": "d", "bool": "?",
               "char": "c"}


def _ulog_layout(src, topic: str, instance: int):
    """(msg_id, {field: (offset in the payload after msg_id, struct code)}) of a topic's
    instance, from pyulog's parse of the formats (interior padding included)."""
    from pyulog import ULog

    ds = ULog(str(src), message_name_filter_list=[topic]).get_dataset(topic, instance)
    layout, off = {}, 0
    for f in ds.field_data:
        code = _ULOG_TYPES[f.type_str]
        layout[f.field_name] = (off, code)
        off += struct.calcsize("<" + code)
    return ds.msg_id, layout


def ulog_mutate(src, dst, topic: str, *, set: dict | None = None,
                drop: Callable[[int, dict], bool] | None = None, instance: int = 0) -> Path:
    """Copy the ULog file src to dst with topic[instance]'s samples changed (module docstring)."""
    msg_id, layout = _ulog_layout(src, topic, instance)
    data = Path(src).read_bytes()
    out = bytearray(data[:16])           # the file header
    pos, k = 16, 0
    edits = set or {}
    while pos + 3 <= len(data):
        size, kind = struct.unpack_from("<HB", data, pos)
        msg = bytearray(data[pos:pos + 3 + size])
        if kind == ord("D") and struct.unpack_from("<H", msg, 3)[0] == msg_id:
            fields = {name: struct.unpack_from("<" + code, msg, 5 + off)[0] for name, (off, code) in layout.items()}
            if drop is not None and drop(k, fields):
                pos, k = pos + 3 + size, k + 1
                continue
            for (name, sample), value in edits.items():
                if sample == k:
                    off, code = layout[name]
                    struct.pack_into("<" + code, msg, 5 + off, value)
            k += 1
        out += msg
        pos += 3 + size
    out += data[pos:]
    Path(dst).write_bytes(bytes(out))
    return Path(dst)


# --- DataFlash -----------------------------------------------------------------------------------
_DF_HEAD = b"\xa3\x95"
_DF_FMT_TYPE = 128
_DF_CODES = {"a": "64s", "b": "b", "B": "B", "g": "e", "h": "h", "H": "H", "i": "i", "I": "I", "f": "f",
             "n": "4s", "N": "16s", "Z": "64s", "c": "h", "C": "H", "e": "i", "E": "I", "L": "i", "d": "d",
             "M": "b", "q": "q", "Q": "Q"}


def dataflash_mutate(src, dst, message: str, *, set: dict | None = None,
                     drop: Callable[[int, dict], bool] | None = None) -> Path:
    """Copy the DataFlash log src to dst (None: nothing written) with `message`'s samples
    changed (module docstring).
    Values are the raw stored integers or floats (TimeUS in us; scaled formats unscaled)."""
    data = Path(src).read_bytes()
    fmts: dict[int, tuple[str, int, str, list[str]]] = {_DF_FMT_TYPE: ("FMT", 89, "BB4s16s64s", [])}
    out, pos, k = bytearray(), 0, 0
    edits = set or {}
    while pos < len(data):
        if data[pos:pos + 2] != _DF_HEAD or pos + 2 >= len(data) or data[pos + 2] not in fmts:
            nxt = data.find(_DF_HEAD, pos + 1)       # junk between messages: copied as it is
            nxt = len(data) if nxt < 0 else nxt
            out += data[pos:nxt]
            pos = nxt
            continue
        name, length, code, cols = fmts[data[pos + 2]]
        msg = bytearray(data[pos:pos + length])
        if data[pos + 2] == _DF_FMT_TYPE and len(msg) == length:
            t, ln, nm, fm, cl = struct.unpack_from("<BB4s16s64s", msg, 3)
            fm_s = fm.rstrip(b"\0").decode()
            fmts[t] = (nm.rstrip(b"\0").decode(), ln, "".join(_DF_CODES[c] for c in fm_s),
                       cl.rstrip(b"\0").decode().split(","))
        elif name == message and len(msg) == length:
            vals = dict(zip(cols, struct.unpack_from("<" + code, msg, 3)))
            if drop is not None and drop(k, vals):
                pos, k = pos + length, k + 1
                continue
            for (field, sample), value in edits.items():
                if sample == k:
                    vals[field] = value
            struct.pack_into("<" + code, msg, 3, *[vals[c] for c in cols])
            k += 1
        out += msg
        pos += length
    if dst is not None:
        Path(dst).write_bytes(bytes(out))
    return Path(dst) if dst is not None else None


def dataflash_values(src, message: str, field: str) -> list:
    """Every stored value of message.field in file order (raw, as dataflash_mutate sets them)."""
    values: list = []
    dataflash_mutate(src, None, message, drop=lambda k, v: values.append(v[field]) is not None)
    return values


# --- ROS 1 bags ----------------------------------------------------------------------------------
def bag_restamp(src, dst, topic: str, stamps_ns: dict) -> Path:
    """Copy the ROS 1 bag src to dst with the header stamps of some of `topic`'s messages
    replaced ({message index from 0: new stamp in ns}); the bag's own record times, and so
    the order the messages are read in, stay as they were."""
    from rosbags.rosbag1 import Reader, Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC)
    Time = ts.types["builtin_interfaces/msg/Time"]
    with Reader(src) as r, Writer(dst) as w:
        conns = {c.id: w.add_connection(c.topic, c.msgtype, typestore=ts) for c in r.connections}
        k = 0
        for c, t_ns, raw in r.messages():
            if c.topic == topic:
                if k in stamps_ns:
                    msg = ts.deserialize_ros1(raw, c.msgtype)
                    ns = int(stamps_ns[k])
                    msg.header.stamp = Time(sec=ns // 10**9, nanosec=ns % 10**9)
                    raw = ts.serialize_ros1(msg, c.msgtype)
                k += 1
            w.write(conns[c.id], t_ns, raw)
    return Path(dst)
