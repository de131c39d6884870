#!/usr/bin/env bash
# The tests that need real servers: starts a throwaway PostgreSQL (initdb + pg_ctl on a
# temporary directory and a free port) and an S3 server (moto, from the venv, behind a front
# that can be stopped), runs the store's tests on them (`store::` in tests/integration/) and the cluster
# test (`cluster::`) (one API server, two `hausr worker` processes, each with its own data dir, sharing
# only PostgreSQL and S3; a worker SIGKILLed mid-training; two /act replicas; the PostgreSQL
# server, then the S3 server, stopped and started again under a running job), then stops
# both servers whatever happened. The tests reach the servers through tests/common/servers.rs.
# `make test` runs this beside its other suites (tests/suites.sh).
set -euo pipefail
cd "$(dirname "$0")/.."
source tests/scripts/postgres.sh
source tests/scripts/s3.sh
source tests/scripts/binaries.sh
binaries
trap 's3_stop; pg_stop' EXIT
pg_start
s3_start
export HAUSR_REQUIRE_SERVERS=1
started=$SECONDS
"$INTEGRATION_BIN" store::
"$INTEGRATION_BIN" --nocapture --test-threads 1 cluster::
echo "cluster tests: $((SECONDS - started)) s"
