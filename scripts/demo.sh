#!/usr/bin/env bash
# The demo (`make demo`): a simulated farm fed by the real gateway, with the dashboard.
#
#   scripts/demo.sh            (environment: BUILD=build SCENARIOS=scenarios
#                               FEEDER_DEMO_LISTEN=127.0.0.1:8080 FEEDER_DEMO_SCALE=60)
#
# The example farm (config/farm-example.json: 2 ponds, 3 zones each, 6 dispensers) and one new
# dispenser, d-a-new (pond-a's centre zone, line-a unit 4), that arrives blank: it is commissioned
# from the dashboard's Commissioning page while the others feed (tests/e2e/demo_farm.mjs writes
# that farm). Two simulated RS-485 lines: pond-a's dispensers on the paper's lab rig (paper-lab),
# pond-b's on a random sea (random-sea), each line a feeder-sitl (--speed 3) with its
# feeder-bridge --dds, and feeder-gateway on a private DDS domain over loopback only
# (tests/data/cyclonedds-loopback.xml). The commissioner's hands (the known masses on the tray, a
# full hopper) are played by tests/e2e/hands.mjs on line-a's --hands socket at each prompt, so
# the person at the dashboard only presses Next and Accept. Without node there is no dashboard,
# no blank unit and no hands: the example farm as it is.
#
# The farm clock runs FEEDER_DEMO_SCALE (60) times real time, from 05:00 farm time today: one
# farm hour is one real minute, so the first meal (06:00) starts after about a minute, then
# 11:30, 17:30 and 22:00 follow 5.5, 6 and 4.5 minutes apart, and a farm day takes 24 minutes.
# The dispensers themselves dose at simulated plant speed (a 70 g dose takes some tens of
# seconds), not at the farm clock's.
#
# State (the gateway's history, the bridges' dose records, logs) goes to $BUILD/demo, emptied at
# each start; the dashboard is built into $BUILD/web/dist when a source changed. Ctrl-C stops
# everything.
set -euo pipefail

root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
build=${BUILD:-build}
case "$build" in /*) ;; *) build="$root/$build" ;; esac
scenarios=${SCENARIOS:-$root/scenarios}
listen=${FEEDER_DEMO_LISTEN:-127.0.0.1:8080}
scale=${FEEDER_DEMO_SCALE:-60}
sitl="$build/firmware/sim/feeder-sitl"
bridge="$build/gateway/bus/feeder-bridge"
gateway="$build/gateway/service/feeder-gateway"
config="$root/config/farm-example.json"

say() { echo "demo: $*"; }
die() { echo "demo: $*" >&2; exit 1; }
for x in "$sitl" "$bridge" "$gateway"; do [ -x "$x" ] || die "$x is not built (make build)"; done
for s in paper-lab random-sea; do [ -f "$scenarios/$s.json" ] || die "no scenario $scenarios/$s.json (make SCENARIOS=/path)"; done

run="$build/demo"
rm -rf "$run"
mkdir -p "$run"

# ---- stopping: every child, in reverse order of start, whatever ends the script ---------------
pids=()
names=()
stopping=0
stop_all() {
  local rc=${1:-0} i p
  [ "$stopping" -eq 1 ] && return
  stopping=1
  trap '' INT TERM # a second Ctrl-C does not cut the clean stop short
  [ ${#pids[@]} -gt 0 ] && say "stopping..."
  for ((i = ${#pids[@]} - 1; i >= 0; i--)); do
    p=${pids[i]}
    kill -TERM "$p" 2>/dev/null || true
  done
  for ((i = ${#pids[@]} - 1; i >= 0; i--)); do
    p=${pids[i]}
    for _ in $(seq 150); do kill -0 "$p" 2>/dev/null || break; sleep 0.1; done
    if kill -0 "$p" 2>/dev/null; then
      say "${names[i]} did not stop in 15 s: killed"
      kill -KILL "$p" 2>/dev/null || true
    fi
    wait "$p" 2>/dev/null || true
  done
  [ ${#pids[@]} -gt 0 ] && say "stopped (state and logs in $run)"
  exit "$rc"
}
trap 'stop_all $?' EXIT
trap 'stop_all 0' INT TERM
start() { # start NAME CMD...: a child, its output in $run/NAME.log
  local name=$1; shift
  "$@" >"$run/$name.log" 2>&1 &
  pids+=($!)
  names+=("$name")
}
tail_logs() {
  for n in "${names[@]}"; do [ -s "$run/$n.log" ] && { echo "--- $run/$n.log"; tail -n 15 "$run/$n.log"; }; done >&2
}

# ---- the dashboard ---------------------------------------------------------------------------
web_args=()
if command -v node >/dev/null && command -v npm >/dev/null; then
  dist=$("$root/tests/e2e/build_web.sh" "$root/web" "$build/web" | tail -n 1) || die "the dashboard did not build"
  web_args=(--web "$dist")
else
  say "node/npm not found (deploy/install-deps.sh installs nodejs and npm): no dashboard, the API only"
fi

# ---- the farm ----------------------------------------------------------------------------------
export CYCLONEDDS_URI="file://$root/tests/data/cyclonedds-loopback.xml"
domain=$(( (RANDOM + $$) % 200 + 1 ))
# the demo's farm: the example and the blank d-a-new (needs node, as the dashboard does)
units_a=1-3 blank_a=() n_units=6
if [ ${#web_args[@]} -gt 0 ] && node "$root/tests/e2e/demo_farm.mjs" "$config" "$run/farm.json"; then
  config="$run/farm.json" units_a=1-4 blank_a=(--blank 4 --hands "$run/hands-a.sock") n_units="7 (one blank)"
fi
say "starting two simulated lines (commissioning the dispensers takes a few seconds)..."
start sitl-a "$sitl" --bus "$run/line-a" --units "$units_a" "${blank_a[@]}" --scenario "$scenarios/paper-lab.json" --speed 3 --seed 1
start sitl-b "$sitl" --bus "$run/line-b" --units 1-3 --scenario "$scenarios/random-sea.json" --speed 3 --seed 2
for _ in $(seq 1200); do [ -L "$run/line-a" ] && [ -L "$run/line-b" ] && break; sleep 0.1; done
[ -L "$run/line-a" ] && [ -L "$run/line-b" ] || { tail_logs; die "the simulated lines did not come up"; }
for l in a b; do
  units=1-3
  [ "$l" = a ] && units=$units_a
  start "bridge-$l" "$bridge" --bus "$run/line-$l" --bus-name "line-$l" --units "$units" --state "$run/state-$l" \
    --dds --domain "$domain"
done
farm_tz=$(sed -n 's/.*"timezone": *"\([^"]*\)".*/\1/p' "$config" | head -n 1)
start_time="$(TZ=${farm_tz:-UTC} date +%F)T05:00:00$(TZ=${farm_tz:-UTC} date +%:z)"
start gateway "$gateway" --config "$config" --data "$run/data" "${web_args[@]}" \
  --listen "$listen" --port-file "$run/port" --domain "$domain" --time-scale "$scale" --start-time "$start_time"
for _ in $(seq 100); do [ -s "$run/port" ] && break; kill -0 "${pids[-1]}" 2>/dev/null || break; sleep 0.1; done
[ -s "$run/port" ] || { tail_logs; die "the gateway did not start listening on $listen (FEEDER_DEMO_LISTEN=host:port to change it)"; }
url="http://${listen%:*}:$(cat "$run/port")"
blank_note=""
if [ ${#blank_a[@]} -gt 0 ]; then
  start hands-a node "$root/tests/e2e/hands.mjs" "$url" "$run/hands-a.sock" line-a
  blank_note="
  New unit    d-a-new (pond-a, line-a unit 4) arrives blank and stays out of the meals: sign in as
              demo-operator, open Commissioning, press Commission beside d-a-new, then Start; answer
              each prompt with Next (the demo's hands put the masses on the tray and fill the
              hopper: $run/hands-a.log) and each fit with Accept; about 5 minutes with the defaults
              (shorter: fewer masses, a 15 s hold and smaller trial doses under Advanced)"
fi

cat <<EOF

  Shrimp-pond feeding demo: 2 ponds, $n_units simulated dispensers (pond-a paper-lab, pond-b random-sea)

  Dashboard   $url/${web_args:+   (sign in with a token below)}
  API         $url/api/v1   (e.g. curl -H 'Authorization: Bearer demo-viewer' $url/api/v1/meals)
  Tokens      demo-admin  demo-operator  demo-viewer  demo-integration
  Farm clock  ${scale}x real time from $start_time: meals at 06:00, 11:30, 17:30, 22:00 farm time,
              the first in about $(( 3600 / scale )) s, then every few minutes
  Logs        $run/*.log$blank_note

  Ctrl-C stops everything.

EOF

# ---- run until Ctrl-C, or until a part stops on its own --------------------------------------
set +e
while :; do
  wait -n "${pids[@]}"
  rc=$?
  [ "$stopping" -eq 1 ] && break
  for i in "${!pids[@]}"; do
    if ! kill -0 "${pids[i]}" 2>/dev/null; then
      say "${names[i]} stopped on its own (exit $rc); its log:"
      tail -n 20 "$run/${names[i]}.log" >&2
      stop_all 1
    fi
  done
done
