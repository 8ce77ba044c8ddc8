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
