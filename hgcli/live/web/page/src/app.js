// The headset page of `hgcli live`: streams the hands every XR frame, shows the robot
// hologram posed by the commands that come back, its zones and the guidance state, and
// lets the user place the seed (pinch-grab, drop, turn with the other hand) and register.
// The wire format is in docs/live.md (and hgcli/live/web/protocol.py).
import * as THREE from 'three';
import { GLTFLoader } from 'three/addons/loaders/GLTFLoader.js';

const KIND_FRAME = 1;
const JOINTS = [
  'wrist',
  'thumb-metacarpal', 'thumb-phalanx-proximal', 'thumb-phalanx-distal', 'thumb-tip',
  'index-finger-metacarpal', 'index-finger-phalanx-proximal',
  'index-finger-phalanx-intermediate', 'index-finger-phalanx-distal', 'index-finger-tip',
  'middle-finger-metacarpal', 'middle-finger-phalanx-proximal',
  'middle-finger-phalanx-intermediate', 'middle-finger-phalanx-distal', 'middle-finger-tip',
  'ring-finger-metacarpal', 'ring-finger-phalanx-proximal',
  'ring-finger-phalanx-intermediate', 'ring-finger-phalanx-distal', 'ring-finger-tip',
  'pinky-finger-metacarpal', 'pinky-finger-phalanx-proximal',
  'pinky-finger-phalanx-intermediate', 'pinky-finger-phalanx-distal', 'pinky-finger-tip',
];
const HEADER_BYTES = 16;
const HAND_FLOATS = JOINTS.length * 8;
const PINCH_M = 0.015;        // thumb tip to index tip: a pinch
const GRAB_M = 0.25;          // a pinch this close to the hologram's base grabs it
const MESH_EVERY_MS = 2000;   // detected meshes are sent at most this often

// What the page saw and did; tests and the benchmark read it (window.hgcli).
const status = {
  framesSent: 0, commands: 0, lastCommand: null, latenciesMs: [], role: 'connecting',
  meshesSent: 0, registration: null, errors: [], qMin: null, qMax: null,
  // XR frames since the page was released (hgcli.hold); when the first and the last frame
  // were streamed (performance.now() ms)
  xrFrames: 0, streamedMs: [null, null],
  // per command that answers a frame (performance.now() ms), the benchmark's stages:
  // {seq, frame: its XR frame callback began, sent: handed to the link, linkSent: the
  // worker sent it, received: the link took the command in, frameEnd: the last XR frame
  // callback ended then, posed: the hologram took it (null if a newer one came first)}
  stages: [],
};
window.hgcli = {
  status,
  // A hook run first in each XR frame (IWER replays); returning false skips the frame.
  beforeFrame: null,
  // Redraw the state on every command (the benchmark's comparison with the old page).
  showEachCommand: false,
  // With ?hold the page streams nothing until a test releases it (hgcli.hold = false).
  hold: new URLSearchParams(location.search).has('hold'),
  // With ?nodraw the page draws nothing in XR frames (the benchmark: software WebGL
  // would otherwise measure the renderer, not the link); the hologram is still posed.
  draw: !new URLSearchParams(location.search).has('nodraw'),
  hologramAngles: () => hologramAngles(),
  // The hologram's base pose in local-floor (row-major 4×4), as the seed would send it.
  basePose: () => rootMatrixRowMajor(),
  referenceSpace: () => renderer.xr.getReferenceSpace(),
};

const statusEl = document.getElementById('state');
const infoEl = document.getElementById('info');
const enterBtn = document.getElementById('enter');
const registerBtn = document.getElementById('register');

// The state text and panel cost the page's main thread a layout and a canvas redraw, so
// commands (one per XR frame) refresh them at most every SHOW_EVERY_MS, and at once when
// what matters to the user changes (the engaged link, limits, a stop): a command that
// waits behind a redraw reaches the page later.
const SHOW_EVERY_MS = 100;
let shownAt = -Infinity;
let shownKey = '';

function showCommand(c) {
  const key = `${c.link}|${c.stop}|${c.limits.join(',')}`;
  const now = performance.now();
  if (window.hgcli.showEachCommand || key !== shownKey || now - shownAt >= SHOW_EVERY_MS) {
    shownKey = key;
    shownAt = now;
    show();
  }
}

function show() {
  const c = status.lastCommand;
  const lines = [`role: ${status.role}`, `frames sent: ${status.framesSent}`];
  if (c) {
    lines.push(`engaged: ${c.link ?? 'none'}`, `gain: ${c.gain.toFixed(2)}`,
      `limits: ${c.limits.length ? c.limits.join(', ') : 'ok'}`,
      `stop: ${c.stop || 'none'}`);
  }
  if (status.registration) {
    const r = status.registration;
    lines.push(`registration: ${r.verdict} (${(100 * r.confidence).toFixed(0)} %)`);
  }
  statusEl.textContent = lines.join('\n');
  drawPanel(lines, c);
}

// ---- the scene ------------------------------------------------------------------------
const renderer = new THREE.WebGLRenderer({ antialias: false, alpha: true,
  preserveDrawingBuffer: true });
renderer.setSize(window.innerWidth, window.innerHeight);
renderer.xr.enabled = true;
renderer.xr.setReferenceSpaceType('local-floor');
document.body.appendChild(renderer.domElement);
const scene = new THREE.Scene();
const camera = new THREE.PerspectiveCamera(60, window.innerWidth / window.innerHeight,
  0.01, 50);
camera.position.set(2.2, 1.9, 2.4);
camera.lookAt(0, 0.7, 0);
scene.add(new THREE.HemisphereLight(0xffffff, 0x444444, 2.5));
const sun = new THREE.DirectionalLight(0xffffff, 1.5);
sun.position.set(2, 4, 3);
scene.add(sun);
const LINK_MATERIAL = new THREE.MeshStandardMaterial({ color: 0xff8c00, roughness: 0.6 });
const root = new THREE.Group();     // base pose in the page's space (placed by the seed)
scene.add(root);
const meshGroup = new THREE.Group();
scene.add(meshGroup);

// The state in the 3D scene too (a headset may not show the DOM overlay): a canvas
// texture on a panel above the robot's base.
const panelCanvas = document.createElement('canvas');
panelCanvas.width = 512;
panelCanvas.height = 256;
const panelTexture = new THREE.CanvasTexture(panelCanvas);
const panel = new THREE.Mesh(new THREE.PlaneGeometry(0.9, 0.45),
  new THREE.MeshBasicMaterial({ map: panelTexture, transparent: true }));
scene.add(panel);

function drawPanel(lines, command) {
  const g = panelCanvas.getContext('2d');
  g.clearRect(0, 0, 512, 256);
  g.fillStyle = command?.stop ? 'rgba(160, 20, 20, 0.8)' : 'rgba(0, 0, 0, 0.6)';
  g.fillRect(0, 0, 512, 256);
  g.fillStyle = '#fff';
  g.font = '28px sans-serif';
  lines.slice(0, 7).forEach((line, i) => g.fillText(line, 16, 36 + 34 * i));
  panelTexture.needsUpdate = true;
}

// The streamed joints, drawn as small dots (what hgcli sees of the hands).
const dots = new THREE.InstancedMesh(new THREE.SphereGeometry(0.01, 6, 4),
  new THREE.MeshBasicMaterial({ color: 0x40ff80 }), 2 * JOINTS.length);
dots.frustumCulled = false;
scene.add(dots);
const dotMatrix = new THREE.Matrix4();

function showDots(count) {
  for (let i = 0; i < count; i++) {
    const o = 7 + 8 * i;
    dotMatrix.makeTranslation(floats[o], floats[o + 1], floats[o + 2]);
    dots.setMatrixAt(i, dotMatrix);
  }
  dots.count = count;
  dots.instanceMatrix.needsUpdate = true;
}

let info = null;
const jointNodes = [];
const zoneNodes = new Map();

function matrixFromRowMajor(values) {
  return new THREE.Matrix4().fromArray(values).transpose();
}

function placeRoot(base2xr) {
  matrixFromRowMajor(base2xr).decompose(root.position, root.quaternion, root.scale);
  panel.position.copy(root.position).add(new THREE.Vector3(-0.9, 1.3, 0));
}

async function loadRobot() {
  info = await (await fetch('robot.json')).json();
  const gltf = await new GLTFLoader().loadAsync('robot.glb');
  // The tree is in the robot's base frame (z up); base2xr places it in local-floor.
  root.add(gltf.scene);
  gltf.scene.traverse((o) => {
    if (o.isMesh && o.name.startsWith('hg_link_')) o.material = LINK_MATERIAL;
  });
  info.joints.forEach((joint, i) => {
    const node = gltf.scene.getObjectByName(`hg_joint_${i}`);
    jointNodes.push({ node, axis: new THREE.Vector3(...joint.axis).normalize(), joint });
  });
  for (const name of info.zones) {
    const node = gltf.scene.getObjectByName(`hg_zone_${name}`);
    if (node) {
      node.traverse((o) => {
        if (o.isMesh) {
          o.material = new THREE.MeshBasicMaterial({ color: 0x50a0ff, transparent: true,
            opacity: 0.2, depthWrite: false });
        }
      });
      zoneNodes.set(name, node);
    }
  }
  placeRoot(info.base2xr);
  if (info.q) setJoints(info.q);
}

function setJoints(q) {
  jointNodes.forEach(({ node, axis, joint }, i) => {
    if (joint.type === 'prismatic') {
      node.position.copy(axis).multiplyScalar(q[i]);
    } else {
      node.quaternion.setFromAxisAngle(axis, q[i]);
    }
  });
}

// The joint values the hologram shows, read back from its nodes.
function hologramAngles() {
  return jointNodes.map(({ node, axis, joint }) => {
    if (joint.type === 'prismatic') return node.position.dot(axis);
    const qn = node.quaternion;
    const s = qn.x * axis.x + qn.y * axis.y + qn.z * axis.z;
    return 2 * Math.atan2(s, qn.w);
  });
}

function highlight(link) {
  for (const [name, node] of zoneNodes) {
    node.traverse((o) => {
      if (o.material) o.material.opacity = name === link ? 0.55 : 0.2;
    });
  }
}

// ---- the link to hgcli ----------------------------------------------------------------
// Two WebSockets. Frames go out on one owned by this thread, sent in the XR frame that made
// them (handing them to a worker first cost a wake-up of its thread, half a millisecond
// and more on a busy machine). Commands come in on one owned by a Web Worker (link.js):
// this thread is busy for most of each XR frame, and a command read here would wait for
// the frame to end. The server sends no commands to the frame socket (its hello says so)
// and takes the worker's socket (/ws?role=viewer, connected once the frame socket drives)
// as a viewer: it gets the commands and sends nothing. The worker writes the newest command's joints
// into shared memory (when the page is cross-origin isolated, which hgcli's headers make
// it), and each XR frame poses the hologram from the newest one before anything else; the
// rest of a command (state, limits, the counters) comes as a message. With ?workerup the
// worker's socket carries the frames too (one socket, the page's previous way); with
// ?mainlink one socket on this thread does everything (the benchmark compares them).
const params = new URLSearchParams(location.search);
const linkInWorker = !params.has('mainlink');
const framesFromHere = linkInWorker && !params.has('workerup');
let link = null;                    // {send(data), open} once connected
let worker = null;                  // the worker's link, once started
const sentAt = new Map();           // frame seq -> when it was handed to the link
const wsSentAt = new Map();         // frame seq -> when this thread's ws.send returned
const frameAt = new Map();          // frame seq -> when its XR frame callback began
const posedAt = new Map();          // frame seq -> when the hologram took its command
const records = new Map();          // frame seq -> its entry in status.stages
let frameEndAt = 0;                 // when the last XR frame callback returned
let applied = 0;                    // the count of the command the hologram shows
let shared = null;                  // the worker's newest command: {control, values}

function wsUrl() {
  const scheme = location.protocol === 'https:' ? 'wss' : 'ws';
  return `${scheme}://${location.host}/ws`;
}

function onOpen() {
  link.open = true;
  link.send(JSON.stringify({ type: 'hello', page: 'hgcli-live/1', joints: JOINTS,
    commands: !framesFromHere }));
}

function onClose() {
  link.open = false;
  status.role = 'disconnected';
  show();
}

function connect() {
  status.link = !linkInWorker ? 'main thread'
    : framesFromHere ? 'frames: main thread, commands: worker' : 'worker';
  status.isolated = self.crossOriginIsolated;
  if (!linkInWorker || framesFromHere) {
    const ws = new WebSocket(wsUrl());
    ws.binaryType = 'arraybuffer';
    link = { open: false, send: (data) => ws.send(data) };
    ws.onopen = onOpen;
    ws.onmessage = (event) => {
      const at = performance.now();
      const msg = JSON.parse(event.data);
      if (msg.type === 'command') {
        onCommand(msg, status.commands + 1, at, null);
      } else {
        onMessage(msg);
        // the commands' socket connects after this one drives, so it is never the driver
        if (framesFromHere && msg.type === 'welcome' && msg.role === 'driver' && !worker) {
          startWorker(false);
        }
      }
    };
    ws.onclose = () => { onClose(); setTimeout(connect, 500); };
    return;
  }
  startWorker(true);
}

// The worker's link: `frames`, it also carries the frames (and is the page's link);
// else it only takes the commands in.
function startWorker(frames) {
  worker = new Worker('link.js');
  if (frames) {
    link = { open: false,
      send: (data) => worker.postMessage(data, data instanceof ArrayBuffer ? [data] : []) };
  }
  let buffer = null;
  if (self.crossOriginIsolated && info) {
    buffer = new SharedArrayBuffer(8 + 8 * (2 + info.joints.length));
    shared = { control: new Int32Array(buffer, 0, 2), values: new Float64Array(buffer, 8) };
  }
  worker.onmessage = (event) => {
    const data = event.data;
    if (data.type === 'command') {
      onCommand(data.msg, data.k, data.at, data.sentAt ?? wsSentAt.get(data.msg.seq));
    } else if (data.type === 'text') {
      const msg = JSON.parse(data.data);
      // a commands-only socket is a viewer: its welcome says nothing about this page
      if (frames || msg.type !== 'welcome') onMessage(msg);
    } else if (data.type === 'open' && frames) onOpen();
    else if (data.type === 'close' && frames) onClose();
  };
  // a commands-only socket asks to be a viewer: were both sockets to drop and reconnect,
  // it must not win the driver's role from the frame socket
  worker.postMessage({ type: 'open', url: frames ? wsUrl() : `${wsUrl()}?role=viewer`,
    timeOrigin: performance.timeOrigin, shared: buffer });
}

// The newest command the worker took in, if the hologram does not show it yet: posed now.
function takeNewest() {
  if (!shared) return;
  const { control, values } = shared;
  const version = Atomics.load(control, 0);
  const k = Atomics.load(control, 1);
  if (version % 2 === 1 || k <= applied) return;
  const seqOf = values[0];
  const q = Array.from(values.subarray(2, 2 + jointNodes.length));
  if (Atomics.load(control, 0) !== version) return;   // written meanwhile: next frame
  applied = k;
  setJoints(q);
  notePosed(seqOf, performance.now());
}

function notePosed(seqOf, at) {
  const record = records.get(seqOf);
  if (record) {
    record.posed = at;
    records.delete(seqOf);
  } else {
    posedAt.set(seqOf, at);
    if (posedAt.size > 1000) posedAt.delete(posedAt.keys().next().value);
  }
}

// A command: `k` counts the commands in arrival order, `at` when the link took it in and
// `linkSentAt` when the link sent its frame (page clock; null with ?mainlink).
function onCommand(msg, k, at, linkSentAt) {
  const t = sentAt.get(msg.seq);
  if (t !== undefined) {
    status.latenciesMs.push(at - t);
    const record = { seq: msg.seq, frame: frameAt.get(msg.seq), sent: t,
      linkSent: linkSentAt, received: at, frameEnd: frameEndAt,
      posed: posedAt.get(msg.seq) ?? null };
    status.stages.push(record);
    posedAt.delete(msg.seq);
    if (record.posed === null) {
      records.set(msg.seq, record);
      if (records.size > 1000) records.delete(records.keys().next().value);
    }
    sentAt.delete(msg.seq);
    frameAt.delete(msg.seq);
    wsSentAt.delete(msg.seq);
  }
  status.commands += 1;
  status.lastCommand = msg;
  status.qMin = status.qMin ? status.qMin.map((v, i) => Math.min(v, msg.q[i])) : msg.q.slice();
  status.qMax = status.qMax ? status.qMax.map((v, i) => Math.max(v, msg.q[i])) : msg.q.slice();
  if (k > applied) {              // not already posed from shared memory
    applied = k;
    setJoints(msg.q);
    notePosed(msg.seq, performance.now());
  }
  highlight(msg.link);
  showCommand(msg);
}

function onMessage(msg) {
  if (msg.type === 'welcome') {
    status.role = msg.role;
  } else if (msg.type === 'registration') {
    status.registration = msg;
    if (msg.base2xr) placeRoot(msg.base2xr);
  } else if (msg.type === 'error') {
    status.errors.push(msg.text);
  }
  show();
}

function sendJson(obj) {
  if (link && link.open) link.send(JSON.stringify(obj));
}

function rootMatrixRowMajor() {
  root.updateMatrix();
  return root.matrix.clone().transpose().toArray();
}

registerBtn.onclick = () => {
  sendJson({ type: 'seed', base2xr: rootMatrixRowMajor() });
  sendJson({ type: 'register' });
};

// ---- XR frames ------------------------------------------------------------------------
let seq = 0;
let refSpace = null;
const buffer = new ArrayBuffer(HEADER_BYTES + 4 * (7 + 2 * HAND_FLOATS));
const view = new DataView(buffer);
const floats = new Float32Array(buffer, HEADER_BYTES);

function writePose(offset, transform) {
  const p = transform.position;
  const o = transform.orientation;
  floats[offset] = p.x; floats[offset + 1] = p.y; floats[offset + 2] = p.z;
  floats[offset + 3] = o.x; floats[offset + 4] = o.y; floats[offset + 5] = o.z;
  floats[offset + 6] = o.w;
}

function handJoints(frame, hand, offset) {
  for (let j = 0; j < JOINTS.length; j++) {
    const pose = frame.getJointPose(hand.get(JOINTS[j]), refSpace);
    if (!pose) return false;
    writePose(offset + 8 * j, pose.transform);
    floats[offset + 8 * j + 7] = pose.radius ?? 0.0;
  }
  return true;
}

const pinches = { left: null, right: null };
let grab = null;

function seedGestures(frame, hands) {
  // Pinch near the base grabs the hologram; it follows the pinch; the other hand's pinch
  // turns it about the vertical; letting go drops it.
  for (const side of ['left', 'right']) {
    const hand = hands[side];
    let at = null;
    if (hand) {
      const thumb = frame.getJointPose(hand.get('thumb-tip'), refSpace);
      const index = frame.getJointPose(hand.get('index-finger-tip'), refSpace);
      if (thumb && index) {
        const a = thumb.transform.position;
        const b = index.transform.position;
        const d = Math.hypot(a.x - b.x, a.y - b.y, a.z - b.z);
        if (d < PINCH_M) at = new THREE.Vector3((a.x + b.x) / 2, (a.y + b.y) / 2, (a.z + b.z) / 2);
      }
    }
    pinches[side] = at;
  }
  if (!grab) {
    for (const side of ['left', 'right']) {
      const p = pinches[side];
      if (p && p.distanceTo(root.position) < GRAB_M && !status.lastCommand?.link) {
        grab = { side, offset: root.position.clone().sub(p), turnFrom: null,
          yaw0: new THREE.Euler().setFromQuaternion(root.quaternion, 'YXZ').y };
      }
    }
    return;
  }
  const p = pinches[grab.side];
  if (!p) { grab = null; return; }
  root.position.copy(p).add(grab.offset);
  const other = pinches[grab.side === 'left' ? 'right' : 'left'];
  if (other) {
    const angle = Math.atan2(-(other.z - p.z), other.x - p.x);
    if (grab.turnFrom === null) grab.turnFrom = angle;
    const yaw = grab.yaw0 + angle - grab.turnFrom;
    const tilt = new THREE.Euler().setFromQuaternion(root.quaternion, 'YXZ');
    root.quaternion.setFromEuler(new THREE.Euler(tilt.x, yaw, tilt.z, 'YXZ'));
  } else if (grab.turnFrom !== null) {
    grab.yaw0 = new THREE.Euler().setFromQuaternion(root.quaternion, 'YXZ').y;
    grab.turnFrom = null;
  }
}

let meshSentAt = -Infinity;
const meshSeen = new Map();

function sendMeshes(frame, time) {
  const meshes = frame.detectedMeshes;
  if (!meshes || time - meshSentAt < MESH_EVERY_MS) return;
  let changed = false;
  for (const mesh of meshes) {
    if (meshSeen.get(mesh) !== mesh.lastChangedTime) changed = true;
  }
  if (!changed) return;
  const out = [];
  for (const mesh of meshes) {
    const pose = frame.getPose(mesh.meshSpace, refSpace);
    if (!pose) continue;
    meshSeen.set(mesh, mesh.lastChangedTime);
    out.push({ vertices: Array.from(mesh.vertices), indices: Array.from(mesh.indices),
      pose: Array.from(pose.transform.matrix), label: mesh.semanticLabel ?? null });
  }
  if (out.length) {
    sendJson({ type: 'mesh', meshes: out });
    status.meshesSent += 1;
    meshSentAt = time;
  }
}

function onXRFrame(time, frame) {
  const began = performance.now();   // (IWER's \`time\` is not on this clock)
  takeNewest();
  if (frame && !window.hgcli.hold) status.xrFrames += 1;
  const hook = window.hgcli.beforeFrame;
  if (!frame || window.hgcli.hold || (hook && hook(time, frame) === false)) {
    if (window.hgcli.draw) renderer.render(scene, camera);
    return;
  }
  refSpace = renderer.xr.getReferenceSpace();
  const viewer = frame.getViewerPose(refSpace);
  const hands = {};
  for (const source of frame.session.inputSources) {
    if (source.hand) hands[source.handedness] = source.hand;
  }
  if (viewer && link && link.open && status.role === 'driver') {
    writePose(0, viewer.transform);
    let mask = 0;
    let offset = 7;
    for (const [bit, side] of [[1, 'left'], [2, 'right']]) {
      if (hands[side] && handJoints(frame, hands[side], offset)) {
        mask |= bit;
        offset += HAND_FLOATS;
      }
    }
    seq += 1;
    view.setUint8(0, KIND_FRAME);
    view.setUint8(1, mask);
    view.setUint16(2, JOINTS.length, true);
    view.setUint32(4, seq, true);
    view.setFloat64(8, frame.predictedDisplayTime ?? time, true);
    sentAt.set(seq, performance.now());
    status.streamedMs[status.framesSent === 0 ? 0 : 1] = sentAt.get(seq);
    // ws.send copies what it is given; the worker's link takes a copy over (this buffer
    // is written again next frame)
    const bytes = HEADER_BYTES + 4 * offset;
    link.send(framesFromHere ? new Uint8Array(buffer, 0, bytes) : buffer.slice(0, bytes));
    if (framesFromHere) wsSentAt.set(seq, performance.now());
    frameAt.set(seq, began);
    if (sentAt.size > 1000) {
      sentAt.delete(sentAt.keys().next().value);
      frameAt.delete(frameAt.keys().next().value);
    }
    if (wsSentAt.size > 1000) wsSentAt.delete(wsSentAt.keys().next().value);
    status.framesSent += 1;
    showDots((offset - 7) / 8);
    panel.lookAt(viewer.transform.position.x, viewer.transform.position.y,
      viewer.transform.position.z);
    seedGestures(frame, hands);
    sendMeshes(frame, time);
  }
  if (window.hgcli.draw) renderer.render(scene, camera);
  frameEndAt = performance.now();
}

async function enterXR() {
  const xr = navigator.xr;
  if (!xr) { infoEl.textContent = 'This browser has no WebXR (see docs/live.md).'; return; }
  const mode = await xr.isSessionSupported('immersive-ar') ? 'immersive-ar' : 'immersive-vr';
  const session = await xr.requestSession(mode, {
    requiredFeatures: ['local-floor', 'hand-tracking'],
    optionalFeatures: ['mesh-detection', 'dom-overlay'],
    domOverlay: { root: document.getElementById('overlay') },
  });
  await renderer.xr.setSession(session);
  infoEl.textContent = `in ${mode}`;
  session.addEventListener('end', () => { infoEl.textContent = 'XR session ended'; });
}

enterBtn.onclick = () => enterXR().catch((err) => {
  status.errors.push(String(err));
  infoEl.textContent = `cannot start XR: ${err}`;
});

renderer.setAnimationLoop(onXRFrame);
window.hgcli.enterXR = enterXR;
window.hgcli.ready = loadRobot().then(() => { connect(); show(); });
