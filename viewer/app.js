// archcapture 3-D view: shows the scene.glb inlined in this page (see viewer/glb.py for its node tree).
import * as THREE from 'three';
import { GLTFLoader } from 'three/addons/loaders/GLTFLoader.js';
import { OrbitControls } from 'three/addons/controls/OrbitControls.js';

const GROUP_LABELS = {
  building: 'building', obstacles: 'obstacles', coverage: 'coverage', levels: 'levels',
  flights: 'flights', frusta: 'frusta', takeoff: 'take-off', geofence: 'geofence',
  flown: 'flown track', taken: 'photos taken',
};
const PICKABLE = new Set(['frusta', 'taken']);

const state = { ready: false, error: null, frusta: 0, taken: 0, groups: {}, levels: {} };
window.archcapture = state;

function fail(err) {
  state.error = String(err && err.message ? err.message : err);
  document.getElementById('info').textContent = 'could not show the scene: ' + state.error;
  console.error('archcapture viewer:', err);
}

function glbBytes() {
  const text = document.getElementById('scene-glb').textContent.trim();
  const raw = atob(text);
  const bytes = new Uint8Array(raw.length);
  for (let i = 0; i < raw.length; i++) bytes[i] = raw.charCodeAt(i);
  return bytes.buffer;
}

const container = document.getElementById('view');
const renderer = new THREE.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
renderer.setPixelRatio(window.devicePixelRatio);
renderer.setSize(container.clientWidth, container.clientHeight);
container.appendChild(renderer.domElement);
const scene = new THREE.Scene();
scene.background = new THREE.Color(0xf4f5f7);
scene.add(new THREE.HemisphereLight(0xffffff, 0x888877, 2.0));
const sun = new THREE.DirectionalLight(0xffffff, 1.5);
sun.position.set(40, 80, 30);
scene.add(sun);
const camera = new THREE.PerspectiveCamera(45, container.clientWidth / container.clientHeight, 0.1, 5000);
const controls = new OrbitControls(camera, renderer.domElement);
controls.enableDamping = false;
state.scene = scene;
state.camera = camera;
state.renderer = renderer;

function render() { renderer.render(scene, camera); }
controls.addEventListener('change', render);
window.addEventListener('resize', () => {
  camera.aspect = container.clientWidth / container.clientHeight;
  camera.updateProjectionMatrix();
  renderer.setSize(container.clientWidth, container.clientHeight);
  render();
});

function groupOf(obj, nodes) {
  for (let o = obj; o; o = o.parent) if (nodes[o.name]) return nodes[o.name];
  return null;
}

function applyVisibility(nodes) {
  for (const [group, obj] of Object.entries(state.groups)) {
    obj.visible = document.getElementById('show-' + group).checked;
  }
  for (const [name, info] of Object.entries(nodes)) {
    if (!info.mission || !state.levels[info.mission]) continue;
    const obj = scene.getObjectByName(name);
    if (obj) obj.visible = state.levels[info.mission].checked;
  }
  render();
}

function checkbox(parent, id, text, onChange, checked = true) {
  const label = document.createElement('label');
  const box = document.createElement('input');
  box.type = 'checkbox';
  box.id = id;
  box.checked = checked;
  box.addEventListener('change', onChange);
  label.append(box, ' ' + text);
  parent.appendChild(label);
  return box;
}

function buildPanel(meta) {
  const toggles = document.getElementById('toggles');
  const layers = document.createElement('fieldset');
  layers.innerHTML = '<legend>layers</legend>';
  toggles.appendChild(layers);
  for (const group of Object.keys(state.groups)) {
    checkbox(layers, 'show-' + group, GROUP_LABELS[group] || group, () => applyVisibility(meta.nodes));
  }
  const levels = document.createElement('fieldset');
  levels.innerHTML = '<legend>levels</legend>';
  toggles.appendChild(levels);
  for (const m of meta.missions) {
    state.levels[m.id] = checkbox(levels, 'level-' + m.id, `${m.id} (${m.altitude_m.toFixed(1)} m)`,
      () => applyVisibility(meta.nodes));
  }
  const legend = document.getElementById('legend');
  const k = meta.k;
  legend.innerHTML = (state.groups.coverage ? '<b>coverage</b><br>' : '') + (state.groups.coverage ? meta.coverage_legend : []).map(([v, c]) =>
    `<span class="swatch" style="background:${c}"></span>${v === k ? '&ge; ' + k : v} photo${v === 1 ? '' : 's'}`)
    .join('<br>')
    + (meta.unobservable_colour ? `<br><span class="swatch" style="background:${meta.unobservable_colour}"></span>no safe place sees it` : '')
    + (meta.error_scale_m ? `${state.groups.coverage ? '<br>' : ''}<b>photos taken</b><br>error 0 &rarr; ${meta.error_scale_m} m: green &rarr; red` : '')
    + '<br><i>transit legs dashed</i>';
}

function describe(name, info) {
  if (info.group === 'taken') {
    return `Photo taken ${info.image} (${info.id})\nmission ${info.mission}, flight ${info.flight}\n`
      + `position ${info.x_m}, ${info.y_m}, ${info.z_m} m\nheading ${info.heading_deg}°, pitch ${info.pitch_deg}°\n`
      + `error ${info.error_m} m from the planned pose`;
  }
  return `Photo ${info.number} (${info.id})\nmission ${info.mission}, flight ${info.flight}\n`
    + `position x ${info.x_m}, y ${info.y_m}, z ${info.z_m} m\n`
    + `  ${info.latitude_deg.toFixed(7)}, ${info.longitude_deg.toFixed(7)}\n`
    + `heading ${info.heading_deg}°, pitch ${info.pitch_deg}°`;
}

function pickAt(clientX, clientY, nodes) {
  const rect = renderer.domElement.getBoundingClientRect();
  const ndc = new THREE.Vector2(((clientX - rect.left) / rect.width) * 2 - 1,
    -((clientY - rect.top) / rect.height) * 2 + 1);
  const ray = new THREE.Raycaster();
  ray.setFromCamera(ndc, camera);
  const targets = [];
  for (const g of PICKABLE) if (state.groups[g] && state.groups[g].visible) targets.push(state.groups[g]);
  for (const hit of ray.intersectObjects(targets, true)) {
    if (!hit.object.visible) continue;
    for (let o = hit.object; o; o = o.parent) {
      const info = nodes[o.name];
      if (info && PICKABLE.has(info.group) && o.visible) return { name: o.name, info };
    }
  }
  return null;
}

// The whole site on opening: the bounding sphere of the building, the flight paths, the levels,
// the photos and the take-off point, at the distance where that sphere fits the narrower of the
// two fields of view (with a margin), looked at from the south-east and above.
const FRAMED = ['building', 'coverage', 'flights', 'levels', 'frusta', 'takeoff', 'flown', 'taken'];
const FRAME_MARGIN = 1.15;

function frame(root) {
  const box = new THREE.Box3();
  for (const g of FRAMED) if (state.groups[g]) box.union(new THREE.Box3().setFromObject(state.groups[g]));
  if (box.isEmpty()) box.setFromObject(root);
  const sphere = box.getBoundingSphere(new THREE.Sphere());
  const radius = Math.max(sphere.radius, 1);
  const vfov = THREE.MathUtils.degToRad(camera.fov);
  const hfov = 2 * Math.atan(Math.tan(vfov / 2) * camera.aspect);
  const distance = FRAME_MARGIN * radius / Math.sin(Math.min(vfov, hfov) / 2);
  const direction = new THREE.Vector3(0.5, 0.42, 0.68).normalize();
  camera.position.copy(sphere.center).addScaledVector(direction, distance);
  camera.near = Math.max(distance - 4 * radius, distance / 1000);
  camera.far = distance + 20 * radius;
  camera.updateProjectionMatrix();
  controls.target.copy(sphere.center);
  controls.update();
  state.framed = { centre: sphere.center.toArray(), radius, distance };
}

function prepare(root) {
  root.traverse((o) => {
    if (!o.material) return;
    for (const m of Array.isArray(o.material) ? o.material : [o.material]) {
      if (m.transparent) m.depthWrite = false;
    }
    if (o.isMesh && o.material.transparent) o.renderOrder = 1;
  });
}

function onLoad(gltf) {
  const meta = gltf.scene.userData.archcapture;
  if (!meta) throw new Error('scene.glb has no archcapture metadata');
  const root = gltf.scene;
  scene.add(root);
  prepare(root);
  for (const group of Object.keys(GROUP_LABELS)) {
    const obj = root.getObjectByName(group);
    if (obj && obj.children.length) state.groups[group] = obj;
  }
  state.frusta = state.groups.frusta ? state.groups.frusta.children.length : 0;
  state.taken = state.groups.taken ? state.groups.taken.children.length : 0;
  state.photos = meta.photos;
  state.meta = meta;
  buildPanel(meta);
  frame(root);
  renderer.domElement.addEventListener('click', (ev) => {
    const picked = pickAt(ev.clientX, ev.clientY, meta.nodes);
    document.getElementById('info').textContent = picked ? describe(picked.name, picked.info) : '';
    state.picked = picked ? picked.name : null;
  });
  state.screenOf = (name) => {  // for tests: where a node is drawn, in CSS pixels
    const obj = scene.getObjectByName(name);
    const p = new THREE.Vector3();
    obj.getWorldPosition(p);
    const box = new THREE.Box3().setFromObject(obj);
    if (!box.isEmpty()) box.getCenter(p);
    p.project(camera);
    const rect = renderer.domElement.getBoundingClientRect();
    return [rect.left + (p.x + 1) / 2 * rect.width, rect.top + (1 - p.y) / 2 * rect.height];
  };
  state.screenOfLocal = (east, north, up) => {  // for tests: where a survey-local ENU point is drawn
    const enu = root.getObjectByName('archcapture') || root;  // the node that turns ENU into y-up
    const p = enu.localToWorld(new THREE.Vector3(east, north, up)).project(camera);
    const rect = renderer.domElement.getBoundingClientRect();
    return [rect.left + (p.x + 1) / 2 * rect.width, rect.top + (1 - p.y) / 2 * rect.height];
  };
  render();
  state.ready = true;
  document.body.dataset.ready = '1';
}

try {
  new GLTFLoader().parse(glbBytes(), '', (gltf) => { try { onLoad(gltf); } catch (e) { fail(e); } }, fail);
} catch (e) {
  fail(e);
}
