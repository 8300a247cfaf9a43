// The dms viewer in headless Chromium, against a real dms-server on loopback: the page loads,
// streams a sequence by range requests, and the positions it decoded in wasm (read back from
// the page) equal the native decoder's for the same bytes; the frame slider seeks (the cluster
// under it is fetched first) and playback pauses. Screenshots go to target/viewer.
//
// Needs: target/release/{dms,dms-server}, web/viewer/dms.wasm (scripts/build-wasm.sh),
// /usr/bin/chromium (Debian's chromium package), `npm ci` here. Run: `npm test` (node --test).

import { test, before, after } from 'node:test';
import assert from 'node:assert/strict';
import { execFileSync } from 'node:child_process';
import { mkdtempSync, mkdirSync, rmSync, writeFileSync } from 'node:fs';
import { tmpdir } from 'node:os';
import { join, dirname, resolve } from 'node:path';
import { fileURLToPath } from 'node:url';
import { readPc2, compare, startServer, launchBrowser } from './lib.mjs';

const repo = resolve(dirname(fileURLToPath(import.meta.url)), '../..');
const bin = (name) => join(repo, 'target/release', name);
const shots = join(repo, 'target/viewer');
const work = mkdtempSync(join(tmpdir(), 'dms-viewer-'));
let server;
let base;
let browser;

function decodeNative(args, seq = 'cyl') {
  const out = join(work, `native-${seq}-${args.join('_') || 'full'}.pc2`);
  execFileSync(bin('dms'), ['decode', join(work, `seqs/${seq}.dms`), '-o', out, '-q', ...args]);
  return readPc2(out);
}

// The chunk table and clusters of a fixture, as the native tool reads them (not the page).
function infoNative(seq) {
  const v = JSON.parse(execFileSync(bin('dms'), ['info', join(work, `seqs/${seq}.dms`), '--json', '--chunks'], { encoding: 'utf8' }));
  return { ...v, clusters: v.clusters.map((c) => [c.start, c.start + c.frames]), keys: v.clusters.map((c) => c.key ?? null) };
}

// The chunks that [a, b) overlaps; asserts that they cover it (a response is whole chunks, or
// pieces of them under a bandwidth limit, never bytes between them).
function chunksOf(info, [a, b]) {
  const hit = info.chunks.filter((c) => c.offset < b && a < c.offset + c.length);
  const covered = hit.reduce((n, c) => n + Math.min(b, c.offset + c.length) - Math.max(a, c.offset), 0);
  assert.equal(covered, b - a, `bytes ${a}..${b} are chunk bytes`);
  return hit;
}

// Every byte of the file fetched exactly once.
function assertOnce(fetched, fileLen) {
  const spans = fetched.map(([a, b]) => [a, b]).sort((x, y) => x[0] - y[0]);
  for (let i = 1; i < spans.length; i++) assert.ok(spans[i - 1][1] <= spans[i][0], `fetched twice: ${spans[i - 1]} and ${spans[i]}`);
  assert.equal(spans.reduce((n, [a, b]) => n + b - a, 0), fileLen, 'the whole file');
}

// The levels of the chunks a run of responses hit, in order, as [lowest, highest] per response:
// a response may hold several levels (a plan takes as many as the measured link carries in a
// quarter second), never a level below one an earlier response of the run reached.
function levelsOf(info, responses) {
  return responses.map((r) => {
    const levels = chunksOf(info, r).map((c) => c.level);
    return [Math.min(...levels), Math.max(...levels)];
  });
}

// Level spans in order: each response's lowest level at least the previous one's highest.
const ascending = (xs) => xs.every((x, i) => i === 0 || xs[i - 1][1] <= x[0]);

before(async () => {
  mkdirSync(join(work, 'seqs'));
  mkdirSync(shots, { recursive: true });
  execFileSync(bin('dms'), ['encode', 'builtin:cylinder', '--clusters', '3', '-o', join(work, 'seqs/cyl.dms'), '-q']);
  // Ten clusters of at most 128 frames (0.5 s to encode), for seeking.
  execFileSync(bin('dms'), ['encode', 'builtin:wander:600x1200', '--max-cluster-len', '128', '-o', join(work, 'seqs/wander.dms'), '-q']);
  // A waving 8 x 8 grid with UVs (OBJ frames with `vt`), for textures.
  mkdirSync(join(work, 'texobj'));
  for (let f = 0; f < 6; f++) {
    const lines = [];
    for (let i = 0; i < 64; i++) lines.push(`v ${i % 8} ${Math.floor(i / 8)} ${Math.sin(i % 8 + f * 0.3).toFixed(4)}`);
    for (let i = 0; i < 64; i++) lines.push(`vt ${(i % 8) / 7} ${Math.floor(i / 8) / 7}`);
    for (let y = 0; y < 7; y++) for (let x = 0; x < 7; x++) {
      const a = y * 8 + x + 1;
      lines.push(`f ${a}/${a} ${a + 1}/${a + 1} ${a + 9}/${a + 9}`, `f ${a}/${a} ${a + 9}/${a + 9} ${a + 8}/${a + 8}`);
    }
    writeFileSync(join(work, 'texobj', `f${f}.obj`), lines.join('\n') + '\n');
  }
  execFileSync(bin('dms'), ['encode', join(work, 'texobj'), '-o', join(work, 'seqs/tex.dms'), '-q']);
  ({ server, base } = await startServer(bin('dms-server'), ['--root', join(work, 'seqs'), '--listen', '127.0.0.1:0', '--web', join(repo, 'web/viewer')]));
  browser = await launchBrowser();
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
  // The first request: the preamble, the base layer and the first levels' 4 KB after it (with
  // the base layer alone a frame is every vertex at one point), in pieces under the limit.
  const native = infoNative('cyl');
  const firstEnd = Math.min(native.bytes, native.base_layer_bytes + 4096);
  const { st: end } = await snapshot(page);
  const k = end.fetched.findIndex(([, b]) => b >= firstEnd);
  assert.equal(end.fetched[k][1], firstEnd, `the first request ends 4 KB after the base layer: ${JSON.stringify(end.fetched.slice(0, k + 2))}`);
  assert.ok(end.fetched.slice(0, k + 1).every(([a], i, r) => a === (i ? r[i - 1][1] : 0)), 'in order from the preamble');
  // The limit holds: the file took at least its size / 40 KB/s, less the first piece (1/8 s).
  assert.ok(st.ms >= (info.fileLen / 40000 - 0.125) * 1000 * 0.95, `throttled: ${st.ms} ms for ${info.fileLen} bytes`);
  compare(await page.evaluate(() => window.dmsViewer.positions()), decodeNative([]), 'whole file');
  const readout = await page.textContent('#readout');
  assert.match(readout, /bpfv/);
  assert.match(readout, /planes \d+\/\d+/);
  assert.match(readout, /frame \d+\/120/);
  // The index's KG error of the levels in, and the loading bar full.
  assert.match(readout, /KG [0-9.e+-]+ %/);
  assert.deepEqual(await page.$eval('#loaded', (b) => [b.value, b.max]), [info.fileLen, info.fileLen]);
  // What is drawn has caught up with the whole file: frame 5's cluster, drawn since the base
  // layer, has had its synthesis made again since the last chunk.
  await page.evaluate(() => window.dmsViewer.pause(5));
  await page.waitForTimeout(200);
  const n = info.vertices * 3;
  compare(await page.evaluate(() => window.dmsViewer.drawn(5)), decodeNative([]).subarray(5 * n, 6 * n), 'frame 5 as drawn');
  await page.evaluate(() => window.dmsViewer.pause(60));
  await page.waitForTimeout(200);
  await page.screenshot({ path: join(shots, 'viewer-done.png') });
  const { webgl, renderer, antialias } = await page.evaluate(() => ({ webgl: window.dmsViewer.webgl, renderer: window.dmsViewer.renderer, antialias: window.dmsViewer.antialias }));
  console.log(`# webgl2: ${webgl} (${renderer}, antialias ${antialias}); screenshots in ${shots}`);
  // Multisampled only where a GPU draws: a software renderer spends no CPU on it.
  if (webgl && renderer) assert.equal(antialias, !/SwiftShader|llvmpipe|softpipe|Software|Microsoft Basic Render/i.test(renderer), renderer);
  assert.deepEqual(errors, []);
  await page.close();
});

// The viewer's state, the frame's positions and the slider. The stream's state and the frame's
// positions are the worker's, read at one instant (its snapshot: the stream cannot move in
// between); the frame shown and the pause are the page's.
const snapshot = (page, frame) => page.evaluate(async (f) => {
  const v = window.dmsViewer;
  const { state, positions } = await v.snapshot(f === undefined ? null : f);
  return { st: { ...state, frame: v.state.frame, paused: v.state.paused }, frame: positions, slider: document.querySelector('#slider').valueAsNumber, shown: document.querySelector('#frameno').textContent };
}, frame);

test('a frame in a middle cluster: its cluster streams first, level by level, then the rest; nothing twice', async () => {
  const info = infoNative('wander');
  assert.equal(info.clusters.length, 10);
  const f = 700; // cluster 6 of 10
  const k = info.clusters.findIndex(([a, b]) => a <= f && f < b);
  const { page, errors } = await open(`seq=wander&autoplay=1&frame=${f}`);
  await page.waitForFunction(() => window.dmsViewer.state.seek?.doneAt != null || window.dmsViewer.state.status === 'error', null, { timeout: 60000 });
  const { st, frame } = await snapshot(page, f);
  assert.equal(st.error, null, `${errors}`);
  assert.equal(st.seek.cluster, k);
  // The base layer, then that cluster's chunks and its key's (format 2.4) and only those, lowest
  // level first.
  const base = st.fetched.findIndex(([a]) => a >= info.base_layer_bytes);
  assert.equal(st.fetched[base - 1][1], info.base_layer_bytes, 'the base layer first');
  assert.deepEqual(st.fetched[0].slice(0, 2), [0, info.base_layer_bytes], 'the preamble and the base layer in one request (the list gives base_len)');
  const first = st.fetched.slice(base, st.seek.doneAt);
  const needed = (c) => c.cluster === k || c.cluster === info.keys[k];
  const mine = info.chunks.filter((c) => needed(c) && c.length > 0);
  for (const r of first) assert.ok(chunksOf(info, r).every(needed), `bytes ${r} belong to cluster ${k} or its key ${info.keys[k]}`);
  assert.equal(first.reduce((n, [a, b]) => n + b - a, 0), mine.reduce((n, c) => n + c.length, 0), 'all of it');
  // Lowest levels first (a level's chunk of the key and of the cluster are two ranges when they
  // are not adjacent).
  const levels = levelsOf(info, first);
  assert.ok(ascending(levels), `lowest levels first: ${JSON.stringify(levels)}`);
  const got = [...new Set(first.flatMap((r) => chunksOf(info, r).map((c) => c.level)))];
  assert.deepEqual(got, [...new Set(mine.map((c) => c.level))], 'every level');
  // Its frames are those of `dms decode --frames`, which reads only that cluster's and its key's chunks.
  compare(frame, decodeNative(['--frames', String(f)], 'wander'), `frame ${f} once its cluster is in`);
  // Then the rest, level by level in file order, each byte once.
  await page.waitForFunction(() => ['done', 'error'].includes(window.dmsViewer.state.status), null, { timeout: 60000 });
  const end = await snapshot(page, 0);
  assert.equal(end.st.status, 'done', `${end.st.error}`);
  assert.ok(ascending(levelsOf(info, end.st.fetched.slice(st.seek.doneAt))), 'the rest level by level');
  assertOnce(end.st.fetched, info.bytes);
  assert.equal(end.st.received, info.bytes);
  compare(end.frame, decodeNative(['--frames', '0'], 'wander'), 'frame 0 at the end');
  assert.deepEqual(errors, []);
  await page.close();
});

test('moving the slider mid-stream turns the stream to the new cluster without fetching anything twice', async () => {
  const info = infoNative('wander');
  const f = 1000; // cluster 8 of 10
  const k = info.clusters.findIndex(([a, b]) => a <= f && f < b);
  const { page, errors } = await open('seq=wander&autoplay=1&limit=40000');
  await page.waitForFunction(() => window.dmsViewer.state.levelsDone >= 8, null, { timeout: 60000 });
  await page.locator('#slider').fill(String(f));
  await page.waitForFunction(() => window.dmsViewer.state.seek?.doneAt != null, null, { timeout: 60000 });
  const { st, frame } = await snapshot(page, f);
  assert.equal(st.status, 'streaming', 'the seek came before the end');
  // The sought cluster sharp, the rest of the file still coarse.
  await page.screenshot({ path: join(shots, 'viewer-seek.png') });
  assert.equal(st.seeks, 1, 'one input event, one seek');
  assert.equal(st.seek.cluster, k);
  // What was asked for after the seek, until the cluster was complete, is that cluster's
  // remaining levels in order; a piece in flight at the seek still counts for the old plan.
  const after = st.fetched.slice(0, st.seek.doneAt).filter(([, , seeks]) => seeks === 1);
  assert.ok(after.length > 0, 'the cluster still had levels to fetch');
  for (const r of after) assert.ok(chunksOf(info, r).every((c) => c.cluster === k || c.cluster === info.keys[k]), `bytes ${r} belong to cluster ${k} or its key`);
  assert.ok(ascending(levelsOf(info, after)), `lowest level first: ${JSON.stringify(levelsOf(info, after))} ${JSON.stringify(after)}`);
  compare(frame, decodeNative(['--frames', String(f)], 'wander'), `frame ${f} once its cluster is in`);
  await page.waitForFunction(() => ['done', 'error'].includes(window.dmsViewer.state.status), null, { timeout: 60000 });
  const end = await snapshot(page);
  assert.equal(end.st.status, 'done', `${end.st.error}`);
  assertOnce(end.st.fetched, info.bytes);
  assert.ok(end.st.info.complete, 'every chunk applied');
  assert.deepEqual(errors, []);
  await page.close();
});

test('pause stops the frame counter (button and space key); the slider and the frame number follow', async () => {
  const { page, errors } = await open('seq=wander&autoplay=1&levels=2');
  await page.waitForFunction(() => ['done', 'error'].includes(window.dmsViewer.state.status), null, { timeout: 60000 });
  const frameAfter = async (ms) => { await page.waitForTimeout(ms); return (await snapshot(page)).st.frame; };
  const f0 = await frameAfter(0);
  assert.ok((await frameAfter(400)) > f0, 'playing: the frame advances');
  await page.keyboard.press('Space');
  const paused = await snapshot(page);
  assert.ok(paused.st.paused, 'space pauses');
  assert.equal(await frameAfter(400), paused.st.frame, 'paused: the frame stays');
  await page.waitForTimeout(100); // one more animation frame for the controls
  const shown = await snapshot(page);
  assert.equal(shown.slider, paused.st.frame, 'the slider shows the frame');
  assert.match(shown.shown, new RegExp(`^frame ${paused.st.frame} of 1200, paused$`));
  assert.equal(await page.textContent('#pause'), 'Play');
  // Space on the focused button toggles once (not once as a key and again as a click).
  await page.focus('#pause');
  await page.keyboard.press('Space');
  assert.equal((await snapshot(page)).st.paused, false, 'space plays again');
  assert.ok((await frameAfter(400)) > paused.st.frame, 'the frame advances again');
  await page.click('#pause');
  const clicked = await snapshot(page);
  assert.ok(clicked.st.paused, 'the button pauses');
  // Seeking while paused shows that frame and stays paused.
  await page.locator('#slider').fill('300');
  await page.waitForTimeout(100);
  const sought = await snapshot(page);
  assert.equal(sought.st.frame, 300);
  assert.ok(sought.st.paused);
  assert.match(sought.shown, /^frame 300 of 1200, paused$/);
  assert.equal(await frameAfter(300), 300);
  assert.deepEqual(errors, []);
  await page.close();
});

test('the camera orbits (drag), pans (shift-drag, right-drag), zooms (wheel) and resets (double-click)', async () => {
  const { page, errors } = await open('seq=cyl&autoplay=1');
  await page.waitForFunction(() => ['done', 'error'].includes(window.dmsViewer.state.status), null, { timeout: 30000 });
  await page.evaluate(() => window.dmsViewer.pause(30));
  const view = () => page.evaluate(() => window.dmsViewer.view());
  const box = await page.locator('#view').boundingBox();
  const [cx, cy] = [box.x + box.width / 2, box.y + box.height / 2];
  const drag = async (dx, dy, opts = {}) => {
    await page.mouse.move(cx, cy);
    await page.mouse.down(opts);
    await page.mouse.move(cx + dx, cy + dy, { steps: 4 });
    await page.mouse.up(opts);
  };
  const v0 = await view();
  await page.waitForTimeout(100);
  const before = await page.screenshot();
  await drag(100, 40);
  const orbited = await view();
  assert.ok(Math.abs(orbited.yaw - v0.yaw - 1.0) < 1e-9 && Math.abs(orbited.pitch - v0.pitch - 0.4) < 1e-9, `orbit: ${JSON.stringify(orbited)}`);
  assert.deepEqual(orbited.pan, v0.pan, 'an orbit does not pan');
  await page.waitForTimeout(100);
  assert.notDeepEqual(await page.screenshot(), before, 'the picture changes');
  await page.keyboard.down('Shift');
  await drag(-60, 30);
  await page.keyboard.up('Shift');
  const panned = await view();
  assert.ok(panned.pan[0] > 0 && panned.pan[1] > 0, `shift-drag pans: ${panned.pan}`);
  assert.equal(panned.yaw, orbited.yaw, 'a pan does not orbit');
  await drag(30, 0, { button: 'right' });
  assert.ok((await view()).pan[0] < panned.pan[0], 'right-drag pans');
  await page.mouse.move(cx, cy);
  await page.mouse.wheel(0, 300);
  await page.waitForTimeout(50);
  assert.ok((await view()).zoom > 1.2, 'the wheel zooms out');
  await page.mouse.wheel(0, -600);
  await page.waitForTimeout(50);
  assert.ok((await view()).zoom < 1, 'and in');
  await page.mouse.dblclick(cx, cy);
  assert.deepEqual(await view(), v0, 'a double-click resets the view');
  assert.deepEqual(errors, []);
  await page.close();
});

// The pixels of the canvas that are clearly red and clearly blue (the test texture's halves):
// their counts and mean heights on the screen (0 at the top).
async function colours(page) {
  const shot = (await page.locator('#view').screenshot()).toString('base64');
  return page.evaluate(async (b64) => {
    const img = new Image();
    img.src = `data:image/png;base64,${b64}`;
    await img.decode();
    const c = new OffscreenCanvas(img.width, img.height);
    const g = c.getContext('2d');
    g.drawImage(img, 0, 0);
    const d = g.getImageData(0, 0, img.width, img.height).data;
    const out = { red: 0, blue: 0, redY: 0, blueY: 0 };
    for (let i = 0; i < d.length; i += 4) {
      const [r, gr, b] = [d[i], d[i + 1], d[i + 2]];
      const y = Math.floor(i / 4 / img.width) / img.height;
      if (r > 60 && r > 2.5 * gr && r > 2.5 * b) (out.red++, (out.redY += y));
      if (b > 60 && b > 2.5 * gr && b > 2.5 * r) (out.blue++, (out.blueY += y));
    }
    out.redY /= out.red || 1;
    out.blueY /= out.blue || 1;
    return out;
  }, shot);
}

test('a file with UVs is drawn with the texture given (texture=URL), and without one as before', async () => {
  // A 4 x 4 PNG, made by the browser: its top half blue, its bottom half red. The grid's UVs
  // put v = 0 (OBJ: the image's bottom) at its low y, which the camera shows lower: red below.
  const { page: blank } = await open('');
  const png = await blank.evaluate(async () => {
    const c = new OffscreenCanvas(4, 4);
    const g = c.getContext('2d');
    g.fillStyle = '#0000ff';
    g.fillRect(0, 0, 4, 2);
    g.fillStyle = '#ff0000';
    g.fillRect(0, 2, 4, 2);
    const blob = await c.convertToBlob({ type: 'image/png' });
    return new Promise((r) => { const f = new FileReader(); f.onload = () => r(f.result); f.readAsDataURL(blob); });
  });
  await blank.close();
  const { page, errors } = await open(`seq=tex&autoplay=1&texture=${encodeURIComponent(png)}`);
  await page.waitForFunction(() => window.dmsViewer.state.status === 'done' && window.dmsViewer.state.textured, null, { timeout: 30000 });
  assert.deepEqual(await page.evaluate(() => window.dmsViewer.texture().width), 4);
  assert.equal((await status(page)).uv, true);
  await page.waitForTimeout(100);
  const c = await colours(page);
  await page.screenshot({ path: join(shots, 'viewer-textured.png') });
  assert.ok(c.red > 2000 && c.blue > 2000, `the texture's two halves: ${JSON.stringify(c)}`);
  assert.ok(c.redY > c.blueY + 0.1, `v = 0 is the image's bottom: ${JSON.stringify(c)}`);
  assert.match(await page.textContent('#readout'), /texture 4x4/);
  assert.deepEqual(errors, []);
  await page.close();

  const plain = await open('seq=tex&autoplay=1');
  await plain.page.waitForFunction(() => window.dmsViewer.state.status === 'done', null, { timeout: 30000 });
  await plain.page.waitForTimeout(100);
  const st = await status(plain.page);
  assert.equal(st.uv, true);
  assert.equal(st.textured, false);
  const none = await colours(plain.page);
  assert.ok(none.red + none.blue < 50, `no texture, no red or blue: ${JSON.stringify(none)}`);
  assert.match(await plain.page.textContent('#readout'), /UVs \(drop an image to texture\)/);
  await plain.page.close();
});

test('a texture that cannot be loaded is named on the page', async () => {
  const { page } = await open('seq=tex&autoplay=1&texture=/no-such-texture.png');
  await page.waitForFunction(() => !document.getElementById('error').hidden, null, { timeout: 30000 });
  assert.match(await page.textContent('#error'), /The texture \/no-such-texture.png could not be loaded: HTTP 404/);
  await page.close();
});
