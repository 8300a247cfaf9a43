// DMSLoader: streams a .dms animated mesh into three.js, in the style of DRACOLoader/KTX2Loader.
//
//   const loader = new DMSLoader().setDecoderPath('/decoder/'); // where dms.js and dms.wasm are
//   const mesh = await loader.loadAsync('http://127.0.0.1:8080/v1/sequences/cow/stream');
//   scene.add(mesh);                  // mesh.player plays it; the geometry is the frame shown
//   mesh.player.addEventListener('refine', (e) => console.log(e.detail.bytes, e.detail.levels));
//
// The stream is fetched by range requests in the viewer's order (web/viewer/viewer.js): the
// preamble and base layer, then one bit-plane level of every cluster at a time, so the whole
// animation refines together while it plays. The loader resolves once the base layer is in (the
// mesh is then the coarsest reconstruction); the rest streams on, and the player dispatches
// 'refine' after each batch of chunks and 'complete' at the end ('error' if the stream fails
// after that). The byte layout is the decoder's business: dms.js (the wasm decoder of
// crates/dms-wasm) says which ranges it wants, and the loader fetches and feeds them.
//
// The geometry holds one frame: Decoder.frame(t) synthesizes it (vertices x 3 floats), then the
// vertex normals and the bounding sphere are recomputed. A file with UVs gets a `uv` attribute,
// so a material's `map` textures it (the vertices that have several UVs, at seams, are copied:
// the first `vertices` are the decoded ones, in order). The player advances with the clock on
// player.update(): call it in the render loop before renderer.render (as AnimationMixer's
// update). The mesh's onBeforeRender calls it too, but three uploads attributes before it calls
// onBeforeRender, so without the explicit call the frame drawn is one render late.

import { BufferAttribute, BufferGeometry, DynamicDrawUsage, Loader, Mesh, MeshStandardMaterial, DoubleSide } from 'three';

// One wasm instance per decoder path, shared by every loader and mesh using it (each mesh has
// its own decoder handle in it).
const decoders = new Map();
const baseURI = () => (globalThis.document ? document.baseURI : location.href);

function loadDecoderModule(path) {
  if (!decoders.has(path)) {
    const p = (async () => {
      const base = new URL(path || './', baseURI());
      const { Decoder } = await import(new URL('dms.js', base).href);
      const first = await Decoder.load(new URL('dms.wasm', base));
      return { Decoder, exports: first.x, first };
    })();
    decoders.set(path, p);
    p.catch(() => decoders.delete(path)); // a later load may try again
  }
  return decoders.get(path).then((m) => {
    if (m.first) { // the instance's first handle goes to the first mesh
      const d = m.first;
      m.first = null;
      return d;
    }
    return new m.Decoder(m.exports);
  });
}

// The manifest URL of a dms-server stream URL (…/v1/sequences/ID/stream[?v=…]), else null.
function manifestOf(url) {
  const u = new URL(url, baseURI());
  if (!/\/v1\/sequences\/[^/]+\/stream$/.test(u.pathname)) return null;
  u.pathname = u.pathname.replace(/\/stream$/, '');
  u.search = '';
  return u.href;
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

export class DMSLoader extends Loader {
  constructor(manager) {
    super(manager);
    this.decoderPath = '';
    this.fps = null;
    this.levels = Infinity;
    this.autoplay = true;
  }

  // The folder (URL) holding dms.js and dms.wasm; dms-server serves both at its root.
  setDecoderPath(path) {
    this.decoderPath = path;
    return this;
  }

  // Frames per second; by default the server's manifest's (from the sequence's ID.json
  // sidecar) when the URL is a dms-server stream, else the file's if the decoder gives one,
  // else 30.
  setFrameRate(fps) {
    this.fps = fps;
    return this;
  }

  // Stop after the first n bit-plane levels (default: all of them).
  setLevels(n) {
    this.levels = n;
    return this;
  }

  // Whether the player starts playing at once (default true).
  setAutoplay(on) {
    this.autoplay = on;
    return this;
  }

  // onLoad(mesh) once the base layer is decoded; onProgress(ProgressEvent) after every response
  // (loaded = bytes fed to the decoder, total = file length), also after onLoad while the mesh
  // refines; onError(error) if the decoder or the base layer cannot be had.
  load(url, onLoad, onProgress, onError) {
    const full = this.manager.resolveURL(this.path + url);
    this.manager.itemStart(full);
    const player = new DMSPlayer(this, full, onProgress);
    player.start().then(
      () => {
        onLoad(player.mesh);
        this.manager.itemEnd(full);
        player.refineInBackground();
      },
      (e) => {
        player.dispose();
        if (onError) onError(e); else console.error(e);
        this.manager.itemError(full);
        this.manager.itemEnd(full);
      },
    );
  }

  dispose() {
    return this;
  }
}

// The mesh's player: play(), pause(), setFrame(f), fps, frame, frames; an EventTarget
// dispatching 'refine' ({bytes, total, levels, levelsTotal, chunks}), 'complete' and 'error'.
export class DMSPlayer extends EventTarget {
  constructor(loader, url, onProgress) {
    super();
    this.url = url;
    this.decoderPath = loader.decoderPath;
    this.requestHeader = loader.requestHeader;
    this.withCredentials = loader.withCredentials;
    this.levelsWanted = loader.levels;
    this.onProgress = onProgress;
    this.fps = loader.fps || 30;
    this.fpsGiven = !!loader.fps;
    this.playing = loader.autoplay;
    this.status = 'loading'; // loading | streaming | complete | error | disposed
    this.error = null;
    this.bytes = 0; // bytes fed to the decoder
    this.requests = 0;
    this.fetched = []; // every response's [start, end), in order
    this.levels = 0; // levels complete in every cluster
    this.levelsTotal = 0;
    this.info = null;
    this.mesh = null;
    this.dec = null;
    this.uvSource = null; // with UVs: the decoded vertex of each geometry vertex, if any is copied
    this.abort = new AbortController();
    this.clock = { frame: 0, t: 0 };
    this.frame = 0;
    this.version = 0; // increments when chunks are applied
    this.shown = { frame: -1, version: -1 };
    this.seekFrame = null; // the frame whose cluster streams first (setFrame while streaming)
  }

  get frames() { return this.info ? this.info.frames : 0; }

  // --- playback ------------------------------------------------------------------------------

  play() {
    this.rebase();
    this.playing = true;
    return this;
  }

  pause() {
    this.update();
    this.playing = false;
    return this;
  }

  // Shows frame f (from 0, as `dms decode --frames`) at once; playing goes on from there.
  setFrame(f) {
    const n = this.frames;
    this.frame = n ? Math.min(Math.max(0, Math.floor(f) || 0), n - 1) : 0;
    if (this.status === 'streaming') this.seekFrame = this.frame;
    this.rebase();
    this.draw();
    return this;
  }

  setFrameRate(fps) {
    this.update();
    this.fps = fps;
    this.fpsGiven = true;
    this.rebase();
    return this;
  }

  rebase() { Object.assign(this.clock, { frame: this.frame, t: performance.now() }); }

  // Advances the frame by the clock (when playing) and puts it in the geometry if it changed
  // (the frame or the chunks applied). Cheap when nothing changed.
  update(now = performance.now()) {
    if (this.playing && this.frames) {
      this.frame = (this.clock.frame + Math.floor((Math.max(0, now - this.clock.t) * this.fps) / 1000)) % this.frames;
    }
    this.draw();
  }

  // The frame shown into the geometry: positions, normals, bounding sphere (and box if used).
  draw() {
    if (!this.dec || !this.mesh) return;
    if (this.shown.frame === this.frame && this.shown.version === this.version) return;
    const p = this.dec.frame(this.frame);
    if (!p) return;
    const g = this.mesh.geometry;
    const pos = g.getAttribute('position');
    pos.array.set(p);
    // With UVs, the vertices after the decoded ones are copies of seam vertices.
    const src = this.uvSource;
    for (let i = p.length / 3; src && i < src.length; i++) pos.array.set(p.subarray(3 * src[i], 3 * src[i] + 3), 3 * i);
    pos.needsUpdate = true;
    g.computeVertexNormals();
    g.computeBoundingSphere();
    if (g.boundingBox) g.computeBoundingBox();
    this.shown = { frame: this.frame, version: this.version };
  }

  dispose() {
    this.status = 'disposed';
    this.abort.abort();
    if (this.dec) this.dec.free();
    this.dec = null;
  }

  // --- streaming -----------------------------------------------------------------------------

  async getRange(start, end) {
    this.requests++;
    const what = `Bytes ${start}-${end - 1} of ${this.url} could not be fetched`;
    let r;
    try {
      r = await fetch(this.url, {
        headers: { ...this.requestHeader, Range: `bytes=${start}-${end - 1}` },
        credentials: this.withCredentials ? 'include' : 'same-origin',
        signal: this.abort.signal,
      });
    } catch (e) {
      if (this.abort.signal.aborted) throw e;
      throw new Error(`${what}: the server could not be reached (${e.message || e})`);
    }
    if (r.status === 206) {
      const m = /bytes (\d+)-(\d+)/.exec(r.headers.get('Content-Range') || '');
      if (!m) throw new Error(`${what}: the server answered 206 without a Content-Range`);
      return { offset: Number(m[1]), bytes: new Uint8Array(await r.arrayBuffer()) };
    }
    if (r.status === 200) return { offset: 0, bytes: new Uint8Array(await r.arrayBuffer()) }; // the whole file
    throw await httpError(what, r);
  }

  // Fetches and feeds [start, end) pairs in order.
  async fetchAll(ranges) {
    for (const [a, b] of ranges) {
      const { offset, bytes } = await this.getRange(a, b);
      if (this.status === 'disposed') return;
      try {
        this.dec.feed(offset, bytes);
      } catch (e) {
        throw new Error(`${this.url} is not a valid .dms file: ${e.message || e}`);
      }
      this.bytes += bytes.length;
      this.fetched.push([offset, offset + bytes.length]);
      const i = this.dec.info();
      if (i && this.onProgress) this.onProgress(new ProgressEvent('progress', { lengthComputable: true, loaded: this.bytes, total: i.fileLen }));
    }
  }

  // The decoder, the preamble and the base layer; then the mesh.
  async start() {
    const manifest = !this.fpsGiven && manifestOf(this.url);
    const fps = manifest
      ? fetch(manifest, { signal: this.abort.signal }).then((r) => (r.ok ? r.json() : null)).then((m) => m && m.fps, () => null)
      : null;
    try {
      this.dec = await loadDecoderModule(this.decoderPath);
    } catch (e) {
      throw new Error(`The dms decoder could not be loaded from ${this.decoderPath || './'} (dms.js, dms.wasm): ${e.message || e}`);
    }
    if (this.status === 'disposed') throw new Error('disposed');
    for (let i = 0; !this.dec.info(); i++) {
      if (i > 5) throw new Error(`${this.url} has no complete base layer (is it a .dms file?)`);
      await this.fetchAll(this.dec.wanted('all'));
    }
    const f = await fps;
    this.info = this.dec.info();
    // The manifest's frame rate, else the file's (a decoder whose info() gives one), else 30.
    if (!this.fpsGiven) this.fps = f > 0 ? f : this.info.fps > 0 ? this.info.fps : this.fps;
    let top = 0;
    for (let i = 0; i < this.info.chunkCount; i++) top = Math.max(top, this.dec.chunk(i).level + 1);
    this.levelsTotal = top;
    this.levelsWanted = Math.min(top, this.levelsWanted);
    this.mesh = this.makeMesh();
    this.version++;
    this.rebase();
    this.draw();
    this.status = 'streaming';
  }

  // The mesh: on the decoded vertices, or for a file with UVs on the textured ones (the
  // decoded vertices, then copies of the vertices that have several UVs) with a `uv` attribute
  // (origin at the image's bottom-left: three's convention with a texture's default flipY).
  makeMesh() {
    const g = new BufferGeometry();
    const uv = this.dec.uvMesh ? this.dec.uvMesh() : null;
    this.uvSource = uv && uv.source.length > this.info.vertices ? uv.source : null;
    const pos = new BufferAttribute(new Float32Array((uv ? uv.source.length : this.info.vertices) * 3), 3);
    pos.setUsage(DynamicDrawUsage);
    g.setAttribute('position', pos);
    if (uv) g.setAttribute('uv', new BufferAttribute(uv.uv, 2));
    g.setIndex(new BufferAttribute(uv ? uv.faces : this.dec.faces(), 1));
    const mesh = new Mesh(g, new MeshStandardMaterial({ color: 0xe69e59, roughness: 0.6, side: DoubleSide }));
    mesh.name = this.url;
    mesh.player = this;
    mesh.onBeforeRender = () => this.update();
    return mesh;
  }

  // What to fetch next, as viewer.js does: while a frame set by setFrame has missing chunks, the
  // lowest missing level of the cluster holding it (so it sharpens first); else the lowest
  // level some cluster is missing (a level of every cluster at once). Null when done.
  next() {
    const f = this.seekFrame;
    for (let L = 1; f !== null && L <= this.levelsWanted; L++) {
      const r = this.dec.wantedFrames(f, f + 1, L);
      if (r.length) return { level: L, ranges: r };
    }
    for (let L = 1; L <= this.levelsWanted; L++) {
      const r = this.dec.wanted('levels', L);
      if (r.length) return { level: L, ranges: r };
    }
    return null;
  }

  async refineInBackground() {
    try {
      let stuck = 0;
      for (let n; this.status === 'streaming' && (n = this.next()); ) {
        const applied = this.dec.info().chunksApplied;
        await this.fetchAll(n.ranges);
        if (this.status !== 'streaming') return;
        const info = this.dec.info();
        // A chunk that fails its checksum stays wanted and is fetched again, six times at most.
        stuck = info.chunksApplied === applied ? stuck + 1 : 0;
        if (stuck > 5) throw new Error(`${this.url} is corrupt: its level ${n.level} chunks fail their checksums in 6 downloads`);
        this.info = info;
        this.version++;
        this.levels = this.complete((L) => this.dec.wanted('levels', L));
        this.draw();
        this.dispatchEvent(new CustomEvent('refine', { detail: this.detail() }));
      }
      if (this.status !== 'streaming') return;
      this.status = 'complete';
      this.dispatchEvent(new CustomEvent('complete', { detail: this.detail() }));
    } catch (e) {
      if (this.status === 'disposed') return;
      this.status = 'error';
      this.error = e;
      // Logged unless a listener calls preventDefault().
      if (this.dispatchEvent(new CustomEvent('error', { detail: { error: e }, cancelable: true }))) console.error(e);
    }
  }

  // How many of the first levelsWanted levels `wanted(L)` (missing chunks below level L) has
  // complete.
  complete(wanted) {
    let L = 0;
    while (L < this.levelsWanted && !wanted(L + 1).length) L++;
    return L;
  }

  // What a 'refine' or 'complete' event says: bytes fed so far and the file's length, levels
  // complete in every cluster, levels complete in the cluster of the frame shown, chunks.
  detail() {
    const i = this.info;
    const f = this.frame;
    return {
      bytes: this.bytes, total: i.fileLen, levels: this.levels, levelsTotal: this.levelsTotal,
      frame: f, frameLevels: this.complete((L) => this.dec.wantedFrames(f, f + 1, L)),
      chunks: i.chunksApplied, chunkCount: i.chunkCount,
    };
  }
}
