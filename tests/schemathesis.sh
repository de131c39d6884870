#!/usr/bin/env bash
# Fuzzes a live `hausr serve` against openapi.yaml with schemathesis (`make schemathesis`; run
# by `make test` beside its other suites, tests/suites.sh). Fails when schemathesis finds a
# problem (a 5xx, a response the spec does not describe, a valid request refused or an invalid
# one accepted) or when the server is not healthy after the run.
#
# The server first runs one worker to make real data in a fresh data dir: the demo scene, an
# uploaded scene with goals by state and by image, a pretrain, a train, an evaluation and a
# failed job. It is then restarted with no workers, so that fuzzed jobs are only queued:
# schemathesis submits configs of every size, and running them would starve the fuzzing of
# the two cores. The ids made are handed to schemathesis as dictionaries
# (tests/schemathesis.toml says how they are used).
#
# Environment: VENV (default .venv), HAUSR_BIN (a built binary; default: the one
# `cargo test --no-run` builds, tests/scripts/binaries.sh), ST_MAX_EXAMPLES (default
# 25), ST_SEED (default random; a failure prints the seed to rerun it with), ST_ARGS (more
# `schemathesis run` arguments, e.g. `--include-operation-id getJob --report har`), ST (the
# schemathesis command; default: the venv's).
set -euo pipefail
cd "$(dirname "$0")/.."

VENV=${VENV:-.venv}
ST_VERSION=4.32.5
ST_MAX_EXAMPLES=${ST_MAX_EXAMPLES:-25}
PY="$VENV/bin/python"
ST=${ST:-"$VENV/bin/schemathesis"}

# Pinned: its command line and configuration changed between releases.
if ! "$ST" --version 2>/dev/null | grep -qF "$ST_VERSION"; then
  echo "installing schemathesis $ST_VERSION into $VENV"
  "$VENV/bin/pip" install --quiet --disable-pip-version-check "schemathesis==$ST_VERSION"
fi

source tests/scripts/binaries.sh
binaries
started=$SECONDS

work=$(mktemp -d)
server_pid=""
stop_server() {
  if [ -n "$server_pid" ]; then
    kill -TERM "$server_pid" 2>/dev/null || true
    wait "$server_pid" 2>/dev/null || true
    server_pid=""
  fi
}
cleanup() {
  stop_server
  rm -rf "$work"
}
trap cleanup EXIT

# start_server WORKERS LOG: starts the server on a free port and sets URL.
start_server() {
  : >"$work/$2"
  "$HAUSR_BIN" serve --addr 127.0.0.1:0 --data-dir "$work/data" --workers "$1" \
    --static-dir "$work/no-static" >"$work/$2" 2>&1 &
  server_pid=$!
  for _ in $(seq 600); do
    URL=$(sed -n 's/^hausr listening on //p' "$work/$2" | head -n 1)
    if [ -n "$URL" ]; then return 0; fi
    if ! kill -0 "$server_pid" 2>/dev/null; then break; fi
    sleep 0.1
  done
  echo "the server did not start:"; cat "$work/$2"; exit 1
}

# api METHOD PATH [curl arguments]: the response body; fails on an error status.
api() {
  local method=$1 path=$2
  shift 2
  curl -sS --fail-with-body --max-time 60 -X "$method" "$@" "$URL$path"
}
post_json() { api POST "$1" -H 'content-type: application/json' -d "$2"; }
field() { "$PY" -c 'import json, sys; print(json.load(sys.stdin)[sys.argv[1]])' "$1"; }

# wait_job ID: waits for the job to end; prints its final status.
wait_job() {
  for _ in $(seq 1200); do
    local status
    status=$(api GET "/jobs/$1" | field status)
    case $status in succeeded|failed|cancelled) echo "$status"; return 0 ;; esac
    sleep 0.1
  done
  echo "job $1 did not end" >&2; return 1
}

# run_job BODY EXPECTED: queues a job, waits for it, checks how it ended; prints its id.
run_job() {
  local id status
  id=$(post_json /jobs "$1" | field id)
  status=$(wait_job "$id")
  if [ "$status" != "$2" ]; then
    echo "job $1 ended $status, not $2:" >&2; api GET "/jobs/$id" >&2; exit 1
  fi
  echo "$id"
}

echo "== making data to fuzz with"
start_server 1 seed.log
net='"net": {"channels": [8, 16, 16], "feature_dim": 32, "fusion_dim": 64, "hidden_dim": 32}'
fast='"agents": 4, "device": "cpu", "threads": 2'
demo=$(api GET /scenes | "$PY" -c 'import json, sys; print(json.load(sys.stdin)["scenes"][0]["id"])')
"$HAUSR_BIN" scene generate --layout tiny --width 64 --height 48 -o "$work/tiny.zip" >/dev/null
scene=$(api POST /scenes -H 'content-type: application/zip' --data-binary "@$work/tiny.zip" | field id)
goal_a=$(post_json "/scenes/$scene/goals" '{"state": 3}' | field id)
goal_b=$(post_json "/scenes/$scene/goals" '{"state": 10}' | field id)
api GET "/scenes/$scene/states/17/view" -o "$work/view.png"
goal_c=$(api POST "/scenes/$scene/goals" -H 'content-type: image/png' --data-binary "@$work/view.png" | field id)
pretrain=$(run_job "{\"kind\": \"pretrain\", \"scene\": \"$scene\", \"config\": {\"steps\": 200, \"batch_size\": 32, \"resolution\": 36, \"report_every\": 100, $fast, $net}}" succeeded)
pretrained=$(api GET "/jobs/$pretrain" | field output_checkpoint)
train=$(run_job "{\"kind\": \"train\", \"checkpoint\": \"$pretrained\", \"config\": {\"steps\": 320, \"report_every\": 160, \"checkpoint_every\": 160, \"epochs\": 1, $fast}}" succeeded)
trained=$(api GET "/jobs/$train" | field output_checkpoint)
evaluate=$(run_job "{\"kind\": \"evaluate\", \"checkpoint\": \"$trained\", \"config\": {\"episodes\": 2, \"max_steps\": 20, $fast}}" succeeded)
# Where there is no CUDA (CI), a job that fails as it starts: a job row with an error.
failed=$(post_json /jobs "{\"kind\": \"evaluate\", \"checkpoint\": \"$trained\", \"config\": {\"device\": \"cuda\", \"episodes\": 1, \"max_steps\": 5}}" | field id)
wait_job "$failed" >/dev/null
stop_server

start_server 0 fuzz.log
queued=$(post_json /jobs "{\"kind\": \"pretrain\", \"scene\": \"$demo\", \"goals\": [5], \"config\": {\"resolution\": 36, $net}}" | field id)
cancelled=$(post_json /jobs "{\"kind\": \"finetune\", \"checkpoint\": \"$trained\", \"goals\": [\"$goal_c\"]}" | field id)
api POST "/jobs/$cancelled/cancel" >/dev/null
echo "data made in $((SECONDS - started)) s; fuzzing $URL"

config="$work/schemathesis.toml"
quote() { printf '"%s", ' "$@" | sed 's/, $//'; }
{
  cat tests/schemathesis.toml
  echo
  echo "[dictionaries]"
  echo "scenes = { values = [$(quote "$demo" "$scene")] }"
  echo "goals = { values = [$(quote "$goal_a" "$goal_b" "$goal_c")] }"
  echo "checkpoints = { values = [$(quote "$pretrained" "$trained")] }"
  echo "jobs = { values = [$(quote "$pretrain" "$train" "$evaluate" "$failed" "$queued" "$cancelled")] }"
} >"$config"

seed_args=()
if [ -n "${ST_SEED:-}" ]; then seed_args=(--seed "$ST_SEED"); fi
# The outer timeout is a guard against a hung run; a normal one takes well under a minute.
# Hypothesis keeps caches in .hypothesis/ under the current directory unless told otherwise.
fuzz() {
  NO_COLOR=1 HYPOTHESIS_STORAGE_DIRECTORY="$work/hypothesis" timeout 300 "$ST" --config-file "$config" run openapi.yaml \
    --url "$URL" \
    --checks all \
    --max-examples "$ST_MAX_EXAMPLES" \
    --workers 2 \
    --request-timeout 20 \
    --no-color \
    "${seed_args[@]}" ${ST_ARGS:-} 2>&1 | tee "$work/schemathesis.out"
  return "${PIPESTATUS[0]}"
}
status=0
fuzz || status=$?
# CPython 3.11 before 3.11.8 can raise a spurious SystemError in ast.parse from threads
# (CPython gh-106905), which kills schemathesis's own case generation: that crash alone, and
# no finding, earns one more run.
if [ "$status" != 0 ] && grep -q "AST constructor recursion depth mismatch" "$work/schemathesis.out" \
  && ! grep -q "= FAILURES =" "$work/schemathesis.out"; then
  echo "schemathesis crashed inside CPython's ast module (gh-106905): running it once more"
  status=0
  fuzz || status=$?
fi

if ! curl -fsS --max-time 10 "$URL/healthz" >/dev/null; then
  echo "the server is not healthy after the fuzzing:"; tail -n 50 "$work/fuzz.log"; status=1
fi
if grep -q "panicked" "$work/fuzz.log"; then
  echo "the server panicked:"; grep -A5 "panicked" "$work/fuzz.log"; status=1
fi
stop_server
echo "schemathesis: exit $status, $((SECONDS - started)) s with the server"
exit "$status"
