#!/usr/bin/env python3
"""The paced line measured: how many units one 115200 baud RS-485 line serves, beside the computed budget.

One feeder-sitl --pace (every character its 10 bit times, the t3.5 silence before every frame, a
driver turnaround; firmware/sim/include/feeder/sim/paced_wire.hpp) holds --max-units units. For a
unit count N, a real feeder-bridge polls units 1..N at the rate (--poll-ms 1000/rate) and logs every
live state it publishes (trace level); after every unit has answered once, each unit's states are
counted over a window. N is served when every unit's state rate is at least 90 % of the nominal rate
(the criterion). The largest N served is searched at 2 Hz with no dose, and at 5 Hz with unit 1
dosing the whole time (a queue of doses, sent one after the other). Prints one JSON object and
writes it to --out.
"""
import argparse
import json
import os
import re
import selectors
import shutil
import signal
import subprocess
import sys
import tempfile
import time

STATE_RE = re.compile(rb" unit (\d+): mode (\d+)")
MODE_DOSING = 2  # unit_mode dosing (protocol/feeder-registers.json)
CRITERION = 0.9


def log(*a):
    print("line_bench:", *a, file=sys.stderr, flush=True)


def computed_budget(bridge, baud, rate_hz):
    out = subprocess.run([bridge, "--line-budget", "--baud", str(baud)], check=True, capture_output=True).stdout
    b = json.loads(out)
    return b, int(b["computed_polls_per_s"] // rate_hz)


class Trial:
    """One feeder-bridge polling units 1..n of the line; counts each unit's published states."""

    def __init__(self, args, work, n, rate_hz, dosing, tag, index):
        self.n, self.rate_hz, self.dosing = n, rate_hz, dosing
        state = os.path.join(work, f"state-{tag}")
        cmd = [args.bridge, "--bus", args.bus_path, "--units", f"1-{n}", "--state", state,
               "--poll-ms", str(round(1000 / rate_hz)), "--log-level", "trace", "--baud", str(args.baud)]
        if dosing:
            # unit 1 doses all along: more doses than the window can finish, each its own id
            # (ids never repeat across trials: the unit's journal remembers them)
            base = 100000 + 1000 * index
            for i in range(40):
                cmd += ["--dose", f"1:{base + i}:20000"]
        self.p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        self.counts = {}
        self.offline = 0
        self.unit1_dosing_states = 0  # unit 1's states in the window that say it is dosing
        self.dose_events = {"dose_sent": 0, "dose_running": 0, "dose_final": 0}  # the whole run
        self.buf = b""

    def pump(self, until, counting):
        sel = selectors.DefaultSelector()
        sel.register(self.p.stderr, selectors.EVENT_READ)
        while time.monotonic() < until:
            if not sel.select(timeout=max(0.0, min(0.2, until - time.monotonic()))):
                continue
            chunk = os.read(self.p.stderr.fileno(), 65536)
            if not chunk:
                break
            self.buf += chunk
            *lines, self.buf = self.buf.split(b"\n")
            for line in lines:
                m = STATE_RE.search(line)
                if m:
                    u = int(m.group(1))
                    if counting:
                        self.counts[u] = self.counts.get(u, 0) + 1
                        if u == 1 and int(m.group(2)) == MODE_DOSING:
                            self.unit1_dosing_states += 1
                    else:
                        self.counts.setdefault(u, 0)
                    continue
                if b"unit_offline" in line and counting:
                    self.offline += 1
                for k in self.dose_events:
                    if (b" " + k.encode() + b":") in line:
                        self.dose_events[k] += 1
        sel.close()

    def run(self, window_s, warmup_limit_s):
        # warm-up: every unit identified and polled once (a unit's first slot identifies it)
        t_end = time.monotonic() + warmup_limit_s
        while time.monotonic() < t_end and len(self.counts) < self.n:
            self.pump(time.monotonic() + 0.2, counting=False)
        seen = len(self.counts)
        self.pump(time.monotonic() + 1.0, counting=False)  # a round after the last identify
        self.counts = {}
        t0 = time.monotonic()
        self.pump(t0 + window_s, counting=True)
        elapsed = time.monotonic() - t0
        self.p.send_signal(signal.SIGTERM)
        try:
            self.p.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.p.kill()
            self.p.wait()
        rates = [self.counts.get(u, 0) / elapsed for u in range(1, self.n + 1)]
        total = sum(self.counts.values()) / elapsed
        dosing_share = self.unit1_dosing_states / max(1, self.counts.get(1, 0))
        return {"units": self.n, "rate_hz": self.rate_hz, "seen_in_warmup": seen, "window_s": round(elapsed, 2),
                "min_unit_hz": round(min(rates), 3), "mean_unit_hz": round(sum(rates) / len(rates), 3),
                "unit1_hz": round(rates[0], 3), "polls_per_s": round(total, 2), "offline_events": self.offline,
                "unit1_dosing_share": round(dosing_share, 3), "dose_events": self.dose_events,
                "served": seen == self.n and min(rates) >= CRITERION * self.rate_hz and self.offline == 0
                and (not self.dosing or dosing_share >= 0.5)}


def largest_served(args, work, rate_hz, dosing, start, window_s):
    """Largest N served (monotone in N): from the computed guess, bracket by steps of 4, then bisect."""
    trials = []

    def served(n):
        t = Trial(args, work, n, rate_hz, dosing, f"{rate_hz}-{n}-{len(trials)}",
                  len(trials) + (0 if rate_hz < 3 else 100)).run(window_s, 30)
        log(json.dumps(t))
        trials.append(t)
        return t["served"]

    n = max(1, min(start, args.max_units))
    if served(n):
        lo, hi = n, None
        while hi is None:
            nxt = min(lo + 4, args.max_units)
            if nxt == lo:
                return lo, trials  # every unit of the line served
            if served(nxt):
                lo = nxt
            else:
                hi = nxt
    else:
        hi, lo = n, 0
        while lo == 0:
            nxt = max(hi - 4, 1)
            if served(nxt):
                lo = nxt
            elif nxt == 1:
                return 0, trials
            else:
                hi = nxt
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if served(mid):
            lo = mid
        else:
            hi = mid
    return lo, trials


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--build", default="build")
    ap.add_argument("--scenarios", default="scenarios")
    ap.add_argument("--out", default="")
    ap.add_argument("--baud", type=int, default=115200)
    ap.add_argument("--max-units", type=int, default=48)
    ap.add_argument("--window-2hz-s", type=float, default=20.0)
    ap.add_argument("--window-5hz-s", type=float, default=12.0)
    args = ap.parse_args()
    sitl = os.path.join(args.build, "firmware/sim/feeder-sitl")
    args.bridge = os.path.join(args.build, "gateway/bus/feeder-bridge")
    for exe in (sitl, args.bridge):
        if not os.access(exe, os.X_OK):
            sys.exit(f"line_bench: {exe} is not built (make build)")
    scenario = os.path.join(args.scenarios, "paper-lab.json")
    if not os.path.exists(scenario):
        sys.exit(f"line_bench: no scenario {scenario} (--scenarios DIR)")

    t_start = time.monotonic()
    work = tempfile.mkdtemp(prefix="feeder-line-bench-")
    args.bus_path = os.path.join(work, "rs485")
    sitl_log = open(os.path.join(work, "sitl.log"), "wb")
    sp = subprocess.Popen([sitl, "--bus", args.bus_path, "--units", f"1-{args.max_units}", "--scenario", scenario,
                           "--pace", "--baud", str(args.baud), "--seed", "1"], stdout=sitl_log, stderr=sitl_log)
    try:
        t_end = time.monotonic() + 120
        while not os.path.islink(args.bus_path):
            if sp.poll() is not None or time.monotonic() > t_end:
                sys.exit("line_bench: feeder-sitl did not make its line: " + open(sitl_log.name).read())
            time.sleep(0.1)
        budget_5, computed_5 = computed_budget(args.bridge, args.baud, 5.0)
        computed_2 = int(budget_5["computed_polls_per_s"] // 2.0)
        log(f"computed: {budget_5['computed_polls_per_s']:.1f} polls/s, {computed_2} units at 2 Hz, {computed_5} at 5 Hz")
        n2, trials2 = largest_served(args, work, 2.0, False, computed_2, args.window_2hz_s)
        n5, trials5 = largest_served(args, work, 5.0, True, computed_5, args.window_5hz_s)
    finally:
        sp.send_signal(signal.SIGTERM)
        try:
            sp.wait(timeout=10)
        except subprocess.TimeoutExpired:
            sp.kill()
        sitl_log.close()
        sitl_tail = open(sitl_log.name, encoding="utf-8", errors="replace").read().strip().splitlines()[-2:]
        shutil.rmtree(work, ignore_errors=True)

    def best_polls(trials):
        # the line's measured capacity: the most states per second any trial carried
        return max(t["polls_per_s"] for t in trials)

    result = {
        "baud": args.baud,
        "bits_per_char": 10,
        "criterion": f"every unit's published state rate >= {CRITERION:.0%} of nominal over the window, "
                     "every unit answered, no unit_offline; at 5 Hz also unit 1 dosing in at least half its states",
        "wire_model": "feeder-sitl --pace: 10 bits a character, t3.5 = 1750 us before every frame (both directions), "
                      "10 us driver turnaround (one bit time: an auto-direction adapter's DE lead; a MAX485's "
                      "own enable is under 70 ns)",
        "line_units_2hz": n2,
        "line_units_5hz": n5,
        "line_units_5hz_dosing_unit": 1,
        "computed_units_2hz": computed_2,
        "computed_units_5hz": computed_5,
        "computed_polls_per_s": round(budget_5["computed_polls_per_s"], 2),
        "computed_poll_ms": round(budget_5["poll_ms"], 3),
        "measured_polls_per_s_2hz": best_polls(trials2),
        "measured_polls_per_s_5hz": best_polls(trials5),
        # every unit at its full rate: the measured capacity shared out (the 90 % criterion admits more)
        "full_rate_units_2hz": int(best_polls(trials2) // 2.0),
        "full_rate_units_5hz": int(best_polls(trials5) // 5.0),
        "measured_poll_ms": round(1000.0 / max(best_polls(trials2), best_polls(trials5)), 3),
        # the wire alone: request, t3.5, reply, t3.5, two turnarounds (what --pace imposes)
        "wire_poll_ms": round(budget_5["bytes_per_poll"] * 10e3 / args.baud + 2 * 1.75 + 2 * 0.01, 3),
        "computed_budget": budget_5,
        "trials_2hz": trials2,
        "trials_5hz_one_dosing": trials5,
        "sitl": sitl_tail,
        "wall_s": round(time.monotonic() - t_start, 1),
    }
    text = json.dumps(result, indent=1)
    print(text)
    if args.out:
        with open(args.out, "w", encoding="utf-8") as f:
            f.write(text + "\n")


if __name__ == "__main__":
    main()
