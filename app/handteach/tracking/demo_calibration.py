"""A calibration acted out by the demo hand, frame by frame on its own clock (no camera, no
wall clock): every prompt of :class:`CaptureSequence`, the joint prompts at their picture
places and the hand-space prompts with the wrist where :func:`demo_hand_space` maps the
gripper. The benchmark and the tests check the fits against that known transform."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from handteach.mapping.calibration import CalibrationResult, fit_calibration
from handteach.mapping.calibration_capture import CaptureSequence
from handteach.mapping.workspace import WorkspaceTransform
from handteach.robot.profile import RobotProfile
from handteach.tracking.demo_hand import demo_hand_space, demo_place
from handteach.tracking.sources import DemoSource


@dataclass(frozen=True)
class HandSpaceError:
    """A fitted camera → workspace transform against the true one."""

    position_mm: float        # worst |fitted - true| over the wrist places of the hand-space prompts
    rotation_deg: float
    scale_pct: float


def run_demo_calibration(profile: RobotProfile, hold_s: float = 1.0, move_s: float = 0.8,
                         max_frames: int = 20000) -> tuple[CaptureSequence, CalibrationResult]:
    """Every prompt captured from the demo hand, then both fits."""
    sequence = CaptureSequence(profile, hold_s=hold_s)
    source = DemoSource(paced=False, render=False)
    source.open()
    try:
        prompted = -1
        for _ in range(max_frames):
            prompt = sequence.current_prompt
            if prompt is None:
                break
            if sequence.index != prompted:
                prompted = sequence.index
                center, prof, flat = demo_place(prompt, profile, source.image_size)
                source.direct(center, prof, move_s=move_s, flat=flat)
            frame = source.read()
            if frame is None:
                break
            sequence.feed(frame.observation, frame.index / float(source.fps or 30.0))
    finally:
        source.close()
    if not sequence.complete:
        raise RuntimeError(f"the demo hand was captured at {sequence.index} of {len(sequence.prompts)} prompts")
    return sequence, fit_calibration(sequence.points, profile)


def hand_space_error(fitted: WorkspaceTransform, truth: WorkspaceTransform, wrists_cam_m: np.ndarray
                     ) -> HandSpaceError:
    cos = (np.trace(fitted.R_cam_to_base.T @ truth.R_cam_to_base) - 1.0) / 2.0
    worst_m = float(np.max(np.linalg.norm(fitted.apply(wrists_cam_m) - truth.apply(wrists_cam_m), axis=1)))
    return HandSpaceError(1000.0 * worst_m, math.degrees(math.acos(float(np.clip(cos, -1.0, 1.0)))),
                          100.0 * (fitted.scale / truth.scale - 1.0))


def demo_hand_space_error(profile: RobotProfile) -> HandSpaceError | None:
    """Calibrate with the demo hand and compare the Cartesian fit with the demo hand's own
    hand space (None: the fit was refused)."""
    sequence, result = run_demo_calibration(profile)
    if result.cartesian is None:
        return None
    wrists = np.array([p.wrist_cam_m for p in sequence.points if p.prompt.hand_space and p.wrist_cam_m is not None])
    return hand_space_error(result.cartesian.transform, demo_hand_space(profile), wrists)
