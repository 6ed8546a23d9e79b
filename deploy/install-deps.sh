#!/usr/bin/env bash
# Installs the Debian 12 packages the build and the tests need, only those missing.
# Every dependency of the project goes through this one list, so a fresh machine
# (or CI) gets exactly what a developer's machine has.
set -euo pipefail

PACKAGES=(
  # host build
  build-essential cmake ninja-build ccache pkg-config python3
  libgtest-dev libgmock-dev
  nlohmann-json3-dev libcli11-dev libspdlog-dev libmodbus-dev
  # DDS bridge: Cyclone DDS library and headers, idlc for the generated IDL
  cyclonedds-dev cyclonedds-tools
  # calibration (least squares) and the fuzzy reference used by tests
  libceres-dev libfuzzylite-dev
  # firmware cross build
  gcc-arm-none-eabi libnewlib-arm-none-eabi
  libstdc++-arm-none-eabi-newlib libstdc++-arm-none-eabi-dev binutils-arm-none-eabi
  # the firmware image in the loop: QEMU's netduino2 (Cortex-M3) runs the F103-linked image
  qemu-system-arm
  # plots of benchmark results
  gnuplot-nox
  # the wire: a Modbus master nobody here wrote, for the register-map test
  mbpoll
  # fuzzers (libFuzzer: clang with compiler-rt's fuzzer runtime)
  clang libclang-rt-14-dev
  # the habits checked by make test: layout (.clang-format) and static checks (.clang-tidy)
  clang-format clang-tidy
  # gateway service: HTTP/WebSocket (Boost.Beast, headers only; 1.81, not 1.74: they conflict),
  # history (SQLite), API tokens (libsodium), meal times in the farm's time zone (date/tz)
  libboost1.81-dev libsqlite3-dev sqlite3 libsodium-dev libhowardhinnant-date-dev tzdata
  # bridges on other hosts: the functional test's network namespaces and veth pairs (ip netns)
  iproute2
  # load test of the API against nginx serving the same JSON
  wrk nginx-light
  # deployment test: systemd-analyze verify and systemd-sysusers on the installed units
  systemd
  # the dashboard's browser test: Debian's chromium driven by playwright-core
  chromium
)
# Node.js and npm build the dashboard (Vite 8 needs Node >= 20.19). A machine that already has a
# node (e.g. NodeSource's nodejs, which bundles npm) keeps it: Debian's npm package would conflict.
if ! command -v node >/dev/null 2>&1; then PACKAGES+=(nodejs npm); fi

missing=()
for p in "${PACKAGES[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
    missing+=("$p")
  fi
done

if [ ${#missing[@]} -eq 0 ]; then
  echo "deploy/install-deps.sh: all ${#PACKAGES[@]} packages present"
  exit 0
fi

echo "deploy/install-deps.sh: installing ${missing[*]}"
SUDO=""
if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -qq
$SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
