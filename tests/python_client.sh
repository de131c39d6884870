#!/usr/bin/env bash
# The Python client's tests (clients/python, pytest) against a real `hausr serve`, which
# clients/python/tests/conftest.py starts on a free port in a fresh data dir, the way
# tests/schemathesis.sh does. Run by `make test` beside its other suites
# (tests/suites.sh).
#
# Environment: VENV (default .venv), HAUSR_BIN (a built binary; default: the one
# `cargo test --no-run` builds, tests/scripts/binaries.sh), PYTEST_ARGS.
set -euo pipefail
cd "$(dirname "$0")/.."

VENV=${VENV:-.venv}
PY="$VENV/bin/python"
"$PY" -c 'import hausr_client, pytest' 2>/dev/null || {
  echo "hausr-client or pytest is not installed in $VENV (make venv installs both)"; exit 1; }

source tests/scripts/binaries.sh
binaries
export HAUSR_BIN
exec "$PY" -m pytest -q clients/python/tests ${PYTEST_ARGS:-}
