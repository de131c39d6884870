#!/usr/bin/env bash
# The Python client's tests (clients/python, pytest) against a real `hausr serve`, which
# clients/python/tests/conftest.py starts on a free port in a fresh data dir, the way
# tests/schemathesis.sh does. Run by `make test` after the Rust tests.
#
# Environment: VENV (default .venv), HAUSR_BIN (a built binary; default: the one
# `cargo test --no-run` builds, the same one cargo test just used), PYTEST_ARGS.
set -euo pipefail
cd "$(dirname "$0")/.."

VENV=${VENV:-.venv}
PY="$VENV/bin/python"
"$PY" -c 'import hausr_client, pytest' 2>/dev/null || {
  echo "hausr-client or pytest is not installed in $VENV (make venv installs both)"; exit 1; }

if [ -z "${HAUSR_BIN:-}" ]; then
  HAUSR_BIN=$(cargo test ${CARGO_TEST_FLAGS:-} --no-run --quiet --message-format=json-render-diagnostics | "$PY" -c '
import json, sys
for line in sys.stdin:
    message = json.loads(line)
    target = message.get("target", {})
    if message.get("reason") == "compiler-artifact" and target.get("name") == "hausr" \
            and "bin" in target.get("kind", []) and message.get("executable") \
            and not message.get("profile", {}).get("test"):
        print(message["executable"])
')
fi
[ -x "$HAUSR_BIN" ] || { echo "no hausr binary (got '$HAUSR_BIN')"; exit 1; }
export HAUSR_BIN
exec "$PY" -m pytest -q clients/python/tests ${PYTEST_ARGS:-}
