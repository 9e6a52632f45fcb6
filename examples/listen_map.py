#!/usr/bin/env python3
"""A Python client of radarmap's live map over iceoryx2 shared memory.

It opens the `radarmap/map` service with the QoS and types that `radarmap::share` defines (the header as a
ctypes struct of the same layout and type name as `radarmap::MapHeader`, the payload a slice of int8 cells in
the ROS `OccupancyGrid` convention), waits on the `radarmap/map/updated` event, prints each map it receives
and, with --out, writes the latest one as a ROS1 map_saver PGM (byte for byte what `radarmap listen --out`
writes).

    pip install iceoryx2==0.10.0        # the iceoryx2 version radarmap is built with
    python3 examples/listen_map.py --once --out /tmp/live.pgm   # iceoryx2's defaults, as the daemon's

Run it as the daemon's user. With no option it uses iceoryx2's built-in defaults, as radarmap does unless its
[share] section overrides them (then pass the same --config/--root/--prefix).
"""

import argparse
import ctypes
import sys
import time

import iceoryx2 as iox

# Must match radarmap::share (crates/daemon/src/share.rs).
MAP_SERVICE = "radarmap/map"
MAP_EVENT_SERVICE = "radarmap/map/updated"
HISTORY_SIZE = 1
SUBSCRIBER_BUFFER = 2
MAX_SUBSCRIBERS = 8
MAX_PUBLISHERS = 2
MAX_NOTIFIERS = 4
MAP_EVENT_ID_MAX = 255


class MapHeader(ctypes.Structure):
    """`radarmap::MapHeader` (#[repr(C)], 56 bytes, 8-aligned)."""

    _fields_ = [
        ("seq", ctypes.c_uint64),
        ("stamp_ns", ctypes.c_uint64),
        ("width", ctypes.c_uint32),
        ("height", ctypes.c_uint32),
        ("resolution_m", ctypes.c_float),
        ("origin_x_m", ctypes.c_float),
        ("origin_y_m", ctypes.c_float),
        ("origin_yaw_rad", ctypes.c_float),
        ("frame_id", ctypes.c_uint8 * 16),
    ]

    @staticmethod
    def type_name() -> str:
        return "radarmap::MapHeader"


assert ctypes.sizeof(MapHeader) == 56 and ctypes.alignment(MapHeader) == 8


def monotonic_ns() -> int:
    return time.clock_gettime_ns(time.CLOCK_MONOTONIC)


def map_saver_pgm(h: MapHeader, cells: bytes) -> bytes:
    """The ROS1 map_saver PGM: row 0 at the top (max y); free (0..25) 254, occupied (>= 65) 0, else 205."""
    lut = bytearray(256)
    for byte in range(256):
        d = byte - 256 if byte >= 128 else byte
        lut[byte] = 254 if 0 <= d <= 25 else (0 if d >= 65 else 205)
    w, rows = h.width, h.height
    pixels = bytearray()
    for row in range(rows - 1, -1, -1):
        pixels += cells[row * w : (row + 1) * w].translate(lut)
    head = f"P5\n# CREATOR: map_saver.cpp {h.resolution_m:.3f} m/pix\n{w} {rows}\n255\n"
    return head.encode() + bytes(pixels)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", help="write the latest map here (PGM)")
    ap.add_argument("--once", action="store_true", help="exit after the first map")
    ap.add_argument("--timeout-s", type=float, default=0.0, help="give up after this long without a map")
    ap.add_argument("--config", help="iceoryx2 config file (default: iceoryx2's built-in defaults, as radarmap's)")
    ap.add_argument("--root", help="override iceoryx2's root path (must match the daemon's)")
    ap.add_argument("--prefix", help="override iceoryx2's shared-memory prefix (must match the daemon's)")
    args = ap.parse_args()

    iox.set_log_level_from_env_or(iox.LogLevel.Warn)
    config = iox.config.from_file(iox.FilePath.new(args.config)) if args.config else iox.config.default()
    if args.root:
        root = args.root if args.root.endswith("/") else args.root + "/"
        config.global_cfg.root_path = iox.Path.new(root)
    if args.prefix:
        config.global_cfg.prefix = iox.FileName.new(args.prefix)

    node = (
        iox.NodeBuilder.new()
        .config(config)
        .signal_handling_mode(iox.SignalHandlingMode.HandleTerminationRequests)
        .create(iox.ServiceType.Ipc)
    )
    maps = (
        node.service_builder(iox.ServiceName.new(MAP_SERVICE))
        .publish_subscribe(iox.Slice[ctypes.c_int8])
        .user_header(MapHeader)
        .history_size(HISTORY_SIZE)
        .subscriber_max_buffer_size(SUBSCRIBER_BUFFER)
        .max_subscribers(MAX_SUBSCRIBERS)
        .max_publishers(MAX_PUBLISHERS)
        .enable_safe_overflow(True)
        .open_or_create()
    )
    events = (
        node.service_builder(iox.ServiceName.new(MAP_EVENT_SERVICE))
        .event()
        .max_notifiers(MAX_NOTIFIERS)
        .max_listeners(MAX_SUBSCRIBERS)
        .event_id_max_value(MAP_EVENT_ID_MAX)
        .open_or_create()
    )
    subscriber = maps.subscriber_builder().history_request(1).create()
    listener = events.listener_builder().create()

    last_map = time.monotonic()
    while True:
        # The history sample (the current map) arrives without an event: look before waiting.
        latest = None
        while True:
            sample = subscriber.receive()
            if sample is None:
                break
            if latest is not None:
                latest.delete()
            latest = sample
        if latest is not None:
            h = latest.user_header().contents
            payload = latest.payload()
            if payload.len() != h.width * h.height:
                print(f"map seq {h.seq}: {payload.len()} cells for {h.width}x{h.height}", file=sys.stderr)
                return 1
            cells = bytes(payload.as_memory_view())
            frame = bytes(h.frame_id).split(b"\0", 1)[0].decode(errors="replace")
            latency_ms = (monotonic_ns() - h.stamp_ns) / 1e6
            print(
                f"map seq {h.seq} {h.width}x{h.height} cells at {h.resolution_m:.3f} m, "
                f"origin ({h.origin_x_m:.2f}, {h.origin_y_m:.2f}) in {frame}, latency {latency_ms:.2f} ms",
                flush=True,
            )
            if args.out:
                with open(args.out, "wb") as f:
                    f.write(map_saver_pgm(h, cells))
            latest.delete()
            last_map = time.monotonic()
            if args.once:
                return 0
        if args.timeout_s > 0 and time.monotonic() - last_map > args.timeout_s:
            print(f"no map received within {args.timeout_s:.1f} s", file=sys.stderr)
            return 1
        listener.timed_wait(iox.Duration.from_millis(100))


if __name__ == "__main__":
    sys.exit(main())
