// Streaming measured as a user sees it: the viewer in headless Chromium against dms-server, each
// file over a link of 1, 5 and 50 Mbit/s (link.mjs: a proxy on loopback that releases the
// server's bytes at that rate, every request sharing it: the page, its scripts and the decoder
// asset too) and unthrottled. Run by scripts/stream-bench.sh:
//
//   node stream-bench.mjs [--web DIR] [--runs N] FILE.dms...
//
// A drawn frame is a draw after new positions were uploaded (`bufferSubData`): a viewer that
// draws the frame it already shows again at every animation frame draws nothing new. For each
// file and rate, from navigation: the first drawn frame, and its goal (300 ms plus the decoder
// asset and the base layer at the link's rate; with the base layer alone a frame is its mean
// trajectories, every vertex at one point); the first frame drawn once the index's KG error of
// the levels in is at most 10 % (the coarse shape moving) and at most 1 %; the first frame
// drawn with the whole file in; the bytes on the wire (every response's body as sent, the
// decoder asset included); the longest gap between drawn frames from the first to full
// quality; the longest task on the page's main thread in that time (the long-task API: 0 when
// none passed 50 ms); the least share, over the stream, of the bytes the link carried against
// what it could have carried since the first range request (from the link's own log, sampled
// at every release after the first eighth of a second, up to the file's last byte; 1 when the
// whole file came within it); and the whole file decoded in the page (`feed` of all bytes, then
// `frames()`) for the unthrottled goal. Medians over --runs (default 3).

import { readFileSync, mkdtempSync, mkdirSync, copyFileSync, rmSync } from 'node:fs';
import { basename, dirname, join, resolve } from 'node:path';
import { tmpdir } from 'node:os';
import { fileURLToPath } from 'node:url';
import { startServer, launchBrowser } from './lib.mjs';
import { startLink } from './link.mjs';

const repo = resolve(dirname(fileURLToPath(import.meta.url)), '../..');
const args = process.argv.slice(2);
const opt = (name, dflt) => {
  const i = args.indexOf(name);
  if (i < 0) return dflt;
  const v = args[i + 1];
  args.splice(i, 2);
  return v;
};
const web = opt('--web', null);
const runs = Number(opt('--runs', 3));
// Link rates in Mbit/s, 0 for none: 1, 5, 50 and 0 unless given (`--rates 0`: only unthrottled).
const rates = opt('--rates', '1,5,50,0').split(',').map(Number);
const files = args;
if (!files.length || rates.some((r) => !(r >= 0))) {
  console.error('usage: node stream-bench.mjs [--web DIR] [--runs N] [--rates MBITS,...] FILE.dms...');
  process.exit(2);
}

// Bytes per second and name.
const RATES = rates.map((r) => [r * 125000, r ? `${r} Mbit/s` : 'unthrottled']);

// Every drawElements call, with what the viewer's state said then (installed before the page).
function hookDraws() {
  window.__draws = [];
  window.__long = [];
  // The page's own long tasks (over 50 ms on its main thread), apart from the drawing's pace,
  // which in headless Chromium is software rendering sharing two cores with the decoder.
  new PerformanceObserver((l) => { for (const e of l.getEntries()) window.__long.push([e.startTime, e.duration]); }).observe({ type: 'longtask', buffered: true });
  // A draw is of a new frame when positions were uploaded since the last one (a draw of the
  // frame already shown, the camera moved or nothing changed, is not a new frame).
  let uploaded = false;
  const upload = WebGL2RenderingContext.prototype.bufferSubData;
  WebGL2RenderingContext.prototype.bufferSubData = function (...a) {
    uploaded = true;
    return upload.apply(this, a);
  };
  const draw = WebGL2RenderingContext.prototype.drawElements;
  WebGL2RenderingContext.prototype.drawElements = function (...a) {
    const s = window.dmsViewer && window.dmsViewer.state;
    window.__draws.push([performance.now(), s ? s.received : 0, s && s.kg != null ? s.kg : null, s ? s.status : null, uploaded]);
    uploaded = false;
    return draw.apply(this, a);
  };
}

const median = (xs) => {
  const v = xs.filter((x) => x != null && !Number.isNaN(x)).sort((a, b) => a - b);
  return v.length ? v[Math.floor((v.length - 1) / 2)] : null;
};

async function once(browser, server, id, bps, baseLen) {
  const link = await startLink(new URL(server).host, bps);
  const page = await browser.newPage({ viewport: { width: 900, height: 640 } });
  await page.addInitScript(hookDraws);
  const bodies = [];
  let wasm = 0;
  let firstRange = null;
  page.on('request', (r) => {
    if (firstRange === null && r.headers().range) firstRange = Date.now();
  });
  page.on('requestfinished', async (r) => {
    try {
      const n = (await r.sizes()).responseBodySize;
      bodies.push(n);
      if (/\.wasm$/.test(new URL(r.url()).pathname)) wasm = n;
    } catch { /* gone */ }
  });
  try {
    await page.goto(`${link.url}/?seq=${encodeURIComponent(id)}&autoplay=1`);
    await page.waitForFunction(() => window.dmsViewer && ['done', 'error'].includes(window.dmsViewer.state.status), null, { timeout: 600000 });
    await page.waitForTimeout(300); // the last level's frame drawn
    const r = await page.evaluate(() => ({ draws: window.__draws, long: window.__long, st: { ...window.dmsViewer.state } }));
    if (r.st.status !== 'done') throw new Error(`${id}: ${r.st.error}`);
    // New frames only: not the viewer's warm-up draw, nor a frame drawn again (a viewer that
    // redraws at every animation frame would otherwise show a level "drawn" before its frame).
    const d = r.draws.filter(([, received, , , uploaded]) => received > 0 && uploaded);
    const first = d.length ? d[0][0] : null;
    const kg10 = d.find(([, , kg]) => kg !== null && kg <= 10);
    const kg1 = d.find(([, , kg]) => kg !== null && kg <= 1);
    const full = d.find(([, , , status]) => status === 'done');
    let gap = 0;
    for (let i = 1; i < d.length && d[i - 1][0] <= (full ? full[0] : Infinity); i++) gap = Math.max(gap, d[i][0] - d[i - 1][0]);
    // The longest main-thread task from the first draw to full quality.
    const longest = r.long.filter(([t, ms]) => t + ms >= (first ?? 0) && t <= (full ? full[0] : Infinity)).reduce((m, [, ms]) => Math.max(m, ms), 0);
    // What the link carried against what it could have, since the first range request (its
    // first 1/8 s excluded: a round trip), just before each release, up to the last.
    let share = null;
    if (bps && firstRange !== null) {
      const log = link.released;
      const t0 = firstRange;
      const at0 = (log.filter(([t]) => t <= t0).pop() || [0, 0])[1];
      for (let i = 1; i < log.length; i++) {
        const [t] = log[i];
        if (t - t0 < 125) continue;
        share = Math.min(share ?? Infinity, Math.min(1, (log[i - 1][1] - at0) / ((bps * (t - t0)) / 1000)));
      }
    }
    // Nothing came after the first eighth of a second: the link carried the whole file in it.
    if (bps && firstRange !== null && share === null) share = 1;
    const goal = bps ? 300 + (1000 * (wasm + baseLen)) / bps : 300;
    return { first, goal, kg10: kg10 ? kg10[0] : null, kg1: kg1 ? kg1[0] : null, full: full ? full[0] : null, wire: bodies.reduce((a, b) => a + b, 0), gap, longest, link: share };
  } finally {
    await page.close();
    link.close();
  }
}

// The whole file decoded in the page: feed all bytes, then every frame.
async function inPage(browser, base, url) {
  const page = await browser.newPage();
  await page.goto(`${base}/`);
  const t = await page.evaluate(async (u) => {
    const { Decoder } = await import('./dms.js');
    const bytes = new Uint8Array(await (await fetch(u)).arrayBuffer());
    const d = await Decoder.load();
    const t0 = performance.now();
    d.feed(0, bytes);
    const t1 = performance.now();
    d.frames();
    const t2 = performance.now();
    d.free();
    return [t1 - t0, t2 - t1];
  }, url);
  await page.close();
  return t;
}

const work = mkdtempSync(join(tmpdir(), 'dms-stream-bench-'));
mkdirSync(join(work, 'seqs'));
for (const f of files) copyFileSync(f, join(work, 'seqs', basename(f)));
const bin = join(repo, 'target/release/dms-server');
const { server, base } = await startServer(bin, ['--root', join(work, 'seqs'), '--listen', '127.0.0.1:0', ...(web ? ['--web', web] : [])]);
const browser = await launchBrowser();
try {
  const list = (await (await fetch(`${base}/v1/sequences`)).json()).sequences;
  console.log(`viewer: ${web || 'built in'}; medians of ${runs} runs; times in ms from navigation`);
  console.log('| file | bytes | base layer | rate | first frame (goal) | KG <= 10 % | KG <= 1 % | full | bytes on the wire | longest gap between new frames | longest task on the page | carried / link (least) | in-page decode (feed + frames) |');
  console.log('|---|---|---|---|---|---|---|---|---|---|---|---|---|');
  for (const f of files) {
    const id = basename(f, '.dms');
    const e = list.find((x) => x.id === id);
    const size = readFileSync(f).length;
    const decode = [];
    for (let i = 0; i < runs; i++) decode.push(await inPage(browser, base, new URL(e.stream, base).href));
    const dec = `${median(decode.map((x) => x[0] + x[1])).toFixed(0)} (${median(decode.map((x) => x[0])).toFixed(0)} + ${median(decode.map((x) => x[1])).toFixed(0)})`;
    for (const [bps, name] of RATES) {
      const rs = [];
      for (let i = 0; i < runs; i++) rs.push(await once(browser, base, id, bps, e.base_len));
      const m = (k, digits = 0) => {
        const v = median(rs.map((r) => r[k]));
        return v === null ? '-' : v.toFixed(digits);
      };
      console.log(`| ${id} | ${size} | ${e.base_len} | ${name} | ${m('first')} (${m('goal')}) | ${m('kg10')} | ${m('kg1')} | ${m('full')} | ${m('wire')} | ${m('gap')} | ${m('longest')} | ${bps ? m('link', 2) : '-'} | ${bps ? '' : dec} |`);
    }
  }
} finally {
  await browser.close();
  server.kill('SIGTERM');
  rmSync(work, { recursive: true, force: true });
}
