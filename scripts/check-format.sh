#!/usr/bin/env bash
# Checks that every C++ file in the repository is laid out by .clang-format (ctest `lint_format`).
# To fix: scripts/check-format.sh --fix (rewrites the files in place).
set -euo pipefail
cd "$(dirname "$0")/.."
CLANG_FORMAT=${CLANG_FORMAT:-clang-format}
command -v "$CLANG_FORMAT" >/dev/null || { echo "check-format: $CLANG_FORMAT not found: apt-get install clang-format" >&2; exit 1; }
mapfile -t files < <(git ls-files -- '*.cpp' '*.hpp' '*.h' '*.c' ':!:web/node_modules/**')
if [[ "${1:-}" == "--fix" ]]; then
    "$CLANG_FORMAT" -i "${files[@]}"
    exit 0
fi
if ! "$CLANG_FORMAT" --dry-run -Werror "${files[@]}"; then
    echo "check-format: the files above are not laid out by .clang-format; run scripts/check-format.sh --fix" >&2
    exit 1
fi
echo "check-format: ${#files[@]} files laid out by .clang-format"
