"""Reads an MCAP recording of uavbs with the `mcap` package (independent of the Rust writer)
and compares it with the run's telemetry.csv (and messages.csv, when given); prints one JSON
object for tests/mcap.rs.

usage: python mcap_read.py RUN.mcap telemetry.csv [messages.csv]
"""
import csv
import json
import struct
import sys
from collections import defaultdict

from mcap.reader import make_reader


def fields(buf):
    """The top-level fields of a protobuf message: {field number: [raw value, ...]}."""
    out = defaultdict(list)
    i = 0
    while i < len(buf):
        key, i = varint(buf, i)
        number, wire = key >> 3, key & 7
        if wire == 0:
            value, i = varint(buf, i)
        elif wire == 1:
            value = struct.unpack_from("<d", buf, i)[0]
            i += 8
        elif wire == 2:
            length, i = varint(buf, i)
            value = buf[i : i + length]
            i += length
        elif wire == 5:
            value = buf[i : i + 4]
            i += 4
        else:
            raise ValueError(f"wire type {wire}")
        out[number].append(value)
    return out


def varint(buf, i):
    shift = result = 0
    while True:
        b = buf[i]
        i += 1
        result |= (b & 0x7F) << shift
        if b < 0x80:
            return result, i
        shift += 7


def vector3(buf):
    f = fields(buf)
    return tuple(f[n][0] if f[n] else 0.0 for n in (1, 2, 3))


def message_key(m):
    """A message's fields in messages.csv's order, typed (CSV text or MCAP JSON alike)."""

    def number(v, kind):
        return None if v in ("", None) else kind(v)

    return (
        float(m["sent_s"]),
        number(m["delivered_s"], float),
        m["kind"],
        m["sender"],
        m["receiver"],
        int(m["seq"]),
        int(m["bytes"]),
        number(m["wall_latency_ns"], int),
        m["fate"],
    )


def main():
    mcap_path, telemetry_path = sys.argv[1], sys.argv[2]
    with open(telemetry_path, newline="") as f:
        rows = list(csv.DictReader(f))
    by_key = {(r["vehicle"], float(r["t_s"])): r for r in rows}
    csv_messages = None
    if len(sys.argv) > 3:
        with open(sys.argv[3], newline="") as f:
            csv_messages = [message_key(r) for r in csv.DictReader(f)]
    mcap_messages = []
    message_fates = defaultdict(int)
    message_kinds = defaultdict(int)

    topics = {}
    mismatches = []
    stage_logs = 0
    log_names = defaultdict(int)
    message_classes = defaultdict(int)
    with open(mcap_path, "rb") as f:
        reader = make_reader(f)
        for schema, channel, message in reader.iter_messages(log_time_order=True):
            t = topics.setdefault(
                channel.topic,
                {
                    "schema": schema.name if schema else None,
                    "encoding": channel.message_encoding,
                    "count": 0,
                },
            )
            t["count"] += 1
            topic = channel.topic
            if topic.endswith("/series"):
                m = json.loads(message.data)
                row = by_key.get((str(m["vehicle"]), m["t_s"]))
                if row is None:
                    mismatches.append(f"{topic}: no telemetry row at t = {m['t_s']}")
                    continue
                if message.log_time != round(m["t_s"] * 1e9):
                    mismatches.append(f"{topic}: log time {message.log_time} at t = {m['t_s']}")
                for column in ("tracking_error_m", "lat_accel_mps2", "along_accel_mps2", "speed_mps"):
                    if m[column] != float(row[column]):
                        mismatches.append(f"{topic} t = {m['t_s']}: {column} {m[column]} != {row[column]}")
                if m["stage"] != row["stage"]:
                    mismatches.append(f"{topic} t = {m['t_s']}: stage {m['stage']} != {row['stage']}")
            elif topic.endswith("/transform"):
                f_ = fields(message.data)
                child = f_[3][0].decode()
                vehicle = child.removeprefix("vehicle_")
                ts = fields(f_[1][0])
                t_s = (ts[1][0] if ts[1] else 0) + (ts[2][0] if ts[2] else 0) / 1e9
                row = by_key.get((vehicle, round(t_s, 3)))
                if row is None:
                    mismatches.append(f"{topic}: no telemetry row at t = {t_s}")
                    continue
                x, y, z = vector3(f_[4][0])
                expected = (float(row["x_m"]), float(row["y_m"]), float(row["z_m"]))
                if (x, y, z) != expected:
                    mismatches.append(f"{topic} t = {t_s}: translation {(x, y, z)} != {expected}")
            elif topic == "/log":
                f_ = fields(message.data)
                name = f_[4][0].decode() if f_[4] else ""
                log_names[name] += 1
            elif topic == "/messages/rate":
                m = json.loads(message.data)
                message_classes[m["class"]] += 1
            elif topic == "/messages":
                m = json.loads(message.data)
                mcap_messages.append(message_key(m))
                message_fates[m["fate"]] += 1
                message_kinds[m["kind"]] += 1
                at = m["delivered_s"] if m["delivered_s"] is not None else m["sent_s"]
                if message.log_time != round(at * 1e9):
                    mismatches.append(f"/messages: log time {message.log_time} for a message of {at} s")
                if m["class"] != "coordination":
                    mismatches.append(f"/messages: class {m['class']}")
                if m["delivered_s"] is not None and abs(m["latency_s"] - (m["delivered_s"] - m["sent_s"])) > 1e-6:
                    mismatches.append(f"/messages: latency {m['latency_s']} for {m}")
    if csv_messages is not None and sorted(map(repr, csv_messages)) != sorted(map(repr, mcap_messages)):
        mismatches.append(
            f"/messages: {len(mcap_messages)} messages differ from messages.csv's {len(csv_messages)}"
        )
    print(
        json.dumps(
            {
                "messages": {
                    "count": len(mcap_messages),
                    "fates": message_fates,
                    "kinds": message_kinds,
                    "with_wall_latency": sum(1 for m in mcap_messages if m[7] is not None),
                    "first": mcap_messages[:3],
                },
                "telemetry_rows": len(rows),
                "topics": topics,
                "mismatches": mismatches[:20],
                "mismatch_count": len(mismatches),
                "log_names": log_names,
                "message_classes": message_classes,
            }
        )
    )


if __name__ == "__main__":
    main()
