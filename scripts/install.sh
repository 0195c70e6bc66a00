#!/usr/bin/env bash
# Install everything shadowcarve needs on Debian/Ubuntu: the system libLLVM that
# Dr.Jit's CPU backend loads (LLVM >= 17; Debian's default LLVM 15 aborts on
# fmaximum), then the package and its test dependencies into the current Python
# (activate a virtual environment first where the system Python refuses pip).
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
"$PY" -m pip install --quiet --upgrade pip
"$PY" -m pip install --quiet -e ".[dev]"
echo "install.sh: done; try: shadowcarve synth scenes/bunny.xml"
