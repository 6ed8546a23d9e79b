#!/usr/bin/env bash
# Browser test of the dashboard against the real system (ctest: e2e_dashboard):
# two feeder-sitl lines (pond-a on paper-lab, units 1-4 of which unit 4 blank, with the
# commissioner's hands on $run/hands-a.sock; pond-b on random-sea, units 1-3; --speed 3), a
# feeder-bridge --dds per line, and feeder-gateway with the demo's farm (config/farm-example.json
# and the blank d-a-new, tests/e2e/demo_farm.mjs) serving a dashboard built into the build folder,
# all on a private DDS domain over loopback; then web/tests/e2e.mjs.
#
#   tests/e2e/run_e2e.sh [--build DIR] [--source DIR] [--scenarios DIR] [--sitl EXE] [--bridge EXE]
#                        [--gateway EXE] [--keep] [--serve]
#
# Defaults: --source is this checkout, --build is <source>/build, --scenarios scenarios/,
# the executables those of --build. Screenshots go to <build>/e2e-shots, logs and state to
# <build>/e2e-run (kept: ctest shows the log tails on a failure; --keep keeps the state too).
# --serve starts the same system and waits for Ctrl-C instead of running the browser test.
# Everything started here is stopped at the end whatever happens (trap).
#
# The injected fault (FEEDER_FAULT_CMD): SIGSTOP of pond-b's feeder-sitl. Its three units stop
# answering, the bridge reports each offline after offline_after failed polls, and the gateway
# raises a unit_offline alarm per unit. This was chosen over a scenario `faults` entry because it
# happens exactly when the test asks for it (a scenario fault fires at a fixed plant time, which
# may fall before the alarm step and would then not be a *new* alarm), and it needs no dose to be
# running. A watcher started here sends SIGCONT once one unit_offline alarm is acknowledged (the
# step's end), so the units are back for the later steps; teardown sends SIGCONT too.
set -euo pipefail

here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
source_dir=$(cd "$here/../.." && pwd)
build_dir="" scenarios="" sitl="" bridge="" gateway="" keep=0 serve=0
while [ $# -gt 0 ]; do
  case "$1" in
    --build) build_dir=$2; shift 2 ;;
    --source) source_dir=$2; shift 2 ;;
    --scenarios) scenarios=$2; shift 2 ;;
    --sitl) sitl=$2; shift 2 ;;
    --bridge) bridge=$2; shift 2 ;;
    --gateway) gateway=$2; shift 2 ;;
    --keep) keep=1; shift ;;
    --serve) serve=1; shift ;;
    -h|--help) sed -n '2,24p' "$0"; exit 0 ;;
    *) echo "run_e2e.sh: unknown option $1" >&2; exit 2 ;;
  esac
done
build_dir=$(cd "${build_dir:-$source_dir/build}" && pwd)
scenarios=${scenarios:-$source_dir/scenarios}
sitl=${sitl:-$build_dir/firmware/sim/feeder-sitl}
bridge=${bridge:-$build_dir/gateway/bus/feeder-bridge}
gateway=${gateway:-$build_dir/gateway/service/feeder-gateway}
chromium=${FEEDER_CHROMIUM:-/usr/bin/chromium}

fail() { echo "run_e2e.sh: $*" >&2; exit 1; }
# what is missing fails the test with what to install: a browser test that cannot run is not a pass
for t in node npm; do command -v "$t" >/dev/null || fail "'$t' not found: install nodejs and npm (deploy/install-deps.sh)"; done
[ -x "$chromium" ] || fail "$chromium not found: install chromium (deploy/install-deps.sh)"
for x in "$sitl" "$bridge" "$gateway"; do [ -x "$x" ] || fail "$x not built"; done
for s in paper-lab random-sea; do [ -f "$scenarios/$s.json" ] || fail "no scenario $scenarios/$s.json"; done

run="$build_dir/e2e-run"
shots="$build_dir/e2e-shots"
rm -rf "$run"
mkdir -p "$run"
if [ "$serve" -eq 0 ]; then rm -rf "$shots"; mkdir -p "$shots"; fi

# ---- teardown: every child, whatever happened ------------------------------------------------
pids=()
stop_pid() { # SIGCONT first (a stopped process never sees SIGTERM), SIGTERM, 15 s, SIGKILL
  local p=$1 i
  kill -0 "$p" 2>/dev/null || { wait "$p" 2>/dev/null || true; return 0; }
  kill -CONT "$p" 2>/dev/null || true
  kill -TERM "$p" 2>/dev/null || true
  for i in $(seq 150); do kill -0 "$p" 2>/dev/null || break; sleep 0.1; done
  kill -KILL "$p" 2>/dev/null || true
  wait "$p" 2>/dev/null || true
}
teardown() {
  local rc=$? i
  trap - EXIT INT TERM
  # a gateway restarted by the test (gateway-restart.sh) first
  if [ -s "$run/gateway.pid" ]; then stop_pid "$(cat "$run/gateway.pid")" || true; fi
  for ((i = ${#pids[@]} - 1; i >= 0; i--)); do stop_pid "${pids[i]}"; done # gateway first, lines last
  if [ "$rc" -ne 0 ]; then
    for f in gateway bridge-a bridge-b sitl-a sitl-b hands-a; do
      [ -s "$run/$f.log" ] && { echo "--- $run/$f.log (tail)"; tail -n 25 "$run/$f.log"; }
    done
  elif [ "$keep" -eq 0 ]; then
    rm -rf "$run/data" "$run/state-a" "$run/state-b"
  fi
  echo "run_e2e.sh: screenshots in $shots, logs in $run (exit $rc)"
  exit "$rc"
}
trap teardown EXIT
trap 'exit 130' INT
trap 'exit 143' TERM
start() { # start LOG CMD...: a child with its output in $run/LOG.log
  local log=$1; shift
  "$@" >"$run/$log.log" 2>&1 &
  pids+=($!)
}

# ---- the dashboard, built in the build folder ---------------------------------------------------
dist=$("$here/build_web.sh" "$source_dir/web" "$build_dir/web" | tail -n 1)
[ -f "$dist/index.html" ] || fail "no dashboard build in $dist"

# ---- the farm: two lines, two bridges, the gateway ----------------------------------------------
export CYCLONEDDS_URI="file://$source_dir/tests/data/cyclonedds-loopback.xml"
domain=$(( (RANDOM + $$) % 200 + 1 ))
start sitl-a "$sitl" --bus "$run/line-a" --units 1-4 --blank 4 --hands "$run/hands-a.sock" \
  --scenario "$scenarios/paper-lab.json" --speed 3 --seed 21
start sitl-b "$sitl" --bus "$run/line-b" --units 1-3 --scenario "$scenarios/random-sea.json" --speed 3 --seed 22
sitl_b_pid=${pids[1]}
for i in $(seq 1200); do [ -L "$run/line-a" ] && [ -L "$run/line-b" ] && break; sleep 0.1; done
[ -L "$run/line-a" ] && [ -L "$run/line-b" ] || fail "the SITL lines did not come up within 120 s"
for l in a b; do
  units=1-3
  [ "$l" = a ] && units=1-4
  start "bridge-$l" "$bridge" --bus "$run/line-$l" --bus-name "line-$l" --units "$units" --state "$run/state-$l" \
    --dds --domain "$domain"
done
# The farm clock: real time, but from 08:00 farm-local of today (between the 06:00 and 11:30
# meals), so no scheduled meal competes with the test's manual dose and calibration whatever the
# wall clock says. Of today's date: the dashboard follows the farm clock (GET /farm `now`), but a
# farm day other than the wall clock's would puzzle whoever reads the screenshots.
farm_tz=$(node -e 'console.log(JSON.parse(require("fs").readFileSync(process.argv[1])).farm.timezone)' \
  "$source_dir/config/farm-example.json")
start_time="$(TZ=$farm_tz date +%F)T08:00:00$(TZ=$farm_tz date +%:z)"
node "$here/demo_farm.mjs" "$source_dir/config/farm-example.json" "$run/farm.json" || fail "cannot write the demo farm"
# --handover-ahead-min 0: no meal is handed to the lines ahead. A handed-over meal's plan is fixed when it is
# handed over (up to 120 min ahead by default), and the gateway adds no make-up to it at its time, so with the
# default the browser test's stop-all mid-meal (the next meal a minute later) would see no make-up at all: the
# make-up rule is tested here where the gateway applies it, and that gap is for the gateway to close (issue 14,
# finding 1; the stale banner's step reads the handover the gateway reports, whichever it is).
gateway_args=(--config "$run/farm.json" --data "$run/data" --web "$dist" --domain "$domain" --rate-limit 0 --time-scale 1
  --handover-ahead-min 0)
start gateway "$gateway" "${gateway_args[@]}" --listen 127.0.0.1:0 --port-file "$run/port" --start-time "$start_time"
gateway_pid=${pids[-1]}
started_s=$(date +%s)
for i in $(seq 200); do [ -s "$run/port" ] && break; sleep 0.1; done
[ -s "$run/port" ] || fail "the gateway did not listen within 20 s"
port=$(cat "$run/port")
url="http://127.0.0.1:$port"
# The gateway gone and back (issue 14 finding 3, the stale-data banner): FEEDER_GATEWAY_KILL_CMD kills it
# with SIGKILL, FEEDER_GATEWAY_START_CMD starts it again on the same port and data, its farm clock where
# the first one's is now (real time from $start_time). The restarted one's pid is in $run/gateway.pid,
# which the teardown stops too.
cat >"$run/gateway-restart.sh" <<EOS
#!/usr/bin/env bash
# written by run_e2e.sh: the e2e gateway started again where the first one left off
set -euo pipefail
now=\$(( \$(date -d $(printf %q "$start_time") +%s) + \$(date +%s) - $started_s ))
start=\$(TZ=$(printf %q "$farm_tz") date -d "@\$now" +%FT%T%:z)
$(printf '%q ' "$gateway" "${gateway_args[@]}") --listen 127.0.0.1:$port --start-time "\$start" >>$(printf %q "$run/gateway.log") 2>&1 &
echo \$! >$(printf %q "$run/gateway.pid")
EOS
chmod +x "$run/gateway-restart.sh"
node "$here/wait.mjs" online "$url" 7 60 || fail "not all 7 dispensers online within 60 s"
echo "run_e2e.sh: gateway $url (DDS domain $domain), dashboard $dist"

if [ "$serve" -eq 1 ]; then
  start hands-a node "$here/hands.mjs" "$url" "$run/hands-a.sock" line-a
  echo "run_e2e.sh: serving; pond-b's feeder-sitl is pid $sitl_b_pid; d-a-new is blank (hands: $run/hands-a.sock); Ctrl-C stops everything"
  sleep infinity &
  pids+=($!)
  wait $! || true
  exit 0
fi

# ---- the fault: pond-b's line stops answering; it comes back once the alarm is acknowledged -----
node "$here/wait.mjs" resume "$url" "$sitl_b_pid" 300 >"$run/fault-watcher.log" 2>&1 &
pids+=($!)
export FEEDER_FAULT_CMD="kill -STOP $sitl_b_pid"
export FEEDER_GATEWAY_KILL_CMD="kill -KILL $gateway_pid" FEEDER_GATEWAY_START_CMD="$run/gateway-restart.sh"

# ---- the browser test ----------------------------------------------------------------------------
export FEEDER_URL="$url" FEEDER_SHOTS="$shots" FEEDER_CHROMIUM="$chromium" FEEDER_UNITS=7
# the blank unit and the hands the test plays at its prompts (tests/e2e/hands.mjs, imported)
export FEEDER_BLANK=d-a-new FEEDER_HANDS="$run/hands-a.sock" FEEDER_HANDS_JS="$here/hands.mjs"
# the build copy of web/tests/e2e.mjs (build_web.sh copied it), so playwright-core resolves from
# the copy's node_modules; in the background, so a signal reaches the trap at once
# (its output also in $run/e2e.log)
node "$build_dir/web/src/tests/e2e.mjs" >"$run/e2e.log" 2>&1 &
e2e_pid=$!
pids+=("$e2e_pid")
tail -n +1 -f --pid="$e2e_pid" "$run/e2e.log" &
pids+=($!)
e2e_rc=0
wait "$e2e_pid" || e2e_rc=$?
sleep 0.3 # tail's last lines
exit "$e2e_rc"
