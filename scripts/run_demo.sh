#!/usr/bin/env bash
# `make run`: start the API and the worker on the embedded SQLite database (in the background),
# feed them an emulated fleet through the ingest API, and print where to look.
# `make stop` (this script with --stop) stops both.
set -euo pipefail
cd "$(dirname "$0")/.."
HW=.venv/bin/haulwise
mkdir -p var
if [ "${1:-}" = "--stop" ]; then
  for p in var/serve.pid var/worker.pid; do
    if [ -f "$p" ]; then
      pid=$(cat "$p")
      if kill "$pid" 2>/dev/null; then
        # wait (up to 10 s) until it has exited, so its port and database are free when `make stop` returns
        for _ in $(seq 1 50); do kill -0 "$pid" 2>/dev/null || break; sleep 0.2; done
        echo "stopped $(basename "$p" .pid) ($pid)"
      fi
      rm -f "$p"
    fi
  done
  exit 0
fi
HOST=${1:-127.0.0.1}
PORT=${2:-8000}
URL="http://$HOST:$PORT"
export HAULWISE_DATABASE_URL HAULWISE_ARCHIVE_DIR

# stop an earlier demo, then start fresh processes
bash "$0" --stop >/dev/null 2>&1 || true
port_busy() { timeout 2 bash -c 'exec 3<>"/dev/tcp/$0/$1"' "$HOST" "$PORT" 2>/dev/null; }
for _ in $(seq 1 25); do port_busy || break; sleep 0.2; done  # the stopped demo may take a moment to let go
if port_busy; then
  echo "make run: port $PORT on $HOST is already in use (another server?): stop it, or run 'make run PORT=8001'" >&2
  exit 1
fi
if [ ! -s var/admin-token ]; then
  $HW admin create-token --role admin --name demo-admin --json | .venv/bin/python -c \
    'import json,sys; print(json.load(sys.stdin)["secret"])' > var/admin-token
fi
ADMIN=$(cat var/admin-token)
# fresh logs: an old process still holding var/serve.log writes into the renamed file, not into the new one
for log in var/serve.log var/worker.log; do if [ -f "$log" ]; then mv -f "$log" "$log.1"; fi; done
nohup $HW serve --host "$HOST" --port "$PORT" > var/serve.log 2>&1 &
echo $! > var/serve.pid
nohup $HW worker > var/worker.log 2>&1 &
echo $! > var/worker.pid
for _ in $(seq 1 100); do
  curl -fs "$URL/healthz" >/dev/null 2>&1 && break
  kill -0 "$(cat var/serve.pid)" 2>/dev/null || break  # the server exited (e.g. the port was taken meanwhile)
  sleep 0.2
done
if ! curl -fs "$URL/readyz" >/dev/null 2>&1; then
  echo "make run: the service did not become ready on $URL; last lines of var/serve.log:" >&2
  tail -n 5 var/serve.log >&2 || true
  bash "$0" --stop >/dev/null 2>&1 || true  # leave no worker (or server) behind
  exit 1
fi

# a second run reuses the demo fleet it fed before; HAULWISE_DEMO_SEED=N uses (or feeds) "Demo fleet N"
quote() { .venv/bin/python -c 'import sys, urllib.parse; print(urllib.parse.quote(sys.argv[1]))' "$1"; }
if [ -n "${HAULWISE_DEMO_SEED:-}" ]; then
  SEED=$HAULWISE_DEMO_SEED
  FLEET_NAME="Demo fleet $SEED"
elif [ -s var/demo-fleet ]; then
  FLEET_NAME=$(cat var/demo-fleet)
  SEED=${FLEET_NAME##* }
else
  SEED=1
  FLEET_NAME="Demo fleet 1"
fi
[ "$(cat var/demo-fleet 2>/dev/null || true)" = "$FLEET_NAME" ] || rm -f var/manager-token  # a token of another fleet
if curl -fs -H "Authorization: Bearer $ADMIN" "$URL/v1/admin/fleets/$(quote "$FLEET_NAME")" >/dev/null 2>&1; then
  echo "== reusing '$FLEET_NAME', fed by an earlier 'make run' (HAULWISE_DEMO_SEED=N make run feeds another fleet;"
  echo "   'make stop && make clean' starts from scratch)"
else
  echo "== feeding an emulated fleet (2 trucks, 1 day, seed $SEED) through the ingest API"
  echo "   each trip is simulated, then sent as 10 s logger packets; the worker computes results meanwhile"
  $HW simulate-fleet --trucks 2 --days 1 --seed "$SEED" --post "$URL" --admin-token "$ADMIN" \
    --fleet-name "$FLEET_NAME"
  rm -f var/manager-token
fi
echo "$FLEET_NAME" > var/demo-fleet
FLEET_ID=$(curl -fs -H "Authorization: Bearer $ADMIN" "$URL/v1/admin/fleets/$(quote "$FLEET_NAME")" | \
  .venv/bin/python -c 'import json,sys; print(json.load(sys.stdin)["id"])')
if [ ! -s var/manager-token ]; then
  $HW admin create-token --fleet "$FLEET_ID" --role manager --name demo-manager --json | \
    .venv/bin/python -c 'import json,sys; print(json.load(sys.stdin)["secret"])' > var/manager-token
fi
MANAGER=$(cat var/manager-token)
echo
echo "== trips of the demo fleet (GET /v1/trips):"
curl -fs -H "Authorization: Bearer $MANAGER" "$URL/v1/trips" | .venv/bin/python -c '
import json, sys
trips = json.load(sys.stdin)
for t in trips:
    print("  trip {id:>4}  {code:<14} truck {truck_id}  {status:<6} {n_samples:>9} samples {n_packets:>5} packets"
          .format(**t))
if any(t["status"] != "closed" for t in trips):
    print("  (open trips close after HAULWISE_TRIP_IDLE_GAP_S without data; the worker then computes their results)")
print("  results are computed by the worker in the background: `haulwise pipeline show TRIP_ID` shows a trip\x27s")
print("  (status pending/running until done; var/worker.log shows the progress)")'
cat <<EOF

Haulwise is running on $URL (SQLite database: ${HAULWISE_DATABASE_URL#sqlite:///}).
  API docs (OpenAPI):  $URL/docs
  Dashboard:           $URL/dashboard   (sign in with the manager token below)
  Health / metrics:    $URL/healthz  $URL/readyz  $URL/metrics
  Manager token:       $MANAGER   (also in var/manager-token)
  Admin token:         var/admin-token
  Try:  curl -H "Authorization: Bearer \$(cat var/manager-token)" $URL/v1/trips
  Logs: var/serve.log, var/worker.log.   Stop with: make stop
EOF
