#!/usr/bin/env bash
# The whole test suite, as CI runs it: formatting, lints, Rust tests, Python tests.
#
#   scripts/test.sh            # everything
#   scripts/test.sh --rust     # Rust only (no Python venv needed for the pure-Rust crates)
#
# Sets up the Python venv first when it is missing (scripts/setup_python.sh, idempotent).
# Tests run in the dev profile (dependencies at opt-level 3, see Cargo.toml); one profile for
# every test build, so the artifacts are shared.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
RUST_ONLY=0
for arg in "$@"; do
  case "$arg" in
    --rust) RUST_ONLY=1 ;;
    -h|--help) sed -n 2,9p "$0"; exit 0 ;;
    *) echo "test.sh: unknown argument $arg (try --help)" >&2; exit 2 ;;
  esac
done
step() { echo; echo "==> $* [$(date +%H:%M:%S)]"; }

if [ "$RUST_ONLY" = 0 ]; then
  step "python environment"
  scripts/setup_python.sh
fi

step "cargo fmt --check"
cargo fmt --all -- --check

step "cargo clippy"
cargo clippy --workspace --all-targets --locked -- -D warnings

step "cargo test"
cargo test --workspace --locked

if [ "$RUST_ONLY" = 0 ]; then
  step "pytest"
  cargo build -q --locked -p heetr-data --example write_fixture
  TARGET="${CARGO_TARGET_DIR:-$ROOT/target}"
  HEETR_FIXTURE_WRITER="$TARGET/debug/examples/write_fixture" \
    "$ROOT/.venv/bin/python" -m pytest -q python/tests
fi
step "all tests passed"
