// The dms decoder in the browser: dms-core compiled to wasm32 (crates/dms-wasm), raw exports.
// Offsets and lengths cross as numbers (f64); views into wasm memory are made fresh on each use,
// because memory can grow on any call.

const utf8 = new TextDecoder();

export class Decoder {
  static async load(url) {
    return Decoder.instantiate(await Decoder.compile(url));
  }

  // Where the decoder's wasm is, beside this file.
  static url() {
    return new URL('dms.wasm', import.meta.url);
  }

  // The compiled decoder (a WebAssembly.Module, which can be posted to a worker), from `url`:
  // compiled while it downloads where the server names it application/wasm.
  static async compile(url = Decoder.url()) {
    const res = await fetch(url);
    if (!res.ok) throw new Error(`${url}: HTTP ${res.status} (build it with scripts/build-wasm.sh)`);
    if (WebAssembly.compileStreaming && /^application\/wasm\b/.test(res.headers.get('Content-Type') || '')) return WebAssembly.compileStreaming(res);
    return WebAssembly.compile(await res.arrayBuffer());
  }

  // A decoder of a compiled module (its instance's exports serve further decoders: new Decoder(d.x)).
  static async instantiate(module) {
    return new Decoder((await WebAssembly.instantiate(module, {})).exports);
  }

  // Decodes a small file built into the wasm and drops it: a browser compiles each wasm
  // function on its first call, so a worker that calls this while it waits for its first bytes
  // pays those compiles then, not in its first frame.
  warmUp() {
    if (this.x.dms_warm_up() !== 0) throw new Error('the decoder could not decode its own warm-up file');
  }

  constructor(x) {
    this.x = x;
    this.d = x.dms_new();
  }

  get mem() { return this.x.memory.buffer; }

  error() {
    return utf8.decode(new Uint8Array(this.mem, this.x.dms_error_ptr(this.d), this.x.dms_error_len(this.d)));
  }

  // Feeds bytes found at `offset`; returns events: {base: true} | {applied: i} | {rejected: i}.
  feed(offset, bytes) {
    const p = this.x.dms_alloc(bytes.length);
    new Uint8Array(this.mem, p, bytes.length).set(bytes);
    const n = this.x.dms_feed(this.d, offset, p, bytes.length);
    this.x.dms_free(p, bytes.length);
    if (n < 0) throw new Error(this.error());
    const ev = new Int32Array(this.mem, this.x.dms_events_ptr(this.d), n);
    return Array.from(ev, (e) => (e === -0x80000000 ? { base: true } : e >= 0 ? { applied: e } : { rejected: -e - 1 }));
  }

  // Missing [start, end) ranges: mode 'all', 'bytes' (arg = budget), 'kg' (arg = %), 'levels' (arg = n).
  wanted(mode = 'all', arg = 0) {
    return this.ranges(this.x.dms_wanted(this.d, { all: 0, bytes: 1, kg: 2, levels: 3 }[mode], arg));
  }

  // Missing [start, end) ranges of the chunks of the clusters holding frames [start, end),
  // their first `levels` levels only (seeking: fetch these first, a level at a time).
  wantedFrames(start, end, levels) {
    return this.ranges(this.x.dms_wanted_frames(this.d, start, end, levels));
  }

  // The n (start, end) pairs the last wanted call left in wasm memory.
  ranges(n) {
    const v = new Float64Array(this.mem, this.x.dms_wanted_ptr(this.d), 2 * n);
    const out = [];
    for (let i = 0; i < n; i++) out.push([v[2 * i], v[2 * i + 1]]);
    return out;
  }

  info() {
    const f = (i) => this.x.dms_info(this.d, i);
    if (Number.isNaN(f(0))) return null;
    return {
      vertices: f(0), frames: f(1), triangles: f(2), clusters: f(3), levels: f(4), baseLen: f(5),
      fileLen: f(6), chunkCount: f(7), chunksApplied: f(8), chunkBytesApplied: f(9), complete: f(10) === 1,
      fps: Number.isNaN(f(11)) ? null : f(11),
    };
  }

  chunk(i) {
    const f = (k) => this.x.dms_chunk(this.d, i, k);
    return { offset: f(0), len: f(1), crc: f(2), cluster: f(3), group: f(4), level: f(5), kgAfter: f(6) };
  }

  // The frames [start, end) of every temporal cluster, in order.
  clusters() {
    const i = this.info();
    const f = (k, e) => this.x.dms_cluster(this.d, k, e);
    return i ? Array.from({ length: i.clusters }, (_, k) => [f(k, 0), f(k, 1)]) : [];
  }

  // The current reconstruction, vertices * frames * 3 floats (a view: copy it to keep it).
  frames() {
    const i = this.info();
    const p = this.x.dms_frames(this.d);
    return i && p ? new Float32Array(this.mem, p, i.vertices * i.frames * 3) : null;
  }

  // Frame t alone, vertices * 3 floats (a view: copy it to keep it). A player draws with this:
  // it synthesizes one frame, where frames() synthesizes every frame of a changed cluster.
  frame(t) {
    const i = this.info();
    const p = this.x.dms_frame(this.d, t);
    return i && p ? new Float32Array(this.mem, p, i.vertices * 3) : null;
  }

  // Frame t as of the last complete synthesis of its cluster (a view, as frame()): what a player
  // draws while refresh() makes the next one, so that a chunk fed never holds up a frame for a
  // whole synthesis.
  frameShown(t) {
    const i = this.info();
    const p = this.x.dms_frame_shown(this.d, t);
    return i && p ? new Float32Array(this.mem, p, i.vertices * 3) : null;
  }

  // One step (a block of 32 signals) of the next synthesis of frame t's cluster: 'current'
  // (nothing to do), 'made' (frameShown changed) or 'working'.
  refresh(t) {
    const r = this.x.dms_refresh(this.d, t);
    if (r < 0) throw new Error(this.error());
    return ['working', 'made', 'current'][r];
  }

  faces() {
    const i = this.info();
    const p = this.x.dms_faces(this.d);
    return i && p ? new Uint32Array(this.mem, p, i.triangles * 3).slice() : null;
  }

  // The textured mesh, for a file with UVs (null without, or before the base layer): `uv` (2
  // floats per vertex), `source` (the decoded vertex each vertex takes its position from: the
  // first `vertices` are themselves, copies of seam vertices follow) and `faces` on them.
  uvMesh() {
    const i = this.info();
    const count = this.x.dms_uv_count(this.d);
    if (!i || !(count > 0)) return null;
    return {
      uv: new Float32Array(this.mem, this.x.dms_uvs(this.d), 2 * count).slice(),
      source: new Uint32Array(this.mem, this.x.dms_uv_source(this.d), count).slice(),
      faces: new Uint32Array(this.mem, this.x.dms_uv_faces(this.d), i.triangles * 3).slice(),
    };
  }

  free() {
    this.x.dms_drop(this.d);
    this.d = 0;
  }
}
