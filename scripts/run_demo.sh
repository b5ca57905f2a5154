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
    [ -f "$p" ] && kill "$(cat "$p")" 2>/dev/null && echo "stopped $(basename "$p" .pid) ($(cat "$p"))"
    rm -f "$p"
  done
  exit 0
fi
HOST=${1:-127.0.0.1}
PORT=${2:-8000}
URL="http://$HOST:$PORT"
export HAULWISE_DATABASE_URL HAULWISE_ARCHIVE_DIR

# stop an earlier demo, then start fresh processes
bash "$0" --stop >/dev/null 2>&1 || true
if [ ! -s var/admin-token ]; then
  $HW admin create-token --role admin --name demo-admin --json | .venv/bin/python -c \
    'import json,sys; print(json.load(sys.stdin)["secret"])' > var/admin-token
fi
ADMIN=$(cat var/admin-token)
nohup $HW serve --host "$HOST" --port "$PORT" > var/serve.log 2>&1 &
echo $! > var/serve.pid
nohup $HW worker > var/worker.log 2>&1 &
echo $! > var/worker.pid
for _ in $(seq 1 100); do
  curl -fs "$URL/healthz" >/dev/null 2>&1 && break
  sleep 0.2
done
curl -fs "$URL/readyz" >/dev/null || { echo "service did not become ready; see var/serve.log"; exit 1; }

SEED=${HAULWISE_DEMO_SEED:-$(( $(find var -maxdepth 1 -name "demo-fleet-*" | wc -l) + 1 ))}
touch "var/demo-fleet-$SEED"
echo "== feeding an emulated fleet (2 trucks, 1 day, seed $SEED) through the ingest API"
$HW simulate-fleet --trucks 2 --days 1 --seed "$SEED" --post "$URL" --admin-token "$ADMIN" \
  --fleet-name "Demo fleet $SEED"
FLEET_ID=$(curl -fs -H "Authorization: Bearer $ADMIN" "$URL/v1/admin/fleets/Demo%20fleet%20$SEED" | \
  .venv/bin/python -c 'import json,sys; print(json.load(sys.stdin)["id"])')
MANAGER=$($HW admin create-token --fleet "$FLEET_ID" --role manager --name demo-manager --json | \
  .venv/bin/python -c 'import json,sys; print(json.load(sys.stdin)["secret"])')
echo "$MANAGER" > var/manager-token
echo
echo "== trips of the demo fleet (GET /v1/trips):"
curl -fs -H "Authorization: Bearer $MANAGER" "$URL/v1/trips" | .venv/bin/python -c '
import json, sys
for t in json.load(sys.stdin):
    print("  trip {id:>4}  {code:<14} truck {truck_id}  {status:<6} {n_samples:>9} samples {n_packets:>5} packets"
          .format(**t))'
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
