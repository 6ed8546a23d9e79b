#!/usr/bin/env bash
# Runs clang-tidy (.clang-tidy) on every project translation unit of a configured build (ctest `lint_tidy`).
# Usage: scripts/check-tidy.sh <build dir> [jobs]. The build dir's compile_commands.json names the units; the
# generated headers must exist (the build made them). Sources under the build dir (generated code) are left out:
# their generator is what gets fixed.
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/.." && pwd)
BUILD=$(cd "${1:?usage: check-tidy.sh <build dir> [jobs]}" && pwd)
JOBS=${2:-$(nproc)}
TIDY=${CLANG_TIDY:-clang-tidy}
command -v "$TIDY" >/dev/null || { echo "check-tidy: $TIDY not found: apt-get install clang-tidy" >&2; exit 1; }
[[ -f "$BUILD/compile_commands.json" ]] || { echo "check-tidy: no $BUILD/compile_commands.json: configure first" >&2; exit 1; }
# Project sources only: not the build tree, not third-party code.
mapfile -t units < <(python3 - "$BUILD/compile_commands.json" "$ROOT" "$BUILD" <<'PY'
import json, os, sys
db, root, build = sys.argv[1:4]
seen = set()
for e in json.load(open(db)):
    f = os.path.realpath(os.path.join(e["directory"], e["file"]))
    if f.startswith(root + "/") and not f.startswith(build + "/") and f not in seen:
        seen.add(f)
        print(f)
PY
)
# Headers of the project's own folders, by absolute path so that the build tree (idlc's and the protocol
# generator's output) is not among them.
HEADERS="^$ROOT/(firmware|gateway|protocol|tests)/"
echo "check-tidy: ${#units[@]} translation units, $JOBS jobs"
# xargs exits non-zero when any clang-tidy does, i.e. when any unit has a finding (WarningsAsErrors: '*').
# nice: it runs beside the real-time system tests, whose timing must not suffer.
if ! printf '%s\n' "${units[@]}" | nice -n 10 xargs -P "$JOBS" -n 4 "$TIDY" --quiet -p "$BUILD" --header-filter="$HEADERS" > "$BUILD/clang-tidy.log" 2>&1; then
    grep -E "error:|warning:" "$BUILD/clang-tidy.log" | sort -u | head -100 >&2
    echo "check-tidy: findings above (full log: $BUILD/clang-tidy.log)" >&2
    exit 1
fi
echo "check-tidy: clean"
