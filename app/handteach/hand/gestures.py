"""Hand gestures from the 21 landmarks: per-gesture confidences and the best gesture, per frame.

The classifier reads one :class:`HandObservation` (a camera's MediaPipe hand, a headset's
joints, the demo hand) and says how sure it is of each named gesture. It works on the metric
world landmarks where the observation has them and on the image landmarks (x, y and MediaPipe's
relative depth, all in pixels) otherwise.

How a gesture is decided
------------------------
Each digit is *extended* or *curled*, with a probability:

- a long finger (index, middle, ring, pinky) by its total flexion: the angles at its MCP (palm
  direction, wrist → MCP, against the first bone), PIP and DIP added up; straight is 0°, a fist
  is about 250°; the finger counts as extended below ``finger_bend_deg``;
- the thumb by its own flexion (at its MCP and IP) and by its *clearance*: how far its tip is
  from every landmark of the four fingers, in palm lengths (a thumb folded over the fingers or
  across the palm lies on them; a thumb held out does not).

Angles and distances in palm lengths (wrist → middle MCP) do not change with the hand's size,
its rotation, or a mirror image (a left hand is a mirrored right hand): the finger state is the
same for either hand at any distance from the camera. Only thumbs up and thumbs down look at the
world: the thumb (MCP → tip), projected onto the picture, points within ``thumb_cone_deg`` of
"up" (−y: image up, and up in MediaPipe's and the headset's camera-aligned world frames) or
"down", and its tip reaches beyond every other landmark along the thumb's own direction by a
margin. An in-plane rotation of up to 30° keeps a thumbs up within the 50° cone. The reach test
keeps a fist from being a thumbs up: a thumb wrapped over the fingers (whose hidden joints
MediaPipe guesses, often as a thumb held out) does not reach past the knuckles, and the demo
hand's thumb, open to the side of a hand whose fingers are up, does not pass its fingertips.

Digit probabilities multiply into pattern probabilities (as if the digits were independent),
so exclusive patterns' confidences add up to at most 1 and at most one passes 0.5.

The names and how they overlap
------------------------------
Program gestures, each a distinct pattern of digits:

=================  ==========================================================================
``thumbs_up``       four fingers curled, thumb out and pointing up
``thumbs_down``     four fingers curled, thumb out and pointing down
``pointing``        index alone, thumb folded. **The same pose as** ``fingers_1``
``victory``         index and middle, thumb folded (spread or not). **The same as** ``fingers_2``
``fingers_3``       index, middle and ring, thumb folded
``fingers_4``       the four fingers, thumb folded
=================  ==========================================================================

Counting starts at the index and takes the thumb last (``fingers_5`` is the whole hand), so
each count is one pattern. Other patterns are no gesture: the thumb and index held out (the
"L", or a count of two from the thumb) is the demo hand's "controls off" pose (the live loop's
activation pose looks at the middle, ring and pinky only), and the half-open hands between
poses rarely make one of the six patterns above.

Teaching poses, recognised and reported like the others but not in :data:`PROGRAM_GESTURES`:

- ``open_palm`` (**same pose as** ``fingers_5``): all five digits out. This *is* the activation
  pose of the live loop (a middle, ring or pinky tip above its MCP: the open hand held up takes
  control of the arm), so the operator shows it whenever they steer; a program that waits for it
  waits for the operator to take the arm, and a teaching session shows it all the time.
- ``fist``: the four fingers curled and the thumb not up or down (wrapped, or out sideways). The
  operator makes a fist to let go of the arm (and, after STOP, before taking it again).

Programs should not offer ``pointing`` and ``fingers_1`` as different choices: they are one pose
under two names (so are ``victory`` and ``fingers_2``, ``open_palm`` and ``fingers_5``).
:attr:`GestureResult.names` lists every name a frame shows (the specific one and its count),
:attr:`GestureResult.best` the specific one.

Pinch, the gripper's command: while the thumb tip touches the index tip (closer than
``pinch_ratio`` palm lengths) no gesture but the fist is recognised. The pinch of teaching (the
index bent onto the thumb, the other fingers up: the "OK" sign) is no pattern of the list, and
the pinch takes the thumb out of every other one.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from handteach.hand.landmarks import HandObservation, Landmark

FloatArray = NDArray[np.float64]

GESTURE_NAMES: tuple[str, ...] = (
    "open_palm", "fist", "thumbs_up", "thumbs_down", "victory", "pointing",
    "fingers_1", "fingers_2", "fingers_3", "fingers_4", "fingers_5",
)
# the gestures a program may wait for or choose by: none of them is a pose of ordinary teaching
PROGRAM_GESTURES: tuple[str, ...] = (
    "thumbs_up", "thumbs_down", "victory", "pointing", "fingers_1", "fingers_2", "fingers_3", "fingers_4",
)
# the live loop's own poses: the open hand steers the arm, the fist lets go of it
TEACHING_POSES: tuple[str, ...] = ("open_palm", "fingers_5", "fist")
# a specific name's pose shows its count too (the count name is the wider of the two)
COUNT_ALIASES: Mapping[str, str] = {"pointing": "fingers_1", "victory": "fingers_2", "open_palm": "fingers_5"}

DIGITS: tuple[str, ...] = ("thumb", "index", "middle", "ring", "pinky")
LONG_FINGERS: Mapping[str, tuple[Landmark, Landmark, Landmark, Landmark]] = {
    "index": (Landmark.INDEX_MCP, Landmark.INDEX_PIP, Landmark.INDEX_DIP, Landmark.INDEX_TIP),
    "middle": (Landmark.MIDDLE_MCP, Landmark.MIDDLE_PIP, Landmark.MIDDLE_DIP, Landmark.MIDDLE_TIP),
    "ring": (Landmark.RING_MCP, Landmark.RING_PIP, Landmark.RING_DIP, Landmark.RING_TIP),
    "pinky": (Landmark.PINKY_MCP, Landmark.PINKY_PIP, Landmark.PINKY_DIP, Landmark.PINKY_TIP),
}
THUMB: tuple[Landmark, Landmark, Landmark, Landmark] = (
    Landmark.THUMB_CMC, Landmark.THUMB_MCP, Landmark.THUMB_IP, Landmark.THUMB_TIP)
_FINGER_POINTS = np.array([int(lm) for ids in LONG_FINGERS.values() for lm in ids])
_NOT_THUMB = np.array([int(lm) for lm in Landmark if lm not in THUMB])
# (4, 5): wrist, MCP, PIP, DIP, TIP of each long finger; the thumb's CMC, MCP, IP, TIP
_FINGER_CHAINS = np.array([[int(Landmark.WRIST), *(int(lm) for lm in ids)] for ids in LONG_FINGERS.values()])
_THUMB_CHAIN = np.array([int(lm) for lm in THUMB])

# the exclusive patterns (digits out, in DIGITS order) and the class each one is
_PATTERNS: tuple[tuple[str, frozenset[str]], ...] = (
    ("pointing", frozenset({"index"})),
    ("victory", frozenset({"index", "middle"})),
    ("fingers_3", frozenset({"index", "middle", "ring"})),
    ("fingers_4", frozenset({"index", "middle", "ring", "pinky"})),
    ("open_palm", frozenset(DIGITS)),
)
# the classes :attr:`GestureResult.best` is chosen among (each frame is at most one of them)
CLASSES: tuple[str, ...] = ("fist", "thumbs_up", "thumbs_down", "pointing", "victory", "fingers_3", "fingers_4",
                            "open_palm")


@dataclass(frozen=True)
class GestureConfig:
    """Thresholds of the classifier; each is the middle of a soft step (a logistic)."""

    min_confidence: float = 0.5       # a gesture below this is not shown (best is None)
    # a long finger's MCP + PIP + DIP flexion [deg]: straight 0, the demo hand's fist 255
    finger_bend_deg: float = 95.0
    finger_bend_width_deg: float = 14.0
    # the thumb's MCP + IP flexion [deg] (a thumb folded into the palm bends at both)
    thumb_bend_deg: float = 70.0
    thumb_bend_width_deg: float = 12.0
    # the thumb tip's distance to the nearest finger landmark [palm lengths]: out above this
    thumb_clearance: float = 0.32
    thumb_clearance_width: float = 0.05
    # thumbs up/down: the thumb within this angle of up/down in the picture [deg] ...
    thumb_cone_deg: float = 50.0
    thumb_cone_width_deg: float = 6.0
    # ... and its tip beyond every other landmark along the thumb's direction by this [palm lengths]
    thumb_reach: float = 0.2
    thumb_reach_width: float = 0.04
    # the thumb's projection onto the image over its length: below this it points at the camera
    thumb_in_plane: float = 0.45
    thumb_in_plane_width: float = 0.06
    # thumb tip to index tip [palm lengths]: a pinch (the gripper) below this
    pinch_ratio: float = 0.3
    pinch_width: float = 0.05


def _sigmoid(x: float) -> float:
    if x < -40.0:
        return 0.0
    if x > 40.0:
        return 1.0
    return 1.0 / (1.0 + math.exp(-x))


def _angles_deg(a: FloatArray, b: FloatArray) -> FloatArray:
    """Angles between corresponding vectors of two (..., 3) arrays [deg] (0 where one is zero)."""
    dot = (a * b).sum(axis=-1)
    norms = np.sqrt((a * a).sum(axis=-1) * (b * b).sum(axis=-1))
    cos = np.divide(dot, norms, out=np.ones_like(dot), where=norms > 1e-24)
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def hand_points(observation: HandObservation) -> tuple[FloatArray, str]:
    """The landmarks the classifier reads and their frame: ``"world"`` (metric, where the
    observation has finite, non-degenerate world landmarks) or ``"image"`` (pixels, with depth)."""
    world = np.asarray(observation.world_m, dtype=float)
    if world.shape == (21, 3) and np.all(np.isfinite(world)) and \
            math.hypot(*(world[Landmark.MIDDLE_MCP] - world[Landmark.WRIST]).tolist()) > 1e-4:
        return world, "world"
    return np.asarray(observation.image_px, dtype=float), "image"


@dataclass(frozen=True)
class DigitState:
    """What the classifier saw of each digit (for tests, tuning and the bench)."""

    extended: Mapping[str, float]      # digit -> probability it is out, 0..1
    bend_deg: Mapping[str, float]      # digit -> total flexion [deg]
    thumb_clearance: float             # [palm lengths]
    thumb_up: float                    # probability the thumb points up (and stands out of the hand)
    thumb_down: float
    pinch: float                       # probability thumb and index tips touch


def digit_state(points: FloatArray, config: GestureConfig | None = None) -> DigitState:
    """Each digit's state from (21, 3) landmarks in one frame (world [m] or image [px])."""
    c = config or GestureConfig()
    p = np.asarray(points, dtype=float)
    wrist = p[Landmark.WRIST]
    palm = math.hypot(*(p[Landmark.MIDDLE_MCP] - wrist).tolist())
    palm = palm if palm > 1e-12 else 1.0
    # every bone of the four fingers at once: (finger, bone, xyz), the first "bone" wrist → MCP
    bones = np.diff(p[_FINGER_CHAINS], axis=1)
    bends_deg = _angles_deg(bones[:, :-1], bones[:, 1:]).sum(axis=1)
    extended: dict[str, float] = {}
    bends: dict[str, float] = {}
    for name, bend in zip(LONG_FINGERS, bends_deg.tolist(), strict=True):
        bends[name] = bend
        extended[name] = _sigmoid((c.finger_bend_deg - bend) / c.finger_bend_width_deg)
    thumb_bones = np.diff(p[_THUMB_CHAIN], axis=0)
    thumb_bend = float(_angles_deg(thumb_bones[:-1], thumb_bones[1:]).sum())
    mcp_t, tip_t = p[Landmark.THUMB_MCP], p[Landmark.THUMB_TIP]
    bends["thumb"] = thumb_bend
    clearance = math.sqrt(float(((p[_FINGER_POINTS] - tip_t) ** 2).sum(axis=1).min())) / palm
    extended["thumb"] = (_sigmoid((c.thumb_bend_deg - thumb_bend) / c.thumb_bend_width_deg)
                         * _sigmoid((clearance - c.thumb_clearance) / c.thumb_clearance_width))
    # thumbs up / down, in the picture: −y is up in every frame the observation carries (image,
    # MediaPipe's camera-aligned world, the headset's virtual camera). The direction is the
    # thumb's projection (MediaPipe's depth is its least sure coordinate: a thumbs up often reads
    # 40–50° out of the image plane in world landmarks); a thumb aimed at the camera has a short
    # projection and is neither up nor down.
    direction = tip_t - mcp_t
    dx, dy, dz = direction.tolist()
    in_plane = math.hypot(dx, dy) / max(math.hypot(dx, dy, dz), 1e-12)
    facing = _sigmoid((in_plane - c.thumb_in_plane) / c.thumb_in_plane_width)
    # the tip stands out beyond the rest of the hand along the thumb's own (projected) direction
    # (a thumb folded over the fist, however MediaPipe guesses its hidden joints, does not)
    along = direction[:2] / max(math.hypot(dx, dy), 1e-12)
    reach = float(((tip_t[:2] - p[_NOT_THUMB, :2]) @ along).min()) / palm
    stands_out = _sigmoid((reach - c.thumb_reach) / c.thumb_reach_width)
    from_up_deg = math.degrees(math.atan2(abs(dx), -dy))      # 0: straight up, 180: straight down
    thumb_up = facing * stands_out * _sigmoid((c.thumb_cone_deg - from_up_deg) / c.thumb_cone_width_deg)
    thumb_down = facing * stands_out * _sigmoid((c.thumb_cone_deg - (180.0 - from_up_deg))
                                                / c.thumb_cone_width_deg)
    pinch_ratio = math.hypot(*(tip_t - p[Landmark.INDEX_TIP]).tolist()) / palm
    pinch = _sigmoid((c.pinch_ratio - pinch_ratio) / c.pinch_width)
    return DigitState(extended, bends, clearance, thumb_up, thumb_down, pinch)


@dataclass(frozen=True)
class GestureResult:
    """The gestures of one hand in one frame."""

    best: str | None                       # the most specific name shown, or None
    confidence: float                      # of ``best`` (0 when None)
    confidences: Mapping[str, float]       # every name of GESTURE_NAMES -> 0..1
    handedness: str                        # as the observation reports it ("Right" / "Left")
    capture_time_s: float                  # the observation's capture time
    frame: str = "world"                   # the landmarks read: "world" or "image"
    min_confidence: float = 0.5
    digits: DigitState | None = field(default=None, compare=False, repr=False)

    @property
    def names(self) -> tuple[str, ...]:
        """Every name this frame shows (``best`` and its count alias), in GESTURE_NAMES order."""
        return tuple(n for n in GESTURE_NAMES if self.confidences.get(n, 0.0) >= self.min_confidence)

    def shows(self, name: str) -> bool:
        return self.confidences.get(name, 0.0) >= self.min_confidence


def classify_points(points: FloatArray, handedness: str = "Right", capture_time_s: float = 0.0,
                    config: GestureConfig | None = None, frame: str = "world") -> GestureResult:
    """Gestures of (21, 3) landmarks (see :func:`classify_gesture`)."""
    c = config or GestureConfig()
    s = digit_state(points, c)
    e = s.extended

    def pattern(out: frozenset[str]) -> float:
        prob = 1.0
        for digit in DIGITS:
            prob *= e[digit] if digit in out else 1.0 - e[digit]
        return prob

    curled = 1.0
    for name in LONG_FINGERS:
        curled *= 1.0 - e[name]
    no_pinch = 1.0 - s.pinch
    classes = dict.fromkeys(CLASSES, 0.0)
    classes["thumbs_up"] = curled * e["thumb"] * s.thumb_up
    classes["thumbs_down"] = curled * e["thumb"] * s.thumb_down
    classes["fist"] = curled - classes["thumbs_up"] - classes["thumbs_down"]
    for name, out in _PATTERNS:
        classes[name] += pattern(out) * no_pinch
    confidences = {name: 0.0 for name in GESTURE_NAMES}
    confidences.update({name: classes[name] for name in ("fist", "thumbs_up", "thumbs_down", "pointing",
                                                          "victory", "fingers_3", "fingers_4", "open_palm")})
    confidences["fingers_1"] = classes["pointing"]
    confidences["fingers_2"] = classes["victory"]
    confidences["fingers_5"] = classes["open_palm"]
    best_class = max(CLASSES, key=lambda n: classes[n])
    best_conf = classes[best_class]
    best: str | None = best_class if best_conf >= c.min_confidence else None
    return GestureResult(best, best_conf if best is not None else 0.0,
                         {n: round(v, 6) for n, v in confidences.items()}, handedness, float(capture_time_s),
                         frame, c.min_confidence, s)


def classify_gesture(observation: HandObservation, config: GestureConfig | None = None) -> GestureResult:
    """The gestures of one observed hand (world landmarks where it has them)."""
    points, frame = hand_points(observation)
    return classify_points(points, observation.handedness, observation.capture_time_s, config, frame)


class GestureClassifier:
    """:func:`classify_gesture` with its configuration; ``None`` or an invalid hand gives None."""

    def __init__(self, config: GestureConfig | None = None) -> None:
        self.config = config or GestureConfig()

    def classify(self, observation: HandObservation | None) -> GestureResult | None:
        if observation is None or not observation.is_valid():
            return None
        return classify_gesture(observation, self.config)
