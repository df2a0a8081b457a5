#!/usr/bin/env bash
# The bindings' tests (part of the README's test command, so CI runs them): lint and test the C
# ABI crate (header in sync with the code, null pointers, the sample's poses), build its shared
# library, then install the Python package into a fresh venv and run pytest, which also builds
# and runs the C example with plain `cc` and compares both with the CLI on the shipped sample.
# Run from the repository root after `cargo test --features cli` (it reuses that build: the
# CLI binary and the dev-profile dependencies).
set -euo pipefail
cd "$(dirname "$0")/.."
cargo clippy -p unipose9d-capi -p unipose9d-python --all-targets -- -D warnings
cargo test -p unipose9d-capi
cargo build -p unipose9d-capi
cargo build --features cli --bin unipose9d
venv="${UNIPOSE9D_VENV:-target/bindings-venv}"
python3 -m venv --clear "$venv"
venv="$(cd "$venv" && pwd)"
"$venv/bin/python" -m pip install -q --upgrade pip
"$venv/bin/python" -m pip install -q maturin numpy pytest
# The dev profile reuses the dependencies `cargo test` compiled (a user's `pip install ./python`
# builds the optimised release profile).
PATH="$venv/bin:$PATH" MATURIN_PEP517_ARGS="--profile dev" "$venv/bin/python" -m pip install -q --no-build-isolation ./python
export UNIPOSE9D_CLI="$PWD/target/debug/unipose9d" UNIPOSE9D_CAPI_DIR="$PWD/target/debug"
set +e
"$venv/bin/python" -m pytest -q python/tests
rc=$?
set -e
# pytest exits 5 when it collected no tests: that is a failure here, not a pass.
if [ "$rc" -eq 5 ]; then echo "pytest collected no tests" >&2; exit 1; fi
exit "$rc"
