#!/usr/bin/env bash
# Compares this crate's assignment with scipy's linear_sum_assignment on identical instances of
# every family in src/core/assignment/families.rs (issues 7 and 22). Usage, from the repository
# root: bash bench/scipy/run.sh [N ...] (default N = 100 1000 4000 10000). Needs python3 with
# venv and access to PyPI. CARGO_PROFILE (default release) picks the build profile;
# SCIPY_UP_TO=N leaves scipy out above N points (minutes per instance at 10,000).
set -euo pipefail
root="$(cd "$(dirname "$0")/../.." && pwd)"
cd "$root"
venv="target/scipy-venv"
instances="target/scipy-instances"
if [ ! -x "$venv/bin/python" ]; then
    python3 -m venv "$venv"
    "$venv/bin/pip" install --quiet --disable-pip-version-check scipy numpy
fi
cargo run --profile "${CARGO_PROFILE:-release}" --example write_instances -- "$instances" "$@"
"$venv/bin/python" bench/scipy/compare.py "$instances" --markdown \
    ${SCIPY_UP_TO:+--scipy-up-to "$SCIPY_UP_TO"}
