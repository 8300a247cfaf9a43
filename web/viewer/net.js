// The viewer's network. The page imports it for the list of sequences; the stream's worker
// (stream.js) starts it as a Web Worker of its own (`startNet`), which does nothing but fetch,
// so that a response is read off the link as fast as it comes even while the stream's worker
// spends a quarter second decoding a large chunk (a worker that decodes and fetches alike stops
// reading its responses while it decodes; once the browser's buffer for a response is full, the
// link stands idle). The stream's worker orders ranges ahead (`get`); this one fetches them and
// hands each body over as soon as it is in.
//
// Messages from the stream: {type: 'get', id, url, start, end} | {type: 'cancel', ids} (a new
// stream: the orders are aborted). To it: {type: 'got', id, offset, bytes, whole, ms} (ms: the
// link's time on it, for its rate) | {type: 'cancelled', id} | {type: 'failed', id, error} (in
// words).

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
    if (e.name === 'AbortError') throw e;
    throw new Error(`${what}: the server could not be reached (${e.message || e})`);
  }
}

// The server's list of sequences.
export async function list(url) {
  const what = 'The list of sequences could not be loaded';
  const r = await get(url, what);
  if (!r.ok) throw await httpError(what, r);
  try {
    return (await r.json()).sequences;
  } catch (e) {
    throw new Error(`${what}: the answer is not the server's JSON list (${e.message || e})`);
  }
}

// Bytes [start, end) of url: { offset, bytes, whole } (whole: the server sent the whole file).
async function range(url, start, end, signal) {
  const what = `Bytes ${start}-${end - 1} of ${url} could not be fetched`;
  const r = await get(url, what, { headers: { Range: `bytes=${start}-${end - 1}` }, signal });
  if (r.status === 206) {
    const m = /bytes (\d+)-(\d+)/.exec(r.headers.get('Content-Range') || '');
    if (!m) throw new Error(`${what}: the server answered 206 without a Content-Range`);
    return { offset: Number(m[1]), bytes: new Uint8Array(await r.arrayBuffer()), whole: false };
  }
  if (r.status === 200) return { offset: 0, bytes: new Uint8Array(await r.arrayBuffer()), whole: true };
  throw await httpError(what, r);
}

// Orders not yet answered: id -> their AbortController; when the last answer came in.
const orders = new Map();
let lastEnd = 0;

async function order({ id, url, start, end }) {
  const abort = new AbortController();
  orders.set(id, abort);
  const t = performance.now();
  try {
    const got = await range(url, start, end, abort.signal);
    if (!orders.delete(id)) return;
    // The link's time on this answer alone: from its request or the previous answer, the later.
    const now = performance.now();
    const ms = now - Math.max(t, lastEnd);
    lastEnd = now;
    post({ type: 'got', id, ...got, ms }, [got.bytes.buffer]);
  } catch (e) {
    if (!orders.delete(id)) return;
    if (e.name === 'AbortError') post({ type: 'cancelled', id });
    else post({ type: 'failed', id, error: String(e.message || e) });
  }
}

// A new stream: the old one's orders are dropped, fetched or not.
function cancel(ids) {
  for (const id of ids) {
    const abort = orders.get(id);
    if (!abort) continue;
    orders.delete(id);
    abort.abort();
    post({ type: 'cancelled', id });
  }
}

const post = (msg, transfer = []) => self.postMessage(msg, transfer);

// This module as the network's worker (it names itself, so that it needs no file name).
export function startNet() {
  return new Worker(import.meta.url, { type: 'module', name: NAME });
}

const NAME = 'dms-net';
if (typeof WorkerGlobalScope !== 'undefined' && self.name === NAME) {
  self.onmessage = ({ data: m }) => {
    if (m.type === 'get') order(m);
    else if (m.type === 'cancel') cancel(m.ids);
  };
}
