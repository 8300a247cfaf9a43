// The viewer as a user gets it: dms-server installed by `cargo install --path crates/dms-server
// --root DIR --locked` into a fresh folder (scripts/test-viewer.sh does that and passes the binary
// in $DMS_INSTALLED_SERVER), started from an empty folder with only --root (and --listen on a
// free port): `/` lists the sequences and plays one in headless Chromium from the built-in viewer
// (positions equal to the native decoder's; screenshot target/viewer/installed-playing.png), its
// files under content-hashed names with immutable caching, compressed (brotli or gzip). Then every failure shows on the
// page in words: a file whose base layer is corrupt (the server's 500 and its reason), a chunk that
// fails its checksum on every fetch, an unknown sequence (404), and, with `--web DIR` (which
// overrides the built-in viewer), a decoder asset that is missing or is not wasm.
//
// Needs: $DMS_INSTALLED_SERVER, target/release/dms, /usr/bin/chromium, `npm ci` here.

import { test, before, after } from 'node:test';
import assert from 'node:assert/strict';
import { execFileSync } from 'node:child_process';
import { mkdtempSync, mkdirSync, rmSync, readFileSync, writeFileSync, copyFileSync } from 'node:fs';
import { tmpdir } from 'node:os';
import { join, dirname, resolve } from 'node:path';
import { fileURLToPath } from 'node:url';
import { readPc2, compare, startServer, launchBrowser } from './lib.mjs';

const repo = resolve(dirname(fileURLToPath(import.meta.url)), '../..');
const installed = process.env.DMS_INSTALLED_SERVER;
const dms = join(repo, 'target/release/dms');
const shots = join(repo, 'target/viewer');
const work = mkdtempSync(join(tmpdir(), 'dms-install-'));
const seqs = join(work, 'seqs');
const servers = [];
let browser;

// A copy of `from` with the byte at `at` flipped.
function corrupt(from, to, at) {
  const b = readFileSync(from);
  b[at] ^= 0x5a;
  writeFileSync(to, b);
}

before(async () => {
  assert.ok(installed, 'DMS_INSTALLED_SERVER: the dms-server that `cargo install` put in a fresh folder');
  mkdirSync(seqs);
  mkdirSync(shots, { recursive: true });
  const cyl = join(seqs, 'cyl.dms');
  execFileSync(dms, ['encode', 'builtin:cylinder', '--clusters', '3', '-o', cyl, '-q']);
  const info = JSON.parse(execFileSync(dms, ['info', cyl, '--json', '--chunks'], { encoding: 'utf8' }));
  // A byte of the base layer after the preamble: the server judges the file corrupt (500).
  corrupt(cyl, join(seqs, 'bad-base.dms'), info.base_layer_bytes - 8);
  // A byte in the middle of the largest chunk: served as stored; the page's decoder rejects the
  // chunk by its checksum, fetches it again and gives up after five more tries.
  const big = info.chunks.reduce((a, c) => (c.length > a.length ? c : a));
  corrupt(cyl, join(seqs, 'bad-chunk.dms'), big.offset + (big.length >> 1));
  browser = await launchBrowser();
});

after(async () => {
  if (browser) await browser.close();
  for (const s of servers) s.kill('SIGTERM');
  rmSync(work, { recursive: true, force: true });
});

// The installed server, started in an empty folder (nothing of the source tree beside it).
async function serve(...extra) {
  const cwd = mkdtempSync(join(work, 'cwd-'));
  const { server, base } = await startServer(installed, ['--root', seqs, '--listen', '127.0.0.1:0', ...extra], { cwd });
  servers.push(server);
  return base;
}

async function open(base, query = '') {
  const page = await browser.newPage({ viewport: { width: 900, height: 640 } });
  const errors = [];
  const responses = [];
  page.on('pageerror', (e) => errors.push(String(e)));
  page.on('console', (m) => { if (m.type() === 'error') errors.push(m.text()); });
  page.on('response', (r) => responses.push({ url: r.url(), status: r.status(), headers: r.headers() }));
  await page.goto(`${base}/${query}`);
  return { page, errors, responses };
}

const ended = (page, timeout = 30000) =>
  page.waitForFunction(() => window.dmsViewer && ['done', 'error'].includes(window.dmsViewer.state.status), null, { timeout });

// The message shown on the page once the stream has stopped with an error; it must be visible.
async function shownError(page) {
  await ended(page);
  const st = await page.evaluate(() => window.dmsViewer.state.status);
  assert.equal(st, 'error', 'the stream stopped with an error');
  assert.ok(await page.locator('#error').isVisible(), 'the error is visible');
  return page.textContent('#error');
}

test('the installed server plays a sequence at / with its built-in viewer', async () => {
  const base = await serve();
  const { page, errors, responses } = await open(base);
  // As a user: choose the sequence in the list, press Load.
  await page.waitForFunction(() => [...document.querySelectorAll('#seq option')].some((o) => o.textContent.startsWith('cyl ')));
  const options = await page.$$eval('#seq option', (o) => o.map((x) => x.textContent));
  assert.deepEqual(options.map((t) => t.split(' ')[0]), ['bad-chunk', 'cyl'], 'the corrupt base layer is left out of the list');
  await page.selectOption('#seq', { label: options.find((t) => t.startsWith('cyl ')) });
  await page.click('#play');
  await ended(page);
  const st = await page.evaluate(() => ({ ...window.dmsViewer.state }));
  assert.equal(st.status, 'done', `${st.error} ${errors}`);
  assert.ok(st.info.complete, 'every chunk applied');
  assert.equal(await page.locator('#error').isVisible(), false, 'no error shown');
  const native = join(work, 'cyl.pc2');
  execFileSync(dms, ['decode', join(seqs, 'cyl.dms'), '-o', native, '-q']);
  compare(await page.evaluate(() => window.dmsViewer.positions()), readPc2(native), 'the whole file');
  // It plays: the frame advances.
  const f0 = await page.evaluate(() => window.dmsViewer.state.frame);
  await page.waitForFunction((f) => window.dmsViewer.state.frame !== f, f0, { timeout: 5000 });
  await page.screenshot({ path: join(shots, 'installed-playing.png') });
  // The built-in files: hashed names, immutable, compressed; the page itself revalidated.
  const doc = responses.find((r) => r.url === `${base}/`);
  assert.equal(doc.headers['cache-control'], 'no-cache');
  const asset = (re) => {
    const r = responses.find((x) => re.test(new URL(x.url).pathname));
    assert.ok(r, `a response for ${re}: ${responses.map((x) => x.url)}`);
    return r;
  };
  for (const [re, type] of [[/^\/viewer\.[0-9a-f]{16}\.js$/, 'text/javascript'], [/^\/stream\.[0-9a-f]{16}\.js$/, 'text/javascript'], [/^\/dms\.[0-9a-f]{16}\.js$/, 'text/javascript'], [/^\/dms\.[0-9a-f]{16}\.wasm$/, 'application/wasm']]) {
    const r = asset(re);
    assert.equal(r.status, 200);
    assert.ok(r.headers['content-type'].startsWith(type), `${r.url}: ${r.headers['content-type']}`);
    assert.equal(r.headers['cache-control'], 'public, max-age=31536000, immutable', r.url);
    // Brotli where the browser offers it (Chromium does over HTTPS), else gzip.
    assert.ok(['br', 'gzip'].includes(r.headers['content-encoding']), `${r.url}: ${r.headers['content-encoding']}`);
  }
  assert.deepEqual(errors, []);
  await page.close();
});

test('a corrupt file, a corrupt chunk and an HTTP error are shown on the page in words', async () => {
  const base = await serve();
  {
    const { page } = await open(base, '?src=/v1/sequences/bad-base/stream&autoplay=1');
    const text = await shownError(page);
    assert.match(text, /HTTP 500/);
    assert.match(text, /"bad-base" is not a valid \.dms file/);
    await page.screenshot({ path: join(shots, 'installed-error-corrupt-file.png') });
    await page.close();
  }
  {
    const { page } = await open(base, '?seq=bad-chunk&autoplay=1');
    const text = await shownError(page);
    assert.match(text, /^The file is corrupt: chunk \d+ failed its checksum in 6 downloads$/);
    await page.screenshot({ path: join(shots, 'installed-error-corrupt-chunk.png') });
    await page.close();
  }
  {
    const { page } = await open(base, '?src=/v1/sequences/nope/stream&autoplay=1');
    const text = await shownError(page);
    assert.match(text, /could not be fetched: HTTP 404 Not Found \(no sequence "nope"\)/);
    await page.close();
  }
});

test('with --web DIR, a missing worker script, a missing network module and a missing or broken decoder asset are shown on the page in words', async () => {
  const web = join(work, 'web');
  mkdirSync(web);
  for (const f of ['index.html', 'viewer.js', 'dms.js', 'net.js']) copyFileSync(join(repo, 'web/viewer', f), join(web, f));
  const base = await serve('--web', web);
  {
    // Without the worker's script the page cannot stream, and says so.
    const { page } = await open(base, '?seq=cyl&autoplay=1');
    const text = await shownError(page);
    assert.match(text, /^The viewer's stream \(stream\.js\) failed/);
    await page.close();
  }
  copyFileSync(join(repo, 'web/viewer/stream.js'), join(web, 'stream.js'));
  rmSync(join(web, 'net.js'));
  {
    // Nor without the network's worker beside it.
    const { page } = await open(base, '?seq=cyl&autoplay=1');
    const text = await shownError(page);
    assert.match(text, /^The viewer's network \(net\.js\) could not be loaded/);
    await page.close();
  }
  copyFileSync(join(repo, 'web/viewer/net.js'), join(web, 'net.js'));
  {
    const { page, responses } = await open(base, '?seq=cyl&autoplay=1');
    const text = await shownError(page);
    assert.match(text, /^The decoder \(dms\.wasm\) could not be loaded: .*dms\.wasm: HTTP 404/);
    // --web overrides the built-in viewer: unhashed names, from DIR.
    assert.ok(responses.some((r) => new URL(r.url).pathname === '/viewer.js' && r.status === 200));
    await page.screenshot({ path: join(shots, 'installed-error-no-decoder.png') });
    await page.close();
  }
  writeFileSync(join(web, 'dms.wasm'), 'not wasm');
  {
    const { page } = await open(base, '?seq=cyl&autoplay=1');
    const text = await shownError(page);
    assert.match(text, /^The decoder \(dms\.wasm\) could not be loaded: .*(CompileError|magic)/i);
    await page.close();
  }
});
