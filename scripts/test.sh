#!/usr/bin/env bash
# The test suite as CI runs it (.ci/run, the README's test command): the tests not judged on the
# wall clock on two workers (pytest-xdist, one test file per worker: a module's shared rehearsal
# runs once), then the wall-clock ones (real time, signals, heartbeat timeouts; marker
# `wallclock`) alone, so that the other worker's load is not what they measure.
# Extra arguments go to both runs (e.g. -x, --junitxml is not: each run would overwrite it).
set -uo pipefail
cd "$(dirname "$0")/.."
.venv/bin/python -m pytest -q -n 2 --dist loadfile -m "not wallclock" "$@"
first=$?
.venv/bin/python -m pytest -q -p no:xdist -m wallclock "$@"
second=$?
[ "$second" = 5 ] && second=0          # 5: no test carried the marker
exit $(( first != 0 ? first : second ))
