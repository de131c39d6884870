#!/usr/bin/env bash
# `make test` after the build: every suite against the binaries `cargo test` built, two at a
# time on two cores. The suites are independent processes (every server listens on port 0 or
# a free port, every data dir is a fresh temporary one), so they can run side by side:
#   unit           no import circle between src/'s files and the layers of docs/architecture.md
#                  kept (tests/scripts/import_cycles.py), the README's figures in the docs
#                  sections it cites (tests/scripts/readme_figures.py), then the unit tests in
#                  src/ (`cargo test --lib --bins`, and `--doc`)
#   integration    tests/integration/ (the API, /act, scenes, captures, the browser, …)
#   training       tests/training/ (seeded training runs, one at a time)
#   golden         tests/golden.rs (the update's arithmetic, kernels pinned to AVX2)
#   encoder        tests/encoder.rs (the pretrained encoder; it hides the encoder's file
#                  through an environment variable, so it has a process of its own)
#   readme         the README's curl session (tests/integration/readme.rs, ignored otherwise)
#   schemathesis   tests/schemathesis.sh
#   cluster        tests/cluster.sh (PostgreSQL and S3)
#   python-client  tests/python_client.sh
# Each suite's output goes to its own log ($SUITE_LOGS/NAME.log, default target/suites/); a
# line says when each starts and ends, a failed suite's log is printed when it ends, and the
# exit status is non-zero when any failed. The test binaries run directly, not through
# `cargo test`, which holds cargo's build-directory lock for its whole run: only `unit` runs
# cargo, and nothing else here does once the binaries are found.
#
# Environment: SUITES (which, in the order they start; default all, longest first),
# SUITE_JOBS (how many at once; default 2), VENV, CARGO_TEST_FLAGS.
set -uo pipefail
cd "$(dirname "$0")/.."
source tests/scripts/binaries.sh
binaries || exit 1

SUITES=${SUITES:-integration training readme python-client cluster unit schemathesis golden encoder}
JOBS=${SUITE_JOBS:-2}
LOGS=${SUITE_LOGS:-target/suites}
rm -rf "$LOGS"
mkdir -p "$LOGS"

suite() {
  case $1 in
    unit) python3 tests/scripts/import_cycles.py && python3 tests/scripts/readme_figures.py && cargo test ${CARGO_TEST_FLAGS:-} --lib --bins && cargo test ${CARGO_TEST_FLAGS:-} --doc ;;
    integration) "$INTEGRATION_BIN" ;;
    training) "$TRAINING_BIN" ;;
    golden) "$GOLDEN_BIN" ;;
    encoder) "$ENCODER_BIN" ;;
    readme) "$INTEGRATION_BIN" --ignored --exact readme::the_readme_session_runs_as_written --nocapture ;;
    schemathesis) bash tests/schemathesis.sh ;;
    cluster) bash tests/cluster.sh ;;
    python-client) bash tests/python_client.sh ;;
    *) echo "no suite named $1"; return 2 ;;
  esac
}

declare -A name_of=() started=()
failed=()
began=$SECONDS

# Waits for one suite to end and reports it.
reap() {
  local pid status name
  wait -n -p pid
  status=$?
  name=${name_of[$pid]}
  unset "name_of[$pid]"
  local took=$((SECONDS - ${started[$name]}))
  if [ "$status" = 0 ]; then
    echo "== $name: ok, $took s"
  else
    failed+=("$name")
    echo "== $name: FAILED (exit $status), $took s; the end of $LOGS/$name.log:"
    tail -n 400 "$LOGS/$name.log" | sed "s/^/$name| /"
    echo "== end of $name's log"
  fi
}

for name in $SUITES; do
  while [ "${#name_of[@]}" -ge "$JOBS" ]; do reap; done
  started[$name]=$SECONDS
  suite "$name" </dev/null >"$LOGS/$name.log" 2>&1 &
  name_of[$!]=$name
  echo "-- $name started (log: $LOGS/$name.log)"
done
while [ "${#name_of[@]}" -gt 0 ]; do reap; done

echo "suites: $((SECONDS - began)) s"
if [ "${#failed[@]}" -gt 0 ]; then
  echo "failed: ${failed[*]}"
  exit 1
fi
