#!/usr/bin/env bash
# Set up (libllvm19, .venv, mitremesh[dev,largesteps,ray,docs,asset], chromium, gltf-validator)
# and run the whole test suite on the CPU (Mitsuba variant llvm_ad_rgb), slow tests included (the strict docs build and
# the wheel/sdist install among them), after ruff lint and format checks.
# Extra arguments go to pytest: scripts/test.sh -m "not slow" is the quick run for the
# edit-test loop (1.4 min on 2 cores; the full run 2.5 min), scripts/test.sh tests/test_docs.py -x one file.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
source "$ROOT/scripts/setup.sh" dev,largesteps,ray,docs,asset
cd "$ROOT"
# Headless Chromium for the HTML-report screenshot test (skipped with a message without it).
if ! command -v chromium >/dev/null 2>&1 && [ "$(id -u)" -eq 0 ] && command -v apt-get >/dev/null; then
  echo "[test] installing Debian's chromium for the report screenshot test (apt-get)"
  (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium) \
    || echo "[test] chromium could not be installed; the screenshot test will be skipped"
fi
# The Khronos glTF validator for the export-asset GLB test (skipped with a message without it).
if command -v npm >/dev/null 2>&1 && [ ! -f "$VENV/node/node_modules/gltf-validator/package.json" ]; then
  echo "[test] installing the Khronos glTF validator into $VENV/node (npm)"
  npm install --silent --no-audit --no-fund --prefix "$VENV/node" gltf-validator@2.0.0-dev.3.10 \
    || echo "[test] gltf-validator could not be installed; the validator test will be skipped"
fi
echo "[test] ruff check + format check"
ruff check mitremesh tests scripts
ruff format --check mitremesh tests scripts
# One pytest worker per core (pytest-xdist), a test file's tests in one worker (module
# fixtures and generated scenes are built once per file); PYTEST_WORKERS=0 runs in-process.
echo "[test] pytest"
HYPOTHESIS_PROFILE="${HYPOTHESIS_PROFILE:-ci}" python -m pytest -q \
  -n "${PYTEST_WORKERS:-auto}" --dist loadfile "$@"
