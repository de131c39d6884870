# Starts a throwaway S3 server for the tests (source this file, then `s3_start`): moto's
# server mode from the project's venv (`make venv` installs it) on a free port of the
# loopback, with one bucket. `s3_stop` stops it. Exports the standard AWS variables hausr
# reads (endpoint, keys, region, plain HTTP) and HAUSR_TEST_S3_URL, the bucket's s3:// URL.

S3_VENV=${VENV:-.venv}
S3_BUCKET=hausr-test

s3_free_port() {
  python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])'
}

s3_start() {
  [ -x "$S3_VENV/bin/moto_server" ] || { echo "moto is not installed in $S3_VENV (make venv)" >&2; return 1; }
  S3_DIR=$(mktemp -d /tmp/hausr-s3.XXXXXX)
  S3_PORT=$(s3_free_port)
  "$S3_VENV/bin/moto_server" -H 127.0.0.1 -p "$S3_PORT" >"$S3_DIR/server.log" 2>&1 &
  S3_PID=$!
  export AWS_ACCESS_KEY_ID=hausr-test AWS_SECRET_ACCESS_KEY=hausr-test-secret AWS_REGION=us-east-1
  export AWS_ENDPOINT_URL="http://127.0.0.1:$S3_PORT" AWS_ALLOW_HTTP=true
  # The bucket, once the server answers (boto3 comes with moto).
  local tries=0
  until "$S3_VENV/bin/python" - "$S3_BUCKET" >/dev/null 2>&1 <<'PY'
import os, sys, boto3
boto3.client("s3", endpoint_url=os.environ["AWS_ENDPOINT_URL"]).create_bucket(Bucket=sys.argv[1])
PY
  do
    tries=$((tries + 1))
    if [ "$tries" -ge 100 ] || ! kill -0 "$S3_PID" 2>/dev/null; then
      echo "the S3 server did not start:" >&2; cat "$S3_DIR/server.log" >&2; s3_stop; return 1
    fi
    sleep 0.2
  done
  export HAUSR_TEST_S3_URL="s3://$S3_BUCKET"
  echo "S3 (moto) on $AWS_ENDPOINT_URL, bucket $S3_BUCKET ($S3_DIR)"
}

s3_stop() {
  if [ -n "${S3_PID:-}" ]; then
    kill "$S3_PID" 2>/dev/null || true
    wait "$S3_PID" 2>/dev/null || true
    S3_PID=
  fi
  [ -n "${S3_DIR:-}" ] && rm -rf "$S3_DIR"
  S3_DIR=
}
