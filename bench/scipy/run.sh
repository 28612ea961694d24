#!/usr/bin/env bash
# Compares this crate's assignment with scipy's linear_sum_assignment on identical Euclidean
# instances (issue 7). Usage, from the repository root: bash bench/scipy/run.sh [N ...]
# (default N = 1000 4000 10000). Needs python3 with venv and access to PyPI.
set -euo pipefail
root="$(cd "$(dirname "$0")/../.." && pwd)"
cd "$root"
venv="target/scipy-venv"
instances="target/scipy-instances"
if [ ! -x "$venv/bin/python" ]; then
    python3 -m venv "$venv"
    "$venv/bin/pip" install --quiet --disable-pip-version-check scipy numpy
fi
cargo run --release --example write_instances -- "$instances" "$@"
"$venv/bin/python" bench/scipy/compare.py "$instances"
