#!/usr/bin/env bash
# Set up (libllvm19, .venv, mitremesh[dev]) and run the whole test suite on the CPU
# (Mitsuba variant llvm_ad_rgb), slow tests included, then ruff.
# Extra arguments go to pytest, e.g. scripts/test.sh -m "not slow" -x
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
source "$ROOT/scripts/setup.sh" dev,largesteps
cd "$ROOT"
echo "[test] ruff check"
ruff check mitremesh tests scripts
echo "[test] pytest"
HYPOTHESIS_PROFILE="${HYPOTHESIS_PROFILE:-ci}" python -m pytest -q "$@"
