#!/usr/bin/env bash
# Sets up a fresh clone: .venv with the project and its test tools, and a C compiler for the
# fixed-point header test (Debian's gcc, installed when missing and apt is usable).
set -euo pipefail
cd "$(dirname "$0")/.."
python3 -m venv .venv
.venv/bin/pip install -q -e '.[dev]'
if ! command -v gcc >/dev/null 2>&1; then
    if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
        apt-get update -qq && apt-get install -y -qq gcc >/dev/null
    else
        echo "setup: no C compiler and no root apt-get: the C header test will be skipped" >&2
    fi
fi
