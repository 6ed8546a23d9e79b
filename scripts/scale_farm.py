#!/usr/bin/env python3
"""The farm of the scale bench (make bench-scale): P ponds of D dispensers on B buses of U units each.

    scripts/scale_farm.py --bridges 20 --units 50 --ponds 100 --out farm.json [--meals 06:00,09:00,12:00,18:00]

Pond p's dispensers are consecutive units: dispenser k of all of them (k = 0 .. B*U-1) is on bus
line-NN (NN = k // U + 1, the names feeder-loadgen units gives its bridges) at address k % U + 1, so
a pond sits on one or two lines, as a farm groups a line per pond group. Each pond has two zones
(the dispensers split between them) and the same meals. Policies, feeding table and users (the demo
tokens) come from config/farm-example.json, so the bench's tokens are the demo's.
"""
import argparse
import datetime
import json
import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def build(bridges, units, ponds, meals, bus_prefix, stock_count, abw_g):
    total = bridges * units
    if ponds < 1 or total % ponds:
        sys.exit(f"scale_farm: {total} dispensers ({bridges} x {units}) do not split evenly over {ponds} ponds: "
                 f"choose --ponds dividing {total}")
    per_pond = total // ponds
    if per_pond < 2:
        sys.exit(f"scale_farm: {per_pond} dispenser a pond; each pond's two zones need one each: fewer --ponds")
    example = json.load(open(os.path.join(ROOT, "config", "farm-example.json")))
    shares = [round(1.0 / len(meals), 6)] * len(meals)
    shares[-1] = round(1.0 - sum(shares[:-1]), 6)
    sampled = (datetime.date.today() - datetime.timedelta(days=7)).isoformat()
    farm = {
        "format": "feeder-farm/1",
        "farm": {"name": f"Scale bench: {ponds} ponds, {total} dispensers on {bridges} lines",
                 "timezone": example["farm"]["timezone"]},
        "buses": [{"name": f"{bus_prefix}{b + 1:02d}", "device": f"/dev/ttyLG{b}", "baud": 115200}
                  for b in range(bridges)],
        "feeding_table": example["feeding_table"],
        "policies": example["policies"],
        "ponds": [],
        "dispensers": [],
        "users": example["users"],
    }
    width = 10.0 * per_pond  # 10 m of pond per dispenser, 20 m deep
    for p in range(ponds):
        pid = f"pond-{p + 1:03d}"
        half = per_pond // 2
        zones = [
            {"id": f"{pid}-inlet", "name": "Inlet half", "rect_m": {"x": 0, "y": 0, "w": 10.0 * half, "h": 20},
             "neighbours": [f"{pid}-drain"], "prior_weight": 1},
            {"id": f"{pid}-drain", "name": "Drain half",
             "rect_m": {"x": 10.0 * half, "y": 0, "w": width - 10.0 * half, "h": 20},
             "neighbours": [f"{pid}-inlet"], "prior_weight": 1},
        ]
        farm["ponds"].append({
            "id": pid,
            "name": f"Pond {p + 1}",
            "area_m2": width * 20,
            "stock": {"count": stock_count, "abw_g": abw_g, "sampled_on": sampled, "growth_g_day": 0.2,
                      "daily_mortality_pct": 0.1},
            "meals": [{"id": f"m{i + 1}", "time": t, "share": s} for i, (t, s) in enumerate(zip(meals, shares))],
            "zones": zones,
        })
        for j in range(per_pond):
            k = p * per_pond + j
            farm["dispensers"].append({
                "id": f"d-{p + 1:03d}-{j + 1:02d}",
                "pond": pid,
                "zone": zones[0]["id"] if j < half else zones[1]["id"],
                "bus": f"{bus_prefix}{k // units + 1:02d}",
                "unit_id": k % units + 1,
                "position_m": {"x": 10.0 * j + 5.0, "y": 10},
                "hopper_capacity_g": 1000,
                "controller": "fuzzy",
                "enabled": True,
            })
    return farm


def main():
    a = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    a.add_argument("--bridges", type=int, default=20)
    a.add_argument("--units", type=int, default=50, help="units per bridge")
    a.add_argument("--ponds", type=int, default=100)
    a.add_argument("--meals", default="06:00,09:00,12:00,18:00", help="farm-local meal times, comma-separated")
    a.add_argument("--bus-prefix", default="line-")
    a.add_argument("--stock-count", type=int, default=20000, help="shrimp per pond")
    a.add_argument("--abw-g", type=float, default=5.0, help="average body weight")
    a.add_argument("--out", required=True)
    o = a.parse_args()
    meals = [m.strip() for m in o.meals.split(",") if m.strip()]
    farm = build(o.bridges, o.units, o.ponds, meals, o.bus_prefix, o.stock_count, o.abw_g)
    with open(o.out, "w") as f:
        json.dump(farm, f, indent=1)
        f.write("\n")


if __name__ == "__main__":
    main()
