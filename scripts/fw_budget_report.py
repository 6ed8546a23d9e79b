#!/usr/bin/env python3
"""Merges the firmware budget figures of one run into one JSON: the images' flash and RAM
(tests/arm/check_elf.sh: the board's, the PIL variant's and the bootloader's), the PIL reports of both pipelines (functional/test_pil.cpp) and the
flash journal's wear over days of doses (unit/test_host_firmware.cpp, JournalWearOverDaysOfDoses)."""
import json
import os
import subprocess
import sys
from pathlib import Path


def main() -> int:
    if len(sys.argv) != 3:
        print("usage: fw_budget_report.py BUILD_DIR OUT.json", file=sys.stderr)
        return 2
    build, out = Path(sys.argv[1]), Path(sys.argv[2])
    root = Path(__file__).resolve().parent.parent
    images = {}
    # the board's application against its slot (pages 9..47), the bootloader against its 8 KB
    # (pages 0..7, docs/firmware-update.md), the QEMU image against the 48 KB below the journal
    budgets = {"feeder-fw": 39936, "feeder-fw-pil": 49152, "feeder-boot": 8192}
    for name, flash_budget in budgets.items():
        elf = build / "firmware-arm" / f"{name}.elf"
        env = dict(os.environ, FLASH_BUDGET=str(flash_budget))
        r = subprocess.run([str(root / "tests/arm/check_elf.sh"), str(elf)], capture_output=True, text=True, env=env)
        if r.returncode != 0:
            print(r.stderr, file=sys.stderr)
            return 1
        images[name] = json.loads(r.stdout.strip().splitlines()[-1])
    pil = {}
    for p in ("best", "paper"):
        f = build / f"pil-budget-{p}.json"
        if not f.exists():
            print(f"fw_budget_report.py: {f} missing: run ctest -R Pil.TickBudget first", file=sys.stderr)
            return 1
        r = json.loads(f.read_text())
        pil[p] = {k: r[k] for k in ("ticks", "worst_tick_instructions", "worst_share_of_tick", "idle", "dosing",
                                   "static_ram_bytes", "stack_region_bytes", "stack_used_max_bytes",
                                   "ram_used_bytes", "doses")}
    wear_file = build / "journal-wear.json"
    if not wear_file.exists():
        print(f"fw_budget_report.py: {wear_file} missing: run ctest -R HostFirmware.JournalWear first", file=sys.stderr)
        return 1
    wear = json.loads(wear_file.read_text())
    wear["what"] = ("the flash journal over 6 days of 50 doses (after warm_up_doses past the ring's first, erase-free trip) through the firmware's main loop on the host board, "
                    "programs and erases counted by the RAM flash model (board::RamFlash); life = pages x "
                    "cycles_per_page / pages_erased_per_dose (wear is even over the ring)")
    doc = {
        "what": "firmware budgets: image sizes (check_elf.sh) and tick cost, stack and RAM measured under "
                "qemu-system-arm -M netduino2 -icount shift=0 (instructions stand in for cycles)",
        "budgets": {"flash_bytes": 49152, "app_slot_bytes": 39936, "app_aim_bytes": 36864, "boot_flash_bytes": 8192,
                    "ram_bytes": 12288, "tick_cycles": 7.2e6,
                    "tick_share": 0.05},
        "images": images,
        "pil": pil,
        "journal": wear,
    }
    out.write_text(json.dumps(doc, indent=2) + "\n")
    print(json.dumps({"images": images, "worst_tick_instructions": {p: pil[p]["worst_tick_instructions"] for p in pil},
                      "ram_used_bytes": {p: pil[p]["ram_used_bytes"] for p in pil},
                      "journal": {k: wear[k] for k in ("bytes_programmed_per_dose", "pages_erased_per_dose",
                                                        "erase_life_doses")}}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
