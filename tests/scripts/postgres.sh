# Starts a throwaway PostgreSQL server for the tests (source this file, then `pg_start`).
# initdb + pg_ctl on a temporary directory and a free port; `pg_stop` stops it and removes the
# directory. Exports HAUSR_TEST_DATABASE_URL, and PG_BIN, PG_DIR and PG_PORT so that a test can
# take the server down and up again (`pg_pause`, `pg_resume` through `bash -c`). PostgreSQL
# refuses to run as root, so as root it runs as the `postgres` user the Debian package creates.

PG_BIN=${PG_BIN:-$(ls -d /usr/lib/postgresql/*/bin 2>/dev/null | sort -V | tail -1)}

pg_as() {
  if [ "$(id -u)" = 0 ]; then runuser -u postgres -- "$@"; else "$@"; fi
}

free_port() {
  python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])'
}

pg_start() {
  [ -x "$PG_BIN/initdb" ] || { echo "PostgreSQL is not installed (Debian package postgresql)" >&2; return 1; }
  PG_DIR=$(mktemp -d /tmp/hausr-pg.XXXXXX)
  [ "$(id -u)" = 0 ] && chown postgres "$PG_DIR"
  PG_PORT=$(free_port)
  pg_as "$PG_BIN/initdb" -D "$PG_DIR/data" -U hausr --auth=trust -E UTF8 >"$PG_DIR/initdb.log" 2>&1 \
    || { cat "$PG_DIR/initdb.log" >&2; return 1; }
  pg_resume || return 1
  export PG_BIN PG_DIR PG_PORT
  export HAUSR_TEST_DATABASE_URL="postgres://hausr@127.0.0.1:$PG_PORT/postgres"
  echo "PostgreSQL on $HAUSR_TEST_DATABASE_URL ($PG_DIR)"
}

# Starts the server on PG_DIR and PG_PORT (again, after `pg_pause`), waiting until it accepts
# connections.
pg_resume() {
  pg_as "$PG_BIN/pg_ctl" -D "$PG_DIR/data" -l "$PG_DIR/server.log" -w -t 60 \
    -o "-p $PG_PORT -k $PG_DIR -c listen_addresses=127.0.0.1 -c fsync=off -c max_connections=200" start >/dev/null \
    || { cat "$PG_DIR/server.log" >&2; return 1; }
}

# Stops the server, ending its sessions (an outage: clients get refused connections), and keeps
# its data for `pg_resume`.
pg_pause() {
  pg_as "$PG_BIN/pg_ctl" -D "$PG_DIR/data" -m fast -w -t 60 stop >/dev/null
}

# A fresh database on the test server; prints its URL.
pg_new_database() {
  local name=$1
  pg_as "$PG_BIN/psql" -q -h 127.0.0.1 -p "$PG_PORT" -U hausr -d postgres -c "CREATE DATABASE $name" >/dev/null
  echo "postgres://hausr@127.0.0.1:$PG_PORT/$name"
}

pg_stop() {
  [ -n "${PG_DIR:-}" ] || return 0
  pg_as "$PG_BIN/pg_ctl" -D "$PG_DIR/data" -m immediate stop >/dev/null 2>&1 || true
  rm -rf "$PG_DIR"
  PG_DIR=
}
