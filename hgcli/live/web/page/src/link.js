// The page's link to hgcli, in a Web Worker: it owns the WebSocket, so the frames go out
// and the commands come in on a thread of their own. The page's main thread is busy for
// most of each XR frame (the frame callbacks, then the frame's commit, which waits for the
// GPU), and a WebSocket message there waits for that to end; here it is read at once.
//
// From the page: {type: 'open', url, timeOrigin, shared?} once; then ArrayBuffers (binary
// frames, sent as they are) and strings (JSON messages, sent as they are).
// To the page: {type: 'open'}, {type: 'close'}, {type: 'text', data} for every message
// but a command, and {type: 'command', msg, k, at, sentAt} per command, with the times on
// the page's clock (performance.now() of the page). With a SharedArrayBuffer (`shared`,
// the page is cross-origin isolated) the newest command's joints are also written there
// (layout in newestCommand below), for the page's next XR frame to take without waiting
// for this message.
let ws = null;
let url = '';
let shift = 0;           // this worker's performance.now() + shift = the page's
let control = null;      // Int32Array: [version (odd while writing), command count]
let values = null;       // Float64Array: [frame seq, received at, q...]
let count = 0;
const sentAt = new Map(); // frame seq -> when this worker sent it (page clock)

const now = () => performance.now() + shift;

function open() {
  ws = new WebSocket(url);
  ws.binaryType = 'arraybuffer';
  ws.onopen = () => postMessage({ type: 'open' });
  ws.onclose = () => {
    postMessage({ type: 'close' });
    setTimeout(open, 500);     // a dropped link comes back by itself
  };
  ws.onmessage = (event) => {
    const at = now();
    const msg = JSON.parse(event.data);
    if (msg.type !== 'command') {
      postMessage({ type: 'text', data: event.data });
      return;
    }
    count += 1;
    if (control) writeNewest(msg, at);
    const sent = sentAt.get(msg.seq);
    sentAt.delete(msg.seq);
    postMessage({ type: 'command', msg, k: count, at, sentAt: sent ?? null });
  };
}

// A seqlock: the page reads only when the version is even and the same before and after.
function writeNewest(msg, at) {
  Atomics.add(control, 0, 1);
  values[0] = msg.seq;
  values[1] = at;
  for (let i = 0; i < msg.q.length && i + 2 < values.length; i++) values[i + 2] = msg.q[i];
  Atomics.store(control, 1, count);
  Atomics.add(control, 0, 1);
}

onmessage = (event) => {
  const data = event.data;
  if (data instanceof ArrayBuffer) {
    if (ws && ws.readyState === WebSocket.OPEN) {
      ws.send(data);
      sentAt.set(new DataView(data).getUint32(4, true), now());
      if (sentAt.size > 1000) sentAt.delete(sentAt.keys().next().value);
    }
  } else if (typeof data === 'string') {
    if (ws && ws.readyState === WebSocket.OPEN) ws.send(data);
  } else if (data.type === 'open') {
    url = data.url;
    shift = performance.timeOrigin - data.timeOrigin;
    if (data.shared) {
      control = new Int32Array(data.shared, 0, 2);
      values = new Float64Array(data.shared, 8);
    }
    open();
  }
};
