#!/usr/bin/env python3
"""Checks radarmap's BNO055 emulator against a driver nobody here wrote: Adafruit's Python driver.

Needs: pip install --no-deps adafruit-bno055 pyserial
(adafruit-bno055 1.0.2 is Adafruit_Python_BNO055, the driver the original thesis used; on a UART it only
imports pyserial, so no GPIO/I2C shims are needed.)

Usage:
  check_emulator.py --port /dev/pts/N --yaw-rad Y --pitch-rad P --roll-rad R
      talk to an emulator already served on that pseudo-terminal (what tests/adafruit.rs does);
  check_emulator.py --yaw-rad Y ...
      start `cargo run -q -p bno055 --example emulator_pty` with that orientation and use it.

Runs begin() in NDOF mode, then read_quaternion(), read_euler(), get_revision(), get_system_status() and
get_calibration_status(), and asserts the emulated orientation and identity. Exit 0 and a PASS line on
success; an assertion message and exit 1 otherwise.
"""

import argparse
import math
import subprocess
import sys

import serial  # noqa: F401  (pyserial: Adafruit's UART path opens serial.Serial)
from Adafruit_BNO055 import BNO055


def quat_from_ypr(yaw, pitch, roll):
    """(w, x, y, z) of intrinsic ZYX angles, the same convention as bno055::sample::quat_wxyz_from_ypr."""
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


def angle_diff_deg(a, b):
    return (a - b + 180.0) % 360.0 - 180.0


def check(port, yaw, pitch, roll):
    bno = BNO055.BNO055(serial_port=port, serial_timeout_sec=2)
    assert bno.begin(), "begin() returned False: CHIP_ID was not 0xA0"

    x, y, z, w = bno.read_quaternion()
    ew, ex, ey, ez = quat_from_ypr(yaw, pitch, roll)
    sign = 1.0 if w * ew + x * ex + y * ey + z * ez >= 0 else -1.0
    got = (w, x, y, z)
    want = tuple(sign * c for c in (ew, ex, ey, ez))
    err = max(abs(g - e) for g, e in zip(got, want))
    assert err < 0.01, f"quaternion {got} but expected {want} (max error {err:.4f})"
    norm = math.sqrt(sum(c * c for c in got))
    assert abs(norm - 1.0) < 0.002, f"quaternion norm {norm}"

    # Adafruit divides the Euler registers by 16: degrees, UNIT_SEL's reset default. The heading is the
    # compass heading (clockwise positive), so it is minus the counter-clockwise yaw.
    heading, e_roll, e_pitch = bno.read_euler()
    want_heading = math.degrees(-yaw) % 360.0
    assert abs(angle_diff_deg(heading, want_heading)) < 1.0, f"heading {heading} deg, expected {want_heading}"
    assert abs(e_roll - math.degrees(roll)) < 1.0, f"roll {e_roll} deg, expected {math.degrees(roll)}"
    assert abs(e_pitch - math.degrees(pitch)) < 1.0, f"pitch {e_pitch} deg, expected {math.degrees(pitch)}"

    sw, bl, accel_id, mag_id, gyro_id = bno.get_revision()
    assert (accel_id, mag_id, gyro_id) == (0xFB, 0x32, 0x0F), f"sensor ids {accel_id:#x} {mag_id:#x} {gyro_id:#x}"
    assert sw == 0x0311, f"software revision {sw:#x}"

    status, self_test, error = bno.get_system_status(run_self_test=True)
    assert self_test == 0x0F, f"self-test result {self_test:#x}"
    assert error == 0, f"SYS_ERR {error}"
    assert status == 5, f"SYS_STATUS {status}, expected 5 (fusion running)"

    gx, gy, gz = bno.read_gravity()
    assert abs(math.sqrt(gx * gx + gy * gy + gz * gz) - 9.81) < 0.2, f"gravity {(gx, gy, gz)}"

    cal = bno.get_calibration_status()
    assert all(0 <= c <= 3 for c in cal), f"calibration status {cal}"

    print(
        f"PASS adafruit-bno055 on {port}: quaternion (w,x,y,z)=({w:.4f},{x:.4f},{y:.4f},{z:.4f}) "
        f"expected ({want[0]:.4f},{want[1]:.4f},{want[2]:.4f},{want[3]:.4f}); heading {heading:.2f} deg; "
        f"calibration {cal}"
    )


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--port", help="pty slave path of a running emulator")
    ap.add_argument("--yaw-rad", type=float, default=0.6)
    ap.add_argument("--pitch-rad", type=float, default=0.1)
    ap.add_argument("--roll-rad", type=float, default=-0.2)
    args = ap.parse_args()

    child = None
    port = args.port
    if port is None:
        child = subprocess.Popen(
            ["cargo", "run", "-q", "-p", "bno055", "--example", "emulator_pty", "--",
             "--yaw-rad", str(args.yaw_rad), "--pitch-rad", str(args.pitch_rad), "--roll-rad", str(args.roll_rad)],
            stdout=subprocess.PIPE, text=True)
        line = child.stdout.readline().strip()
        if not line.startswith("PTY "):
            child.kill()
            sys.exit(f"emulator_pty printed {line!r}, expected 'PTY <path>'")
        port = line[4:]
    try:
        check(port, args.yaw_rad, args.pitch_rad, args.roll_rad)
    except AssertionError as e:
        print(f"FAIL: {e}", file=sys.stderr)
        sys.exit(1)
    finally:
        if child is not None:
            child.kill()
            child.wait()


if __name__ == "__main__":
    main()
