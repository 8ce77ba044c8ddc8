// Streams both hands' 25 WebXR joints to the application, one JSON message per XR frame.
// Message: {"type": "hands", "seq": n, "t": seconds, "hands": [{"handedness": "right", "joints": [[x, y, z] x 25]}]}
// in metres, local-floor space; an untracked hand is left out. Test mode (?emulate=1) installs
// an emulated headset first and starts the session without a button.

const JOINTS = [
  'wrist', 'thumb-metacarpal', 'thumb-phalanx-proximal', 'thumb-phalanx-distal', 'thumb-tip',
  ...['index', 'middle', 'ring', 'pinky'].flatMap((f) =>
    ['metacarpal', 'phalanx-proximal', 'phalanx-intermediate', 'phalanx-distal', 'tip'].map((p) => `${f}-finger-${p}`)),
];
// a slow link must not queue up old frames: skip sending while this much is still unsent
const MAX_BUFFERED_BYTES = 32 * 1024;
const RECONNECT_MS = 300;

const params = new URLSearchParams(location.search);
const statusEl = document.getElementById('status');
const page = {
  state: 'starting', sessionMode: null, sent: 0, skipped: 0, framesWithHands: 0,
  connected: false, connects: 0, paused: false, error: null,
};
window.handteachPage = page;   // read by tests and shown below

let socket = null;
let seq = 0;

function show() {
  statusEl.textContent = `${page.state}\nserver: ${page.connected ? 'connected' : 'not connected'}` +
    `\nsent ${page.sent} messages, ${page.framesWithHands} with hands` + (page.error ? `\nerror: ${page.error}` : '');
}

function connect() {
  if (page.paused) return;
  const scheme = location.protocol === 'https:' ? 'wss' : 'ws';
  // on the network the address carries a key; the socket must show it
  const key = params.get('key');
  socket = new WebSocket(`${scheme}://${location.host}/ws` + (key ? `?key=${encodeURIComponent(key)}` : ''));
  socket.onopen = () => { page.connected = true; page.connects += 1; show(); };
  socket.onclose = () => {
    page.connected = false; show();
    setTimeout(connect, RECONNECT_MS);
  };
  socket.onerror = () => {};   // onclose follows and reconnects
}

// tests: drop the connection and stay away until resume()
page.disconnect = () => { page.paused = true; if (socket) socket.close(); };
page.resume = () => { page.paused = false; if (!page.connected) connect(); };
page.sendRaw = (text) => { if (socket && socket.readyState === WebSocket.OPEN) socket.send(text); };

function handsOf(frame, refSpace) {
  const hands = [];
  for (const source of frame.session.inputSources) {
    if (!source.hand) continue;
    const joints = [];
    for (const name of JOINTS) {
      const space = source.hand.get(name);
      const pose = space && frame.getJointPose(space, refSpace);
      if (!pose) break;                       // this hand is not tracked now: leave it out
      const p = pose.transform.position;
      joints.push([p.x, p.y, p.z]);
    }
    if (joints.length === JOINTS.length) hands.push({ handedness: source.handedness, joints });
  }
  return hands;
}

async function startSession(mode) {
  try {
    const session = await navigator.xr.requestSession(mode, { requiredFeatures: ['hand-tracking', 'local-floor'] });
    page.sessionMode = mode;
    const gl = document.getElementById('gl').getContext('webgl2', { xrCompatible: true });
    await gl.makeXRCompatible();
    const layer = new XRWebGLLayer(session, gl);
    session.updateRenderState({ baseLayer: layer });   // no frames run without a base layer
    const refSpace = await session.requestReferenceSpace('local-floor');
    session.addEventListener('end', () => { page.state = 'session ended'; show(); });
    page.state = `in ${mode}`;
    show();
    const onFrame = (time, frame) => {
      session.requestAnimationFrame(onFrame);
      gl.bindFramebuffer(gl.FRAMEBUFFER, layer.framebuffer);
      // passthrough (AR) shows through a transparent frame; VR gets a dim room
      if (mode === 'immersive-ar') gl.clearColor(0, 0, 0, 0); else gl.clearColor(0.12, 0.13, 0.15, 1.0);
      gl.clear(gl.COLOR_BUFFER_BIT);
      const hands = handsOf(frame, refSpace);
      if (hands.length) page.framesWithHands += 1;
      if (!socket || socket.readyState !== WebSocket.OPEN) return;
      if (socket.bufferedAmount > MAX_BUFFERED_BYTES) { page.skipped += 1; return; }
      socket.send(JSON.stringify({ type: 'hands', seq: seq++, t: time / 1000, hands }));
      page.sent += 1;
      if (page.sent % 30 === 0) show();
    };
    session.requestAnimationFrame(onFrame);
  } catch (err) {
    page.state = 'no XR session';
    page.error = `${err.name || 'Error'}: ${err.message}`;
    show();
  }
}

async function main() {
  if (params.has('emulate')) {
    const emulator = await import('./emulate.js');
    emulator.install();
  }
  connect();
  if (!navigator.xr) {
    page.state = 'this browser has no WebXR (open the page on the headset, over https or http://localhost)';
    show();
    return;
  }
  const vrButton = document.getElementById('enter-vr');
  const arButton = document.getElementById('enter-ar');
  vrButton.onclick = () => startSession('immersive-vr');
  arButton.onclick = () => startSession('immersive-ar');
  if (await navigator.xr.isSessionSupported('immersive-ar').catch(() => false)) arButton.hidden = false;
  page.state = 'ready: press Enter VR';
  show();
  if (params.has('emulate')) startSession(params.get('mode') || 'immersive-vr');
}

main();
