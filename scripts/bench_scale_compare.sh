#!/usr/bin/env bash
# Before and after on one reduced farm-scale load, in one run: scripts/bench_scale.sh with another build's gateway, then this one's.
#
#   BASE_GATEWAY=/path/to/old/feeder-gateway scripts/bench_scale_compare.sh [OUT.json]   (default bench-out/scale-compare.json)
#   environment: BUILD=build, and bench_scale.sh's SCALE_* (defaults here: 500 units over 10 bridges, 60 s, 50 clients,
#                wrk 8 s), the same for both; the same feeder-loadgen (this build's) drives both.
# The two gateways run one after the other, never together (they would share the two cores); the machine's load
# average is recorded beside each. Prints and writes {"before": figures, "after": figures, "setup": ...}.
set -euo pipefail
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
BUILD=${BUILD:-build}
case "$BUILD" in /*) ;; *) BUILD="$ROOT/$BUILD" ;; esac
OUT=${1:-$ROOT/bench-out/scale-compare.json}
[ -n "${BASE_GATEWAY:-}" ] && [ -x "$BASE_GATEWAY" ] || { echo "bench-scale-compare: set BASE_GATEWAY to the old feeder-gateway" >&2; exit 1; }
export SCALE_UNITS=${SCALE_UNITS:-500} SCALE_BRIDGES=${SCALE_BRIDGES:-10} SCALE_S=${SCALE_S:-60}
export SCALE_WS_CLIENTS=${SCALE_WS_CLIENTS:-50} SCALE_WRK_S=${SCALE_WRK_S:-8} BUILD
W=$(mktemp -d /tmp/feeder-scale-compare-XXXXXX)
trap 'rm -rf "$W"' EXIT
GATEWAY="$BASE_GATEWAY" "$ROOT/scripts/bench_scale.sh" "$W/before.json" >/dev/null
GATEWAY="$BUILD/gateway/service/feeder-gateway" "$ROOT/scripts/bench_scale.sh" "$W/after.json" >/dev/null
mkdir -p "$(dirname "$OUT")"
python3 - "$W/before.json" "$W/after.json" "$OUT" "$BASE_GATEWAY" <<'PY'
import json, sys
before, after = json.load(open(sys.argv[1])), json.load(open(sys.argv[2]))
keys = ["stream_lag_p99_ms", "ws_lag_p99_ms", "api_p99_ms", "api_vs_nginx", "meals_late", "doses_lost", "doses_repeated",
        "gateway_cpu_pct_mean", "gateway_cpu_pct_max", "gateway_rss_mb_max"]
def fig(d):
    f = {k: d.get(k) for k in keys}
    api = (d.get("detail", {}).get("api_vs_nginx") or {})
    f["api_req_s"] = (api.get("gateway") or {}).get("requests_per_s")
    f["nginx_req_s"] = (api.get("nginx") or {}).get("requests_per_s")
    f["monitor_drops"] = ((d.get("detail", {}).get("monitor_client") or {}).get("reasons"))
    ws = d.get("detail", {}).get("ws_clients") or {}
    f["ws_still_connected"] = ws.get("still_connected")
    f["meals"] = d.get("detail", {}).get("meals", {}).get("by_status")
    f["loadavg_at_end"] = d["setup"].get("loadavg_1_5_15_at_end")
    f["units_online_after_s"] = d["setup"].get("units_online_after_s")
    return f
doc = {"benchmark": "issue 16 items 2, 4, 5: bench_scale.sh on a reduced load, the old gateway then the new, one run",
       "setup": {k: before["setup"][k] for k in ("units", "bridges", "ponds", "window_s", "farm_clock_scale", "machine_cpus")},
       "base_gateway": sys.argv[4], "before": fig(before), "after": fig(after)}
s = json.dumps(doc, indent=2)
open(sys.argv[3], "w").write(s + "\n")
print(s)
PY
