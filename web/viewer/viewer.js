// dms viewer: lists the server's sequences, streams one by range requests (level by level, so
// the whole animation refines together while it plays), decodes in wasm, draws with WebGL2.
// The frame slider seeks: the temporal cluster holding the frame is fetched first, a level at a
// time (it shows at once, coarse, and sharpens while it plays), then the rest of the file in the
// usual order. Space or the Pause button pauses. Frames count from 0, as in `dms decode --frames`.
//
// URL parameters (all optional): seq=ID (preselect), autoplay=1, limit=BYTES_PER_S,
// levels=N (stop after N bit-plane levels), src=URL (a .dms URL instead of the list),
// frame=F (start at frame F: its cluster streams first).
// Every failure is shown on the page in words (#error): the decoder asset missing or broken,
// an HTTP error (with the server's message), a file that is not valid .dms or whose chunks keep
// failing their checksums, and anything unexpected (uncaught errors and rejections).
// For tests, window.dmsViewer exposes the state, the decoded positions and every range fetched.

import { Decoder } from './dms.js';

const $ = (id) => document.getElementById(id);
const params = new URLSearchParams(location.search);
const sleep = (ms) => new Promise((r) => setTimeout(r, ms));

// Shows `message` on the page (and keeps it in state.error); empty clears it.
function showError(message) {
  const el = $('error');
  el.textContent = message;
  el.hidden = !message;
}

// A failure of the stream or the page: state and page say what went wrong.
function fail(e) {
  state.status = 'error';
  state.error = String((e && e.message) || e);
  showError(state.error);
  if (!state.info) $('readout').textContent = 'stopped: see the message above';
}

// The server's words for an HTTP error: its JSON {"error": ...} or text body, if any.
async function httpError(what, r) {
  let why = '';
  try {
    const text = (await r.text()).trim();
    try { why = JSON.parse(text).error || text; } catch { why = text; }
  } catch { /* no body */ }
  return new Error(`${what}: HTTP ${r.status}${r.statusText ? ` ${r.statusText}` : ''}${why ? ` (${why.slice(0, 300)})` : ''}`);
}

// fetch, with a network failure put in words.
async function get(url, what, init) {
  try {
    return await fetch(url, init);
  } catch (e) {
    throw new Error(`${what}: the server could not be reached (${e.message || e})`);
  }
}

// The wasm decoder, or an error that says it could not be loaded and why.
async function loadDecoder() {
  try {
    return await Decoder.load();
  } catch (e) {
    throw new Error(`The decoder (dms.wasm) could not be loaded: ${e.message || e}`);
  }
}

const state = {
  status: 'idle', // idle | streaming | done | error
  error: null,
  received: 0, // bytes fed to the decoder
  requests: 0,
  levelsDone: 0, // levels complete in every cluster
  levelsTotal: 0,
  levelsWanted: 0, // where the stream stops (levels=N, else all)
  frame: 0,
  paused: true,
  info: null,
  rejected: 0,
  fetched: [], // every response, in order: [start, end, seeks] (state.seeks when it was asked for)
  seeks: 0, // seeks so far: a fetch planned before the latest one stops at its next piece
  seek: null, // { frame, cluster, levels (of it complete), doneAt (fetched.length when complete) }
};
let dec = null;
let run = 0; // increments on every play; an old stream stops when it sees a newer run
let have = []; // byte spans fetched by this stream: never asked for again
let retries = new Map(); // chunk index -> times it failed its checksum
let pendingSeek = null; // a seek asked for before the base layer could place it

// --- byte spans: sorted, disjoint [start, end) pairs -----------------------------------------
function addSpan(spans, a, b) {
  const out = [];
  for (const [s, e] of spans) {
    if (e < a || s > b) out.push([s, e]);
    else [a, b] = [Math.min(a, s), Math.max(b, e)]; // touching or overlapping: merge
  }
  out.push([a, b]);
  return out.sort((x, y) => x[0] - y[0]);
}

function removeSpan(spans, a, b) {
  return spans.flatMap(([s, e]) => [[s, Math.min(e, a)], [Math.max(s, b), e]]).filter(([s, e]) => s < e);
}

// The parts of `ranges` not yet fetched. The decoder's wanted lists name whole chunks; a chunk
// whose fetch a seek cut short is partly here already, and only the rest may be asked for.
function missing(ranges) {
  return have.reduce((out, [a, b]) => removeSpan(out, a, b), ranges);
}

// --- bandwidth limit: range requests cut into pieces, spaced to average `bps` -------------
const throttle = {
  bps: Number(params.get('limit') || 0),
  t0: 0,
  sent: 0,
  set(bps) { this.bps = bps; this.t0 = performance.now(); this.sent = 0; },
  piece() { return this.bps > 0 ? Math.max(1024, Math.floor(this.bps / 8)) : Infinity; },
  async wait(n) {
    if (!(this.bps > 0)) return;
    this.sent += n;
    const late = this.t0 + (1000 * this.sent) / this.bps - performance.now();
    if (late > 0) await sleep(late);
  },
};

async function getRange(url, start, end) {
  state.requests++;
  const what = `Bytes ${start}-${end - 1} of ${url} could not be fetched`;
  const r = await get(url, what, { headers: { Range: `bytes=${start}-${end - 1}` } });
  if (r.status === 206) {
    const m = /bytes (\d+)-(\d+)/.exec(r.headers.get('Content-Range') || '');
    if (!m) throw new Error(`${what}: the server answered 206 without a Content-Range`);
    return { offset: Number(m[1]), bytes: new Uint8Array(await r.arrayBuffer()), whole: false };
  }
  if (r.status === 200) return { offset: 0, bytes: new Uint8Array(await r.arrayBuffer()), whole: true };
  throw await httpError(what, r);
}

// Hands bytes to the decoder and logs them. A chunk that fails its checksum is taken out of
// `have`, so the stream fetches it again (at most five times).
function take(offset, bytes, seeks) {
  state.fetched.push([offset, offset + bytes.length, seeks]);
  state.received += bytes.length;
  have = addSpan(have, offset, offset + bytes.length);
  let events;
  try {
    events = dec.feed(offset, bytes);
  } catch (e) {
    throw new Error(`The file is not a valid .dms file: ${e.message || e}`);
  }
  for (const e of events) if ('rejected' in e) refetch(e.rejected);
}

function refetch(i) {
  const n = (retries.get(i) || 0) + 1;
  if (n > 5) throw new Error(`The file is corrupt: chunk ${i} failed its checksum in ${n} downloads`);
  retries.set(i, n);
  state.rejected++;
  const c = dec.chunk(i);
  have = removeSpan(have, c.offset, c.offset + c.len);
}

// Fetches [a, b) in throttled pieces for stream `me`. `plan` is state.seeks when the range was
// chosen: a later seek stops it at the next piece, so the stream can turn to the new frame
// (null: the base layer, which every plan needs). Returns true if the server sent the whole
// file instead.
async function fetchRange(url, a, b, me, plan = null) {
  const current = () => me === run && (plan === null || plan === state.seeks);
  for (let s = a; s < b && current(); ) {
    const e = Math.min(b, s + throttle.piece());
    const seeks = state.seeks;
    const r = await getRange(url, s, e);
    if (me !== run) return false; // a newer stream has dropped this decoder
    take(r.offset, r.bytes, seeks);
    if (r.whole) return true;
    await throttle.wait(r.bytes.length);
    if (r.offset + r.bytes.length < e) { // the file ends there: nothing more to ask for
      have = addSpan(have, s, e);
      break;
    }
    s = e;
  }
  return false;
}

// The preamble and the base layer in one request where the list gave their length, else a
// first block that holds typical base layers (what follows them is the file's first levels,
// which every plan fetches first anyway), then whatever of the base layer is still missing.
// One round trip to the first drawn frame.
const FIRST_BLOCK = 16384;
async function fetchBase(url, me, baseLen) {
  if (await fetchRange(url, 0, baseLen > 0 ? baseLen : FIRST_BLOCK, me)) return;
  for (let i = 0; me === run && !dec.info(); i++) {
    if (i > 5) throw new Error('The file has no complete base layer (is it a .dms file?)');
    for (const [a, b] of missing(dec.wanted('all'))) if (await fetchRange(url, a, b, me)) return;
  }
}

// What to fetch next: the seeked cluster's lowest missing level while it has one, so it
// sharpens first; else the lowest missing level of the whole file. Null when all is in.
function nextRanges() {
  const s = state.seek;
  for (let L = 1; s && L <= state.levelsWanted; L++) {
    const r = missing(dec.wantedFrames(s.frame, s.frame + 1, L));
    if (r.length) return r;
  }
  for (let L = 1; L <= state.levelsWanted; L++) {
    const r = missing(dec.wanted('levels', L));
    if (r.length) return r;
  }
  return null;
}

// Fetches `ranges` in order, until done or until a seek wants something else first.
async function fetchPlan(url, ranges, me) {
  const plan = state.seeks;
  for (const [a, b] of ranges) {
    if (await fetchRange(url, a, b, me, plan)) return; // the server sent the whole file
    if (plan !== state.seeks) return;
  }
}

// How many of the first `state.levelsWanted` levels `wanted(L)` (the decoder's list of missing
// chunks below level L) says are complete.
function levelsComplete(wanted) {
  let L = 0;
  while (L < state.levelsWanted && !wanted(L + 1).length) L++;
  return L;
}

// After each batch of ranges: the levels complete everywhere and in the seeked cluster.
function progress() {
  const before = state.levelsDone;
  state.levelsDone = levelsComplete((L) => dec.wanted('levels', L));
  const s = state.seek;
  if (s) {
    s.levels = levelsComplete((L) => dec.wantedFrames(s.frame, s.frame + 1, L));
    if (s.levels === state.levelsWanted && s.doneAt === null) s.doneAt = state.fetched.length;
  }
  if (state.levelsDone !== before) refit();
}

async function stream(url, baseLen) {
  const me = ++run;
  // The old stream's decoder goes now; that stream notices `run` and stops before using it.
  if (dec) dec.free();
  dec = null;
  dropMesh();
  have = [];
  retries = new Map();
  Object.assign(state, {
    status: 'streaming', error: null, received: 0, requests: 0, levelsDone: 0, rejected: 0, info: null, fetched: [], seek: null,
  });
  state.startedMs = performance.now();
  throttle.set(throttle.bps);
  try {
    const d = await loadDecoder();
    if (me !== run) return d.free();
    dec = d;
    await fetchBase(url, me, baseLen);
    if (me !== run) return;
    begin();
    for (let next; me === run && (next = nextRanges()); ) {
      await fetchPlan(url, next, me);
      if (me === run) progress();
    }
    if (me === run) {
      state.status = 'done';
      state.ms = performance.now() - state.startedMs;
    }
  } catch (e) {
    if (me === run) fail(e);
  }
  if (me === run && dec) state.info = dec.info();
}

// The base layer is in: what it says, the mesh, the controls, and a seek that was waiting.
function begin() {
  state.info = dec.info();
  let top = 0;
  for (let i = 0; i < state.info.chunkCount; i++) top = Math.max(top, dec.chunk(i).level + 1);
  state.levelsTotal = top;
  state.levelsWanted = Math.min(top, Number(params.get('levels') || top));
  setupMesh();
  setupControls(state.info);
  if (pendingSeek !== null) seek(pendingSeek);
  pendingSeek = null;
}

// --- playback ---------------------------------------------------------------------------------
// While playing, the frame shown is `clock.frame` plus the frames elapsed since `clock.t`;
// seeking and pausing re-base the clock, so playback goes on from the new frame.
const clock = { frame: 0, t: 0 };
const fps = () => Number(state.fps) || Number(state.info && state.info.fps) || 30;

function showFrame(frame) {
  Object.assign(clock, { frame, t: performance.now() });
  state.frame = frame;
}

function tick(now, frames) {
  // max(0): a requestAnimationFrame time can be a little older than the clock's re-basing.
  if (!state.paused) state.frame = (clock.frame + Math.floor((Math.max(0, now - clock.t) * fps()) / 1000)) % frames;
}

function setPaused(paused) {
  showFrame(state.frame);
  state.paused = paused;
  $('pause').textContent = paused ? 'Play' : 'Pause';
}

// Shows `frame` and makes its cluster what the stream fetches next: the current fetch stops
// at its next piece (state.seeks changes) and the loop in `stream` plans again. Until the
// stream has read the base layer (`begin`) there are no clusters, so the seek waits for it.
function seek(frame) {
  state.seeks++;
  const info = dec && state.info;
  if (!info) {
    pendingSeek = frame;
    return;
  }
  frame = Math.min(Math.max(0, Math.floor(frame) || 0), info.frames - 1);
  const cluster = dec.clusters().findIndex(([a, b]) => a <= frame && frame < b);
  state.seek = { frame, cluster, levels: 0, doneAt: null };
  showFrame(frame);
  progress(); // already complete, if it was fetched before
}

// --- WebGL2 ---------------------------------------------------------------------------------
const canvas = $('view');
const gl = canvas.getContext('webgl2', { antialias: true, preserveDrawingBuffer: true });
let mesh = null; // { vao, vbo, ibo, count, radius }
let prog = null;

const VS = `#version 300 es
in vec3 p; uniform mat4 mvp; out vec3 wp;
void main() { wp = p; gl_Position = mvp * vec4(p, 1.0); }`;
const FS = `#version 300 es
precision highp float; in vec3 wp; out vec4 o;
void main() {
  vec3 n = normalize(cross(dFdx(wp), dFdy(wp)));
  float l = 0.25 + 0.75 * abs(dot(n, normalize(vec3(0.4, 0.7, 0.6))));
  o = vec4(vec3(0.9, 0.62, 0.35) * l, 1.0);
}`;

function compile() {
  const sh = (type, src) => {
    const s = gl.createShader(type);
    gl.shaderSource(s, src);
    gl.compileShader(s);
    if (!gl.getShaderParameter(s, gl.COMPILE_STATUS)) throw new Error(gl.getShaderInfoLog(s));
    return s;
  };
  const p = gl.createProgram();
  gl.attachShader(p, sh(gl.VERTEX_SHADER, VS));
  gl.attachShader(p, sh(gl.FRAGMENT_SHADER, FS));
  gl.linkProgram(p);
  if (!gl.getProgramParameter(p, gl.LINK_STATUS)) throw new Error(gl.getProgramInfoLog(p));
  return p;
}

// The bounding sphere of positions [from, to) (x y z floats).
function sphere(pos, from, to) {
  const lo = [Infinity, Infinity, Infinity];
  const hi = [-Infinity, -Infinity, -Infinity];
  for (let i = from; i < to; i++) {
    lo[i % 3] = Math.min(lo[i % 3], pos[i]);
    hi[i % 3] = Math.max(hi[i % 3], pos[i]);
  }
  const center = lo.map((v, k) => (v + hi[k]) / 2);
  const radius = Math.hypot(hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]) / 2 || 1;
  return { center, radius };
}

// The camera follows the frame shown (a long sequence may wander far from where it starts) at
// one distance: the largest radius of the frames drawn since the last level arrived (a full
// synthesis of every frame to find the largest would cost what drawing one frame saves).
function refit() {
  if (mesh) mesh.radius = 0;
}

// The old sequence's buffers, when a new stream starts.
function dropMesh() {
  if (mesh && gl) {
    gl.deleteVertexArray(mesh.vao);
    gl.deleteBuffer(mesh.vbo);
    gl.deleteBuffer(mesh.ibo);
  }
  mesh = null;
}

function setupMesh() {
  const info = dec.info();
  if (!gl) return;
  prog = prog || compile();
  const vao = gl.createVertexArray();
  gl.bindVertexArray(vao);
  const vbo = gl.createBuffer();
  gl.bindBuffer(gl.ARRAY_BUFFER, vbo);
  gl.bufferData(gl.ARRAY_BUFFER, info.vertices * 12, gl.DYNAMIC_DRAW);
  const loc = gl.getAttribLocation(prog, 'p');
  gl.enableVertexAttribArray(loc);
  gl.vertexAttribPointer(loc, 3, gl.FLOAT, false, 0, 0);
  const ibo = gl.createBuffer();
  gl.bindBuffer(gl.ELEMENT_ARRAY_BUFFER, ibo);
  gl.bufferData(gl.ELEMENT_ARRAY_BUFFER, dec.faces(), gl.STATIC_DRAW);
  mesh = { vao, vbo, ibo, count: info.triangles * 3, radius: 0 };
}

function perspective(fovy, aspect, near, far) {
  const f = 1 / Math.tan(fovy / 2);
  const nf = 1 / (near - far);
  return [f / aspect, 0, 0, 0, 0, f, 0, 0, 0, 0, (far + near) * nf, -1, 0, 0, 2 * far * near * nf, 0];
}

function mul(a, b) { // column-major 4x4: a * b
  const o = new Array(16).fill(0);
  for (let c = 0; c < 4; c++) for (let r = 0; r < 4; r++) for (let k = 0; k < 4; k++) o[c * 4 + r] += a[k * 4 + r] * b[c * 4 + k];
  return o;
}

function lookAt(eye, at) {
  const sub = (a, b) => a.map((v, i) => v - b[i]);
  const norm = (a) => { const l = Math.hypot(...a); return a.map((v) => v / l); };
  const cross = (a, b) => [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
  const dot = (a, b) => a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
  const z = norm(sub(eye, at));
  const x = norm(cross([0, 1, 0], z));
  const y = cross(z, x);
  return [x[0], y[0], z[0], 0, x[1], y[1], z[1], 0, x[2], y[2], z[2], 0, -dot(x, eye), -dot(y, eye), -dot(z, eye), 1];
}

let yaw = 0.6;
let dragging = null;
canvas.addEventListener('pointerdown', (e) => { dragging = e.clientX; });
addEventListener('pointerup', () => { dragging = null; });
addEventListener('pointermove', (e) => {
  if (dragging !== null) { yaw += (e.clientX - dragging) * 0.01; dragging = e.clientX; }
});

function draw(now) {
  requestAnimationFrame(draw);
  const info = dec && dec.info();
  if (info) {
    tick(now, info.frames);
    followSlider(info);
    readout(info);
  }
  if (!gl) return;
  const w = canvas.clientWidth * devicePixelRatio;
  const h = canvas.clientHeight * devicePixelRatio;
  if (canvas.width !== w || canvas.height !== h) { canvas.width = w; canvas.height = h; }
  gl.viewport(0, 0, canvas.width, canvas.height);
  gl.clearColor(0.11, 0.12, 0.13, 1);
  gl.clear(gl.COLOR_BUFFER_BIT | gl.DEPTH_BUFFER_BIT);
  if (!mesh || !info) return;
  const n = info.vertices * 3;
  const shown = dec.frame(state.frame);
  if (!shown) return;
  gl.bindBuffer(gl.ARRAY_BUFFER, mesh.vbo);
  gl.bufferSubData(gl.ARRAY_BUFFER, 0, shown);
  const s = sphere(shown, 0, n);
  const r = (mesh.radius = Math.max(mesh.radius, s.radius));
  const c = s.center;
  const eye = [c[0] + 1.9 * r * Math.sin(yaw), c[1] + 0.6 * r, c[2] + 1.9 * r * Math.cos(yaw)];
  const mvp = mul(perspective(0.8, canvas.width / canvas.height, 0.05 * r, 10 * r), lookAt(eye, c));
  gl.enable(gl.DEPTH_TEST);
  gl.useProgram(prog);
  gl.uniformMatrix4fv(gl.getUniformLocation(prog, 'mvp'), false, mvp);
  gl.bindVertexArray(mesh.vao);
  gl.drawElements(gl.TRIANGLES, mesh.count, gl.UNSIGNED_INT, 0);
}

function readout(info) {
  const bpfv = (8 * state.received) / (info.vertices * info.frames);
  $('readout').textContent =
    `${state.status.padEnd(9)} ${String(state.received).padStart(9)} / ${info.fileLen} bytes` +
    `   ${bpfv.toFixed(3)} bpfv   planes ${state.levelsDone}/${state.levelsTotal}` +
    `   chunks ${info.chunksApplied}/${info.chunkCount}   frame ${state.frame}/${info.frames}` +
    (state.seek ? `   seek: cluster ${state.seek.cluster} planes ${state.seek.levels}/${state.levelsWanted}` : '') +
    `   ${info.vertices} vertices   ${throttle.bps > 0 ? `limit ${throttle.bps / 1000} KB/s` : 'no limit'}` +
    (state.rejected ? `   ${state.rejected} chunks refetched` : '') +
    (gl ? '' : '   (no WebGL2: decoding only)');
}

// --- UI ---------------------------------------------------------------------------------------
let entries = [];

async function list() {
  if (params.get('src')) {
    entries = [{ id: params.get('src'), stream: params.get('src') }];
  } else {
    const what = 'The list of sequences could not be loaded';
    const r = await get(new URL('v1/sequences', location.href.replace(/[^/]*$/, '')), what);
    if (!r.ok) throw await httpError(what, r);
    try {
      entries = (await r.json()).sequences;
    } catch (e) {
      throw new Error(`${what}: the answer is not the server's JSON list (${e.message || e})`);
    }
    if (!entries.length) $('readout').textContent = 'the server has no sequences: put .dms files in the folder it serves (--root)';
  }
  $('seq').replaceChildren(...entries.map((e, i) => new Option(`${e.id}${e.frames ? ` (${e.vertices} v x ${e.frames} f)` : ''}`, i)));
  const want = entries.findIndex((e) => e.id === params.get('seq'));
  if (want >= 0) $('seq').value = String(want);
}

$('limit').value = String(throttle.bps);
if ($('limit').value === '') $('limit').append(new Option(`${throttle.bps / 1000} KB/s`, throttle.bps)), ($('limit').value = String(throttle.bps));
$('limit').addEventListener('change', () => throttle.set(Number($('limit').value)));

// Starts streaming the chosen sequence from its first frame, or from frame=F of the URL.
function play() {
  const e = entries[Number($('seq').value)];
  if (!e) return;
  state.fps = e.fps;
  showFrame(0);
  setPaused(false);
  pendingSeek = params.has('frame') ? Number(params.get('frame')) : null;
  $('play').textContent = 'Restart';
  showError('');
  stream(new URL(e.stream, location.href).href, e.base_len);
}
$('play').addEventListener('click', play);

// The slider shows the playing frame, except while the user holds it (it would jump back
// under the pointer); moving it seeks.
const slider = $('slider');
let sliderHeld = false;
slider.addEventListener('pointerdown', () => { sliderHeld = true; });
addEventListener('pointerup', () => { sliderHeld = false; });
slider.addEventListener('input', () => seek(slider.valueAsNumber));

function setupControls(info) {
  slider.max = String(info.frames - 1);
  slider.disabled = false;
  $('pause').disabled = false;
}

function followSlider(info) {
  if (!sliderHeld && slider.valueAsNumber !== state.frame) slider.value = String(state.frame);
  const text = `frame ${state.frame} of ${info.frames}${state.paused ? ', paused' : ''}`;
  if ($('frameno').textContent !== text) $('frameno').textContent = text;
}

$('pause').addEventListener('click', () => setPaused(!state.paused));
// Space pauses and plays wherever the focus is. Prevented by default: a focused button would
// also take it as a click, and a select would open.
addEventListener('keydown', (e) => {
  if (e.code !== 'Space') return;
  e.preventDefault();
  if (!e.repeat) setPaused(!state.paused);
});
addEventListener('keyup', (e) => { if (e.code === 'Space') e.preventDefault(); });

window.dmsViewer = {
  state,
  positions: () => (dec && dec.frames() ? Array.from(dec.frames()) : null),
  // Frame f's positions as drawn (vertices * 3 floats).
  framePositions(f) {
    const one = dec && dec.frame(f);
    return one ? Array.from(one) : null;
  },
  webgl: !!gl,
  seek,
  pause(frame) {
    setPaused(true);
    if (frame !== undefined) showFrame(frame);
  },
  play: () => setPaused(false),
};

// Anything not caught above (a drawing error, a bug) is shown too, not only logged.
addEventListener('error', (e) => fail(new Error(`Unexpected error: ${e.message}`)));
addEventListener('unhandledrejection', (e) => fail(new Error(`Unexpected error: ${(e.reason && e.reason.message) || e.reason}`)));

list()
  .then(() => { if (params.get('autoplay')) play(); })
  .catch(fail);
requestAnimationFrame(draw);
