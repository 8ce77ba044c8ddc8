"""The VR page's messages: one JSON text a frame, checked before anything trusts it.

``{"type": "hands", "seq": n, "t": seconds, "hands": [{"handedness": "right", "joints": [[x, y, z] × 25]}]}``
— joints in metres in ``local-floor`` space, in WebXR order; a hand that is not tracked is left
out. Anything else is refused with a reason (never an exception): the page is on the network.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from handteach.hand.webxr import NUM_WEBXR_JOINTS

FloatArray = NDArray[np.float64]

# Two hands of 25 joints are ~4 kB of JSON; anything far larger is not from the page.
MAX_MESSAGE_BYTES = 64 * 1024
# local-floor coordinates of a hand: within a room, not light years away
MAX_COORDINATE_M = 20.0
MAX_HANDS = 2


class RefusedMessageError(ValueError):
    """A message from the page that cannot be used; the text says why."""


@dataclass(frozen=True)
class XrHand:
    handedness: str                # "right" / "left": the real hand
    joints_m: FloatArray           # (25, 3) local-floor [m]


@dataclass(frozen=True)
class HandsMessage:
    seq: int
    xr_time_s: float               # the XR frame's time on the headset's clock [s]
    hands: tuple[XrHand, ...]

    def hand(self, handedness: str) -> XrHand | None:
        return next((h for h in self.hands if h.handedness == handedness), None)


def parse_message(text: str | bytes) -> HandsMessage:
    """A message's text → HandsMessage, or RefusedMessageError naming what is wrong."""
    if len(text) > MAX_MESSAGE_BYTES:
        raise RefusedMessageError(f"message of {len(text)} bytes (at most {MAX_MESSAGE_BYTES})")
    try:
        raw = json.loads(text, parse_constant=_refuse_constant)
    except RefusedMessageError:
        raise
    except (ValueError, UnicodeDecodeError, RecursionError) as exc:
        raise RefusedMessageError(f"not JSON: {exc}") from None
    if not isinstance(raw, dict):
        raise RefusedMessageError("a message is a JSON object")
    if raw.get("type") != "hands":
        raise RefusedMessageError(f"unknown message type {raw.get('type')!r}")
    seq, t = raw.get("seq"), raw.get("t")
    if not isinstance(seq, int) or isinstance(seq, bool) or seq < 0:
        raise RefusedMessageError(f"seq must be a non-negative integer, not {seq!r}")
    if not isinstance(t, int | float) or isinstance(t, bool) or not math.isfinite(t):
        raise RefusedMessageError(f"t must be a finite number of seconds, not {t!r}")
    hands_raw = raw.get("hands")
    if not isinstance(hands_raw, list) or len(hands_raw) > MAX_HANDS:
        raise RefusedMessageError(f"hands must be a list of at most {MAX_HANDS}")
    hands: list[XrHand] = []
    for item in hands_raw:
        hand = _parse_hand(item)
        if any(h.handedness == hand.handedness for h in hands):
            raise RefusedMessageError(f"two {hand.handedness} hands in one message")
        hands.append(hand)
    return HandsMessage(seq, float(t), tuple(hands))


def _refuse_constant(name: str) -> float:
    raise RefusedMessageError(f"non-finite number {name}")


def _parse_hand(item: object) -> XrHand:
    if not isinstance(item, dict):
        raise RefusedMessageError("a hand is a JSON object")
    handedness = item.get("handedness")
    if handedness not in ("right", "left"):
        raise RefusedMessageError(f"handedness must be 'right' or 'left', not {handedness!r}")
    joints = item.get("joints")
    if not isinstance(joints, list) or len(joints) != NUM_WEBXR_JOINTS:
        count = len(joints) if isinstance(joints, list) else type(joints).__name__
        raise RefusedMessageError(f"a hand needs {NUM_WEBXR_JOINTS} joints, got {count}")
    for joint in joints:
        if (not isinstance(joint, list) or len(joint) != 3
                or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in joint)):
            raise RefusedMessageError(f"a joint is [x, y, z] in metres, not {str(joint)[:40]}")
    array = np.asarray(joints, dtype=float)
    if not np.all(np.isfinite(array)):
        raise RefusedMessageError("non-finite joint coordinate")
    if np.max(np.abs(array)) > MAX_COORDINATE_M:
        raise RefusedMessageError(f"joint coordinate {np.max(np.abs(array)):.3g} m is beyond {MAX_COORDINATE_M} m")
    return XrHand(str(handedness), array)
