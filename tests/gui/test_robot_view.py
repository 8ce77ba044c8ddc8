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


def test_an_arm_with_stl_meshes_is_drawn(qtbot, tmp_path, monkeypatch) -> None:
    """The 3D view draws links whose visuals are STL files (read through Pinocchio's visual model)."""
    import shutil

    from handteach.gui.robot_view import RobotView
    from handteach.robot.profile import load_profile

    folder = tmp_path / "robots" / "stl_arm"
    shutil.copytree(load_profile("px100").folder, folder)
    (folder / "profile.toml").write_text((folder / "profile.toml").read_text().replace('name = "px100"',
                                                                                       'name = "stl_arm"'))
    # an ASCII STL tetrahedron (the other test writes binary STL)
    corners = ["0 0 0", "1 0 0", "0 1 0", "0 0 1"]
    facets = "".join("facet normal 0 0 0\n outer loop\n" + "".join(f"  vertex {corners[i]}\n" for i in tri)
                     + " endloop\nendfacet\n" for tri in ((0, 2, 1), (0, 1, 3), (0, 3, 2), (1, 2, 3)))
    (folder / "upper.stl").write_text(f"solid upper\n{facets}endsolid upper\n")
    urdf = (folder / "px100.urdf").read_text()
    urdf = urdf.replace('<geometry><box size="0.03 0.04 0.106"/></geometry>',
                        '<geometry><mesh filename="upper.stl" scale="0.03 0.04 0.106"/></geometry>', 1)
    (folder / "px100.urdf").write_text(urdf)
    monkeypatch.setenv("HANDTEACH_ROBOTS_DIR", str(tmp_path / "robots"))
    view = RobotView()
    qtbot.addWidget(view)
    view.set_robot(load_profile("stl_arm"))
    assert "upper_arm_link" in view.link_names
    item = view._links["upper_arm_link"]
    assert len(item.opts["meshdata"].faces()) == 4
    assert item.visible() and item in view.gl.items


def test_the_view_redraws_only_when_something_moved_and_at_a_capped_rate(qtbot) -> None:
    import time

    from handteach.gui.robot_view import MAX_REDRAW_HZ, RobotView
    from handteach.robot.profile import load_profile

    view = RobotView()
    qtbot.addWidget(view)
    view.resize(400, 300)
    view.show()
    qtbot.waitExposed(view)
    view.set_robot(load_profile("px100"))
    painted: list[float] = []
    original = view.gl.paintGL
    view.gl.paintGL = lambda: (painted.append(time.monotonic()), original())
    T = np.eye(4)
    view.set_link_poses({name: T for name in view.link_names})
    qtbot.wait(300)
    painted.clear()
    # a still arm: the same poses 30 times cost no frame
    for _ in range(30):
        view.set_link_poses({name: T for name in view.link_names})
        qtbot.wait(5)
    view.set_link_poses({name: T for name in view.link_names})
    qtbot.wait(100)
    still_frames = len(painted)
    # a moving arm updated at 200 Hz for 1 s, ghost too: at most MAX_REDRAW_HZ frames a second
    painted.clear()
    start = time.monotonic()
    i = 0
    while time.monotonic() - start < 1.0:
        i += 1
        T = np.eye(4)
        T[0, 3] = 1e-3 * i
        view.set_link_poses({name: T for name in view.link_names})
        view.set_ghost_poses({name: T for name in view.link_names})
        qtbot.wait(5)
    qtbot.wait(100)
    assert still_frames <= 1
    assert 5 <= len(painted) <= MAX_REDRAW_HZ * 1.1 + 2, f"{len(painted)} frames for {i} updates"
