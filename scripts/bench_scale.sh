#!/usr/bin/env bash
# The farm-scale bench (make bench-scale, issue 16): today's gateway under 1,000 units over 20 stand-in bridges.
#
#   scripts/bench_scale.sh [OUT.json]      (default docs/bench/scale.json)
#   environment: BUILD=build SCALE_UNITS=1000 SCALE_BRIDGES=20 SCALE_S=300 SCALE_WS_CLIENTS=500
#                SCALE_PER_POND=10 SCALE_WRK_S=20 SCALE_WS_THREADS=1 (a short try: SCALE_UNITS=100 SCALE_S=60 SCALE_WS_CLIENTS=50)
#                GATEWAY=$BUILD/gateway/service/feeder-gateway LOADGEN=$BUILD/gateway/loadgen/feeder-loadgen
#
# One run, side by side on this machine, loopback only (Cyclone on lo, unicast discovery: the tests' XML):
#   t<0      feeder-loadgen units: SCALE_BRIDGES bridges of SCALE_UNITS/SCALE_BRIDGES units at 5 Hz, answering
#            every dose as a bridge does; the farm (scripts/scale_farm.py) has SCALE_UNITS/SCALE_PER_POND ponds
#   t=0      feeder-gateway on that farm, farm clock x(36000/SCALE_S) from 05:00 farm time: the meals of 06:00,
#            09:00 and 12:00 fall at 0.1, 0.4 and 0.7 of the window (x120 for 300 s: at 30, 120 and 210 s), so every
#            pond has three meals in it; one WebSocket client (the monitor, reconnecting when dropped) times
#            every unit_state to the end
#   t=0.2 S  wrk on GET /api/v1/dispensers, then nginx on the same bytes (tests/bench/api_vs_nginx.sh with
#            GATEWAY_PORT: its wrk and nginx, this gateway under this load)
#   t=0.45 S SCALE_WS_CLIENTS WebSocket clients for min(60 s, 0.3 S)
#   t=S      the monitor ends; the doses still running finish (at most 120 s); the loadgen's report is taken and
#            held against the gateway's store through the REST API (GET /doses, /meals); doses_lost counts the
#            doses that ran or were sent and have no true record; the doses of meals handed over ahead that the
#            bench's own end-of-run pause withdrew (failed, not_fed, never sent) are doses_withdrawn_unsent instead
# The gateway's CPU (utime + stime, /proc) and RSS are sampled every second over the window. Everything is
# bounded: the whole run takes S + at most about 4 minutes. Figures and pass/fail per target go to OUT.
set -euo pipefail
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
BUILD=${BUILD:-build}
case "$BUILD" in /*) ;; *) BUILD="$ROOT/$BUILD" ;; esac
OUT=${1:-$ROOT/docs/bench/scale.json}
UNITS=${SCALE_UNITS:-1000}
BRIDGES=${SCALE_BRIDGES:-20}
WINDOW=${SCALE_S:-300}
WS_CLIENTS=${SCALE_WS_CLIENTS:-500}
PER_POND=${SCALE_PER_POND:-10}
WRK_S=${SCALE_WRK_S:-20}
WS_THREADS=${SCALE_WS_THREADS:-1}  # the WebSocket clients' loadgen threads (1: all on one, as before)
LOADGEN=${LOADGEN:-$BUILD/gateway/loadgen/feeder-loadgen}
# GATEWAY: another build's gateway under the same load (scripts/bench_scale_compare.sh: before and after)
GATEWAY=${GATEWAY:-$BUILD/gateway/service/feeder-gateway}

say() { echo "bench-scale: $*" >&2; }
die() { echo "bench-scale: $*" >&2; exit 1; }
for x in "$LOADGEN" "$GATEWAY"; do [ -x "$x" ] || die "$x is not built (make build)"; done
for t in wrk nginx curl python3; do command -v $t >/dev/null || die "$t missing (deploy/install-deps.sh)"; done
[ $((UNITS % BRIDGES)) -eq 0 ] || die "SCALE_UNITS=$UNITS must be a multiple of SCALE_BRIDGES=$BRIDGES"
[ $((UNITS % PER_POND)) -eq 0 ] || die "SCALE_UNITS=$UNITS must be a multiple of SCALE_PER_POND=$PER_POND"
[ "$WINDOW" -ge 30 ] && [ "$WINDOW" -le 600 ] || die "SCALE_S=$WINDOW must be 30..600 s (the run is bounded)"
PER_BRIDGE=$((UNITS / BRIDGES))
PONDS=$((UNITS / PER_POND))
SCALE=$(python3 -c "print(round(36000 / $WINDOW, 3))")

W=$(mktemp -d /tmp/feeder-scale-XXXXXX)
PIDS=()
cleanup() {
  local p
  for p in "${PIDS[@]}"; do kill -TERM "$p" 2>/dev/null || true; done
  for p in "${PIDS[@]}"; do
    for _ in $(seq 100); do kill -0 "$p" 2>/dev/null || break; sleep 0.1; done
    kill -KILL "$p" 2>/dev/null || true
  done
  wait 2>/dev/null || true
  if [ -n "${KEEP:-}" ]; then say "kept $W"; else rm -rf "$W"; fi
}
trap cleanup EXIT
trap 'exit 130' INT TERM

export CYCLONEDDS_URI="file://$ROOT/tests/data/cyclonedds-loopback.xml"
DOMAIN=$(( (RANDOM + $$) % 200 + 1 ))
python3 "$ROOT/scripts/scale_farm.py" --bridges "$BRIDGES" --units "$PER_BRIDGE" --ponds "$PONDS" --out "$W/farm.json"
TZ_FARM=$(python3 -c "import json; print(json.load(open('$W/farm.json'))['farm']['timezone'])")
DAY=$(TZ=$TZ_FARM date +%F)
START="${DAY}T05:00:00$(TZ=$TZ_FARM date +%:z)"
say "$UNITS units ($BRIDGES bridges x $PER_BRIDGE), $PONDS ponds, ${WINDOW} s window, farm clock x$SCALE from $START"

# ---- the units first, so they are there when the gateway's clock starts ---------------------------
"$LOADGEN" units --domain "$DOMAIN" --bridges "$BRIDGES" --units "$PER_BRIDGE" --state-hz 5 \
  --report "$W/units.json" >"$W/units.out" 2>"$W/units.log" &
LG_PID=$!
PIDS+=("$LG_PID")
sleep 2
kill -0 "$LG_PID" 2>/dev/null || { cat "$W/units.log" >&2; die "feeder-loadgen units did not start"; }

"$GATEWAY" --config "$W/farm.json" --data "$W/data" --listen 127.0.0.1:0 --port-file "$W/port" --domain "$DOMAIN" \
  --rate-limit 0 --threads 2 --log-level warn --time-scale "$SCALE" --start-time "$START" >"$W/gateway.log" 2>&1 &
GW_PID=$!
PIDS+=("$GW_PID")
T0=$(date +%s.%N)
for _ in $(seq 300); do [ -s "$W/port" ] && break; kill -0 "$GW_PID" 2>/dev/null || break; sleep 0.1; done
[ -s "$W/port" ] || { tail -20 "$W/gateway.log" >&2; die "the gateway did not start"; }
PORT=$(cat "$W/port")
URL="http://127.0.0.1:$PORT"
AUTH="Authorization: Bearer demo-viewer"
elapsed() { python3 -c "import time; print(time.time() - $T0)"; }
wait_until() { # wait_until SECONDS_SINCE_T0
  local d
  d=$(python3 -c "import time; print(max(0.0, $T0 + $1 - time.time()))")
  sleep "$d"
}

# ---- gateway CPU and RSS, once a second ----------------------------------------------------------------
(
  tck=$(getconf CLK_TCK)
  while kill -0 "$GW_PID" 2>/dev/null; do
    read -r -a st <"/proc/$GW_PID/stat" || break
    rss=$(awk '/^VmRSS:/ {print $2}' "/proc/$GW_PID/status" 2>/dev/null || echo 0)
    echo "$(date +%s.%N) $(( st[13] + st[14] )) $tck $rss"
    sleep 1
  done
) >"$W/gw-proc.txt" 2>/dev/null &
PIDS+=($!)

# every unit online (bounded), then the monitor client for the rest of the window
online=0
ONLINE_END=$(python3 -c "import time; print(time.time() + 60)")
while python3 -c "import sys, time; sys.exit(0 if time.time() < $ONLINE_END else 1)"; do
  online=$(curl -s --max-time 20 -H "$AUTH" "$URL/api/v1/dispensers" |
    python3 -c 'import json,sys; print(sum(d["state"]["online"] for d in json.load(sys.stdin)))' 2>/dev/null || echo 0)
  [ "$online" = "$UNITS" ] && break
  sleep 0.2
done
T_ONLINE=$(elapsed)
say "$online of $UNITS units online after ${T_ONLINE} s"
SNAPSHOT=$((PONDS + UNITS))
MON_S=$(python3 -c "print(max(5.0, $WINDOW - $T_ONLINE))")
"$LOADGEN" ws --port "$PORT" --clients 1 --duration-s "$MON_S" --snapshot "$SNAPSHOT" --reconnect --report "$W/monitor.json" \
  >/dev/null 2>"$W/monitor.log" &
MON_PID=$!
PIDS+=("$MON_PID")

# ---- wrk against the gateway, then nginx on the same bytes, under the load -----------------------------
wait_until "$(python3 -c "print(0.2 * $WINDOW)")"
say "wrk: GET /api/v1/dispensers, gateway then nginx, ${WRK_S} s each"
GATEWAY_PORT=$PORT DURATION=$WRK_S BUILD=$BUILD "$ROOT/tests/bench/api_vs_nginx.sh" "$W/api.json" >/dev/null 2>"$W/api.log" ||
  { cat "$W/api.log" >&2; say "wrk run failed: api figures left out"; }

# ---- many dashboards -----------------------------------------------------------------------------------
wait_until "$(python3 -c "print(0.45 * $WINDOW)")"
WS_S=$(python3 -c "print(min(60.0, 0.3 * $WINDOW))")
say "$WS_CLIENTS WebSocket clients for ${WS_S} s"
"$LOADGEN" ws --port "$PORT" --clients "$WS_CLIENTS" --duration-s "$WS_S" --snapshot "$SNAPSHOT" --threads "$WS_THREADS" \
  --report "$W/ws.json" >/dev/null 2>"$W/ws.log" || say "the WebSocket clients failed: $(tail -1 "$W/ws.log")"

# ---- end of the window: the monitor, then the doses still running ------------------------------------
wait_until "$WINDOW"
T_END=$(elapsed)
wait "$MON_PID" || say "the monitor client failed: $(tail -1 "$W/monitor.log")"
cp "$W/gw-proc.txt" "$W/gw-proc-window.txt"
# no new meals after the window (a fast farm clock would start the next day's): every pond paused, as an
# operator would (running doses finish), then the doses still running are waited for
say "window over at ${T_END} s; pausing the ponds, waiting for the doses still running (at most 120 s)"
python3 - "$URL" "$W/farm.json" <<'PY' || say "pausing the ponds failed: new meals may have started after the window"
import json, sys, urllib.request
url, farm = sys.argv[1], json.load(open(sys.argv[2]))
for p in farm["ponds"]:
    r = urllib.request.Request(f"{url}/api/v1/ponds/{p['id']}/pause", method="POST", data=b'{}',
                               headers={"Authorization": "Bearer demo-operator", "Content-Type": "application/json"})
    urllib.request.urlopen(r, timeout=30).read()
PY
open_doses() {
  local n=0 s c
  for s in pending sent running; do
    c=$(curl -s --max-time 20 -H "$AUTH" "$URL/api/v1/doses?status=$s&limit=500" |
      python3 -c 'import json,sys; print(len(json.load(sys.stdin)["items"]))' 2>/dev/null || echo 999)
    n=$((n + c))
  done
  echo "$n"
}
DRAIN_END=$(python3 -c "import time; print(time.time() + 120)")
while python3 -c "import sys, time; sys.exit(0 if time.time() < $DRAIN_END else 1)"; do
  n=$(open_doses)
  [ "$n" = 0 ] && break
  sleep 2
done
T_DRAINED=$(elapsed)
OPEN_AT_END=$(open_doses)
say "doses not final at ${T_DRAINED} s: $OPEN_AT_END"
kill -TERM "$LG_PID"
for _ in $(seq 100); do kill -0 "$LG_PID" 2>/dev/null || break; sleep 0.1; done
[ -s "$W/units.json" ] || die "the loadgen wrote no report ($W/units.log)"

# ---- the gateway's store through the API -----------------------------------------------------------------
# A gateway that no longer answers under the load (each page waits at most 30 s) is stopped and started again on
# the same data without DDS and without load, and the store is read from that one: the records are the same.
cat >"$W/store.py" <<'PY'
import json, sys, urllib.request
url, w = sys.argv[1], sys.argv[2]
def get_all(path):
    items, cursor = [], None
    for _ in range(1000):
        q = path + ("&" if "?" in path else "?") + "limit=500" + (f"&cursor={cursor}" if cursor else "")
        r = urllib.request.Request(url + q, headers={"Authorization": "Bearer demo-viewer"})
        page = json.load(urllib.request.urlopen(r, timeout=30))
        items += page["items"]
        cursor = page.get("next_cursor")
        if not cursor:
            break
    return items
json.dump({"doses": get_all("/api/v1/doses"), "meals": get_all("/api/v1/meals")}, open(f"{w}/store.json", "w"))
PY
STORE_READ=live
if ! python3 "$W/store.py" "$URL" "$W" 2>"$W/store.log"; then
  say "the loaded gateway did not answer the store queries: reading its store after a restart without DDS"
  kill -TERM "$GW_PID" 2>/dev/null || true
  for _ in $(seq 150); do kill -0 "$GW_PID" 2>/dev/null || break; sleep 0.1; done
  kill -KILL "$GW_PID" 2>/dev/null || true
  "$GATEWAY" --config "$W/farm.json" --data "$W/data" --listen 127.0.0.1:0 --port-file "$W/port-readback" --no-dds \
    --rate-limit 0 --log-level warn >"$W/gateway-readback.log" 2>&1 &
  RB_PID=$!
  PIDS+=("$RB_PID")
  for _ in $(seq 300); do [ -s "$W/port-readback" ] && break; sleep 0.1; done
  python3 "$W/store.py" "http://127.0.0.1:$(cat "$W/port-readback")" "$W" || die "the store could not be read ($W)"
  STORE_READ="after a restart of the gateway on the same data, --no-dds (the loaded one did not answer in 30 s)"
fi

# ---- the figures -----------------------------------------------------------------------------------------
python3 - "$W" "$OUT" "$UNITS" "$BRIDGES" "$PONDS" "$WINDOW" "$SCALE" "$START" "$T_ONLINE" "$T_END" "$WS_CLIENTS" "$T_DRAINED" "$OPEN_AT_END" "$STORE_READ" <<'PY'
import datetime, json, os, sys
w, out = sys.argv[1], sys.argv[2]
units, bridges, ponds, window = int(sys.argv[3]), int(sys.argv[4]), int(sys.argv[5]), float(sys.argv[6])
scale, start, t_online, t_end, ws_clients = float(sys.argv[7]), sys.argv[8], float(sys.argv[9]), float(sys.argv[10]), int(sys.argv[11])
t_drained, open_at_end, store_read = float(sys.argv[12]), int(sys.argv[13]), sys.argv[14]
load = lambda n: json.load(open(os.path.join(w, n))) if os.path.exists(os.path.join(w, n)) else None
farm, lg, store = load("farm.json"), load("units.json"), load("store.json")
mon, ws, api = load("monitor.json"), load("ws.json"), load("api.json")

# doses: the loadgen's ledger against the gateway's records
addr = {d["id"]: (d["bus"], d["unit_id"]) for d in farm["dispensers"]}
ran = {}
for b in lg["per_bridge"]:
    for d in b["doses"]:
        ran[(b["bus"], d["unit"], d["dose_id"])] = d
final = {"delivered", "aborted", "failed", "lost"}
lost_ids, withdrawn_ids, why = set(), set(), {"lost": 0, "not_final": 0, "recorded_not_run": 0, "run_not_recorded": 0, "outcome_differs": 0}
seen = {}
for g in store["doses"]:
    seen[g["id"]] = seen.get(g["id"], 0) + 1
    key = addr.get(g["dispenser"], ("?", 0)) + (g["id"],)
    l = ran.get(key)
    if g["status"] == "lost":
        why["lost"] += 1; lost_ids.add(g["id"])
    elif g["status"] not in final:
        why["not_final"] += 1; lost_ids.add(g["id"])
    elif l is None and g["status"] == "failed" and g.get("fault") == "not_fed" and not g.get("started_at"):
        # a meal handed over ahead whose pond the bench's end-of-run pause withdrew: never sent, so not lost
        withdrawn_ids.add(g["id"])
    elif l is None:
        why["recorded_not_run"] += 1; lost_ids.add(g["id"])
    elif (l["outcome"] == "delivered") != (g["status"] == "delivered"):
        why["outcome_differs"] += 1; lost_ids.add(g["id"])
recorded = {addr.get(g["dispenser"], ("?", 0)) + (g["id"],) for g in store["doses"]}
for k in ran:
    if k not in recorded:
        why["run_not_recorded"] += 1; lost_ids.add(k[2])
t = lg["totals"]
doses_repeated = int(t.get("repeated_ids", 0)) + sum(n - 1 for n in seen.values() if n > 1)

# meals: every pond's meals whose farm time fell in the window, started within 5 s of real time
fmt = lambda s: datetime.datetime.fromisoformat(s.replace("Z", "+00:00"))
t_start = fmt(start)
late_s = 5.0
due, late, late_ex, statuses, start_lag = 0, 0, [], {}, []
runs = {(m["pond"], m["meal"], m.get("date")): m for m in store["meals"]}
for p in farm["ponds"]:
    for meal in p["meals"]:
        hh, mm = map(int, meal["time"].split(":"))
        at = t_start.replace(hour=hh, minute=mm, second=0)
        real = (at - t_start).total_seconds() / scale
        if real < 0 or real > t_end:
            continue
        due += 1
        r = runs.get((p["id"], meal["id"], at.date().isoformat()))
        st = r["status"] if r else "none"
        statuses[st] = statuses.get(st, 0) + 1
        if not r or not r.get("started_at") or st in ("missed", "pending"):
            late += 1; late_ex.append(f"{p['id']} {meal['id']}: {st}"); continue
        lag_real = (fmt(r["started_at"]) - at).total_seconds() / scale
        start_lag.append(lag_real)
        if lag_real > late_s:
            late += 1; late_ex.append(f"{p['id']} {meal['id']}: started {lag_real:.1f} s (real) late")
start_lag.sort()

# gateway CPU and RSS over the window
rows = [l.split() for l in open(os.path.join(w, "gw-proc-window.txt")) if len(l.split()) == 4]
cpu = []
for a, b in zip(rows, rows[1:]):
    dt = float(b[0]) - float(a[0])
    if dt > 0:
        cpu.append(100.0 * (int(b[1]) - int(a[1])) / int(b[2]) / dt)
rss = [int(r[3]) / 1024.0 for r in rows]
total_cpu = 100.0 * (int(rows[-1][1]) - int(rows[0][1])) / int(rows[0][2]) / (float(rows[-1][0]) - float(rows[0][0])) if len(rows) > 1 else None
cpu.sort()

def p99(h):
    return None if not h or h["lag_ms"]["samples"] == 0 else h["lag_ms"]["p99"]
gw, ng = (api or {}).get("gateway", {}), (api or {}).get("nginx", {})
fig = {
    "stream_lag_p99_ms": p99(mon),
    "doses_lost": len(lost_ids),
    "doses_withdrawn_unsent": len(withdrawn_ids),
    "doses_repeated": doses_repeated,
    "meals_late": late,
    "api_vs_nginx": (api or {}).get("gateway_vs_nginx"),
    "api_p99_ms": gw.get("p99_ms"),
    "ws_clients": ws_clients,
    "ws_lag_p99_ms": p99(ws),
}
targets = {"stream_lag_p99_ms": ("<=", 100), "doses_lost": ("==", 0), "doses_repeated": ("==", 0), "meals_late": ("==", 0),
           "api_vs_nginx": (">=", 0.5), "api_p99_ms": ("<=", 10), "ws_lag_p99_ms": ("<=", 50)}
def ok(v, op, x):
    if v is None: return False
    return v <= x if op == "<=" else v >= x if op == ">=" else v == x
result = {k: {"value": fig[k], "target": f"{op} {x}", "pass": ok(fig[k], op, x)} for k, (op, x) in targets.items()}
for k, h in (("stream_lag_p99_ms", mon), ("ws_lag_p99_ms", ws)):
    if not h or h["lag_ms"]["samples"] == 0:
        result[k]["note"] = "no unit_state reached a client: " + json.dumps((h or {}).get("reasons", "no report"))
if ws and ws.get("still_connected", 0) < ws_clients:
    result["ws_lag_p99_ms"]["pass"] = False
    result["ws_lag_p99_ms"]["note"] = f"{ws_clients - ws.get('still_connected', 0)} of {ws_clients} clients failed or were dropped"
doc = {
    "benchmark": "issue 16 farm scale: feeder-gateway with feeder-loadgen units over DDS (loopback), one run",
    "date_utc": datetime.datetime.utcnow().strftime("%Y-%m-%dT%H:%M:%SZ"),
    "setup": {"units": units, "bridges": bridges, "units_per_bridge": units // bridges, "ponds": ponds, "state_hz": 5,
              "window_s": window, "farm_clock_scale": scale, "farm_start": start,
              "units_online_after_s": round(t_online, 1), "window_ended_at_s": round(t_end, 1),
              "drained_at_s": round(t_drained, 1), "doses_open_after_drain": open_at_end,
              "store_read": store_read, "machine_cpus": os.cpu_count(),
              "meal_late_after_real_s": late_s,
              "loadavg_1_5_15_at_end": [round(x, 2) for x in os.getloadavg()],
              "loadgen_units_cpu_s": lg.get("cpu_s"), "loadgen_units_elapsed_s": lg.get("elapsed_s"),
              "lag": "state sample (send ms in UnitState.mass_filtered_mg) to a WebSocket client's read, same host clock, 1 ms resolution"},
    **fig,
    "gateway_cpu_pct_mean": round(total_cpu, 1) if total_cpu is not None else None,
    "gateway_cpu_pct_p95": round(cpu[int(0.95 * (len(cpu) - 1))], 1) if cpu else None,
    "gateway_cpu_pct_max": round(cpu[-1], 1) if cpu else None,
    "gateway_rss_mb_max": round(max(rss), 1) if rss else None,
    "targets": result,
    "pass": all(v["pass"] for v in result.values()),
    "detail": {
        "doses": {"recorded_by_gateway": len(store["doses"]), "run_by_loadgen": len(ran), "lost_by_reason": why,
                  "loadgen_totals": t},
        "meals": {"due_in_window": due, "by_status": statuses, "late_examples": late_ex[:10],
                  "start_lag_real_s_p50": start_lag[len(start_lag) // 2] if start_lag else None,
                  "start_lag_real_s_max": start_lag[-1] if start_lag else None},
        "monitor_client": mon, "ws_clients": ws, "api_vs_nginx": api,
    },
}
s = json.dumps(doc, indent=2)
os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
open(out, "w").write(s + "\n")
print(json.dumps({k: doc[k] for k in list(fig) + ["gateway_cpu_pct_mean", "gateway_rss_mb_max", "pass"]}, indent=2))
PY
say "wrote $OUT"
