#!/usr/bin/env node
// Runs tests/e2e.mjs against dev/mock-server.mjs (build web/dist first: npm run build).
// Screenshots go to FEEDER_SHOTS (default web/shots/). The fault is raised through the mock's
// POST /mock/fault hook, the way the gateway's harness will through FEEDER_FAULT_CMD.
import { spawn } from 'node:child_process';
import path from 'node:path';
import { fileURLToPath } from 'node:url';

const web = path.resolve(path.dirname(fileURLToPath(import.meta.url)), '..');
const mock = spawn(process.execPath, [path.join(web, 'dev', 'mock-server.mjs'), '--port', '0'], { stdio: ['ignore', 'pipe', 'inherit'] });
const url = await new Promise((resolve, reject) => {
  let buf = '';
  mock.stdout.on('data', (c) => {
    buf += c;
    const m = /listening on (http:\/\/\S+)/.exec(buf);
    if (m) resolve(m[1]);
  });
  mock.on('exit', (code) => reject(new Error(`the mock exited (${code})`)));
  setTimeout(() => reject(new Error('the mock did not start')), 10000);
});
mock.stdout.resume();
const env = {
  ...process.env,
  FEEDER_URL: url,
  FEEDER_SHOTS: process.env.FEEDER_SHOTS || path.join(web, 'shots'),
  FEEDER_FAULT_CMD: process.env.FEEDER_FAULT_CMD
    || `"${process.execPath}" -e "fetch(process.env.FEEDER_URL + '/mock/fault?dispenser=b1', {method: 'POST'}).then((r) => process.exit(r.ok ? 0 : 1))"`,
};
const e2e = spawn(process.execPath, [path.join(web, 'tests', 'e2e.mjs')], { env, stdio: 'inherit' });
const code = await new Promise((resolve) => e2e.on('exit', (c) => resolve(c ?? 1)));
mock.kill('SIGTERM');
process.exit(code);
