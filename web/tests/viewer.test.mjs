// The dms viewer in headless Chromium, against a real dms-server on loopback: the page loads,
// streams a sequence by range requests, and the positions it decoded in wasm (read back from
// the page) equal the native decoder's for the same bytes. Screenshots go to target/.
//
// Needs: target/release/{dms,dms-server}, web/viewer/dms.wasm (scripts/build-wasm.sh),
// /usr/bin/chromium (Debian's chromium package), `npm ci` here. Run: `npm test` (node --test).

import { test, before, after } from 'node:test';
import assert from 'node:assert/strict';
import { spawn, execFileSync } from 'node:child_process';
import { mkdtempSync, readFileSync, mkdirSync, rmSync } from 'node:fs';
import { tmpdir } from 'node:os';
import { join, dirname, resolve } from 'node:path';
import { fileURLToPath } from 'node:url';
import { chromium } from 'playwright-core';

const repo = resolve(dirname(fileURLToPath(import.meta.url)), '../..');
const bin = (name) => join(repo, 'target/release', name);
const shots = join(repo, 'target/viewer');
const work = mkdtempSync(join(tmpdir(), 'dms-viewer-'));
let server;
let base;
let browser;

function readPc2(path) {
  const b = readFileSync(path);
  assert.equal(b.subarray(0, 11).toString('latin1'), 'POINTCACHE2');
  return new Float32Array(b.buffer.slice(b.byteOffset + 32, b.byteOffset + b.length));
}

function decodeNative(args) {
  const out = join(work, `native-${args.join('_') || 'full'}.pc2`);
  execFileSync(bin('dms'), ['decode', join(work, 'seqs/cyl.dms'), '-o', out, '-q', ...args]);
  return readPc2(out);
}

function compare(page, native, what) {
  assert.ok(page, `${what}: the page has positions`);
  assert.equal(page.length, native.length, `${what}: position count`);
  // Equal to within 1e-6 relative: the decoder's f32 matrix product runs different kernels
  // natively (AVX-512 with FMA) and in wasm, so a coordinate may differ by an ulp or two.
  let bad = 0;
  let maxDiff = 0;
  for (let i = 0; i < native.length; i++) {
    if (Math.abs(Math.fround(page[i]) - native[i]) > 1e-6 * Math.max(1, Math.abs(native[i]))) bad++;
    maxDiff = Math.max(maxDiff, Math.abs(page[i] - native[i]));
  }
  assert.equal(bad, 0, `${what}: ${bad} of ${native.length} coordinates differ (max ${maxDiff})`);
}

before(async () => {
  mkdirSync(join(work, 'seqs'));
  mkdirSync(shots, { recursive: true });
  execFileSync(bin('dms'), ['encode', 'builtin:cylinder', '--clusters', '3', '-o', join(work, 'seqs/cyl.dms'), '-q']);
  server = spawn(bin('dms-server'), ['--root', join(work, 'seqs'), '--listen', '127.0.0.1:0', '--web', join(repo, 'web/viewer')], {
    stdio: ['ignore', 'ignore', 'pipe'],
    env: { ...process.env, RUST_LOG: 'info', NO_COLOR: '1' },
  });
  base = await new Promise((ok, fail) => {
    let log = '';
    const t = setTimeout(() => fail(new Error(`dms-server did not start: ${log}`)), 15000);
    server.stderr.on('data', (d) => {
      log += d;
      const m = /http:\/\/(127\.0\.0\.1:\d+)/.exec(log.replace(/\x1b\[[0-9;]*m/g, ''));
      if (m) { clearTimeout(t); ok(`http://${m[1]}`); }
    });
    server.on('exit', (c) => fail(new Error(`dms-server exited (${c}): ${log}`)));
  });
  browser = await chromium.launch({
    executablePath: process.env.CHROMIUM || '/usr/bin/chromium',
    args: ['--headless', '--no-sandbox', '--disable-gpu', '--disable-background-networking', '--disable-component-update',
      '--no-first-run', '--disable-sync', '--enable-unsafe-swiftshader', '--use-angle=swiftshader'],
  });
});

after(async () => {
  if (browser) await browser.close();
  if (server) server.kill('SIGTERM');
  rmSync(work, { recursive: true, force: true });
});

async function open(query) {
  const page = await browser.newPage({ viewport: { width: 900, height: 640 } });
  const errors = [];
  page.on('pageerror', (e) => errors.push(String(e)));
  page.on('console', (m) => { if (m.type() === 'error') errors.push(m.text()); });
  await page.goto(`${base}/?${query}`);
  return { page, errors };
}

const status = (page) => page.evaluate(() => window.dmsViewer && { ...window.dmsViewer.state, info: undefined });

test('the page lists the sequences and streams the first levels like `dms decode --planes 3`', async () => {
  const { page, errors } = await open('seq=cyl&autoplay=1&levels=3');
  await page.waitForFunction(() => window.dmsViewer && ['done', 'error'].includes(window.dmsViewer.state.status), null, { timeout: 30000 });
  const st = await status(page);
  assert.equal(st.status, 'done', `${st.error} ${errors}`);
  assert.equal(st.levelsDone, 3);
  const options = await page.$$eval('#seq option', (o) => o.map((x) => x.textContent));
  assert.ok(options.some((t) => t.startsWith('cyl')), `list: ${options}`);
  compare(await page.evaluate(() => window.dmsViewer.positions()), decodeNative(['--planes', '3']), 'first 3 levels');
  assert.deepEqual(errors, []);
  await page.close();
});

test('the page refines while it plays under a bandwidth limit and ends at the full decode', async () => {
  const { page, errors } = await open('seq=cyl&autoplay=1&limit=40000');
  // Mid-stream: at least one level in, not done yet.
  await page.waitForFunction(() => window.dmsViewer.state.levelsDone >= 2, null, { timeout: 30000 });
  const mid = await status(page);
  assert.equal(mid.status, 'streaming', 'still streaming under the limit');
  await page.screenshot({ path: join(shots, 'viewer-streaming.png') });
  await page.waitForFunction(() => ['done', 'error'].includes(window.dmsViewer.state.status), null, { timeout: 60000 });
  const st = await status(page);
  assert.equal(st.status, 'done', `${st.error} ${errors}`);
  const info = await page.evaluate(() => window.dmsViewer.state.info);
  assert.equal(st.received, info.fileLen, 'every byte once');
  assert.ok(info.complete, 'every chunk applied');
  // The limit holds: the file took at least its size / 40 KB/s, less the first piece (1/8 s).
  assert.ok(st.ms >= (info.fileLen / 40000 - 0.125) * 1000 * 0.95, `throttled: ${st.ms} ms for ${info.fileLen} bytes`);
  compare(await page.evaluate(() => window.dmsViewer.positions()), decodeNative([]), 'whole file');
  const readout = await page.textContent('#readout');
  assert.match(readout, /bpfv/);
  assert.match(readout, /planes \d+\/\d+/);
  assert.match(readout, /frame \d+\/120/);
  await page.evaluate(() => window.dmsViewer.pause(60));
  await page.waitForTimeout(200);
  await page.screenshot({ path: join(shots, 'viewer-done.png') });
  const webgl = await page.evaluate(() => window.dmsViewer.webgl);
  console.log(`# webgl2: ${webgl}; screenshots in ${shots}`);
  assert.deepEqual(errors, []);
  await page.close();
});
