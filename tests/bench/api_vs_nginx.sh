#!/usr/bin/env bash
# Benchmark: wrk against the gateway's GET /api/v1/dispensers and against nginx serving the same JSON
# as a static file, in one run on this machine, while the bridges poll two lines of simulated
# dispensers. Prints one JSON object (and writes it to $1 if given): both throughputs, the
# gateway's latency percentiles, and the bus poll period before and during the load.
# With GATEWAY_PORT set (a gateway already running on 127.0.0.1:GATEWAY_PORT, e.g. under make bench-scale's
# load), no rig is started: wrk and nginx run against that gateway as it is.
set -euo pipefail
BUILD=${BUILD:-build}
SCEN=${SCENARIOS:-scenarios}
OUT=${1:-}
DURATION=${DURATION:-10}
CONNS=${CONNS:-32}
THREADS=${THREADS:-2}
SRC=$(cd "$(dirname "$0")/../.." && pwd)
BUILD=$(cd "$BUILD" && pwd)
SCEN=$(cd "$SCEN" && pwd)
for t in wrk nginx curl python3; do command -v $t >/dev/null || { echo "api_vs_nginx: $t missing (deploy/install-deps.sh)" >&2; exit 1; }; done

W=$(mktemp -d /tmp/feeder-bench-XXXXXX)
PIDS=()
cleanup() {
  for p in "${PIDS[@]}"; do kill "$p" 2>/dev/null || true; done
  wait 2>/dev/null || true
  [ -f "$W/nginx.pid" ] && kill "$(cat "$W/nginx.pid")" 2>/dev/null || true
  rm -rf "$W"
}
trap cleanup EXIT INT TERM

if [ -n "${GATEWAY_PORT:-}" ]; then
  PORT=$GATEWAY_PORT
  AUTH="Authorization: Bearer ${GATEWAY_TOKEN:-demo-viewer}"
  curl -sf -H "$AUTH" "http://127.0.0.1:$PORT/api/v1/dispensers" >/dev/null ||
    { echo "api_vs_nginx: no gateway answering GET /api/v1/dispensers on 127.0.0.1:$PORT (GATEWAY_PORT)" >&2; exit 1; }
else
  export CYCLONEDDS_URI="file://$SRC/tests/data/cyclonedds-loopback.xml"
  DOMAIN=$(( (RANDOM % 200) + 1 ))
  "$BUILD/firmware/sim/feeder-sitl" --bus "$W/line-a" --units 1-3 --scenario "$SCEN/paper-lab.json" >"$W/sitl-a.log" 2>&1 & PIDS+=($!)
  "$BUILD/firmware/sim/feeder-sitl" --bus "$W/line-b" --units 1-3 --scenario "$SCEN/random-sea.json" >"$W/sitl-b.log" 2>&1 & PIDS+=($!)
  for _ in $(seq 1 300); do [ -L "$W/line-a" ] && [ -L "$W/line-b" ] && break; sleep 0.1; done
  for l in a b; do
    "$BUILD/gateway/bus/feeder-bridge" --bus "$W/line-$l" --units 1-3 --state "$W/state-$l" --dds --domain $DOMAIN \
      --bus-name line-$l >"$W/bridge-$l.log" 2>&1 & PIDS+=($!)
  done
  "$BUILD/gateway/service/feeder-gateway" --config "$SRC/config/farm-example.json" --data "$W/data" --listen 127.0.0.1:0 \
    --port-file "$W/port" --domain $DOMAIN --rate-limit 0 --threads 2 --log-level warn >"$W/gateway.log" 2>&1 & PIDS+=($!)
  for _ in $(seq 1 200); do [ -s "$W/port" ] && break; sleep 0.1; done
  PORT=$(cat "$W/port")
  AUTH="Authorization: Bearer demo-viewer"
  # wait for the six units to be online, so the JSON is the real one
  for _ in $(seq 1 300); do
    n=$(curl -s -H "$AUTH" "http://127.0.0.1:$PORT/api/v1/dispensers" | python3 -c 'import json,sys; print(sum(d["state"]["online"] for d in json.load(sys.stdin)))' 2>/dev/null || echo 0)
    [ "$n" = 6 ] && break; sleep 0.2
  done
fi

poll_ms() { curl -s "http://127.0.0.1:$PORT/healthz" | python3 -c 'import json,sys; b=json.load(sys.stdin)["checks"]["buses"]; print(max([v["poll_period_ms"] for v in b.values()] or [0]))'; }

# nginx: the same bytes as a static file, on its own port
mkdir -p "$W/www/api/v1" "$W/nginx"
chmod 755 "$W" "$W/www" "$W/www/api" "$W/www/api/v1"  # nginx's workers run as an unprivileged user
curl -s -H "$AUTH" "http://127.0.0.1:$PORT/api/v1/dispensers" >"$W/www/api/v1/dispensers"
NPORT=$(python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1",0)); print(s.getsockname()[1])')
cat >"$W/nginx.conf" <<CONF
worker_processes 2;
pid $W/nginx.pid;
error_log $W/nginx/error.log;
events { worker_connections 1024; }
http {
  access_log off;
  client_body_temp_path $W/nginx; proxy_temp_path $W/nginx; fastcgi_temp_path $W/nginx; uwsgi_temp_path $W/nginx; scgi_temp_path $W/nginx;
  server { listen 127.0.0.1:$NPORT; root $W/www; default_type application/json; keepalive_requests 1000000; }
}
CONF
nginx -p "$W" -c "$W/nginx.conf"
for _ in $(seq 1 50); do curl -sf "http://127.0.0.1:$NPORT/api/v1/dispensers" >/dev/null && break; sleep 0.1; done
curl -sf "http://127.0.0.1:$NPORT/api/v1/dispensers" | cmp -s - "$W/www/api/v1/dispensers" || { echo "api_vs_nginx: nginx does not serve the file" >&2; cat "$W/nginx/error.log" >&2; exit 1; }

run_wrk() { wrk -t"$THREADS" -c"$CONNS" -d"${DURATION}s" --latency "$@" 2>&1; }
POLL_BEFORE=$(poll_ms)
G=$(run_wrk -H "$AUTH" "http://127.0.0.1:$PORT/api/v1/dispensers")
POLL_DURING=$(poll_ms)
N=$(run_wrk "http://127.0.0.1:$NPORT/api/v1/dispensers")
POLL_AFTER=$(poll_ms)

python3 - "$OUT" "$POLL_BEFORE" "$POLL_DURING" "$POLL_AFTER" "$DURATION" "$CONNS" "$THREADS" "$(stat -c %s "$W/www/api/v1/dispensers")" <<PY
import json, re, sys
def parse(text):
    rps = float(re.search(r"Requests/sec:\s+([\d.]+)", text).group(1))
    lat = {}
    for p, v, u in re.findall(r"\s+(50|75|90|99)%\s+([\d.]+)(us|ms|s)\b", text):
        lat[f"p{p}_ms"] = float(v) * {"us": 1e-3, "ms": 1.0, "s": 1e3}[u]
    m = re.search(r"Non-2xx or 3xx responses:\s+(\d+)", text)
    return {"requests_per_s": rps, **lat, "non_2xx": int(m.group(1)) if m else 0}
g, n = parse("""$G"""), parse("""$N""")
for name, r in (("gateway", g), ("nginx", n)):
    if r["non_2xx"]:
        sys.exit(f"api_vs_nginx: {name} answered {r['non_2xx']} requests with errors: the figures would be wrong")
out = {"benchmark": "GET /api/v1/dispensers: feeder-gateway vs nginx static file (same bytes), one run",
       "wrk": {"threads": int(sys.argv[6+1]), "connections": int(sys.argv[6]), "duration_s": int(sys.argv[5])},
       "body_bytes": int(sys.argv[8]),
       "gateway": g, "nginx": n,
       "gateway_vs_nginx": round(g["requests_per_s"] / n["requests_per_s"], 4),
       "bus_poll_period_ms": {"before": int(sys.argv[2]), "during_gateway_load": int(sys.argv[3]), "after": int(sys.argv[4])}}
s = json.dumps(out, indent=2)
print(s)
if sys.argv[1]:
    open(sys.argv[1], "w").write(s + "\n")
PY
