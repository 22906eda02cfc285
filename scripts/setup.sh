#!/usr/bin/env bash
# Sets up a fresh clone: .venv with the project and its test tools, and a C compiler for the
# tests that compile the generated fixed-point C (Debian's gcc) and for the headless-browser
# test of the web viewer (Debian's chromium), installed when missing and apt is usable. With --cross also Debian's gcc-arm-none-eabi (about 2.5 GB) and qemu-system-arm
# (75 MB) for the Cortex-M4 build and its run on an emulated Cortex-M4.
set -euo pipefail
cd "$(dirname "$0")/.."
cross=0
for arg in "$@"; do
    case "$arg" in
        --cross) cross=1 ;;
        *) echo "setup: unknown option $arg (expected --cross)" >&2; exit 2 ;;
    esac
done
python3 -m venv .venv
.venv/bin/pip install -q -e '.[dev]'
need=()
command -v gcc >/dev/null 2>&1 || need+=(gcc)
# Debian's chromium: the headless-browser test of the web viewer (tests/test_web_viewer.py)
command -v chromium >/dev/null 2>&1 || need+=(chromium)
if [ "$cross" = 1 ]; then
    command -v arm-none-eabi-gcc >/dev/null 2>&1 || need+=(gcc-arm-none-eabi)
    command -v qemu-system-arm >/dev/null 2>&1 || need+=(qemu-system-arm)
fi
if [ "${#need[@]}" -gt 0 ]; then
    if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
        apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${need[@]}" >/dev/null
    else
        echo "setup: cannot install ${need[*]} (needs root and apt-get): the tests that need them will be skipped" >&2
    fi
fi
