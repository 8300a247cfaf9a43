// The three.js loader (web/three) in headless Chromium: the example page, served by
// web/three/example/serve.mjs (dms-server serves only its own viewer), streams from a real
// dms-server on loopback. The positions DMSLoader puts in the BufferGeometry equal the native
// decoder's for that frame after every refinement (`dms decode --planes L`, and the whole file
// at the end); bytes grow and the error against the full decode falls; a frame set while
// streaming has its cluster fetched first; play, pause and setFrame work on the example page.
// Screenshot: target/viewer/three-example.png.
//
// Needs: target/release/{dms,dms-server}, web/viewer/dms.wasm, /usr/bin/chromium, `npm ci` in
// web/tests and web/three. Run: `npm test` here (scripts/test-viewer.sh does all of it).

import { test, before, after } from 'node:test';
import assert from 'node:assert/strict';
import { execFileSync, spawn } from 'node:child_process';
import { mkdtempSync, mkdirSync, readFileSync, rmSync, writeFileSync } from 'node:fs';
import { tmpdir } from 'node:os';
import { join, dirname, resolve } from 'node:path';
import { fileURLToPath } from 'node:url';
import { readPc2, compare, startServer, launchBrowser } from './lib.mjs';

const repo = resolve(dirname(fileURLToPath(import.meta.url)), '../..');
const bin = (name) => join(repo, 'target/release', name);
const shots = join(repo, 'target/viewer');
const work = mkdtempSync(join(tmpdir(), 'dms-three-'));
const seq = join(work, 'seqs/cyl.dms');
let server;
let base;
let statics;
let example;
let browser;

const native = new Map();
// Every frame of `dms decode` with `args` (cached).
function decodeNative(args) {
  const key = args.join(' ');
  if (!native.has(key)) {
    const out = join(work, `native-${native.size}.pc2`);
    execFileSync(bin('dms'), ['decode', seq, '-o', out, '-q', ...args]);
    native.set(key, readPc2(out));
  }
  return native.get(key);
}

const info = () => JSON.parse(execFileSync(bin('dms'), ['info', seq, '--json', '--chunks'], { encoding: 'utf8' }));
const frameOf = (all, f, vertices) => all.subarray(f * vertices * 3, (f + 1) * vertices * 3);
const rms = (a, b) => Math.sqrt(a.reduce((s, v, i) => s + (v - b[i]) ** 2, 0) / a.length);

before(async () => {
  mkdirSync(join(work, 'seqs'));
  mkdirSync(shots, { recursive: true });
  execFileSync(bin('dms'), ['encode', 'builtin:cylinder', '--clusters', '3', '-o', seq, '-q']);
  execFileSync(bin('dms'), ['encode', 'builtin:cylinder', '-o', join(work, 'seqs/cylinder.dms'), '-q']); // as the README does
  writeFileSync(join(work, 'seqs/cyl.json'), '{"fps": 24}'); // the server's sidecar: the manifest gives 24 fps
  ({ server, base } = await startServer(bin('dms-server'), ['--root', join(work, 'seqs'), '--listen', '127.0.0.1:0']));
  statics = spawn(process.execPath, [join(repo, 'web/three/example/serve.mjs'), '--port', '0'], { stdio: ['ignore', 'pipe', 'inherit'] });
  example = await new Promise((ok, fail) => {
    statics.stdout.on('data', (d) => { const m = /http:\S+/.exec(String(d)); if (m) ok(m[0]); });
    statics.on('exit', (c) => fail(new Error(`serve.mjs exited (${c})`)));
  });
  browser = await launchBrowser();
});

after(async () => {
  if (browser) await browser.close();
  if (server) server.kill('SIGTERM');
  if (statics) statics.kill('SIGTERM');
  rmSync(work, { recursive: true, force: true });
});

async function open(query) {
  const page = await browser.newPage({ viewport: { width: 800, height: 600 } });
  const errors = [];
  page.on('pageerror', (e) => errors.push(String(e)));
  page.on('console', (m) => { if (m.type() === 'error') errors.push(m.text()); });
  await page.goto(`${example}?server=${encodeURIComponent(base)}&${query}`);
  return { page, errors };
}

test('DMSLoader: the geometry equals the native decode after every refinement; the frame set first streams first', async (t) => {
  const { page, errors } = await open('seq=none&autoplay=0');
  const v = info();
  const F = 40; // in the middle cluster (frames 29..89)
  const cluster = v.clusters.findIndex((c) => c.start <= F && F < c.start + c.frames);
  assert.equal(cluster, 1);
  // A loader of the test's own on the example page (its import map resolves 'three').
  const run = await page.evaluate(async ([url, F]) => {
    const { DMSLoader } = await import('../src/DMSLoader.js');
    const loader = new DMSLoader().setDecoderPath('../../viewer/').setAutoplay(false);
    const progress = [];
    const mesh = await loader.loadAsync(url, (e) => progress.push([e.loaded, e.total]));
    const p = mesh.player;
    const geom = () => Array.from(mesh.geometry.getAttribute('position').array);
    const steps = [{ bytes: p.bytes, frameLevels: 0, levels: 0, frame: p.frame, positions: geom() }];
    p.setFrame(F); // before any chunk: its cluster streams first
    steps.push({ bytes: p.bytes, frameLevels: 0, levels: 0, frame: p.frame, positions: geom() });
    p.addEventListener('refine', (e) => steps.push({ ...e.detail, positions: geom() }));
    await new Promise((ok) => p.addEventListener('complete', ok));
    const g = mesh.geometry;
    return {
      steps, progress, fetched: p.fetched, status: p.status, fps: p.fps, baseLen: p.info.baseLen, fileLen: p.info.fileLen,
      index: Array.from(g.index.array), normals: g.getAttribute('normal').count, sphere: g.boundingSphere.radius,
    };
  }, [`${base}/v1/sequences/cyl/stream`, F]);
  assert.deepEqual(errors, []);
  assert.equal(run.status, 'complete');
  assert.equal(run.fps, 24, 'the frame rate of the manifest (sidecar cyl.json)');
  assert.equal(run.index.length, v.triangles * 3);
  assert.equal(run.normals, v.vertices);
  assert.ok(run.sphere > 0);
  const N = v.vertices;
  const full = frameOf(decodeNative([]), F, N);

  // Base layer only: frame 0, then frame F, as `dms decode --planes 0`.
  compare(run.steps[0].positions, frameOf(decodeNative(['--planes', '0']), 0, N), 'base layer, frame 0');
  compare(run.steps[1].positions, frameOf(decodeNative(['--planes', '0']), F, N), 'base layer, frame F');
  // Every refinement: frame F as the native decoder gives it with the levels its cluster has.
  const errs = [];
  for (const [i, s] of run.steps.entries()) {
    if (i === 0) continue;
    assert.equal(s.frame, F);
    compare(s.positions, frameOf(decodeNative(['--planes', String(s.frameLevels)]), F, N), `step ${i}: ${s.frameLevels} levels in frame ${F}'s cluster`);
    errs.push(rms(s.positions, full));
  }
  compare(run.steps.at(-1).positions, full, 'the whole file');
  assert.equal(run.steps.at(-1).bytes, run.fileLen, 'every byte once');
  // Refines: bytes grow at every step, the error against the full decode falls to 0.
  for (let i = 2; i < run.steps.length; i++) assert.ok(run.steps[i].bytes > run.steps[i - 1].bytes, `bytes grow at step ${i}`);
  for (let i = 1; i < errs.length; i++) assert.ok(errs[i] <= errs[i - 1] * (1 + 1e-9) + 1e-7, `error falls at step ${i}: ${errs}`);
  assert.ok(errs[0] > 100 * (errs.at(-1) + 1e-6), `error ${errs[0]} -> ${errs.at(-1)}`);
  assert.ok(run.steps.length >= 10, `${run.steps.length} refinements`);
  t.diagnostic(`${run.steps.length - 2} refinements, bytes ${run.steps.map((s) => s.bytes).join(' ')}`);
  t.diagnostic(`frame ${F} rms error vs the full decode: ${errs.map((e) => e.toPrecision(2)).join(' ')}`);
  // The seek: after the base layer, chunks of frame F's cluster and its key (format 2.4) only,
  // until it has every level.
  const done = run.steps.findIndex((s) => s.frameLevels > 0 && s.frameLevels === s.levelsTotal);
  assert.ok(done > 1, 'the cluster completes');
  const upTo = run.steps[done].bytes;
  let at = 0;
  for (const [a, b] of run.fetched) {
    if (at >= run.baseLen && at < upTo) {
      const hit = v.chunks.filter((c) => c.offset < b && a < c.offset + c.length);
      const key = v.clusters[cluster].key;
      assert.ok(hit.length && hit.every((c) => c.cluster === cluster || c.cluster === key), `bytes ${a}..${b} are cluster ${cluster}'s or its key ${key}'s`);
    }
    at += b - a;
  }
  assert.ok(run.progress.length > 0 && run.progress.at(-1)[0] === run.fileLen && run.progress.at(-1)[1] === run.fileLen, 'onProgress');
  await page.close();
});

test('the example page plays, pauses and sets frames; the geometry is the native frame', async (t) => {
  const { page, errors } = await open('seq=cyl');
  await page.waitForFunction(() => window.dmsExample.player && window.dmsExample.player.status === 'complete', null, { timeout: 30000 });
  const v = info();
  const all = decodeNative([]);
  const state = () => page.evaluate(() => {
    const { player, mesh } = window.dmsExample;
    return { frame: player.frame, playing: player.playing, fps: player.fps, positions: Array.from(mesh.geometry.getAttribute('position').array) };
  });
  // Playing (autoplay) at the manifest's 24 fps: the frame advances with the clock.
  const a = await state();
  assert.equal(a.playing, true);
  assert.equal(a.fps, 24);
  await page.waitForTimeout(1000);
  const b = await state();
  const advanced = (b.frame - a.frame + v.frames) % v.frames;
  assert.ok(advanced >= 12 && advanced <= 40, `advanced ${advanced} frames in about 1 s at 24 fps`);
  // Pause (the page's button): the frame stays, and the geometry is that frame.
  await page.click('#pause');
  const p1 = await state();
  assert.equal(p1.playing, false);
  await page.waitForTimeout(400);
  const p2 = await state();
  assert.equal(p2.frame, p1.frame, 'paused');
  compare(p2.positions, frameOf(all, p2.frame, v.vertices), `paused at frame ${p2.frame}`);
  // setFrame, paused: the geometry is that frame at once.
  for (const f of [0, 77, v.frames - 1]) {
    await page.evaluate((f) => window.dmsExample.player.setFrame(f), f);
    const s = await state();
    assert.equal(s.frame, f);
    compare(s.positions, frameOf(all, f, v.vertices), `setFrame(${f})`);
  }
  // The slider seeks too.
  await page.$eval('#slider', (el) => { el.value = '50'; el.dispatchEvent(new Event('input')); });
  const sl = await state();
  assert.equal(sl.frame, 50);
  compare(sl.positions, frameOf(all, 50, v.vertices), 'slider at 50');
  // Play again: it goes on from there.
  await page.click('#pause');
  await page.waitForTimeout(300);
  const pl = await state();
  assert.equal(pl.playing, true);
  assert.ok(pl.frame > 50 && pl.frame < 70, `playing on from 50: ${pl.frame}`);
  // three drew the mesh, and it is in view: a good part of the canvas is not the background.
  const drawn = await page.evaluate(() => {
    const { renderer, scene } = window.dmsExample;
    const gl = renderer.getContext();
    const [w, h] = [gl.drawingBufferWidth, gl.drawingBufferHeight];
    const px = new Uint8Array(w * h * 4);
    gl.readPixels(0, 0, w, h, gl.RGBA, gl.UNSIGNED_BYTE, px);
    const hex = scene.background.getHex(); // sRGB, as drawn
    const bg = [hex >> 16, (hex >> 8) & 255, hex & 255];
    let mesh = 0;
    for (let i = 0; i < px.length; i += 4) if (Math.abs(px[i] - bg[0]) + Math.abs(px[i + 1] - bg[1]) + Math.abs(px[i + 2] - bg[2]) > 30) mesh++;
    return { triangles: renderer.info.render.triangles, share: mesh / (w * h) };
  });
  assert.equal(drawn.triangles, v.triangles);
  t.diagnostic(`the mesh covers ${(100 * drawn.share).toFixed(1)} % of the canvas`);
  assert.ok(drawn.share > 0.05, `the mesh covers ${(100 * drawn.share).toFixed(1)} % of the canvas`);
  await page.screenshot({ path: join(shots, 'three-example.png') });
  assert.deepEqual(errors, []);
  await page.close();
});

test('DMSLoader rejects with the reason: a stream the server does not have, a decoder path without the decoder', async () => {
  const { page } = await open('seq=cyl');
  await page.waitForFunction(() => window.dmsExample.player, null, { timeout: 30000 });
  // The message loadAsync rejects with, from a loader of the page's own.
  const rejection = (decoderPath, url) => page.evaluate(async ([decoderPath, url]) => {
    const { DMSLoader } = await import('../src/DMSLoader.js');
    return new DMSLoader().setDecoderPath(decoderPath).loadAsync(url).then(() => 'loaded', (e) => e.message);
  }, [decoderPath, url]);
  assert.match(await rejection('../../viewer/', `${base}/v1/sequences/nosuch/stream`), /HTTP 404/);
  const bad = await rejection('/nowhere/', `${base}/v1/sequences/cyl/stream`);
  assert.match(bad, /decoder could not be loaded/);
  await page.close();
});

test("the README's smallest page, as written (only the server's address changed), loads and refines to the whole file", async () => {
  const readme = readFileSync(join(repo, 'README.md'), 'utf8');
  const start = readme.indexOf('\n## three.js\n');
  assert.ok(start >= 0, 'the README has a three.js section');
  const end = readme.indexOf('\n## ', start + 1);
  const section = readme.slice(start, end < 0 ? undefined : end);
  const html = /```html\n([\s\S]*?)```/.exec(section)[1];
  assert.ok(html.includes("'http://127.0.0.1:8080/v1/sequences/cylinder/stream'"));
  const page = await browser.newPage({ viewport: { width: 640, height: 480 } });
  const errors = [];
  const logs = [];
  page.on('pageerror', (e) => errors.push(String(e)));
  // (The page names no icon: the browser's request for /favicon.ico gets serve.mjs's 404.)
  page.on('console', (m) => (m.type() !== 'error' ? logs : /favicon\.ico$/.test(m.location().url) ? [] : errors).push(m.text()));
  // Saved beside where the README says (web/three/example/mine.html) under a name of the test's
  // own, and served by serve.mjs: Chromium lets only a page from a loopback server fetch from
  // loopback (a page fulfilled by the test would be refused the stream).
  const name = `.readme-test-${process.pid}.html`;
  const file = join(repo, 'web/three/example', name);
  writeFileSync(file, html.replace('http://127.0.0.1:8080', base));
  try {
    await page.goto(`${example}${name}`);
    const size = JSON.parse(execFileSync(bin('dms'), ['info', join(work, 'seqs/cylinder.dms'), '--json'], { encoding: 'utf8' })).bytes;
    for (let i = 0; i < 300 && !logs.some((l) => l.startsWith(`${size} of ${size} bytes`)); i++) await page.waitForTimeout(100);
    assert.ok(logs.some((l) => l.startsWith(`${size} of ${size} bytes`)), `refine logs: ${logs.join(' | ')}; errors: ${errors.join(' | ')}`);
    assert.ok(logs.filter((l) => / bytes, \d+ levels$/.test(l)).length >= 5, `refinements: ${logs.join(' | ')}`);
    assert.deepEqual(errors, []);
    await page.screenshot({ path: join(shots, 'three-readme.png') });
  } finally {
    rmSync(file, { force: true });
  }
  await page.close();
});

test('DMSLoader: a file with UVs has a uv attribute, corner by corner the UVs of `dms decode` to OBJ', async () => {
  // Two quads with their own UVs on a shared edge (its two vertices are split for the uv
  // attribute), over four frames.
  const dir = join(work, 'uvobj');
  mkdirSync(dir);
  for (let f = 0; f < 4; f++) {
    writeFileSync(join(dir, `f${f}.obj`), `v 0 0 0\nv 1 0 ${f * 0.1}\nv 1 1 0\nv 0 1 0\nv 2 0 0\nv 2 1 ${f * 0.2}\n` +
      'vt 0 0\nvt 0.5 0\nvt 0.5 1\nvt 0 1\nvt 0.75 0\nvt 1 0\nvt 1 1\nvt 0.75 1\nf 1/1 2/2 3/3 4/4\nf 2/5 5/6 6/7 3/8\n');
  }
  execFileSync(bin('dms'), ['encode', dir, '-o', join(work, 'seqs/uv.dms'), '-q']);
  const out = join(work, 'uv-out');
  execFileSync(bin('dms'), ['decode', join(work, 'seqs/uv.dms'), '-o', out, '-q']);
  const obj = readFileSync(join(out, 'frame_00001.obj'), 'utf8').split('\n');
  const vt = obj.filter((l) => l.startsWith('vt ')).map((l) => l.split(' ').slice(1).map(Number));
  const corners = obj.filter((l) => l.startsWith('f ')).flatMap((l) => l.split(' ').slice(1).map((c) => vt[Number(c.split('/')[1]) - 1]));
  const { page, errors } = await open('seq=none&autoplay=0');
  const got = await page.evaluate(async (url) => {
    const { loader } = window.dmsExample;
    const mesh = await loader.loadAsync(url);
    const g = mesh.geometry;
    const uv = g.getAttribute('uv');
    const index = Array.from(g.index.array);
    return { count: uv.count, vertices: g.getAttribute('position').count, corners: index.map((i) => [uv.getX(i), uv.getY(i)]) };
  }, `${base}/v1/sequences/uv/stream`);
  assert.equal(got.count, 8, 'the edge (1, 2) has two UVs at each end: two copies');
  assert.equal(got.vertices, 8);
  assert.deepEqual(got.corners, corners);
  assert.deepEqual(errors, []);
  await page.close();
});
