#!/usr/bin/env node
// The demo's farm: config/farm-example.json and one more dispenser, d-a-new (pond-a's centre
// zone, line-a unit 4), that arrives blank (feeder-sitl --blank 4) to be commissioned from the
// dashboard while the others feed. Written to OUT for scripts/demo.sh and tests/e2e/run_e2e.sh.
//
//   demo_farm.mjs IN OUT
import fs from 'node:fs';

const [input, output] = process.argv.slice(2);
if (!input || !output) {
  console.error('usage: demo_farm.mjs IN OUT');
  process.exit(2);
}
const farm = JSON.parse(fs.readFileSync(input, 'utf8'));
if (!farm.dispensers.some((d) => d.id === 'd-a-new')) {
  farm.dispensers.push({
    id: 'd-a-new',
    pond: 'pond-a',
    zone: 'a-centre',
    bus: 'line-a',
    unit_id: 4,
    position_m: { x: 15.0, y: 16.0 },
    hopper_capacity_g: 1000,
    controller: 'fuzzy',
    enabled: true,
  });
}
fs.writeFileSync(output, `${JSON.stringify(farm, null, 2)}\n`);
