#!/usr/bin/env bash
# The project's tests: the Rust workspace, then the Python package.
#
# The Python tests run in a virtual environment under target/ (created on
# first use), with the package built from crates/hilbo-py by pip and
# maturin in the dev profile, which reuses the dependencies `cargo test`
# has just compiled; the journal test runs the `hilbo` binary of that build.
# PYTHON chooses the interpreter (default python3, 3.9 or later).
set -euo pipefail
cd "$(dirname "$0")/.."

cargo test --workspace

venv=target/python-venv
if [ ! -x "$venv/bin/python" ]; then
    "${PYTHON:-python3}" -m venv "$venv"
fi
# pip runs maturin from the environment (no build isolation: no second
# download of it per run).
export PATH="$PWD/$venv/bin:$PATH"
python -m pip install --quiet --disable-pip-version-check maturin pytest numpy pandas
MATURIN_PEP517_ARGS="--profile dev" python -m pip install --quiet \
    --disable-pip-version-check --no-build-isolation --force-reinstall --no-deps ./crates/hilbo-py
HILBO_BIN="$PWD/target/debug/hilbo" python -m pytest crates/hilbo-py/tests -q
