// Test mode only (?emulate=1): an emulated Quest 3 with hand tracking (iwer), and helpers
// that put a hand in a given pose. Never loaded on a real headset.
import { XRDevice, metaQuest3, P_HAND_INPUT } from './vendor/iwer.module.js';

const JOINTS = [
  'wrist', 'thumb-metacarpal', 'thumb-phalanx-proximal', 'thumb-phalanx-distal', 'thumb-tip',
  ...['index', 'middle', 'ring', 'pinky'].flatMap((f) =>
    ['metacarpal', 'phalanx-proximal', 'phalanx-intermediate', 'phalanx-distal', 'tip'].map((p) => `${f}-finger-${p}`)),
];

export function install() {
  const device = new XRDevice(metaQuest3);
  // forceInstall: headless Chromium has WebXR of its own, which refuses without a user gesture
  device.installRuntime({ forceInstall: true });
  device.primaryInputMode = 'hand';
  window.handteachEmulator = {
    device,
    // origin: the hand's position in local-floor [m]; joints: 25 [x, y, z] offsets from it as
    // the real hand shows them. iwer authors poses for the left hand and mirrors x for the
    // right, so a right-hand pose is registered mirrored.
    setHand(handedness, origin, joints) {
      const hand = device.hands[handedness];
      const mirror = handedness === 'right' ? -1 : 1;
      const jointTransforms = {};
      JOINTS.forEach((name, i) => {
        const [x, y, z] = joints[i];
        jointTransforms[name] = { offsetMatrix: [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, mirror * x, y, z, 1], radius: 0.008 };
      });
      const id = `handteach-${handedness}`;
      hand[P_HAND_INPUT].poses[id] = { jointTransforms };
      hand.poseId = id;
      hand.setPinchValueImmediate(0);   // the shown pose is blended toward 'pinch' by this value
      hand.position.set(origin[0], origin[1], origin[2]);
      hand.quaternion.set(0, 0, 0, 1);
      hand.connected = true;
    },
    setTracked(handedness, tracked) { device.hands[handedness].connected = tracked; },
  };
}
