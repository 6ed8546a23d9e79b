#!/usr/bin/env python3
"""make fuzz: runs every libFuzzer target of the build for a stated time and prints each one's executions and edges.

Usage: scripts/fuzz.py BUILD_DIR SECONDS [REPORT.json]. The targets come from BUILD_DIR/tests/fuzz/fuzz_targets.txt
(written by tests/fuzz/CMakeLists.txt: "name;binary;seed dir;..."). Each runs from a fresh corpus in
BUILD_DIR/fuzz-run/<name> plus its seed folders of the tree, one after the other (the machine's cores are shared;
a fuzzer is one process). "edges" is libFuzzer's cov: (edges of the instrumented code reached), "features" its
ft:. Exit status 1 when any target found a crash, a leak or a broken invariant; its input is in
BUILD_DIR/fuzz-run/artifacts/.
"""
import json
import os
import re
import shutil
import subprocess
import sys


def run(name, exe, seeds, seconds, run_dir):
    corpus = os.path.join(run_dir, name)
    artifacts = os.path.join(run_dir, "artifacts")
    shutil.rmtree(corpus, ignore_errors=True)
    os.makedirs(corpus)
    os.makedirs(artifacts, exist_ok=True)
    cmd = [exe, f"-max_total_time={seconds}", "-rss_limit_mb=2048", "-print_final_stats=1",
           f"-artifact_prefix={artifacts}/", corpus] + [s for s in seeds if os.path.isdir(s)]
    p = subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, errors="replace")
    log = p.stderr
    with open(os.path.join(run_dir, name + ".log"), "w") as f:
        f.write(log)
    execs = re.findall(r"stat::number_of_executed_units:\s*(\d+)", log)
    cov = re.findall(r"\bcov: (\d+) ft: (\d+) corp: (\d+)", log)
    return {
        "target": name,
        "seconds": seconds,
        "executions": int(execs[-1]) if execs else None,
        "edges": int(cov[-1][0]) if cov else None,
        "features": int(cov[-1][1]) if cov else None,
        "corpus": int(cov[-1][2]) if cov else None,
        "finding": p.returncode != 0,
    }


def main():
    if len(sys.argv) < 3:
        sys.exit(__doc__)
    build, seconds = sys.argv[1], int(sys.argv[2])
    manifest = os.path.join(build, "tests", "fuzz", "fuzz_targets.txt")
    if not os.path.exists(manifest):
        sys.exit(f"fuzz: {manifest} missing: configure and build the fuzz_targets target first")
    run_dir = os.path.join(build, "fuzz-run")
    results = []
    for line in open(manifest):
        parts = [x for x in line.strip().split(";") if x]
        if len(parts) < 2:
            continue
        name, exe, seeds = parts[0], parts[1], parts[2:]
        if not os.path.exists(exe):
            sys.exit(f"fuzz: {exe} not built (cmake --build {build} --target fuzz_targets)")
        print(f"fuzz: {name} for {seconds} s ...", file=sys.stderr, flush=True)
        results.append(run(name, exe, seeds, seconds, run_dir))
        print(json.dumps(results[-1]), file=sys.stderr, flush=True)
    report = {"seconds_per_target": seconds, "targets": results}
    text = json.dumps(report, indent=2)
    print(text)
    if len(sys.argv) > 3:
        with open(sys.argv[3], "w") as f:
            f.write(text + "\n")
    sys.exit(1 if any(r["finding"] for r in results) else 0)


if __name__ == "__main__":
    main()
