#!/usr/bin/env bash
# Sets up a fresh clone: .venv with the project and its test tools (fatal if it fails), then the
# optional Debian packages the tests use when present: gcc (the generated fixed-point C step is
# compiled and checked bit-exact) and chromium (the headless-browser test of the web viewer);
# with --cross also gcc-arm-none-eabi (about 2.5 GB) and qemu-system-arm (75 MB) for the
# Cortex-M4 build and its run on an emulated Cortex-M4. An optional package that cannot be
# installed (no root, no apt, a dpkg lock, a failing mirror) costs one warning line naming the
# tests that will be skipped; the setup still succeeds.
set -euo pipefail
cd "$(dirname "$0")/.."
cross=0
for arg in "$@"; do
    case "$arg" in
        --cross) cross=1 ;;
        *) echo "setup: unknown option $arg (expected --cross)" >&2; exit 2 ;;
    esac
done

echo "setup: .venv and the project (pip install -e '.[dev]')" >&2
python3 -m venv .venv
.venv/bin/pip install -q -e '.[dev]'

# what each optional package is for: the tests skipped without it
skipped_without() {
    case "$1" in
        gcc) echo "the tests that compile the generated C step (tests/test_fixed_point.py, test_fixed_gains.py)" ;;
        chromium) echo "the web viewer's headless-browser test (tests/test_web_viewer.py)" ;;
        gcc-arm-none-eabi|qemu-system-arm) echo "the Cortex-M4 build and its run on QEMU (tests/test_fixed_point.py)" ;;
    esac
}
warn_skipped() {   # $1: the package, $2: why it is missing
    echo "setup: warning: $1 not installed ($2): $(skipped_without "$1") will be skipped" >&2
}

need=()
command -v gcc >/dev/null 2>&1 || need+=(gcc)
command -v chromium >/dev/null 2>&1 || command -v chromium-browser >/dev/null 2>&1 || need+=(chromium)
if [ "$cross" = 1 ]; then
    command -v arm-none-eabi-gcc >/dev/null 2>&1 || need+=(gcc-arm-none-eabi)
    command -v qemu-system-arm >/dev/null 2>&1 || need+=(qemu-system-arm)
fi
[ "${#need[@]}" -eq 0 ] && exit 0

if [ "$(id -u)" != 0 ] || ! command -v apt-get >/dev/null 2>&1; then
    for pkg in "${need[@]}"; do warn_skipped "$pkg" "installing it needs root and apt-get"; done
    exit 0
fi
echo "setup: optional Debian packages: ${need[*]}" >&2
apt_log=$(mktemp)
apt_get() {   # waits up to 2 min for a dpkg lock another apt holds; its output kept in $apt_log
    DEBIAN_FRONTEND=noninteractive apt-get -o DPkg::Lock::Timeout=120 -y -qq "$@" >"$apt_log" 2>&1
}
apt_get update || echo "setup: warning: apt-get update failed ($(tail -n 1 "$apt_log")); trying the package lists as they are" >&2
if ! apt_get install --no-install-recommends "${need[@]}"; then
    for pkg in "${need[@]}"; do      # one by one: one that fails does not take the others with it
        apt_get install --no-install-recommends "$pkg" \
            || warn_skipped "$pkg" "apt-get install failed: $(tail -n 1 "$apt_log")"
    done
fi
rm -f "$apt_log"
exit 0
