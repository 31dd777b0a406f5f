#!/usr/bin/env bash
# Set up (libllvm19, .venv, mitremesh) and run the main job on a generated default scene:
# make the scene, refine its coarse mesh, and write a report to ./out/demo (override: $1).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
source "$ROOT/scripts/setup.sh" largesteps
OUT="${1:-$ROOT/out/demo}"
echo "[demo] mitremesh demo --out $OUT"
mitremesh demo --out "$OUT"
