#!/usr/bin/env python3
"""Reads an MCAP file with the Python `mcap` reader (not voliro's): decodes every message of
every channel as JSON, checks it has every field its channel's JSON Schema requires (and the
well-known Foxglove ones theirs), and prints one JSON line: the message count per topic, the
schema names, and whether the file was cut.

A cut file (a recorder killed before it closed it) is read with the streaming reader up to the
last whole record: `--allow-cut` accepts that, otherwise a cut is an error.

`--instances`: prints instead, for each channel, who published it in log order: one run per
change of (instance_id, epoch), with its first and last cycle stamp and its message count, and
for the health channel each reporting pid's last stamp (when each instance was last alive).

`--health`: prints instead, for each process that reported health, the largest value each of its
counters reached (rejected_inputs, duplicate_inputs, max_cycle_compute_us, ...), over all its
instances.
"""
import json
import sys

from mcap.reader import make_reader, NonSeekingReader
from mcap.exceptions import McapError

FOXGLOVE_FIELDS = {
    "foxglove.FrameTransform": ["timestamp", "parent_frame_id", "child_frame_id", "translation", "rotation"],
    "foxglove.PoseInFrame": ["timestamp", "frame_id", "pose"],
}


def instances(path):
    runs = {}
    last_health = {}
    with open(path, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages(log_time_order=True):
            decoded = json.loads(message.data)
            header = decoded.get("header") or {}
            if "instance_id" not in header:
                continue
            key = [header["instance_id"], header.get("epoch", 0)]
            cycle = header["cycle_stamp_ns"]
            topic_runs = runs.setdefault(channel.topic, [])
            if topic_runs and topic_runs[-1]["publisher"] == key:
                topic_runs[-1]["last_cycle_ns"] = cycle
                topic_runs[-1]["count"] += 1
            else:
                topic_runs.append({"publisher": key, "first_cycle_ns": cycle, "last_cycle_ns": cycle, "count": 1})
            if "pid" in decoded and "name" in decoded:
                last_health[str(decoded["pid"])] = {"name": decoded["name"], "stamp_ns": header["stamp_ns"]}
    print(json.dumps({"runs": runs, "last_health": last_health}))


def health(path):
    largest = {}
    with open(path, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages(log_time_order=True):
            decoded = json.loads(message.data)
            if not ("pid" in decoded and "name" in decoded and "rejected_inputs" in decoded):
                continue
            counters = largest.setdefault(decoded["name"], {})
            for key, value in decoded.items():
                if isinstance(value, (int, float)) and not isinstance(value, bool) and key != "pid":
                    counters[key] = max(counters.get(key, value), value)
    print(json.dumps(largest))


def main():
    path = sys.argv[1]
    if "--instances" in sys.argv[2:]:
        return instances(path)
    if "--health" in sys.argv[2:]:
        return health(path)
    allow_cut = "--allow-cut" in sys.argv[2:]
    counts = {}
    schemas = {}
    required = {}
    cut = None
    with open(path, "rb") as f:
        reader = NonSeekingReader(f, validate_crcs=True) if allow_cut else make_reader(f)
        try:
            for schema, channel, message in reader.iter_messages(log_time_order=False):
                if channel.topic not in required:
                    if schema is None or schema.encoding != "jsonschema" or channel.message_encoding != "json":
                        raise SystemExit(f"{channel.topic}: not a JSON channel with a JSON Schema")
                    document = json.loads(schema.data)
                    fields = document.get("required") or FOXGLOVE_FIELDS.get(schema.name)
                    if not fields:
                        raise SystemExit(f"{channel.topic}: schema {schema.name} names no fields")
                    required[channel.topic] = fields
                    schemas[channel.topic] = schema.name
                decoded = json.loads(message.data)
                missing = [k for k in required[channel.topic] if k not in decoded]
                if missing:
                    raise SystemExit(f"{channel.topic}: a message without {missing}")
                counts[channel.topic] = counts.get(channel.topic, 0) + 1
        except (McapError, EOFError, ValueError) as e:
            if not allow_cut:
                raise
            cut = f"{type(e).__name__}: {e}"
    print(json.dumps({"counts": counts, "schemas": schemas, "cut": cut}))


if __name__ == "__main__":
    main()
