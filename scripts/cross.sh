#!/usr/bin/env bash
# Cross-builds radarmap for the Raspberry Pi (aarch64: Pi 3B+/4/5 on 64-bit Pi OS; armv7: 32-bit Pi OS),
# then runs the decoder, grid and estimator test binaries under qemu-aarch64.
# Prints a line starting with "SKIPPED cross-build:" instead of failing when a target's std or a cross
# compiler cannot be had on this machine.
set -uo pipefail
cd "$(dirname "$0")/.."

skip() { echo "SKIPPED cross-build: $*"; exit 0; }

command -v aarch64-linux-gnu-gcc >/dev/null || skip "aarch64-linux-gnu-gcc not installed"
command -v arm-linux-gnueabihf-gcc >/dev/null || skip "arm-linux-gnueabihf-gcc not installed"
rustup target add aarch64-unknown-linux-gnu armv7-unknown-linux-gnueabihf >/dev/null 2>&1 \
    || skip "rustup could not download the aarch64/armv7 standard libraries"

set -e
export CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_LINKER=aarch64-linux-gnu-gcc
export CC_aarch64_unknown_linux_gnu=aarch64-linux-gnu-gcc
export CARGO_TARGET_ARMV7_UNKNOWN_LINUX_GNUEABIHF_LINKER=arm-linux-gnueabihf-gcc
export CC_armv7_unknown_linux_gnueabihf=arm-linux-gnueabihf-gcc

# CROSS_JOBS=1 on a busy or small machine (the release build of the workspace is heavy).
jobs=()
[ -n "${CROSS_JOBS:-}" ] && jobs=(-j "$CROSS_JOBS")
target_dir="${CARGO_TARGET_DIR:-target}"

for t in aarch64-unknown-linux-gnu armv7-unknown-linux-gnueabihf; do
    echo "-- cargo build --release --target $t -p radarmap"
    cargo build --release --locked "${jobs[@]}" --target "$t" -p radarmap
    bin="$target_dir/$t/release/radarmap"
    case "$t" in
        aarch64-*) strip_tool=aarch64-linux-gnu-strip ;;
        armv7-*) strip_tool=arm-linux-gnueabihf-strip ;;
    esac
    "$strip_tool" -o "$bin.stripped" "$bin"
    echo "binary size $t: $(stat -c %s "$bin") bytes ($(stat -c %s "$bin.stripped") stripped)"
done

if command -v qemu-aarch64 >/dev/null; then
    export CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_RUNNER="qemu-aarch64 -L /usr/aarch64-linux-gnu"
    echo "-- decoder, grid and estimator tests under qemu-aarch64"
    cargo test --release --locked "${jobs[@]}" --target aarch64-unknown-linux-gnu -p awr1843 -p ogm -p ekf --lib
else
    echo "SKIPPED cross-test: qemu-aarch64 not installed"
fi
