# Starts a throwaway S3 server for the tests (source this file, then `s3_start`): moto's
# server mode from the project's venv (`make venv` installs it) on a free port of the
# loopback, with one bucket. `s3_stop` stops it. Exports the standard AWS variables hausr
# reads (endpoint, keys, region, plain HTTP) and HAUSR_TEST_S3_URL, the bucket's s3:// URL.
#
# Clients reach moto through a TCP front (`tcp_front.py`) on S3_PROXY_PORT, the endpoint's
# port: `s3_pause` stops the front (an outage: connections refused, open ones cut) and
# `s3_resume` starts it again on the same port. Stopping moto itself would lose the bucket's
# contents, which it keeps in memory; a real S3 outage loses nothing.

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
  S3_PROXY_PORT=$(s3_free_port)
  export S3_DIR S3_PORT S3_PROXY_PORT
  s3_resume || { s3_stop; return 1; }
  export AWS_ACCESS_KEY_ID=hausr-test AWS_SECRET_ACCESS_KEY=hausr-test-secret AWS_REGION=us-east-1
  export AWS_ENDPOINT_URL="http://127.0.0.1:$S3_PROXY_PORT" AWS_ALLOW_HTTP=true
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

# Starts the front on S3_PROXY_PORT (again, after `s3_pause`), waiting until it listens.
s3_resume() {
  python3 "$(dirname "${BASH_SOURCE[0]}")/tcp_front.py" "$S3_PROXY_PORT" "$S3_PORT" \
    >>"$S3_DIR/front.log" 2>&1 &
  echo $! >"$S3_DIR/front.pid"
  local tries=0
  until python3 -c 'import socket, sys; socket.create_connection(("127.0.0.1", int(sys.argv[1])), 1).close()' "$S3_PROXY_PORT" 2>/dev/null; do
    tries=$((tries + 1))
    [ "$tries" -lt 100 ] || { echo "the S3 front did not start:" >&2; cat "$S3_DIR/front.log" >&2; return 1; }
    sleep 0.1
  done
}

# Stops the front: clients of the endpoint get refused connections until `s3_resume`.
s3_pause() {
  [ -f "$S3_DIR/front.pid" ] || return 0
  local pid
  pid=$(cat "$S3_DIR/front.pid")
  kill "$pid" 2>/dev/null || true
  while kill -0 "$pid" 2>/dev/null; do sleep 0.05; done
  rm -f "$S3_DIR/front.pid"
}

s3_stop() {
  [ -n "${S3_DIR:-}" ] && s3_pause
  if [ -n "${S3_PID:-}" ]; then
    kill "$S3_PID" 2>/dev/null || true
    wait "$S3_PID" 2>/dev/null || true
    S3_PID=
  fi
  [ -n "${S3_DIR:-}" ] && rm -rf "$S3_DIR"
  S3_DIR=
}
