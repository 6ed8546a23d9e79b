# Quick start: `make demo` runs the main job, `make test` runs every test. Both install what is
# missing first (deploy/install-deps.sh, Debian packages only).
BUILD ?= build
JOBS ?= $(shell nproc)
SCENARIOS ?= $(abspath scenarios)
CMAKE_FLAGS ?=

.PHONY: all deps configure build test asan-configure test-asan demo demo-dose bench bench-api bench-line bench-store bench-scale bench-fw bench-regen bench-check fuzz soak week clean

all: build

deps:
	@bash deploy/install-deps.sh

configure: deps
	@cmake -S . -B $(BUILD) -G Ninja -DFEEDER_SCENARIO_DIR=$(SCENARIOS) $(CMAKE_FLAGS) >/dev/null

build: configure
	@cmake --build $(BUILD) -j $(JOBS)

# Every test: the main build's (unit, functional, system, fuzz, lint), and the unit tests again under ASan and
# UBSan. The system tests mostly wait on real time (Commissioning: 41 s of CPU in 392 s), so ctest runs one test
# more than there are cores (TEST_JOBS), and the asan preset (clang) compiles and then runs its unit tests, niced,
# in the background on the CPU they leave idle; make waits for both. Logs: build-asan/build.log, build-asan/ctest.log.
TEST_JOBS ?= $(shell echo $$(( $(JOBS) + 1 )))
test: build asan-configure
	@( nice -n 15 cmake --build --preset asan -j $(JOBS) --target $(ASAN_TARGETS) > $(CURDIR)/build-asan/build.log 2>&1 || exit 2; \
	   nice -n 10 ctest --preset asan-unit -j $(JOBS) --timeout 900 > $(CURDIR)/build-asan/ctest.log 2>&1 || exit 3 ) & \
	  asan=$$!; cd $(BUILD) && ctest --output-on-failure -j $(TEST_JOBS) --timeout 900; rc=$$?; \
	  wait $$asan; arc=$$?; \
	  if [ $$arc = 2 ]; then echo "asan build failed (build-asan/build.log):"; tail -40 $(CURDIR)/build-asan/build.log; exit 1; fi; \
	  if [ $$arc != 0 ]; then echo "unit tests under ASan/UBSan failed (build-asan/ctest.log):"; tail -300 $(CURDIR)/build-asan/ctest.log; exit 1; fi; \
	  echo "unit tests under ASan/UBSan (build-asan/ctest.log):"; grep -E "tests passed|Total Test time" $(CURDIR)/build-asan/ctest.log; \
	  exit $$rc

# The unit tests again, built by the asan preset (AddressSanitizer and UBSan, host only, Debug) in
# build-asan/: only the unit test programs are built there, so it costs a few minutes, not a second build.
ASAN_TARGETS = unit_tests firmware_table_tests gateway_time_tests gateway_farm_tests gateway_planner_tests gateway_store_tests \
               gateway_api_tests gateway_service_tests gateway_ctl_tests
asan-configure: deps
	@cmake --preset asan -DFEEDER_SCENARIO_DIR=$(SCENARIOS) >/dev/null

test-asan: asan-configure
	@cmake --build --preset asan -j $(JOBS) --target $(ASAN_TARGETS)
	@ctest --preset asan-unit -j $(JOBS) --timeout 900

# The main job: the example farm (2 ponds, 6 simulated dispensers on two RS-485 lines, paper-lab
# and random-sea motion), two bridges and the gateway with its dashboard; meals every few minutes
# on a fast farm clock. Prints the dashboard's address and the demo tokens; Ctrl-C stops it all.
demo: build
	@BUILD=$(BUILD) SCENARIOS=$(SCENARIOS) bash scripts/demo.sh

# The first demo: commission one simulated dispenser on the paper's rig and dose with P, Fuzzy-P and STR.
demo-dose: build
	@$(BUILD)/firmware/sim/feeder-sim demo --scenario $(SCENARIOS)/paper-lab.json --seed 1

# Benchmarks of the estimator (issue 2) on the three public scenarios; JSON and PNG in bench-out/.
bench: build
	@mkdir -p bench-out
	@for s in paper-lab random-sea still; do \
	  $(BUILD)/firmware/sim/feeder-sim bench estimator --scenario $(SCENARIOS)/$$s.json --pipeline both \
	    --seed 1 --json bench-out/estimator-$$s.json --plot bench-out/estimator-$$s.png || exit 1; \
	done

# wrk against GET /api/v1/dispensers and nginx serving the same JSON, while the bridges poll (issue 5).
bench-api: build
	@BUILD=$(BUILD) SCENARIOS=$(SCENARIOS) tests/bench/api_vs_nginx.sh docs/bench/api-vs-nginx.json

# The paced line (issue 16): units one 115200 baud line serves at 2 Hz, and at 5 Hz with one unit
# dosing, measured with feeder-sitl --pace and the real bridge, beside the computed budget (about 4 min).
bench-line: build
	@python3 tests/bench/line_bench.py --build $(BUILD) --scenarios $(SCENARIOS) --out docs/bench/line.json
# The history store at farm scale (issue 16): group-committed dose records and trend rows per second with
# synchronous=FULL beside the per-call-transaction baseline, fsyncs per batch, one dispenser's day out of a
# year of 64 units. About a minute; files in a temp dir on the disk of /tmp (set STORE_BENCH_DIR to the
# gateway's disk for its figures).
STORE_BENCH_DIR ?= /tmp
bench-store: build
	@mkdir -p docs/bench
	@$(BUILD)/gateway/store/bench_store $(STORE_BENCH_DIR) 5 > docs/bench/store-scale.json.tmp && \
	  mv docs/bench/store-scale.json.tmp docs/bench/store-scale.json && cat docs/bench/store-scale.json
# The gateway at farm scale (issue 16): 1,000 feeder-loadgen units over 20 stand-in bridges for 5 minutes, with wrk
# vs nginx and 500 WebSocket clients in the same run (docs/bench/scale.json; about 8 minutes, it occupies the
# machine). A short try: make bench-scale SCALE_UNITS=100 SCALE_S=60 SCALE_WS_CLIENTS=50 SCALE_OUT=/tmp/scale.json
SCALE_OUT ?= docs/bench/scale.json
bench-scale: build
	@BUILD=$(BUILD) SCALE_UNITS=$(SCALE_UNITS) SCALE_S=$(SCALE_S) SCALE_WS_CLIENTS=$(SCALE_WS_CLIENTS) \
	  bash scripts/bench_scale.sh $(SCALE_OUT)

# Firmware budgets: both images' flash/RAM and, under QEMU, instructions per control tick for both
# pipelines and all three controllers, stack high-water and RAM in use (docs/bench/firmware-budget.json).
bench-fw: build
	@cd $(BUILD) && ctest -R "Pil.TickBudget|firmware_arm_elf|HostFirmware.JournalWear" --output-on-failure
	@python3 scripts/fw_budget_report.py $(BUILD) docs/bench/firmware-budget.json

# docs/bench/ rewritten from the current code: the seeded simulation benchmarks (checked against the
# committed files by the bench_files_* tests), the firmware budget; bench-api stays its own (wall clock).
bench-regen: build
	@python3 scripts/bench_check.py --build $(BUILD) --scenarios $(SCENARIOS) --update
	@$(MAKE) --no-print-directory bench-fw

# Every seeded simulation file of docs/bench/ against a rerun (make test checks the cheap ones).
bench-check: build
	@python3 scripts/bench_check.py --build $(BUILD) --scenarios $(SCENARIOS)

# Every libFuzzer target (tests/fuzz: ASan + UBSan) for FUZZ_SECONDS each, one after the other, from a fresh
# corpus plus the seeds kept in the tree; prints each target's executions and edges (libFuzzer's cov) as JSON,
# also written to $(BUILD)/fuzz-report.json. CI runs the same targets for a few seconds each (ctest -L fuzz).
FUZZ_SECONDS ?= 600
fuzz: configure
	@cmake --build $(BUILD) -j $(JOBS) --target fuzz_targets
	@python3 scripts/fuzz.py $(BUILD) $(FUZZ_SECONDS) $(BUILD)/fuzz-report.json

# Crash soak (issue 17): the example farm's gateway killed -9 at random points of meals SOAK_GATEWAY_KILLS times, a
# bridge SOAK_BRIDGE_KILLS times at random points of doses (a third of them inside a configuration commit through
# the register tunnel), the units' power cut at random (feeder-sitl --faults reset); every dose against the plants'
# truth and PRAGMA integrity_check after each gateway kill (tests/functional/test_soak.cpp, seeded: SOAK_SEED).
# Writes docs/bench/soak.json as it goes; ctest runs the same test with a few kills of each kind.
SOAK_GATEWAY_KILLS ?= 100
SOAK_BRIDGE_KILLS ?= 100
SOAK_SEED ?= 17
SOAK_MAX_S ?= 14400
SOAK_OUT ?= docs/bench/soak.json
soak: build
	@FEEDER_SOAK_GATEWAY_KILLS=$(SOAK_GATEWAY_KILLS) FEEDER_SOAK_BRIDGE_KILLS=$(SOAK_BRIDGE_KILLS) \
	  FEEDER_SOAK_SEED=$(SOAK_SEED) FEEDER_SOAK_MAX_S=$(SOAK_MAX_S) FEEDER_SOAK_OUT=$(abspath $(SOAK_OUT)) \
	  nice -n 10 $(BUILD)/tests/functional_tests --gtest_filter='Soak.*'

# The long unattended week (issue 17): the example farm through 7 farm days at x600 with line noise, a line unplugged
# for an hour, a unit's power cut mid-dose, a hopper left to run dry, a gateway kill and a restart
# (tests/functional/test_week.cpp, about 20 min); writes docs/bench/week.json.
WEEK_SEED ?= 5
WEEK_OUT ?= docs/bench/week.json
week: build
	@FEEDER_WEEK_SEED=$(WEEK_SEED) FEEDER_WEEK_OUT=$(abspath $(WEEK_OUT)) \
	  nice -n 10 $(BUILD)/tests/functional_tests --gtest_filter='Week.*'

clean:
	@rm -rf $(BUILD) build-asan
