// The DMSLoader example: lists a dms-server's sequences and plays one in a three.js scene
// (orbit controls), refining as its chunks arrive. URL parameters: server=URL (default
// http://127.0.0.1:8080), seq=ID (default the first), autoplay=0 (start paused).
// window.dmsExample exposes the loader, mesh and player (the browser test reads them).

import * as THREE from 'three';
import { OrbitControls } from 'three/addons/controls/OrbitControls.js';
import { DMSLoader } from '../src/DMSLoader.js';

const $ = (id) => document.getElementById(id);
const params = new URLSearchParams(location.search);
const server = (params.get('server') || 'http://127.0.0.1:8080').replace(/\/$/, '');

const renderer = new THREE.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
renderer.setPixelRatio(devicePixelRatio);
$('view').append(renderer.domElement);
const scene = new THREE.Scene();
scene.background = new THREE.Color(0x303236);
scene.add(new THREE.HemisphereLight(0xffffff, 0x444444, 1.5));
const sun = new THREE.DirectionalLight(0xffffff, 2);
sun.position.set(1, 2, 1.5);
scene.add(sun);
const camera = new THREE.PerspectiveCamera(45, 1, 0.01, 1000);
const controls = new OrbitControls(camera, renderer.domElement);

function showError(e) {
  $('error').textContent = String((e && e.message) || e);
  $('error').hidden = false;
}

// The camera frames the mesh from the frame's bounding sphere, again whenever the mesh has grown
// much (the base layer alone may be a point: a file's first levels bring the shape).
let framed = 0;
function frameCamera(mesh) {
  const s = mesh.geometry.boundingSphere;
  if (!(s.radius > 1.25 * framed)) return;
  framed = s.radius;
  controls.target.copy(s.center);
  camera.position.copy(s.center).add(new THREE.Vector3(0.9, 0.5, 1.6).multiplyScalar(1.3 * s.radius));
  camera.near = s.radius / 100;
  camera.far = s.radius * 100;
  camera.updateProjectionMatrix();
}

const loader = new DMSLoader()
  .setDecoderPath('../../viewer/') // dms.js and dms.wasm, served by example/serve.mjs
  .setAutoplay(params.get('autoplay') !== '0');
window.dmsExample = { loader, mesh: null, player: null, renderer, THREE, camera, scene };

async function load(entry) {
  const mesh = await loader.loadAsync(`${server}${entry.stream}`, (p) => { $('readout').dataset.loaded = p.loaded; });
  const player = mesh.player;
  scene.add(mesh);
  frameCamera(mesh);
  Object.assign(window.dmsExample, { mesh, player });
  $('slider').max = String(player.frames - 1);
  $('slider').disabled = false;
  $('pause').disabled = false;
  $('pause').textContent = player.playing ? 'Pause' : 'Play';
  player.addEventListener('error', (e) => showError(e.detail.error));
  player.addEventListener('refine', () => frameCamera(mesh));
  return mesh;
}

$('pause').addEventListener('click', () => {
  const p = window.dmsExample.player;
  if (p.playing) p.pause(); else p.play();
  $('pause').textContent = p.playing ? 'Pause' : 'Play';
});
$('slider').addEventListener('input', () => window.dmsExample.player.setFrame($('slider').valueAsNumber));

renderer.setAnimationLoop(() => {
  const el = $('view');
  if (renderer.domElement.width !== el.clientWidth * devicePixelRatio || renderer.domElement.height !== el.clientHeight * devicePixelRatio) {
    renderer.setSize(el.clientWidth, el.clientHeight);
    camera.aspect = el.clientWidth / Math.max(1, el.clientHeight);
    camera.updateProjectionMatrix();
  }
  controls.update();
  const p = window.dmsExample.player;
  // The frame for now into the geometry (the mesh's onBeforeRender would do it too, but a frame
  // late: three uploads attributes before it calls onBeforeRender).
  if (p) p.update();
  renderer.render(scene, camera);
  if (!p) return;
  if (document.activeElement !== $('slider')) $('slider').value = String(p.frame);
  $('readout').textContent = `${p.status}  ${p.bytes} / ${p.info.fileLen} bytes  levels ${p.levels}/${p.levelsTotal}` +
    `  frame ${p.frame}/${p.frames} at ${p.fps} fps${p.playing ? '' : ', paused'}  ${p.info.vertices} vertices`;
});

(async () => {
  const what = `The list of sequences of ${server} could not be loaded`;
  const r = await fetch(`${server}/v1/sequences`).catch((e) => { throw new Error(`${what}: ${e.message}`); });
  if (!r.ok) throw new Error(`${what}: HTTP ${r.status}`);
  const list = (await r.json()).sequences;
  if (!list.length) throw new Error(`${server} serves no sequences`);
  $('seq').replaceChildren(...list.map((e, i) => new Option(`${e.id} (${e.vertices} v x ${e.frames} f)`, i)));
  const want = Math.max(0, list.findIndex((e) => e.id === params.get('seq')));
  $('seq').value = String(want);
  $('seq').addEventListener('change', () => {
    const old = window.dmsExample.mesh;
    if (old) { scene.remove(old); old.player.dispose(); old.geometry.dispose(); }
    window.dmsExample.player = null;
    framed = 0;
    load(list[Number($('seq').value)]).catch(showError);
  });
  await load(list[want]);
})().catch(showError);
