// dms viewer: lists the server's sequences, streams one by range requests (level by level, so
// the whole animation refines together while it plays), decodes in wasm, draws with WebGL2.
// The decoder is in a Web Worker (`stream.js`), the network in another (`net.js`); this page
// keeps the controls, the camera and the drawing, and asks the worker for the frame it shows,
// so it stays responsive while chunks arrive and decode. The frame slider seeks: the temporal cluster
// holding the frame is fetched first, a level at a time (it shows at once, coarse, and sharpens
// while it plays), then the rest of the file in the usual order. Space or the Pause button
// pauses. Drag orbits, shift-drag or right-drag pans, the wheel zooms, a double-click resets
// the view. Frames count from 0, as in `dms decode --frames`.
//
// URL parameters (all optional): seq=ID (preselect), autoplay=1, limit=BYTES_PER_S,
// levels=N (stop after N bit-plane levels), src=URL (a .dms URL instead of the list),
// frame=F (start at frame F: its cluster streams first), texture=URL (an image mapped by the
// file's UVs; an image file dropped on the canvas does the same).
// Every failure is shown on the page in words (#error): the worker or the decoder asset missing
// or broken, an HTTP error (with the server's message), a file that is not valid .dms or whose
// chunks keep failing their checksums, and anything unexpected (uncaught errors and rejections).
// For tests, window.dmsViewer exposes the state and asks the worker for positions and for
// every range fetched.

const $ = (id) => document.getElementById(id);
const params = new URLSearchParams(location.search);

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

// The page's copy of the stream's state (the worker's, `stream.js`, as last posted) and what
// the page adds: the frame shown and whether it plays.
const state = {
  status: 'idle', // idle | streaming | done | error
  error: null,
  received: 0,
  levelsDone: 0,
  levelsTotal: 0,
  levelsWanted: 0,
  info: null,
  kg: null,
  seeks: 0,
  seek: null,
  frame: 0,
  paused: true,
  uv: false, // the file has UVs
  textured: false, // the last draw used the texture
};

// The stream: the decoder in a worker, which starts the network in another (net.js) and loads
// the decoder itself, so that drawing never waits on them and they never wait on this page
// (software GL holds this thread for a tenth of a second when it first draws). It starts now,
// before the WebGL context; meanwhile this page fetches the list of sequences.
let worker = null;
let questions = 0;
const answers = new Map(); // id -> resolve, for the test hooks' questions
const netModule = import('./net.js');
const netWords = (e) => new Error(`The viewer's network (net.js) could not be loaded: ${(e && e.message) || e}`);
function startWorkers() {
  try {
    worker = new Worker(new URL('./stream.js', import.meta.url), { type: 'module' });
  } catch (e) {
    throw new Error(`The viewer's stream (stream.js) could not be started: ${e.message || e}`);
  }
  worker.onmessage = ({ data: m }) => {
    if (m.type === 'state') onState(m.state);
    else if (m.type === 'begin') begin(m.faces, m.uv);
    else if (m.type === 'frame') onFrame(m);
    else if (m.type === 'answer') { answers.get(m.id)(m.value); answers.delete(m.id); }
  };
  worker.onerror = (e) => { e.preventDefault(); broken(new Error(`The viewer's stream (stream.js) failed: ${e.message || 'it could not be loaded'}`)); };
}
let workerError = null;
function broken(e) {
  workerError = workerError || e;
  fail(workerError);
}
try {
  startWorkers();
} catch (e) {
  workerError = e;
}
const listed = params.get('src') || workerError ? null : netModule.then(({ list }) => list(new URL('v1/sequences', location.href.replace(/[^/]*$/, '')).href), (e) => { throw netWords(e); });
if (listed) listed.catch(() => {}); // reported by list(), which awaits it
// The list's request goes out before the WebGL context is made (it holds this thread for a
// while on software GL); a module that failed is reported above.
await netModule.catch(() => {});
const ask = (what, frame) => new Promise((resolve) => {
  const id = ++questions;
  answers.set(id, resolve);
  worker.postMessage({ type: 'ask', id, what, frame });
});

function onState(s) {
  const wasError = state.status === 'error';
  Object.assign(state, s);
  if (state.status === 'error' && !wasError) fail(new Error(state.error));
  if (state.levelsDone !== shownLevels) { shownLevels = state.levelsDone; refit(); }
}
let shownLevels = 0;

// The base layer is in: the mesh and the controls.
function begin(faces, uv) {
  setupMesh(faces, uv);
  setupControls(state.info);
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

// Shows `frame` and makes its cluster what the stream fetches next (the worker stops the
// current fetch at its next piece and plans again; before the base layer, the seek waits for it).
function seek(frame) {
  const n = state.info && state.info.frames;
  if (n) showFrame(Math.min(Math.max(0, Math.floor(frame) || 0), n - 1));
  worker.postMessage({ type: 'seek', frame });
}

// --- WebGL2 ---------------------------------------------------------------------------------
// Multisampled where a GPU draws; on a software renderer without (on a fresh canvas, since a
// canvas keeps the attributes of its first context): there 4x MSAA takes the CPU the decoder
// needs, and drawn frames came up to 270 ms apart while a file streamed, against under 80 ms
// without (docs/experiments.md, 2026-12-25).
const SOFTWARE = /SwiftShader|llvmpipe|softpipe|Software|Microsoft Basic Render/i;
// The renderer's name, where the browser tells it (else null).
function rendererName(g) {
  const info = g && g.getExtension('WEBGL_debug_renderer_info');
  return info ? g.getParameter(info.UNMASKED_RENDERER_WEBGL) : null;
}
function context() {
  let c = $('view');
  let g = c.getContext('webgl2', { antialias: true });
  if (SOFTWARE.test(rendererName(g) || '')) {
    const lose = g.getExtension('WEBGL_lose_context');
    if (lose) lose.loseContext();
    const fresh = c.cloneNode();
    c.replaceWith(fresh);
    c = fresh;
    g = c.getContext('webgl2', { antialias: false });
  }
  return [c, g];
}
const [canvas, gl] = context();

let mesh = null; // { vao, vbo, ibo, count, radius }
let prog = null;

// UVs have their origin at the image's bottom-left (`Decoder.uvMesh`), and textures are
// uploaded bottom row first, so they are sampled as they are.
const VS = `#version 300 es
in vec3 p; in vec2 uv; uniform mat4 mvp; out vec3 wp; out vec2 tc;
void main() { wp = p; tc = uv; gl_Position = mvp * vec4(p, 1.0); }`;
const FS = `#version 300 es
precision highp float; in vec3 wp; in vec2 tc; uniform sampler2D tex; uniform bool textured; out vec4 o;
void main() {
  vec3 n = normalize(cross(dFdx(wp), dFdy(wp)));
  float l = 0.25 + 0.75 * abs(dot(n, normalize(vec3(0.4, 0.7, 0.6))));
  vec3 base = textured ? texture(tex, tc).rgb : vec3(0.9, 0.62, 0.35);
  o = vec4(base * l, 1.0);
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

// Buffers for a mesh: positions (a Float32Array, or a byte size to fill later), faces, and
// UVs (2 floats per vertex) or null.
function makeMesh(positions, usage, faces, uv) {
  const vao = gl.createVertexArray();
  gl.bindVertexArray(vao);
  const buffer = (data, name, size) => {
    const b = gl.createBuffer();
    gl.bindBuffer(gl.ARRAY_BUFFER, b);
    gl.bufferData(gl.ARRAY_BUFFER, data, name === 'p' ? usage : gl.STATIC_DRAW);
    const loc = gl.getAttribLocation(prog, name);
    gl.enableVertexAttribArray(loc);
    gl.vertexAttribPointer(loc, size, gl.FLOAT, false, 0, 0);
    return b;
  };
  const vbo = buffer(positions, 'p', 3);
  const tbo = uv ? buffer(uv, 'uv', 2) : null;
  const ibo = gl.createBuffer();
  gl.bindBuffer(gl.ELEMENT_ARRAY_BUFFER, ibo);
  gl.bufferData(gl.ELEMENT_ARRAY_BUFFER, faces, gl.STATIC_DRAW);
  return { vao, vbo, tbo, ibo, count: faces.length };
}

function deleteMesh(m) {
  gl.deleteVertexArray(m.vao);
  for (const b of [m.vbo, m.tbo, m.ibo]) if (b) gl.deleteBuffer(b);
}

function drawMesh(m, mvp) {
  gl.useProgram(prog);
  gl.uniformMatrix4fv(gl.getUniformLocation(prog, 'mvp'), false, mvp);
  const textured = !!(m.tbo && texture.gl);
  gl.uniform1i(gl.getUniformLocation(prog, 'textured'), textured ? 1 : 0);
  if (textured) {
    gl.activeTexture(gl.TEXTURE0);
    gl.bindTexture(gl.TEXTURE_2D, texture.gl);
    gl.uniform1i(gl.getUniformLocation(prog, 'tex'), 0);
  }
  state.textured = textured;
  gl.bindVertexArray(m.vao);
  gl.drawElements(gl.TRIANGLES, m.count, gl.UNSIGNED_INT, 0);
}

// --- texture: texture=URL, or an image file dropped on the canvas ---------------------------
const texture = { gl: null, name: null, width: 0, height: 0, error: '' };

// Loads `source` (a URL or a File) as the texture; failures are shown on the page.
async function loadTexture(source) {
  const name = source.name || String(source);
  try {
    let blob = source;
    if (typeof source === 'string') {
      const res = await fetch(source);
      if (!res.ok) throw new Error(`HTTP ${res.status}`);
      blob = await res.blob();
    }
    // Bottom row first: UV (0, 0) is the image's bottom-left.
    const image = await createImageBitmap(blob, { imageOrientation: 'flipY' }).catch(() => {
      throw new Error('not an image the browser can decode');
    });
    if (!gl) return;
    if (texture.gl) gl.deleteTexture(texture.gl);
    const t = gl.createTexture();
    gl.bindTexture(gl.TEXTURE_2D, t);
    gl.texImage2D(gl.TEXTURE_2D, 0, gl.RGBA, gl.RGBA, gl.UNSIGNED_BYTE, image);
    gl.generateMipmap(gl.TEXTURE_2D);
    gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MIN_FILTER, gl.LINEAR_MIPMAP_LINEAR);
    gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_WRAP_S, gl.REPEAT);
    gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_WRAP_T, gl.REPEAT);
    Object.assign(texture, { gl: t, name, width: image.width, height: image.height, error: '' });
    image.close();
  } catch (e) {
    // Kept until a texture loads: a new stream's start does not clear it.
    texture.error = `The texture ${name} could not be loaded: ${e.message || e}`;
    showError(texture.error);
  }
}
if (params.get('texture')) loadTexture(params.get('texture'));
canvas.addEventListener('dragover', (e) => e.preventDefault());
canvas.addEventListener('drop', (e) => {
  e.preventDefault();
  const file = e.dataTransfer && e.dataTransfer.files[0];
  if (file) loadTexture(file);
});

// The program compiled and drawn once as the page loads: compiling and a first draw block the
// page for tens of milliseconds (more with software rendering), which is better spent before
// the stream starts than in the middle of its refinement.
function warmUp() {
  prog = compile();
  const m = makeMesh(new Float32Array(9), gl.STATIC_DRAW, new Uint32Array([0, 1, 2]));
  drawMesh(m, new Float32Array(16));
  deleteMesh(m);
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
  if (mesh && gl) deleteMesh(mesh);
  mesh = null;
  shown = null;
}

// The sequence's mesh; with UVs, on the textured vertices (`Decoder.uvMesh`: seam vertices
// copied), whose positions each frame fills from the decoded ones.
function setupMesh(faces, uv) {
  dropMesh();
  state.uv = !!uv;
  if (!gl) return;
  prog = prog || compile();
  const n = uv ? uv.source.length : state.info.vertices;
  mesh = { ...makeMesh(n * 12, gl.DYNAMIC_DRAW, uv ? uv.faces : faces, uv && uv.uv), radius: 0 };
  if (uv && n > state.info.vertices) Object.assign(mesh, { source: uv.source, scratch: new Float32Array(3 * n) });
}

// A frame's positions on the mesh's vertices: the decoded ones, then the seam copies.
function meshPositions(m, positions) {
  if (!m.source) return positions;
  const out = m.scratch;
  out.set(positions);
  for (let i = positions.length / 3; i < m.source.length; i++) {
    const s = 3 * m.source[i];
    out[3 * i] = positions[s];
    out[3 * i + 1] = positions[s + 1];
    out[3 * i + 2] = positions[s + 2];
  }
  return out;
}

// --- frames from the worker -------------------------------------------------------------------
// One request in flight at a time: the frame to show, again whenever the frame or the decoder's
// state (`version`) changes. Drawing goes on with the last frame received meanwhile.
let shown = null; // { t, version, positions, sphere }
let inFlight = false;

function wantFrame() {
  if (inFlight || !worker || !state.info) return;
  if (shown && shown.t === state.frame && shown.version === state.version) return;
  inFlight = true;
  worker.postMessage({ type: 'frame', t: state.frame });
}

function onFrame(m) {
  inFlight = false;
  if (!m.positions || !state.info || m.positions.length !== state.info.vertices * 3) return;
  shown = { t: m.t, version: m.version, positions: m.positions, sphere: sphere(m.positions, 0, m.positions.length) };
  if (mesh && gl) {
    gl.bindBuffer(gl.ARRAY_BUFFER, mesh.vbo);
    gl.bufferSubData(gl.ARRAY_BUFFER, 0, meshPositions(mesh, m.positions));
  }
  wantFrame();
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

// --- camera: drag orbits, shift-drag or right-drag pans, the wheel zooms, double-click resets.
const view = { yaw: 0.6, pitch: 0.3, zoom: 1, pan: [0, 0] };
const resetView = () => Object.assign(view, { yaw: 0.6, pitch: 0.3, zoom: 1, pan: [0, 0] });
let dragging = null; // { x, y, pan }
canvas.addEventListener('contextmenu', (e) => e.preventDefault());
canvas.addEventListener('pointerdown', (e) => {
  dragging = { x: e.clientX, y: e.clientY, pan: e.shiftKey || e.button === 2 };
  canvas.setPointerCapture(e.pointerId);
});
canvas.addEventListener('pointerup', () => { dragging = null; });
canvas.addEventListener('pointermove', (e) => {
  if (!dragging) return;
  const dx = e.clientX - dragging.x;
  const dy = e.clientY - dragging.y;
  Object.assign(dragging, { x: e.clientX, y: e.clientY });
  if (dragging.pan) {
    // In units of the view's radius, so a drag across the canvas moves about one radius.
    const k = (2.5 * view.zoom) / Math.max(1, canvas.clientHeight);
    view.pan = [view.pan[0] - dx * k, view.pan[1] + dy * k];
  } else {
    view.yaw += dx * 0.01;
    view.pitch = Math.min(1.5, Math.max(-1.5, view.pitch + dy * 0.01));
  }
});
canvas.addEventListener('wheel', (e) => {
  e.preventDefault();
  view.zoom = Math.min(20, Math.max(0.05, view.zoom * Math.exp(e.deltaY * 0.001)));
}, { passive: false });
canvas.addEventListener('dblclick', resetView);

// The camera's eye and target for a frame whose bounding sphere is (c, r).
function camera(c, r) {
  const d = 2 * r * view.zoom;
  const fwd = [Math.sin(view.yaw) * Math.cos(view.pitch), Math.sin(view.pitch), Math.cos(view.yaw) * Math.cos(view.pitch)];
  // The view's right and up, for panning in the image plane.
  const right = [Math.cos(view.yaw), 0, -Math.sin(view.yaw)];
  const up = [-Math.sin(view.yaw) * Math.sin(view.pitch), Math.cos(view.pitch), -Math.cos(view.yaw) * Math.sin(view.pitch)];
  const at = c.map((v, i) => v + r * (view.pan[0] * right[i] + view.pan[1] * up[i]));
  return { eye: at.map((v, i) => v + d * fwd[i]), at, near: Math.max(1e-4 * r, d - 3 * r, 0.01 * d), far: d + 3 * r };
}

function draw(now) {
  requestAnimationFrame(draw);
  const info = state.info;
  if (info && state.levelsTotal) {
    tick(now, info.frames);
    followSlider(info);
    readout(info);
    wantFrame();
  }
  if (!gl) return;
  const w = canvas.clientWidth * devicePixelRatio;
  const h = canvas.clientHeight * devicePixelRatio;
  if (canvas.width !== w || canvas.height !== h) { canvas.width = w; canvas.height = h; }
  let mvp = null;
  if (mesh && shown) {
    const r = (mesh.radius = Math.max(mesh.radius, shown.sphere.radius));
    const cam = camera(shown.sphere.center, r);
    mvp = mul(perspective(0.8, canvas.width / canvas.height, cam.near, cam.far), lookAt(cam.eye, cam.at));
  }
  // A canvas not drawn to keeps its picture: an unchanged one is not drawn again (at 60 Hz
  // against a 30 fps sequence, every other draw; on software GL the drawing takes CPU time
  // the decoder needs).
  const picture = [canvas.width, canvas.height, mesh, mesh && shown, texture.gl, ...(mvp || [])];
  if (drawn && picture.length === drawn.length && picture.every((v, i) => v === drawn[i])) return;
  drawn = picture;
  gl.viewport(0, 0, canvas.width, canvas.height);
  gl.clearColor(0.11, 0.12, 0.13, 1);
  gl.clear(gl.COLOR_BUFFER_BIT | gl.DEPTH_BUFFER_BIT);
  if (!mvp) return;
  gl.enable(gl.DEPTH_TEST);
  drawMesh(mesh, mvp);
}
let drawn = null; // what the canvas shows: the size, mesh, frame, texture and matrix it was drawn with

// The loading bar (bytes received of the file) and the quality readout.
function readout(info) {
  const bpfv = (8 * state.received) / (info.vertices * info.frames);
  const bar = $('loaded');
  if (bar.max !== info.fileLen) bar.max = info.fileLen;
  if (bar.value !== state.received) bar.value = state.received;
  const text =
    `${state.status.padEnd(9)} ${String(state.received).padStart(9)} / ${info.fileLen} bytes` +
    `   ${bpfv.toFixed(3)} bpfv   planes ${state.levelsDone}/${state.levelsTotal}` +
    (state.kg !== null ? `   KG ${state.kg < 0.01 ? state.kg.toExponential(2) : state.kg.toFixed(3)} %` : '') +
    `   chunks ${info.chunksApplied}/${info.chunkCount}   frame ${state.frame}/${info.frames}` +
    (state.seek ? `   seek: cluster ${state.seek.cluster} planes ${state.seek.levels}/${state.levelsWanted}` : '') +
    `   ${info.vertices} vertices   ${throttle.bps > 0 ? `limit ${throttle.bps / 1000} KB/s` : 'no limit'}` +
    (state.rejected ? `   ${state.rejected} chunks refetched` : '') +
    (texture.gl ? (state.uv ? `   texture ${texture.width}x${texture.height}` : '   texture unused: the file has no UVs') : state.uv ? '   UVs (drop an image to texture)' : '') +
    (gl ? '' : '   (no WebGL2: decoding only)');
  if ($('readout').textContent !== text) $('readout').textContent = text;
}

// --- UI ---------------------------------------------------------------------------------------
let entries = [];

// The server's list of sequences (fetched as the page starts), into the sequence menu.
async function list() {
  if (params.get('src')) {
    entries = [{ id: params.get('src'), stream: params.get('src') }];
  } else {
    entries = await listed;
    if (!entries.length) $('readout').textContent = 'the server has no sequences: put .dms files in the folder it serves (--root)';
  }
  $('seq').replaceChildren(...entries.map((e, i) => new Option(`${e.id}${e.frames ? ` (${e.vertices} v x ${e.frames} f)` : ''}`, i)));
  const want = entries.findIndex((e) => e.id === params.get('seq'));
  if (want >= 0) $('seq').value = String(want);
}

// The bandwidth limit (bytes per second, 0 for none): the worker paces its requests to it.
const throttle = { bps: Number(params.get('limit') || 0) };
$('limit').value = String(throttle.bps);
if ($('limit').value === '') $('limit').append(new Option(`${throttle.bps / 1000} KB/s`, throttle.bps)), ($('limit').value = String(throttle.bps));
$('limit').addEventListener('change', () => {
  throttle.bps = Number($('limit').value);
  worker.postMessage({ type: 'limit', bps: throttle.bps });
});

// Starts streaming the chosen sequence from its first frame, or from frame=F of the URL.
function play() {
  const e = entries[Number($('seq').value)];
  if (!e) return;
  if (workerError) return fail(workerError);
  state.fps = e.fps;
  Object.assign(state, { status: 'streaming', error: null, info: null, levelsTotal: 0, seek: null });
  dropMesh();
  resetView();
  showFrame(params.has('frame') ? Number(params.get('frame')) : 0);
  setPaused(false);
  $('play').textContent = 'Restart';
  showError(texture.error);
  worker.postMessage({
    type: 'stream',
    url: new URL(e.stream, location.href).href,
    baseLen: e.base_len,
    bytes: e.bytes,
    levels: Number(params.get('levels') || 0),
    limit: throttle.bps,
    seek: params.has('frame') ? Number(params.get('frame')) : null,
  });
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

// For tests: the state (the worker's as last posted, with the page's frame and pause), and
// questions to the worker, answered at one instant of its stream.
window.dmsViewer = {
  state,
  // Every frame's positions (vertices * frames * 3 floats), as the decoder holds them.
  positions: () => ask('positions'),
  // Frame f's positions as the page draws them (vertices * 3 floats): the last complete
  // synthesis of its cluster, which follows the decoder's state a block of signals at a time.
  drawn: (f) => ask('drawn', f),
  // The worker's state with every range fetched, and frame f's positions as drawn (vertices * 3
  // floats; null without f), read at one instant.
  snapshot: (f) => ask('snapshot', f),
  webgl: !!gl,
  // The renderer's name (where the browser tells it) and whether it draws multisampled.
  renderer: rendererName(gl),
  antialias: !!(gl && gl.getContextAttributes().antialias),
  // The texture in use: its name and size (null name: none).
  texture: () => ({ name: texture.name, width: texture.width, height: texture.height }),
  // The camera: yaw and pitch (radians), zoom (distance factor), pan (in view radii).
  view: () => ({ ...view, pan: [...view.pan] }),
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

// The first draw and the program's compiling hold this thread for a tenth of a second on
// software GL: they wait until the list is in and the stream asked for (with autoplay), so that
// they overlap the stream's first response and its decoding instead of delaying its request.
try {
  if (workerError) throw workerError;
  list()
    .then(() => { if (params.get('autoplay')) play(); })
    .catch(fail)
    .finally(() => {
      if (gl) warmUp();
      requestAnimationFrame(draw);
    });
} catch (e) {
  fail(e);
  requestAnimationFrame(draw);
}
