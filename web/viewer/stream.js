// The viewer's stream, in a Web Worker: it owns the decoder and the plan of what to fetch, so
// that feeding chunks and synthesizing frames never hold up the page's drawing; the fetching is
// in a worker of its own (net.js, started by this one as it starts), which reads the link
// while this one decodes. It streams a sequence by range requests: the preamble, base layer and
// first levels, a guess at the bytes after them (the next levels), then the lowest missing
// levels of every cluster, as many at once as the measured link carries in PLAN_MS; a seek
// fetches the cluster holding the frame first. DEPTH requests are in the air while the decoder
// works on what has arrived, a slice at a time. It decodes in wasm and answers the page's
// requests for a frame with that frame's positions, synthesized alone (`Decoder.frame`).
//
// Messages from the page: {type: 'stream', url, baseLen, bytes, levels, limit, seek} | {type:
// 'seek', frame} | {type: 'limit', bps} | {type: 'frame', t} | {type: 'ask', id, what:
// 'positions' | 'drawn' | 'snapshot', frame}. To the page:
// {type: 'state', state} (after every change; `fetched` only in snapshots) | {type: 'begin',
// faces, uv} (the base layer is in; uv: the textured mesh, Decoder.uvMesh) | {type: 'frame', t,
// version, positions} | {type: 'answer', id, value}.
// A failure of any kind comes as a state whose status is 'error' and whose error says what
// went wrong, in words.

import { Decoder } from './dms.js';

const sleep = (ms) => new Promise((r) => setTimeout(r, ms));
const post = (msg, transfer = []) => self.postMessage(msg, transfer);

const state = {
  status: 'idle', // idle | streaming | done | error
  error: null,
  received: 0, // bytes fed to the decoder
  requests: 0,
  levelsDone: 0, // levels complete in every cluster
  levelsTotal: 0,
  levelsWanted: 0, // where the stream stops (levels=N, else all)
  info: null,
  kg: null, // the index's KG error (%) of the complete levels, once there is one
  rejected: 0,
  version: 0, // increments whenever the frames shown change: the base layer, a synthesis made
  fetched: [], // every response, in order: [start, end, seeks] (state.seeks when it was asked for)
  seeks: 0, // seeks so far: a fetch planned before the latest one stops at its next piece
  seek: null, // { frame, cluster, levels (of it complete), doneAt (fetched.length when complete) }
};
let dec = null;
let run = 0; // increments on every stream; an old stream stops when it sees a newer run
let retries = new Map(); // chunk index -> times it failed its checksum
let pendingSeek = null; // a seek asked for before the base layer could place it
let startedMs = 0;
let assetRate = 0; // bytes per ms the decoder asset came at (0: cached, or not yet known)
let wake = null; // the running stream's `issue`, run when the asset's rate is known
let fileLen = 0; // the file's size, as the list gave it (0: not given)
let wantedLevels = 0; // levels=N (0: all)
let guessed = false; // the guess after the base layer was asked for (or not wanted)

function publish() {
  const { fetched, ...rest } = state;
  post({ type: 'state', state: rest });
}

// A failure of the stream: the state says what went wrong.
function fail(e) {
  state.status = 'error';
  state.error = String((e && e.message) || e);
  publish();
}

// --- the network: a worker of its own (net.js), which reads responses off the link while this
// one decodes. Each order is a promise of its answer: { offset, bytes, whole }, or null when
// cancelled; a failure rejects it with the error in words.
const orders = new Map(); // id -> { resolve, reject }
let orderId = 0;
function onAnswer({ data: m }) {
  const o = orders.get(m.id);
  if (!o) return;
  orders.delete(m.id);
  if (m.type === 'got') {
    link.add(m.bytes.length, m.ms);
    o.resolve({ offset: m.offset, bytes: m.bytes, whole: m.whole });
  } else if (m.type === 'cancelled') o.resolve(null);
  else o.reject(new Error(m.error));
}
// Started by this worker, not the page, so that it never waits for the page's thread. Imported
// when this worker starts (not statically, so that a missing net.js is named as such).
const netWords = (e) => new Error(`The viewer's network (net.js) could not be loaded: ${(e && e.message) || e || 'its worker failed'}`);
const netReady = import('./net.js').then(({ startNet }) => {
  const net = startNet();
  net.onmessage = onAnswer;
  net.onerror = (e) => {
    e.preventDefault();
    fail(netWords(e.message));
  };
  return net;
});
netReady.catch((e) => fail(netWords(e)));

function send(msg) {
  const id = ++orderId;
  return new Promise((resolve, reject) => {
    orders.set(id, { resolve, reject });
    netReady.then((net) => net.postMessage({ ...msg, id }), (e) => reject(netWords(e)));
  });
}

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

// --- the link: a bandwidth limit (range requests cut into pieces whose starts are spaced to
// average `bps`) and the measured rate, which sizes each plan --------------------------------
const throttle = {
  bps: 0,
  t0: 0,
  sent: 0,
  set(bps) { this.bps = bps; this.t0 = performance.now(); this.sent = 0; },
  piece() { return this.bps > 0 ? Math.max(1024, Math.floor(this.bps / 8)) : Infinity; },
  // Waits until the link would have carried what was asked for before, and counts n more.
  async pace(n) {
    if (!(this.bps > 0)) return;
    const late = this.t0 + (1000 * this.sent) / this.bps - performance.now();
    this.sent += n;
    if (late > 0) await sleep(late);
  },
};

// Bytes per millisecond over the last responses, as net.js saw them arrive (each one's bytes
// over the time the link spent on it alone).
const link = {
  rate: 0,
  add(bytes, ms) {
    const r = bytes / Math.max(ms, 1);
    this.rate = this.rate ? 0.5 * this.rate + 0.5 * r : r;
  },
};

// A plan asks for about this much of the link's time (and at least one level): on a fast link
// the whole file comes in a request or two, on a slow one a level or less at a time, so that
// the picture refines as often as the link allows and a seek is never queued behind much.
const PLAN_MS = 250;
// Requests in the air at once, and the bytes asked for but not yet fed to the decoder: the next
// requests are on their way while the decoder works (on a link faster than the decoder the file
// is fetched ahead of it, up to UNFED bytes; a seek's answers are fed before them).
const DEPTH = 2;
const UNFED = 32 << 20;

// Bytes fed to the decoder at once: between two slices the worker answers the page (a frame
// to draw) and makes a block of the next synthesis, so a large response does not stall
// playback while it decodes. A chunk is decoded when its last byte is fed, so a slice that
// completes a large one still takes that chunk's time. 64 KB against 256 KB: the longest wait
// for a new frame on jump 164-217 -> 118-172 ms (docs/experiments.md, 2026-12-25).
const SLICE = 1 << 16;
const nextTask = () => new Promise((resolve) => {
  const c = new MessageChannel();
  c.port1.onmessage = () => resolve();
  c.port2.postMessage(0);
});

// Logs a response and hands its bytes to the decoder, a slice at a time: the parts the decoder
// still wants (all of it before the base layer; afterwards the chunks of the levels wanted, so a
// guess fetched with the base layer never brings a level beyond levels=N). A chunk that fails
// its checksum is taken out of the spans asked for, so the stream fetches it again (at most
// five times).
async function take(offset, bytes, seeks, me) {
  state.fetched.push([offset, offset + bytes.length, seeks]);
  const end = offset + bytes.length;
  const parts = state.levelsTotal
    ? dec.wanted('levels', state.levelsWanted).map(([a, b]) => [Math.max(a, offset), Math.min(b, end)]).filter(([a, b]) => a < b)
    : [[offset, end]];
  for (const [a, b] of parts) {
    for (let i = a; i < b; i += SLICE) {
      await nextTask();
      if (me !== run) return;
      feed(i, bytes.subarray(i - offset, Math.min(b, i + SLICE) - offset));
    }
  }
}

function feed(offset, bytes) {
  state.received += bytes.length;
  let events;
  try {
    events = dec.feed(offset, bytes);
  } catch (e) {
    throw new Error(`The file is not a valid .dms file: ${e.message || e}`);
  }
  for (const e of events) if ('rejected' in e) refetch(e.rejected);
  state.info = dec.info();
  if (state.levelsTotal && events.some((e) => !('rejected' in e))) refreshSoon();
  // The levels complete so far, and their KG, after every slice (a large response is many).
  if (state.levelsTotal) progress();
  else publish();
}

function refetch(i) {
  const n = (retries.get(i) || 0) + 1;
  if (n > 5) throw new Error(`The file is corrupt: chunk ${i} failed its checksum in ${n} downloads`);
  retries.set(i, n);
  state.rejected++;
  const c = dec.chunk(i);
  asked = removeSpan(asked, c.offset, c.offset + c.len);
}

// --- the plan: what to ask for next ------------------------------------------------------
// Byte spans asked for by this stream (in flight or in): never asked for twice. A chunk that
// fails its checksum leaves it again (`refetch`).
let asked = [];
const unasked = (ranges) => asked.reduce((out, [a, b]) => removeSpan(out, a, b), ranges);
const bytesOf = (ranges) => ranges.reduce((n, [a, b]) => n + b - a, 0);

// The lowest missing levels that `wanted(L)` (the decoder's list of missing chunks below level
// L) names, as many as fit in `budget` bytes and at least one.
function levelsUpTo(wanted, budget) {
  let out = [];
  for (let L = 1; L <= state.levelsWanted; L++) {
    const r = unasked(wanted(L));
    if (out.length && bytesOf(r) > budget) break;
    out = r;
    if (out.length && bytesOf(out) >= budget) break;
  }
  return out;
}

// The preamble, the base layer and the FIRST_LEVELS bytes after it in one request where the
// list gave the base layer's length, else a first block that holds typical base layers (what
// follows them is the file's first levels, which every plan fetches first anyway), then
// whatever of the base layer is still missing: one round trip to the first drawn frame, and
// the guess after it (`guess`). Then the seeked cluster's lowest missing levels while it has
// any, so it sharpens first; else the lowest missing levels of the whole file.
// Empty when all is asked for.
const FIRST_BLOCK = 16384;
function nextRanges(baseLen) {
  if (!state.levelsTotal) {
    if (!asked.length) return first(baseLen);
    // The guess goes out once the page has said at what rate the decoder asset came, or once
    // the decoder is in (from the cache, the asset says nothing).
    if (!guessed && (dec || assetRate > 0)) {
      guessed = true;
      const g = guess(baseLen);
      if (g.length) return g;
    }
    return dec ? unasked(dec.wanted('all')) : [];
  }
  const budget = link.rate * PLAN_MS;
  const s = state.seek;
  const seeking = s ? levelsUpTo((L) => dec.wantedFrames(s.frame, s.frame + 1, L), budget) : [];
  return seeking.length ? seeking : levelsUpTo((L) => dec.wanted('levels', L), budget);
}

// The first request goes out while the decoder still loads: it needs none. With the base layer
// alone every vertex of a frame is at one point (its mean), so the first frame drawn is worth
// drawing only with the first levels: they are a few hundred bytes each, and the 4 KB after the
// base layer take cow, samba and jump to KG 5 %. Decoded with the base layer, they cost the
// first frame no synthesis of its own. Not when a seek waits (its cluster comes first) or
// levels=N stops the stream early (they might be levels past N).
const FIRST_LEVELS = 4096;
function first(baseLen) {
  if (!(baseLen > 0)) return [[0, FIRST_BLOCK]];
  const more = pendingSeek === null && !wantedLevels ? FIRST_LEVELS : 0;
  return [[0, fileLen > 0 ? Math.min(fileLen, baseLen + more) : baseLen + more]];
}

// Once the link's rate is known (or the decoder is in), before the base layer is fed to the
// decoder (unless a seek waits), a guess at the next request: the bytes after the base layer
// are the first levels of every cluster, which the first plan would ask for once the base layer
// is decoded; asked for now, they keep the link busy while it decodes. The guess is what the
// link carries in FIRST_MS at the rate of the limit, else of the decoder asset, else of the
// responses so far, so that a fast link is not left idle while a large base layer decodes and a
// slow one is not given half the file at once; 256 KB when none tells, and when levels=N stops
// the stream early (the levels past N would be fetched for nothing).
const FIRST_MS = 500;
function guess(baseLen) {
  if (!(baseLen > 0) || pendingSeek !== null) return [];
  const rate = throttle.bps > 0 ? throttle.bps / 1000 : assetRate || link.rate;
  const n = rate > 0 && !wantedLevels ? rate * FIRST_MS : 1 << 18;
  const end = baseLen + Math.max(FIRST_BLOCK, Math.round(n));
  // Never past the end: the first request may have reached it (a range starting there is refused).
  return unasked([[baseLen, fileLen > 0 ? Math.min(fileLen, end) : end]]).filter(([a, b]) => a < b);
}

// The pieces of `ranges` (at most throttle.piece() bytes each), in order.
function pieces(ranges) {
  const n = throttle.piece();
  return ranges.flatMap(([a, b]) => {
    const out = [];
    for (let s = a; s < b; s += n) out.push([s, Math.min(b, s + n)]);
    return out;
  });
}

// Requests waiting for the limit to allow them: a seek cancels them (`cancelWaiting`).
const waiting = new Set();

// Asks net.js for [a, b) once the limit allows; null if a seek or a newer stream cancelled it
// first. `plan` is state.seeks when it was planned (the answer's `seeks`).
function request(url, me, a, b, plan) {
  asked = addSpan(asked, a, b);
  const w = { a, b, cancelled: false };
  waiting.add(w);
  return (async () => {
    await throttle.pace(b - a);
    waiting.delete(w);
    if (me !== run || w.cancelled) return null;
    state.requests++;
    try {
      const r = await send({ type: 'get', url, start: a, end: b });
      return me !== run || !r ? null : { ...r, seeks: plan };
    } catch (e) {
      if (me !== run) return null; // a newer stream dropped this one
      throw e;
    }
  })();
}

// A seek: what waits for the limit is not asked for after all, so that the new plan (the
// sought cluster first) may ask for it in its order, and the limit does not count it.
function cancelWaiting() {
  for (const w of waiting) {
    w.cancelled = true;
    asked = removeSpan(asked, w.a, w.b);
    throttle.sent -= w.b - w.a;
  }
  waiting.clear();
}

// A new stream: the old one's requests are dropped, sent or not.
function dropAll() {
  cancelWaiting();
  const ids = [...orders.keys()];
  if (ids.length) netReady.then((net) => net.postMessage({ type: 'cancel', ids }), () => {});
}

// Fetches and feeds until every wanted level is in: requests go out as the link and UNFED allow
// and are fed in the order they were asked for.
async function pump(url, me, baseLen, levels, shown, decReady) {
  const flight = []; // requests asked for and not yet fed: { p, n (bytes), plan }
  let queue = [];
  let queued = state.seeks;
  let inAir = 0; // requests sent, not yet answered
  let unfed = 0; // bytes asked for and not yet fed (in the air or waiting in `flight`)
  // Asks for more while fewer than DEPTH requests are in the air and less than UNFED bytes
  // wait: run again as each answer arrives, so the link stays busy while the decoder works.
  const issue = () => {
    if (me !== run) return;
    if (queued !== state.seeks) [queue, queued] = [[], state.seeks]; // a seek plans again
    while (inAir < DEPTH && unfed < UNFED) {
      if (!queue.length) [queue, queued] = [pieces(nextRanges(baseLen)), state.seeks];
      if (!queue.length) break;
      const [a, b] = queue.shift();
      inAir++;
      unfed += b - a;
      const p = request(url, me, a, b, queued);
      const land = (r) => {
        inAir--;
        if (!r) unfed -= b - a; // cancelled
        issue();
      };
      p.then(land, () => { inAir--; });
      flight.push({ p, n: b - a, plan: queued });
    }
  };
  decReady.then(issue, () => {}); // the guess goes out as soon as it can be sized
  wake = issue;
  try {
    for (;;) {
      issue();
      if (!flight.length) return;
      // The latest plan's answers first (after a seek, the sought cluster's), else in order.
      // Entries only join at the end while this one is awaited, so k stays its index.
      const k = Math.max(0, flight.findIndex((f) => f.plan === state.seeks));
      const r = await flight[k].p;
      const { n } = flight.splice(k, 1)[0];
      if (me !== run) return;
      if (!r) continue;
      if (!dec) { // the first answer came before the decoder
        await decReady;
        if (me !== run) return;
      }
      await take(r.offset, r.bytes, r.seeks, me);
      unfed -= n;
      if (me !== run) return;
      if (r.whole) { // the server sent the whole file: nothing more to ask for
        asked = [[0, r.bytes.length]];
        for (const f of flight.splice(0)) f.p.catch(() => {});
        queue = [];
      }
      if (!state.levelsTotal && dec.info()) begin(levels, shown);
      if (state.levelsTotal) progress();
    }
  } finally {
    if (wake === issue) wake = null;
    for (const f of flight) f.p.catch(() => {}); // failed or dropped: their ends are not news
  }
}

// How many of the first `state.levelsWanted` levels `wanted(L)` (the decoder's list of missing
// chunks below level L) says are complete.
function levelsComplete(wanted) {
  let L = 0;
  while (L < state.levelsWanted && !wanted(L + 1).length) L++;
  return L;
}

// The index's KG error once the first `levels` levels are in everywhere: that of the last
// chunk, in file order, of those levels (the file is level-major). Null before the first.
function kgAt(levels) {
  let kg = null;
  const n = state.info.chunkCount;
  for (let i = 0; i < n; i++) {
    const c = dec.chunk(i);
    if (c.level < levels && !Number.isNaN(c.kgAfter)) kg = c.kgAfter;
  }
  return kg;
}

// After each response: the levels complete everywhere and in the seeked cluster.
function progress() {
  const before = state.levelsDone;
  state.levelsDone = levelsComplete((L) => dec.wanted('levels', L));
  if (state.levelsDone !== before) state.kg = kgAt(state.levelsDone);
  const s = state.seek;
  if (s) {
    s.levels = levelsComplete((L) => dec.wantedFrames(s.frame, s.frame + 1, L));
    if (s.levels === state.levelsWanted && s.doneAt === null) s.doneAt = state.fetched.length;
  }
  publish();
}

// The decoder, fetched and compiled as this worker starts (while the page makes its WebGL
// context and fetches the list), then warmed up on a small file of its own while the first
// response is on its way; each stream gets a decoder of its own in its instance. The rate its
// asset came at measures the link: the stream sizes its first guess by it (from the cache it
// says nothing).
const decoderLoad = (async () => {
  const url = Decoder.url().href;
  let first;
  try {
    first = await Decoder.load(url);
  } catch (e) {
    throw new Error(`The decoder (dms.wasm) could not be loaded: ${(e && e.message) || e}`);
  }
  const t = performance.getEntriesByName(url).pop();
  if (t && t.transferSize > 0) {
    assetRate = t.encodedBodySize / Math.max(t.responseEnd - t.responseStart, 1);
    if (wake) wake();
  }
  try {
    first.warmUp();
  } catch (e) {
    throw new Error(`The decoder (dms.wasm) is broken: ${(e && e.message) || e}`);
  }
  return first;
})();
decoderLoad.catch(() => {}); // reported by the first stream that needs it

async function stream(url, baseLen, bytes, levels, seekTo) {
  const me = ++run;
  fileLen = bytes || 0;
  wantedLevels = levels || 0;
  guessed = false;
  // The old stream's decoder goes now; that stream notices `run` and stops before using it.
  if (dec) dec.free();
  dec = null;
  asked = [];
  dropAll();
  retries = new Map();
  pendingSeek = seekTo;
  Object.assign(state, {
    status: 'streaming', error: null, received: 0, requests: 0, levelsDone: 0, levelsTotal: 0, rejected: 0, info: null, kg: null, fetched: [], seek: null,
  });
  state.version++;
  startedMs = performance.now();
  throttle.set(throttle.bps);
  publish();
  try {
    // The first request goes out now; the decoder is made when its asset is in.
    const decReady = decoderLoad.then((first) => { if (me === run) dec = new Decoder(first.x); });
    decReady.catch(() => {}); // reported where pump awaits it
    await pump(url, me, baseLen, levels, seekTo ?? 0, decReady);
    if (me !== run) return;
    if (!state.levelsTotal) throw new Error('The file has no complete base layer (is it a .dms file?)');
    state.status = 'done';
    state.ms = performance.now() - startedMs;
    publish();
  } catch (e) {
    if (me === run) fail(e);
  }
}

// The base layer is in: what it says, the mesh, and a seek that was waiting.
function begin(levels, shown) {
  state.info = dec.info();
  let top = 0;
  for (let i = 0; i < state.info.chunkCount; i++) top = Math.max(top, dec.chunk(i).level + 1);
  state.levelsTotal = top;
  state.levelsWanted = Math.min(top, levels || top);
  const faces = dec.faces();
  const uv = dec.uvMesh();
  post({ type: 'begin', faces, uv }, uv ? [faces.buffer, uv.uv.buffer, uv.source.buffer, uv.faces.buffer] : [faces.buffer]);
  // The frame the page shows first, without waiting for it to ask (its question would wait
  // behind the next response's decoding).
  sendFrame(Math.min(Math.max(0, Math.floor(shown) || 0), state.info.frames - 1));
  if (pendingSeek !== null) seek(pendingSeek);
  pendingSeek = null;
  publish();
}

// Makes the cluster holding `frame` what the stream fetches next: the current fetch stops at
// its next piece (state.seeks changes) and the loop in `stream` plans again. Until the stream
// has read the base layer there are no clusters, so the seek waits for it.
function seek(frame) {
  state.seeks++;
  const info = dec && state.info;
  if (!info || state.levelsTotal === 0) {
    pendingSeek = frame;
    return;
  }
  frame = Math.min(Math.max(0, Math.floor(frame) || 0), info.frames - 1);
  cancelWaiting();
  const cluster = dec.clusters().findIndex(([a, b]) => a <= frame && frame < b);
  state.seek = { frame, cluster, levels: 0, doneAt: null };
  progress(); // already complete, if it was fetched before
}

// Frame t as it stands (a copy), or null before the base layer.
function frame(t) {
  const one = dec && state.info && dec.frame(t);
  return one ? one.slice() : null;
}

// Frame t as drawn: its cluster's last complete synthesis (a copy), or null before the base layer.
function frameShown(t) {
  const one = dec && state.info && dec.frameShown(t);
  return one ? one.slice() : null;
}

// The frame the page asked for, as of its cluster's last complete synthesis (a copy, handed
// over to the page): a chunk fed costs the frames drawn nothing; the synthesis is made again a
// block of signals at a time between the other work (`refreshSoon`), and the page asks again
// when it is (state.version).
function sendFrame(t) {
  showing = t;
  const positions = frameShown(t);
  post({ type: 'frame', t, version: state.version, positions }, positions ? [positions.buffer] : []);
  refreshSoon();
}

// One step of the shown cluster's next synthesis per task, until it is the current state's.
let showing = 0; // the frame the page asked for last
let refreshing = false; // a step is queued
function refreshSoon() {
  if (refreshing) return;
  refreshing = true;
  nextTask().then(() => {
    refreshing = false;
    if (!dec || !state.levelsTotal || showing >= state.info.frames) return;
    try {
      const r = dec.refresh(showing);
      if (r === 'made') {
        state.version++;
        publish();
      }
      if (r !== 'current') refreshSoon();
    } catch (e) {
      fail(e);
    }
  });
}

const answers = {
  positions: () => (dec && dec.frames() ? Array.from(dec.frames()) : null),
  drawn: (f) => {
    const positions = frameShown(f);
    return positions && Array.from(positions);
  },
  // The state, with every response fetched, and frame f's positions at one instant.
  snapshot: (f) => {
    const positions = f === null || f === undefined ? null : frame(f);
    return { state: { ...state, fetched: state.fetched.map((r) => [...r]), seek: state.seek && { ...state.seek } }, positions: positions && Array.from(positions) };
  },
};

self.onmessage = ({ data: m }) => {
  try {
    if (m.type === 'stream') { throttle.bps = m.limit || 0; stream(m.url, m.baseLen, m.bytes, m.levels, m.seek ?? null); }
    else if (m.type === 'seek') seek(m.frame);
    else if (m.type === 'limit') throttle.set(m.bps);
    else if (m.type === 'frame') sendFrame(m.t); else if (m.type === 'ask') post({ type: 'answer', id: m.id, value: answers[m.what](m.frame) });
  } catch (e) {
    fail(e);
  }
};

// Anything not caught above is shown too, not only logged.
self.addEventListener('unhandledrejection', (e) => fail(new Error(`Unexpected error: ${(e.reason && e.reason.message) || e.reason}`)));
