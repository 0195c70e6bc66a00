#!/usr/bin/env bash
# Install everything shadowcarve needs on Debian/Ubuntu: the system libLLVM that
# Dr.Jit's CPU backend loads (LLVM >= 17; Debian's default LLVM 15 aborts on
# fmaximum), then the package and its test dependencies into the current Python, or into
# ./.venv where that Python is the system's and refuses pip (PEP 668).
set -euo pipefail
cd "$(dirname "$0")/.."
SUDO=""
if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi
if command -v apt-get >/dev/null 2>&1; then
    $SUDO apt-get update -qq
    $SUDO env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libllvm19
else
    echo "install.sh: no apt-get here; install LLVM >= 17 yourself and set DRJIT_LIBLLVM_PATH" >&2
fi
PY="$(command -v python || command -v python3)"
# A distribution's own Python outside a virtual environment refuses pip (PEP 668): install
# into ./.venv instead of failing, and say how to use it.
if "$PY" - <<'CHECK'
import os, sys, sysconfig
managed = os.path.exists(os.path.join(sysconfig.get_path("stdlib"), "EXTERNALLY-MANAGED"))
sys.exit(0 if managed and sys.prefix == sys.base_prefix else 1)
CHECK
then
    echo "install.sh: $PY is managed by the system (PEP 668); installing into ./.venv" >&2
    "$PY" -m venv .venv
    PY="$PWD/.venv/bin/python"
    ACTIVATE="source .venv/bin/activate"
fi
"$PY" -m pip install --quiet --upgrade pip
"$PY" -m pip install --quiet -e ".[dev]"
if [ -n "${ACTIVATE:-}" ]; then
    echo "install.sh: done; first run: $ACTIVATE" >&2
else
    echo "install.sh: done; try: shadowcarve fit scenes/bunny.xml"
fi
