#!/usr/bin/env bash
# The test command: formatting, lints, and every test of the workspace.
# Usage: scripts/test.sh            (from anywhere; needs a Rust toolchain, python3 for the interop tests)
set -euo pipefail
cd "$(dirname "$0")/.."

echo "== cargo fmt --check"
cargo fmt --all --check

echo "== cargo clippy"
cargo clippy --workspace --all-targets --locked -- -D warnings

echo "== cargo test"
cargo test --workspace --locked
