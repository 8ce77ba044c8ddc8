"""The 3D view's grasp marker is built once and then moved or hidden (it follows a 30 Hz status)."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("pytestqt")


def test_the_grasp_marker_is_moved_and_hidden_not_rebuilt(qtbot) -> None:
    from handteach.gui.robot_view import RobotView

    view = RobotView()
    qtbot.addWidget(view)
    T = np.eye(4)
    T[:3, 3] = [0.2, 0.0, 0.05]
    view.set_grasp(T)
    item = view._grasp_item
    assert item is not None and item.visible()
    T[:3, 3] = [0.25, 0.05, 0.05]
    view.set_grasp(T)
    assert view._grasp_item is item
    assert np.allclose(np.array(item.transform().data()).reshape(4, 4).T[:3, 3], [0.25, 0.05, 0.05])
    view.set_grasp(None)
    assert view._grasp_item is item and not item.visible()
    assert item in view.gl.items
    view.set_grasp(T)
    assert view._grasp_item is item and item.visible()
