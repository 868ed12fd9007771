# Throwaway Redis and PostgreSQL servers on 127.0.0.1 for the integration tests.
# Sourced by scripts/test.sh:  source scripts/services.sh; services_start; trap services_stop EXIT
#
# services_start: a private Redis (no persistence) and a private PostgreSQL cluster (initdb in a
#   temp folder, trust auth on loopback only, run as user `postgres` when we are root, since root
#   cannot run postgres), each on a free port; exports
#     ZEROPOSE_TEST_REDIS_URL     redis://127.0.0.1:PORT/0
#     ZEROPOSE_TEST_POSTGRES_URL  postgresql+psycopg://zeropose@127.0.0.1:PORT/postgres
#   and returns non-zero (after stopping whatever it started) when a server does not come up.
# services_stop: stops both and removes the temp folder; safe to call twice.
# Needs: redis-server, PostgreSQL (>= 13) server binaries under /usr/lib/postgresql/*/bin or on
# PATH (scripts/setup.sh installs the Debian packages `redis-server` and `postgresql`).

_zp_log() { echo "services: $*" >&2; }

_zp_free_port() {
  python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1]); s.close()'
}

_zp_pg_bin() {
  local d
  d=$(ls -d /usr/lib/postgresql/*/bin 2>/dev/null | sort -V | tail -n 1 || true)
  if [ -n "$d" ] && [ -x "$d/initdb" ]; then echo "$d"; return 0; fi
  if command -v initdb >/dev/null 2>&1; then dirname "$(command -v initdb)"; return 0; fi
  return 1
}

# Run a command as the PostgreSQL owner: `postgres` when we are root, else ourselves.
_zp_as_pg() {
  if [ "$(id -u)" = 0 ]; then
    runuser -u postgres -- "$@"
  else
    "$@"
  fi
}

_zp_wait_tcp() {  # host port seconds
  local i
  for ((i = 0; i < $3 * 10; i++)); do
    if (exec 3<>"/dev/tcp/$1/$2") 2>/dev/null; then return 0; fi
    sleep 0.1
  done
  return 1
}

services_start() {
  local dir rport pport pgbin
  dir=$(mktemp -d /tmp/zeropose-services.XXXXXX) || return 1
  chmod 755 "$dir"
  export ZP_SERVICES_DIR="$dir"

  # -- Redis -----------------------------------------------------------------------------------
  if ! command -v redis-server >/dev/null 2>&1; then
    _zp_log "redis-server not found (run scripts/setup.sh)"; services_stop; return 1
  fi
  rport=$(_zp_free_port)
  if ! redis-server --bind 127.0.0.1 --port "$rport" --save '' --appendonly no --daemonize yes \
      --dir "$dir" --pidfile "$dir/redis.pid" --logfile "$dir/redis.log" --protected-mode yes \
      || ! _zp_wait_tcp 127.0.0.1 "$rport" 20; then
    _zp_log "redis did not start; log: $(tail -n 5 "$dir/redis.log" 2>/dev/null)"; services_stop; return 1
  fi
  export ZEROPOSE_TEST_REDIS_URL="redis://127.0.0.1:$rport/0"

  # -- PostgreSQL ------------------------------------------------------------------------------
  if ! pgbin=$(_zp_pg_bin); then
    _zp_log "PostgreSQL server binaries not found (run scripts/setup.sh)"; services_stop; return 1
  fi
  if [ "$(id -u)" = 0 ] && ! id postgres >/dev/null 2>&1; then
    _zp_log "running as root but there is no user 'postgres' to run the server as"; services_stop; return 1
  fi
  mkdir -p "$dir/pg" "$dir/pgsock"
  [ "$(id -u)" = 0 ] && chown postgres "$dir/pg" "$dir/pgsock"
  pport=$(_zp_free_port)
  if ! _zp_as_pg "$pgbin/initdb" -D "$dir/pg" -U zeropose --auth=trust -E UTF8 --locale=C --no-sync \
      >"$dir/initdb.log" 2>&1; then
    _zp_log "initdb failed: $(tail -n 5 "$dir/initdb.log")"; services_stop; return 1
  fi
  # A test server: durability off, loopback only.
  if ! _zp_as_pg "$pgbin/pg_ctl" -D "$dir/pg" -l "$dir/pg/server.log" -w -t 60 \
      -o "-c listen_addresses=127.0.0.1 -p $pport -k $dir/pgsock -c fsync=off -c synchronous_commit=off -c full_page_writes=off -c max_connections=200" \
      start >"$dir/pg_ctl.log" 2>&1; then
    _zp_log "postgres did not start: $(tail -n 5 "$dir/pg/server.log" 2>/dev/null)"; services_stop; return 1
  fi
  export ZP_PG_BIN="$pgbin"
  export ZEROPOSE_TEST_POSTGRES_URL="postgresql+psycopg://zeropose@127.0.0.1:$pport/postgres"
  _zp_log "redis on 127.0.0.1:$rport, postgres on 127.0.0.1:$pport (in $dir)"
}

services_stop() {
  local dir="${ZP_SERVICES_DIR:-}"
  [ -n "$dir" ] && [ -d "$dir" ] || return 0
  if [ -f "$dir/pg/postmaster.pid" ] && [ -n "${ZP_PG_BIN:-}" ]; then
    _zp_as_pg "$ZP_PG_BIN/pg_ctl" -D "$dir/pg" -m fast -w -t 30 stop >/dev/null 2>&1 || true
  fi
  if [ -f "$dir/redis.pid" ]; then
    local pid
    pid=$(cat "$dir/redis.pid" 2>/dev/null || true)
    if [ -n "$pid" ]; then
      kill "$pid" 2>/dev/null || true
      local i
      for ((i = 0; i < 50; i++)); do kill -0 "$pid" 2>/dev/null || break; sleep 0.1; done
    fi
  fi
  rm -rf "$dir"
  unset ZP_SERVICES_DIR ZP_PG_BIN ZEROPOSE_TEST_REDIS_URL ZEROPOSE_TEST_POSTGRES_URL
  return 0
}
