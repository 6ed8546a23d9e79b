#!/usr/bin/env bash
# Builds the dashboard into a build folder, never into the source tree:
#   tests/e2e/build_web.sh <web source dir> <out dir>
# <out>/src is a copy of web/ (without node_modules, dist, shots) with its own node_modules
# (npm ci, only when package-lock.json changed), and <out>/dist the Vite build (only when a
# source file is newer than the last build). Prints the dist folder on the last line.
set -euo pipefail
src=$(cd "$1" && pwd)
out=$(mkdir -p "$2" && cd "$2" && pwd)
case "$out/" in "$src/"*) echo "build_web.sh: $out is inside the source tree $src" >&2; exit 2 ;; esac
for t in node npm; do
  command -v "$t" >/dev/null || { echo "build_web.sh: '$t' not found (Debian: apt-get install nodejs npm)" >&2; exit 1; }
done
copy="$out/src"
mkdir -p "$copy"
# the sources: a fresh copy each time (small), node_modules of the copy kept
( cd "$src" && find . -mindepth 1 -maxdepth 1 ! -name node_modules ! -name dist ! -name shots -print0 ) |
  while IFS= read -r -d '' f; do rm -rf "${copy:?}/$f"; cp -a "$src/$f" "$copy/$f"; done
# dependencies: the exact versions of package-lock.json, installed again only when it changes
if ! cmp -s "$copy/package-lock.json" "$out/node_modules.lock" || [ ! -d "$copy/node_modules" ]; then
  echo "build_web.sh: npm ci in $copy" >&2
  ( cd "$copy" && npm ci --prefer-offline --no-audit --no-fund --loglevel=error >&2 )
  cp "$copy/package-lock.json" "$out/node_modules.lock"
fi
# the build, when a source is newer than the last one
dist="$out/dist"
if [ ! -f "$dist/index.html" ] || [ -n "$(cd "$src" && find . \( -name node_modules -o -name dist -o -name shots \) -prune -o -type f -newer "$dist/index.html" -print -quit)" ]; then
  echo "build_web.sh: vite build -> $dist" >&2
  ( cd "$copy" && node node_modules/vite/bin/vite.js build --outDir "$dist" --emptyOutDir --logLevel warn >&2 )
  touch "$dist/index.html"
fi
echo "$dist"
