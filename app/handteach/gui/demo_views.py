"""What the window shows of a demonstration besides its steps: the end-effector path for the 3D
view, the panel's figures, the pose under the review cursor. Forward kinematics of every step is
no GUI work: this runs on the control worker's thread."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from handteach.robot.kinematics import RobotModel
    from handteach.teach.demo_figures import DemoFigures
    from handteach.teach.demonstration import Demonstration

FloatArray = NDArray[np.float64]


class DemoViews:
    """One kinematic model of the recording's arm (made on first use, kept while the arm is the same)."""

    def __init__(self) -> None:
        self._model: RobotModel | None = None

    def forget_model(self) -> None:
        """A new arm was connected: the next view makes its model afresh."""
        self._model = None

    def _model_of(self, robot: str) -> RobotModel:
        from handteach.robot.kinematics import RobotModel
        from handteach.robot.profile import load_profile

        if self._model is None or self._model.profile.name != robot:
            self._model = RobotModel(load_profile(robot))
        return self._model

    def ee_path(self, demo: Demonstration) -> FloatArray | None:
        """The gripper's path, (n, 3) in the base frame; None for an arm without a model."""
        if not demo.steps:
            return None
        try:
            model = self._model_of(demo.info.robot)
            return np.array([model.frame_position(s.q_rad) for s in demo.steps])
        except Exception:
            return None  # a demonstration of an unknown arm has no path to draw

    def figures(self, name: str, demo: Demonstration) -> DemoFigures | None:
        """The panel's figures (after ee_path, which makes the model)."""
        from handteach.robot.scene import load_scene
        from handteach.teach.demo_figures import compute_figures

        model = self._model
        if model is None:
            return None   # ee_path could not make a model of this arm
        try:
            scene_name = demo.info.scene or model.profile.default_scene
            try:
                scene = load_scene(scene_name)
            except (FileNotFoundError, ValueError):
                scene = None
            return compute_figures(name, demo, model, scene)
        except Exception:
            return None

    def pose_at(self, demo: Demonstration, index: int) -> dict[str, FloatArray] | None:
        """Every link's T_link_to_base at step index (the ghost under the review cursor)."""
        if not 0 <= index < len(demo.steps):
            return None
        try:
            model = self._model_of(demo.info.robot)
            q = demo.steps[index].q_rad
            return {n: model.frame_pose(q, n) for n in model.frame_names()}
        except Exception:
            return None   # a recording of an unknown arm has no pose to show
