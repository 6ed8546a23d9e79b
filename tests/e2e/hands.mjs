#!/usr/bin/env node
// The commissioner's hands for the demo and the browser test: watches the gateway's commissioning
// jobs on one line and, at each prompt that needs hands (a known mass on or off the tray, a full
// hopper), does it on feeder-sitl's --hands socket. The person at the dashboard only presses Next
// and Accept; the gateway never talks to this socket.
//
//   hands.mjs URL SOCKET BUS       e.g. hands.mjs http://127.0.0.1:8080 build/demo/hands-a.sock line-a
//
// At a `place` prompt: `remove UNIT`, then `place UNIT MASS_G` when MASS_G > 0. At `fill_hopper`:
// `refill UNIT` on the socket, then POST /dispensers/{id}/refill so the unit learns its hopper is
// full (as the operator records a refill). Each prompt is played once (again only after the job
// has moved on). Tokens: FEEDER_VIEWER_TOKEN (reads, default demo-viewer), FEEDER_OPERATOR_TOKEN
// (the refill, default demo-operator). One line per act on stdout. Runs until killed.
import net from 'node:net';
import { pathToFileURL } from 'node:url';

const sleep = (ms) => new Promise((r) => setTimeout(r, ms));

// One command on the hands socket; resolves with its JSON answer.
export function handsCommand(socketPath, line, timeoutMs = 5000) {
  return new Promise((resolve, reject) => {
    const s = net.createConnection(socketPath);
    let buf = '';
    const t = setTimeout(() => { s.destroy(); reject(new Error(`hands: no answer to "${line}" within ${timeoutMs} ms`)); }, timeoutMs);
    s.on('connect', () => s.write(`${line}\n`));
    s.on('data', (d) => {
      buf += d;
      const nl = buf.indexOf('\n');
      if (nl < 0) return;
      clearTimeout(t);
      s.end();
      try {
        const r = JSON.parse(buf.slice(0, nl));
        if (r.ok === false) reject(new Error(`hands: "${line}": ${r.error}`));
        else resolve(r);
      } catch (e) {
        reject(e);
      }
    });
    s.on('error', (e) => { clearTimeout(t); reject(e); });
  });
}

// What a person does at a prompt, on unit `unit` of the socket's line; returns the commands sent.
export async function playPrompt(socketPath, unit, prompt) {
  const sent = [];
  const run = async (line) => { await handsCommand(socketPath, line); sent.push(line); };
  if (prompt.kind === 'place') {
    await run(`remove ${unit}`);
    const m = Number(prompt.mass_g) || 0;
    if (m > 0) await run(`place ${unit} ${m}`);
  } else if (prompt.kind === 'fill_hopper') {
    await run(`refill ${unit}`);
  }
  return sent;
}

async function main([base, socketPath, bus]) {
  if (!base || !socketPath || !bus) {
    console.error('usage: hands.mjs URL SOCKET BUS');
    process.exit(2);
  }
  const api = `${base.replace(/\/+$/, '')}/api/v1`;
  const viewer = process.env.FEEDER_VIEWER_TOKEN || 'demo-viewer';
  const operator = process.env.FEEDER_OPERATOR_TOKEN || 'demo-operator';
  const played = new Map(); // job id -> the prompt played
  let lastError = '';
  for (;;) {
    try {
      const r = await fetch(`${api}/commissioning-jobs?status=waiting`, { headers: { Authorization: `Bearer ${viewer}` } });
      if (!r.ok) throw new Error(`GET /commissioning-jobs: ${r.status}`);
      const jobs = ((await r.json()).items || []).filter((j) => j.bus === bus && j.state === 'waiting' && j.prompt);
      for (const id of [...played.keys()]) if (!jobs.some((j) => j.id === id)) played.delete(id);
      for (const j of jobs) {
        const sig = JSON.stringify([j.prompt.kind, j.prompt.mass_g, j.prompt.text, j.step]);
        if (played.get(j.id) === sig || !['place', 'fill_hopper'].includes(j.prompt.kind)) continue;
        played.set(j.id, sig);
        const sent = await playPrompt(socketPath, j.unit_id, j.prompt);
        if (j.prompt.kind === 'fill_hopper') {
          const rr = await fetch(`${api}/dispensers/${encodeURIComponent(j.dispenser)}/refill`, {
            method: 'POST', headers: { Authorization: `Bearer ${operator}`, 'Content-Type': 'application/json' }, body: '{}',
          });
          sent.push(`POST /dispensers/${j.dispenser}/refill: ${rr.status}`);
        }
        console.log(`hands: job ${j.id} (${j.dispenser}) ${j.prompt.kind}${j.prompt.mass_g !== undefined ? ` ${j.prompt.mass_g} g` : ''}: ${sent.join('; ')}`);
      }
      lastError = '';
    } catch (e) {
      if (e.message !== lastError) console.error(`hands: ${e.message}`);
      lastError = e.message;
    }
    await sleep(400);
  }
}

if (import.meta.url === pathToFileURL(process.argv[1]).href) main(process.argv.slice(2));
