// IWER (Meta's WebXR emulation runtime) in place of a headset, for tests and the
// benchmark: the page loads it only with ?emulate in its URL. It installs an emulated
// Quest 3 with hand input and the synthetic environment module, replays a capture in the
// ActionRecorder layout one recorded frame per XR frame, and can load a room for mesh
// detection.
import { XRDevice, metaQuest3 } from 'iwer';
import { SyntheticEnvironmentModule } from '@iwer/sem';

const device = new XRDevice(metaQuest3, { stereoEnabled: false });
// Chromium has a WebXR runtime of its own (with no headset behind it): replace it.
device.installRuntime({ forceInstall: true });
device.installSEM(SyntheticEnvironmentModule);
device.primaryInputMode = 'hand';
// With ?nodraw (the benchmark) the synthetic environment is not drawn either: IWER would
// render the room with its own antialiased WebGL renderer every XR frame, which on
// software GL costs the page's main thread several ms waiting for the GPU process. A
// headset shows the room through its passthrough; mesh detection does not need the
// drawing. (?drawroom draws it anyway: the benchmark's comparison.)
const shown = new URLSearchParams(location.search);
if (shown.has('nodraw') && !shown.has('drawroom')) device.sem.render = () => {};

// A headset's display paces its XR frames (90 Hz on a Quest 3); headless chromium has no
// display, and unthrottled (--disable-frame-rate-limit) its frames spin as fast as the CPU
// allows, taking the CPU from everything else. `pace(hz)` holds each animation frame
// (IWER's XR frames are the window's) to the next tick of an hz grid, as a display's vsync
// would; 0 lets them run free.
const nativeFrame = globalThis.requestAnimationFrame.bind(globalThis);
const nativeCancel = globalThis.cancelAnimationFrame.bind(globalThis);
const EARLY_MS = 1.5;
let tickMs = 0;
let ticks = 0;              // the grid's origin (performance.now() ms)
let handles = 0;
const held = new Map();     // handle -> {timer, frame}

globalThis.requestAnimationFrame = (callback) => {
  if (!tickMs) return nativeFrame(callback);
  const handle = -(++handles);
  const now = performance.now();
  // The frame is asked for at the start of the one before, which runs up to EARLY_MS (and
  // the timer's whole-ms rounding) ahead of its tick, or late: the next tick is the one
  // after the tick nearest to now; a frame more than half a period late misses one.
  const tick = ticks + Math.ceil((now + tickMs / 2 - ticks) / tickMs) * tickMs;
  const entry = { timer: 0, frame: 0 };
  // the timer wakes a little early; the native frame then comes at once (unthrottled)
  entry.timer = setTimeout(() => {
    entry.frame = nativeFrame((t) => { held.delete(handle); callback(t); });
  }, Math.max(0, tick - now - EARLY_MS));
  held.set(handle, entry);
  return handle;
};
globalThis.cancelAnimationFrame = (handle) => {
  const entry = held.get(handle);
  if (!entry) { nativeCancel(handle); return; }
  clearTimeout(entry.timer);
  if (entry.frame) nativeCancel(entry.frame);
  held.delete(handle);
};

let player = null;
let remaining = 0;
let times = null;       // the capture's frame times (ms), when paced
let next = 0;           // the next recorded frame
let origin = null;      // performance.now() at which the first recorded frame was due
let lastFrameAt = null; // the last XR frame's performance.now()
let xrPeriod = 0;       // the XR frames' period, a running mean (ms)

window.hgcliEmulation = {
  device,
  pace(hz) {
    tickMs = hz > 0 ? 1000 / hz : 0;
    ticks = performance.now();
  },
  // Replay `capture` ({schema, frames}): each XR frame shows the next recorded frame
  // exactly (no interpolation); the XR session ends after the last one. `paced`: at the
  // capture's own rate (a headset's display rate) rather than one per XR frame, for a
  // browser whose frames come faster: an XR frame well before the next recorded frame is
  // due streams nothing. Behind by more than two recorded frames (a stall), it does not
  // catch up in a burst: the schedule restarts from now.
  replay(capture, refSpace, { paced = false } = {}) {
    // stepFrames(1) moves to the next frame before applying it, so a copy of the first
    // frame goes in front; the device also advances a player by wall-clock time each
    // frame, which a tiny rate makes a no-op, so stepFrames alone decides the frame.
    const first = capture.frames[0].slice();
    first[0] -= 1;
    const recording = { schema: capture.schema, frames: [first, ...capture.frames] };
    player = device.createActionPlayer(refSpace, recording, { playbackRate: 1e-9 });
    // Playing from now on, so the session takes the player's inputs at the next frame's
    // start (stepFrames alone would switch them only after that frame began).
    player.play();
    remaining = capture.frames.length;
    times = paced ? capture.frames.map((f) => f[0]) : null;
    next = 0;
    origin = null;
    lastFrameAt = null;
    xrPeriod = 0;
  },
  beforeFrame(time, frame) {
    if (!player || !frame) return true;
    if (remaining <= 0) {
      player = null;
      frame.session.end();
      return false;
    }
    if (times) {
      // The XR frame nearest the recorded frame's due time streams it: the one before it
      // when that is closer (half an XR frame early at most).
      const now = performance.now();
      if (lastFrameAt !== null) xrPeriod += 0.1 * (now - lastFrameAt - xrPeriod);
      lastFrameAt = now;
      if (origin === null) origin = now;
      let due = origin + times[next] - times[0];
      if (now - due > 2 * (times[next] - times[Math.max(next - 1, 0)])) {
        origin += now - due;
        due = now;
      }
      if (now + xrPeriod / 2 < due) return false;
    }
    player.stepFrames(1);
    remaining -= 1;
    next += 1;
    return true;
  },
  get replaying() { return player !== null; },
  loadRoom(sceneJson) { device.sem.loadEnvironment(sceneJson); },
};
