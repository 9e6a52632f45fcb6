#!/usr/bin/env python3
"""Independent check of radarmap MCAP logs with the official Python reader.

Usage: check_mcap.py [--stream] FILE...

Decodes every message of every file (protobuf with mcap-protobuf-support, JSON with json.loads), checks
the promised schema names, and prints one JSON object:
  {"files": {path: {"topics": {topic: {"count", "schema", "schema_encoding", "message_encoding"}},
                     "summary_counts": {topic: n} | null, "metadata": [names], "error": str | null}},
   "totals": {topic: n}}
--stream reads with NonSeekingReader (no summary needed: crashed files) and reports where it stopped.
Exits 1 if a message does not decode or a schema name is not the promised one.
"""
import json
import sys

from mcap.decoder import DecoderFactory as BaseDecoderFactory
from mcap.reader import NonSeekingReader, make_reader
from mcap_protobuf.decoder import DecoderFactory as ProtobufDecoderFactory

PROMISED = {
    "/radar/points": "foxglove.PointCloud",
    "/pose": "foxglove.PoseInFrame",
    "/tf": "foxglove.FrameTransform",
    "/map": "foxglove.Grid",
    "/log": "foxglove.Log",
    "/radar/raw": "radarmap.RadarRaw",
    "/imu/raw": "radarmap.ImuRaw",
    "/radarmap/config": "radarmap.Config",
}
IMU_KEYS = {"seq", "stamp_ns", "gyro_rps", "euler_rad", "quat_wxyz", "lin_accel_mps2", "gravity_mps2",
            "temp_c", "calib", "yaw_rad", "yaw_rate_rps"}


class JsonDecoderFactory(BaseDecoderFactory):
    def decoder_for(self, message_encoding, schema):
        if message_encoding != "json":
            return None
        if schema is not None and schema.encoding != "jsonschema":
            raise ValueError(f"json message with schema encoding {schema.encoding}")
        if schema is not None:
            doc = json.loads(schema.data)
            if doc.get("type") != "object":
                raise ValueError(f"schema {schema.name} is not an object schema")
        return lambda data: json.loads(data)


def check_message(topic, msg, problems):
    if topic == "/map":
        if msg.column_count == 0 or len(msg.data) % msg.column_count:
            problems.append(f"/map: {msg.column_count} columns, {len(msg.data)} bytes")
        if [f.name for f in msg.fields] != ["occupancy"]:
            problems.append(f"/map fields {[f.name for f in msg.fields]}")
    elif topic == "/radar/points":
        names = [f.name for f in msg.fields]
        for want in ["x", "y", "z", "doppler", "snr", "noise", "class"]:
            if want not in names:
                problems.append(f"/radar/points lacks field {want}")
        if msg.frame_id != "radar" or len(msg.data) % msg.point_stride:
            problems.append(f"/radar/points frame {msg.frame_id} stride {msg.point_stride}")
    elif topic == "/pose":
        if msg.frame_id != "map":
            problems.append(f"/pose frame {msg.frame_id}")
    elif topic == "/imu/raw":
        missing = IMU_KEYS - set(msg)
        if missing:
            problems.append(f"/imu/raw lacks {sorted(missing)}")
    elif topic == "/radar/raw":
        if "data" not in msg or "frame_number" not in msg or "time_cpu_cycles" not in msg:
            problems.append("/radar/raw lacks data/frame_number/time_cpu_cycles")


def check_file(path, stream, problems):
    factories = [ProtobufDecoderFactory(), JsonDecoderFactory()]
    out = {"topics": {}, "summary_counts": None, "metadata": [], "error": None}
    with open(path, "rb") as f:
        if stream:
            reader = NonSeekingReader(f, decoder_factories=factories)
            it = reader.iter_decoded_messages(log_time_order=False)
        else:
            reader = make_reader(f, decoder_factories=factories)
            summary = reader.get_summary()
            if summary is None:
                problems.append(f"{path}: no summary")
            else:
                chans = summary.channels
                out["summary_counts"] = {
                    chans[cid].topic: n for cid, n in summary.statistics.channel_message_counts.items()
                }
            out["metadata"] = [m.name for m in reader.iter_metadata()]
            it = reader.iter_decoded_messages(log_time_order=False)
        try:
            for schema, channel, message, decoded in it:
                t = out["topics"].setdefault(channel.topic, {
                    "count": 0,
                    "schema": schema.name if schema else None,
                    "schema_encoding": schema.encoding if schema else None,
                    "message_encoding": channel.message_encoding,
                })
                t["count"] += 1
                check_message(channel.topic, decoded, problems)
        except Exception as e:  # a crashed file ends in an error: report it
            if not stream:
                problems.append(f"{path}: {type(e).__name__}: {e}")
            out["error"] = f"{type(e).__name__}: {e}"
    for topic, t in out["topics"].items():
        want = PROMISED.get(topic)
        if want and t["schema"] != want:
            problems.append(f"{path}: {topic} has schema {t['schema']}, promised {want}")
        if want and want.startswith("foxglove.") and t["message_encoding"] != "protobuf":
            problems.append(f"{path}: {topic} is {t['message_encoding']}, not protobuf")
    return out


def main(argv):
    stream = "--stream" in argv
    files = [a for a in argv if a != "--stream"]
    problems = []
    result = {"files": {}, "totals": {}}
    for p in files:
        r = check_file(p, stream, problems)
        result["files"][p] = r
        for topic, t in r["topics"].items():
            result["totals"][topic] = result["totals"].get(topic, 0) + t["count"]
    result["problems"] = problems
    print(json.dumps(result))
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
