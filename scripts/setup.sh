#!/usr/bin/env bash
# Idempotent set-up shared by scripts/demo.sh and scripts/test.sh:
#   1. installs the Debian package libllvm19 when no libLLVM >= 16 exists (drjit's LLVM
#      backend crashes with Debian's default libLLVM 14/15),
#   2. creates or reuses the virtual environment .venv (override with MITREMESH_VENV),
#   3. installs mitremesh into it (editable, with the dev extra when asked).
# Usage: source scripts/setup.sh [dev]
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="${MITREMESH_VENV:-$ROOT/.venv}"
EXTRA="${1:-}"

have_llvm() {
  for f in /usr/lib/x86_64-linux-gnu/libLLVM*.so* /usr/lib/aarch64-linux-gnu/libLLVM*.so* \
           /usr/lib/llvm-*/lib/libLLVM*.so* /usr/lib64/libLLVM*.so* /usr/local/lib/libLLVM*.so*; do
    [ -e "$f" ] || continue
    v=$(basename "$f" | sed -nE 's/^libLLVM[-.]?(so\.)?([0-9]+).*/\2/p')
    [ -z "$v" ] && v=$(echo "$f" | sed -nE 's#.*/llvm-([0-9]+)/.*#\1#p')
    if [ -n "$v" ] && [ "$v" -ge 16 ]; then return 0; fi
  done
  return 1
}

if [ -z "${DRJIT_LIBLLVM_PATH:-}" ] && ! have_llvm; then
  echo "[setup] no libLLVM >= 16 found: installing the Debian package libllvm19 (apt-get)"
  if [ "$(id -u)" -ne 0 ]; then SUDO=sudo; else SUDO=; fi
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq libllvm19
else
  echo "[setup] libLLVM >= 16 present"
fi

if [ ! -x "$VENV/bin/python" ]; then
  echo "[setup] creating virtual environment $VENV"
  python3 -m venv "$VENV"
fi
STAMP="$VENV/.mitremesh-installed${EXTRA:+-$EXTRA}"
if [ ! -f "$STAMP" ] || [ "$ROOT/pyproject.toml" -nt "$STAMP" ]; then
  echo "[setup] installing mitremesh${EXTRA:+[$EXTRA]} into $VENV (pip, a few minutes the first time)"
  "$VENV/bin/python" -m pip install -q --upgrade pip
  if [ -n "$EXTRA" ]; then
    "$VENV/bin/python" -m pip install -q -e "$ROOT[$EXTRA]"
  else
    "$VENV/bin/python" -m pip install -q -e "$ROOT"
  fi
  touch "$STAMP"
else
  echo "[setup] mitremesh already installed in $VENV"
fi
export PATH="$VENV/bin:$PATH"
