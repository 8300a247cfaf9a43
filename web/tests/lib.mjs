// Helpers shared by the browser tests: dms-server on loopback, headless Chromium, PC2 files and
// the position comparison with the native decoder.

import assert from 'node:assert/strict';
import { spawn } from 'node:child_process';
import { readFileSync } from 'node:fs';
import { chromium } from 'playwright-core';

export function readPc2(path) {
  const b = readFileSync(path);
  assert.equal(b.subarray(0, 11).toString('latin1'), 'POINTCACHE2');
  return new Float32Array(b.buffer.slice(b.byteOffset + 32, b.byteOffset + b.length));
}

export function compare(page, native, what) {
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

// Starts `bin` with `args` (add `--listen 127.0.0.1:0`) and resolves to { server, base } once it
// logs the address it serves on.
export async function startServer(bin, args, opts = {}) {
  const server = spawn(bin, args, {
    stdio: ['ignore', 'ignore', 'pipe'],
    env: { ...process.env, RUST_LOG: 'info', NO_COLOR: '1' },
    ...opts,
  });
  const base = await new Promise((ok, fail) => {
    let log = '';
    const t = setTimeout(() => fail(new Error(`dms-server did not start: ${log}`)), 15000);
    server.stderr.on('data', (d) => {
      log += d;
      const m = /http:\/\/(127\.0\.0\.1:\d+)/.exec(log.replace(/\x1b\[[0-9;]*m/g, ''));
      if (m) { clearTimeout(t); ok(`http://${m[1]}`); }
    });
    server.on('exit', (c) => fail(new Error(`dms-server exited (${c}): ${log}`)));
  });
  return { server, base };
}

export function launchBrowser() {
  return chromium.launch({
    executablePath: process.env.CHROMIUM || '/usr/bin/chromium',
    args: ['--headless', '--no-sandbox', '--disable-gpu', '--disable-background-networking', '--disable-component-update',
      '--no-first-run', '--disable-sync', '--enable-unsafe-swiftshader', '--use-angle=swiftshader'],
  });
}
