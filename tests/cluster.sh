#!/usr/bin/env bash
# The tests that need real servers: starts a throwaway PostgreSQL (initdb + pg_ctl on a
# temporary directory and a free port), runs the store's tests on it and the cluster test (one
# API server, two `hausr worker` processes, a worker SIGKILLed mid-training, two /act
# replicas), then stops the server whatever happened. `make test` runs this after `cargo test`.
set -euo pipefail
cd "$(dirname "$0")/.."
source tests/scripts/postgres.sh
trap pg_stop EXIT
pg_start
export HAUSR_REQUIRE_SERVERS=1
started=$SECONDS
cargo test ${CARGO_TEST_FLAGS:-} --lib store::
cargo test ${CARGO_TEST_FLAGS:-} --test cluster -- --nocapture --test-threads 1
echo "cluster tests: $((SECONDS - started)) s"
