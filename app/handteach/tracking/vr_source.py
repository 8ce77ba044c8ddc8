"""A VR headset's hand tracking as a frame source: ``vr[:PORT][:lan]``.

Each message from the page becomes one frame whose observation is already known (like the
demo hand's), so the tracker passes it on: the operator's right hand if tracked, else the
left. A message without a hand, or the page disconnecting, is a frame without a hand, which
the live loop answers by holding the arm. The frame's capture time is the message's arrival
at the server, so latency reads "arrival → command".
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from handteach.hand.landmarks import HandObservation
from handteach.hand.webxr import VirtualCamera, hand_observation
from handteach.tracking.sources import Frame, FrameSource, SourceError
from handteach.tracking.vr_protocol import HandsMessage
from handteach.tracking.vr_server import DEFAULT_PORT, VrServer, VrServerError

PREFERRED_HANDS = ("right", "left")     # one hand drives the arm: the right one when both are seen


def parse_vr_spec(spec: str) -> tuple[int, bool]:
    """``vr``, ``vr:8765``, ``vr:lan``, ``vr:8765:lan`` → (port, lan)."""
    parts = spec.split(":")
    if parts[0] != "vr" or len(parts) > 3:
        raise SourceError(f"bad VR source '{spec}' (use vr, vr:PORT, or vr:PORT:lan for a headset on the network)")
    port, lan = DEFAULT_PORT, False
    for part in parts[1:]:
        if part == "lan":
            lan = True
        elif part.isdigit() and 0 < int(part) <= 65535:
            port = int(part)
        else:
            raise SourceError(f"bad port '{part}' in '{spec}' (a number from 1 to 65535, e.g. vr:8765)")
    return port, lan


def observation_from_message(message: HandsMessage, arrival_s: float, camera: VirtualCamera,
                             frame_index: int = -1) -> HandObservation | None:
    """The hand that drives the arm, as an observation; None if neither hand is tracked."""
    for handedness in PREFERRED_HANDS:
        hand = message.hand(handedness)
        if hand is not None:
            return hand_observation(hand.joints_m, hand.handedness, arrival_s, camera, frame_index)
    return None


class VrSource(FrameSource):
    provides_landmarks = True

    def __init__(self, port: int = DEFAULT_PORT, lan: bool = False, camera: VirtualCamera | None = None,
                 cert_folder: Path | None = None, render: bool = False) -> None:
        self.camera = camera or VirtualCamera()
        self.server = VrServer(port, lan=lan, cert_folder=cert_folder)
        self.name = f"vr:{port}" + (":lan" if lan else "")
        self.render = render            # True: draw the hand into the preview frame
        self._count = 0
        self._open = False

    @property
    def url(self) -> str:
        return self.server.url

    def open(self) -> None:
        if self._open:
            return
        try:
            self.server.start()
        except VrServerError as exc:
            raise SourceError(str(exc)) from None
        self._open = True
        self._count = 0

    def read(self) -> Frame | None:
        """Wait for the next message (or the headset leaving); None once interrupted or closed."""
        if not self._open:
            raise SourceError(f"{self.name} is not open")
        delivery = self.server.take()
        if delivery is None:
            return None
        observation = None
        if delivery.message is not None:
            observation = observation_from_message(delivery.message, delivery.arrival_s, self.camera, self._count)
        w, h = self.camera.image_size
        image = np.zeros((h, w, 3), dtype=np.uint8)
        if self.render and observation is not None:
            _draw(image, observation)
        frame = Frame(image, delivery.arrival_s, self._count, observation, tracked=True)
        self._count += 1
        return frame

    def interrupt(self) -> None:
        self.server.interrupt()

    def close(self) -> None:
        if self._open:
            self.server.stop()
            self._open = False

    @property
    def is_open(self) -> bool:
        return self._open


def url_qr_png(url: str, scale: int = 4) -> bytes:
    """The URL as a QR code (PNG), for the headset's camera or a phone to open."""
    import io

    import segno

    buffer = io.BytesIO()
    segno.make(url, error="m").save(buffer, kind="png", scale=scale, border=2)
    return buffer.getvalue()


def _draw(image: np.ndarray, observation: HandObservation) -> None:
    import cv2

    from handteach.hand.landmarks import HAND_CONNECTIONS

    points = observation.image_px[:, :2]
    if not np.all(np.isfinite(points)):
        return
    for a, b in HAND_CONNECTIONS:
        pa = tuple(int(v) for v in points[a])
        pb = tuple(int(v) for v in points[b])
        cv2.line(image, pa, pb, (80, 200, 120), 2)
    for p in points:
        cv2.circle(image, (int(p[0]), int(p[1])), 3, (255, 255, 255), -1)
