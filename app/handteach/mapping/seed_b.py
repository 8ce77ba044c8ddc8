"""Seed B's joint-by-joint gesture mapping for the PincherX-100.

centerX → waist, prof (= |P9 − P0|, a depth proxy) → shoulder, centerY → elbow, wrist_angle
fixed, gripper closed while the thumb–index pinch is below a threshold. Every range is linear
and clipped at its ends, so the mapping is invertible inside them: ``features_for_joints``
gives the hand features that produce a joint pose (the demo hand uses it to act out a task).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from handteach.hand.features import HandFeatures, compute_features
from handteach.hand.landmarks import HandObservation
from handteach.mapping.base import ArmCommand, FloatArray
from handteach.mapping.pinch import pinch_state
from handteach.robot.profile import RobotProfile

Range = tuple[float, float]


def _lerp_clipped(x: float, src: Range, dst: Range) -> float:
    t = float(np.clip((x - src[0]) / (src[1] - src[0]), 0.0, 1.0))
    return dst[0] + t * (dst[1] - dst[0])


@dataclass(frozen=True)
class SeedBConfig:
    """Ranges of the Seed-B mapping; defaults are the paper's, for a 640x480 image.

    Each hand range maps linearly onto its joint range (first onto first, last onto last).
    The calibration wizard replaces them with the operator's own reach.
    """

    image_size: tuple[int, int] = (640, 480)   # (width, height) [px] the pixel values are for
    center_x_px: Range = (0.0, 640.0)
    waist_rad: Range = (np.pi, -np.pi)           # hand to the image's left turns the arm left
    prof_px: Range = (60.0, 170.0)
    shoulder_rad: Range = (-1.9, 1.8)            # hand nearer the camera leans the arm forward
    center_y_px: Range = (0.0, 480.0)
    elbow_rad: Range = (1.6, -2.1)               # hand higher in the image raises the forearm
    wrist_angle_rad: float = 0.0                 # Seed B keeps the wrist fixed
    pinch_threshold_px: float = 35.0             # gripper closes below this thumb–index distance
    # The gripper opens again only above threshold * (1 + hysteresis): MediaPipe's fingertips
    # jitter by a few pixels, which would otherwise make the gripper chatter at the threshold.
    pinch_hysteresis: float = 0.25
    # If set, pinch is judged on the size-normalised distance instead (see HandFeatures.pinch_ratio);
    # then the pixel threshold is ignored and the decision holds at any distance.
    pinch_threshold_ratio: float | None = None

    def to_json(self) -> dict[str, object]:
        """The ranges as a JSON object (recordings keep the mapping they were made with)."""
        return {"image_size": list(self.image_size), "center_x_px": list(self.center_x_px),
                "waist_rad": list(self.waist_rad), "prof_px": list(self.prof_px),
                "shoulder_rad": list(self.shoulder_rad), "center_y_px": list(self.center_y_px),
                "elbow_rad": list(self.elbow_rad), "wrist_angle_rad": self.wrist_angle_rad,
                "pinch_threshold_px": self.pinch_threshold_px, "pinch_hysteresis": self.pinch_hysteresis,
                "pinch_threshold_ratio": self.pinch_threshold_ratio}

    def scaled_to(self, image_size: tuple[int, int]) -> SeedBConfig:
        """The same ranges for another resolution: x by width, y by height, lengths by width
        (a camera keeps its horizontal field of view across its modes)."""
        w0, h0 = self.image_size
        w, h = image_size
        if (w, h) == (w0, h0):
            return self
        sx, sy = w / w0, h / h0
        return replace(
            self,
            image_size=(w, h),
            center_x_px=(self.center_x_px[0] * sx, self.center_x_px[1] * sx),
            center_y_px=(self.center_y_px[0] * sy, self.center_y_px[1] * sy),
            prof_px=(self.prof_px[0] * sx, self.prof_px[1] * sx),
            pinch_threshold_px=self.pinch_threshold_px * sx,
        )


class SeedBMapping:
    """The Mapping protocol for Seed B (see handteach.mapping.base)."""

    name = "joint"

    def __init__(self, config: SeedBConfig | None = None, profile: RobotProfile | None = None) -> None:
        self._scaled: dict[tuple[int, int], SeedBConfig] = {}
        self.config = config or SeedBConfig()
        self.profile = profile      # if given, every command is clipped to its limits
        self.gripper_closed = False

    @property
    def config(self) -> SeedBConfig:
        return self._config

    @config.setter
    def config(self, value: SeedBConfig) -> None:
        # a new calibration: the ranges scaled for each resolution are recomputed
        self._config = value
        self._scaled = {}

    def config_for(self, image_size: tuple[int, int]) -> SeedBConfig:
        if image_size not in self._scaled:
            self._scaled[image_size] = self.config.scaled_to(image_size)
        return self._scaled[image_size]

    def reset(self, q_current_rad: FloatArray) -> None:
        # Nothing to forget: the mapping is absolute. The pinch state is kept on purpose: a
        # hold with a cube in the gripper must not open it when the hand returns mid-hysteresis.
        pass

    # -- the mapping itself ---------------------------------------------------------------
    def joints_for_features(self, features: HandFeatures) -> FloatArray:
        c = self.config_for(features.image_size)
        q = np.array([
            _lerp_clipped(float(features.center_px[0]), c.center_x_px, c.waist_rad),
            _lerp_clipped(features.prof_px, c.prof_px, c.shoulder_rad),
            _lerp_clipped(float(features.center_px[1]), c.center_y_px, c.elbow_rad),
            c.wrist_angle_rad,
        ])
        return self.profile.clip(q) if self.profile is not None else q

    def pinch_closed(self, features: HandFeatures) -> bool:
        """Pinch with hysteresis; updates and returns the gripper state."""
        c = self.config_for(features.image_size)
        if c.pinch_threshold_ratio is not None:
            value, threshold = features.pinch_ratio, c.pinch_threshold_ratio
        else:
            value, threshold = features.pinch_px, c.pinch_threshold_px
        self.gripper_closed = pinch_state(self.gripper_closed, value, threshold, threshold * (1.0 + c.pinch_hysteresis))
        return self.gripper_closed

    def map_features(self, features: HandFeatures) -> ArmCommand | None:
        if not features.active:
            return None
        q = self.joints_for_features(features)
        if not np.all(np.isfinite(q)):
            return None
        return ArmCommand(q, self.pinch_closed(features), None, features.capture_time_s)

    def map(self, observation: HandObservation, q_current_rad: FloatArray,
            features: HandFeatures | None = None) -> ArmCommand | None:
        if features is None:
            if not observation.is_valid():
                return None
            features = compute_features(observation)
        return self.map_features(features)

    # -- the inverse ----------------------------------------------------------------------
    def features_for_joints(
        self, q_rad: FloatArray, image_size: tuple[int, int] | None = None
    ) -> tuple[FloatArray, float]:
        """(hand centre [px], prof [px]) that map onto waist, shoulder, elbow of q_rad.

        Joint values outside a range come back as the nearest range end; wrist_angle is not
        driven by the hand and is ignored.
        """
        c = self.config_for(image_size or self.config.image_size)
        q = np.asarray(q_rad, dtype=float)
        x = _lerp_clipped(float(q[0]), c.waist_rad, c.center_x_px)
        prof = _lerp_clipped(float(q[1]), c.shoulder_rad, c.prof_px)
        y = _lerp_clipped(float(q[2]), c.elbow_rad, c.center_y_px)
        return np.array([x, y]), prof
