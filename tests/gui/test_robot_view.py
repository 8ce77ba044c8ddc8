"""The 3D view: drawn on its own thread, only when something moved, at a capped rate; overlays built once."""

from __future__ import annotations

import time

import numpy as np
import pytest

pytest.importorskip("pytestqt")


def _shown_view(qtbot, size=(400, 300)):
    from handteach.gui.robot_view import RobotView

    view = RobotView()
    qtbot.addWidget(view)
    view.resize(*size)
    view.show()
    qtbot.waitExposed(view)
    qtbot.waitUntil(lambda: view.frames_shown > 0, timeout=5000)   # the first frame: the grid
    return view


def _translation(T) -> np.ndarray:
    return np.array(T.data()).reshape(4, 4).T[:3, 3]


def test_the_grasp_marker_is_moved_and_hidden_not_rebuilt(qtbot) -> None:
    view = _shown_view(qtbot)
    renderer = view.renderer
    T = np.eye(4)
    T[:3, 3] = [0.2, 0.0, 0.05]
    view.set_grasp(T)
    qtbot.waitUntil(lambda: renderer._grasp_item is not None and renderer._grasp_item.visible(), timeout=3000)
    item = renderer._grasp_item
    T[:3, 3] = [0.25, 0.05, 0.05]
    view.set_grasp(T)
    qtbot.waitUntil(lambda: np.allclose(_translation(item.transform()), [0.25, 0.05, 0.05]), timeout=3000)
    assert renderer._grasp_item is item
    view.set_grasp(None)
    qtbot.waitUntil(lambda: not item.visible(), timeout=3000)
    assert renderer._grasp_item is item and item in renderer._view.items
    view.set_grasp(T)
    qtbot.waitUntil(lambda: item.visible(), timeout=3000)
    assert renderer._grasp_item is item


def test_an_arm_with_stl_meshes_is_drawn(qtbot, tmp_path, monkeypatch) -> None:
    """The 3D view draws links whose visuals are STL files (read through Pinocchio's visual model)."""
    import shutil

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
    view = _shown_view(qtbot)
    view.set_robot(load_profile("stl_arm"))
    assert "upper_arm_link" in view.link_names
    renderer = view.renderer
    qtbot.waitUntil(lambda: "upper_arm_link" in renderer._links, timeout=5000)
    item = renderer._links["upper_arm_link"]
    assert len(item.opts["meshdata"].faces()) == 4
    assert item.visible() and item in renderer._view.items




def test_the_view_redraws_only_when_something_moved_and_at_a_capped_rate(qtbot) -> None:
    from handteach.gui.robot_view import MAX_REDRAW_HZ
    from handteach.robot.profile import load_profile

    view = _shown_view(qtbot)
    view.set_robot(load_profile("px100"))
    T = np.eye(4)
    view.set_link_poses({name: T for name in view.link_names})
    qtbot.wait(300)
    before = view.renderer.frames_rendered
    # a still arm: the same poses 30 times cost no frame
    for _ in range(30):
        view.set_link_poses({name: T for name in view.link_names})
        qtbot.wait(5)
    qtbot.wait(100)
    still_frames = view.renderer.frames_rendered - before
    # a moving arm updated at 200 Hz for 1 s, ghost too: at most MAX_REDRAW_HZ frames a second
    before = view.renderer.frames_rendered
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
    moving_frames = view.renderer.frames_rendered - before
    assert still_frames == 0
    assert 5 <= moving_frames <= MAX_REDRAW_HZ * 1.1 + 2, f"{moving_frames} frames for {i} updates"


def test_frames_are_drawn_while_the_gui_thread_is_busy(qtbot) -> None:
    """The drawing runs on the view's own thread: a GUI thread blocked for 400 ms does not stop it,
    and the image it then paints shows the arm where it was last put."""
    from PySide6 import QtCore

    from handteach.robot.profile import load_profile

    view = _shown_view(qtbot)
    assert view.renderer.thread() is not QtCore.QCoreApplication.instance().thread()
    view.set_robot(load_profile("px100"))
    qtbot.wait(200)
    empty = _pixels(view.grab_image())
    before = view.renderer.frames_rendered
    for i in range(40):                       # the GUI thread never returns to its event loop
        T = np.eye(4)
        T[1, 3] = 0.002 * i
        view.set_link_poses({name: T for name in view.link_names})
        time.sleep(0.01)
    assert view.renderer.frames_rendered - before >= 3
    qtbot.wait(200)
    with_arm = _pixels(view.grab_image())
    assert with_arm.shape == empty.shape == (300, 400, 3)
    changed = np.any(np.abs(with_arm.astype(int) - empty.astype(int)) > 30, axis=2)
    assert changed.sum() > 500, "the arm is not in the rendered image"


def test_orbiting_with_the_mouse_turns_the_drawn_view(qtbot) -> None:
    from PySide6 import QtCore
    from PySide6.QtTest import QTest

    from handteach.robot.profile import load_profile

    view = _shown_view(qtbot)
    view.set_robot(load_profile("px100"))
    qtbot.wait(200)
    before = _pixels(view.grab_image())
    azimuth = view.camera.opts["azimuth"]
    centre = QtCore.QPoint(200, 150)
    QTest.mousePress(view, QtCore.Qt.MouseButton.LeftButton, QtCore.Qt.KeyboardModifier.NoModifier, centre)
    for dx in range(10, 110, 10):
        QTest.mouseMove(view, centre + QtCore.QPoint(dx, 0))
    QTest.mouseRelease(view, QtCore.Qt.MouseButton.LeftButton, QtCore.Qt.KeyboardModifier.NoModifier,
                       centre + QtCore.QPoint(100, 0))
    assert abs(view.camera.opts["azimuth"] - azimuth) > 20
    qtbot.wait(200)
    assert view.renderer._view.opts["azimuth"] == view.camera.opts["azimuth"]
    after = _pixels(view.grab_image())
    assert np.any(np.abs(after.astype(int) - before.astype(int)) > 30, axis=2).sum() > 500


def _pixels(image) -> np.ndarray:
    from PySide6 import QtGui

    image = image.convertToFormat(QtGui.QImage.Format.Format_RGB888)
    width, height = image.width(), image.height()
    raw = np.frombuffer(image.constBits(), dtype=np.uint8, count=image.bytesPerLine() * height)
    return raw.reshape(height, image.bytesPerLine())[:, : width * 3].reshape(height, width, 3).copy()


def test_the_lean_mesh_drawing_gives_the_pixels_of_pyqtgraphs_own(qtbot, monkeypatch) -> None:
    """The renderer draws its lit meshes itself (fewer interpreter steps than pyqtgraph's item
    paint): the arm in a random pose, its translucent ghost, the scene's objects and the grasp
    sphere come out as pyqtgraph draws them."""
    from pyqtgraph.opengl.GLViewWidget import GLViewMixin

    from handteach.gui import robot_render
    from handteach.robot.kinematics import RobotModel
    from handteach.robot.profile import load_profile
    from handteach.robot.scene import load_scene

    profile = load_profile("px100")
    view = _shown_view(qtbot, size=(420, 320))
    view.set_robot(profile)
    view.set_scene(load_scene(profile.default_scene))
    rng = np.random.default_rng(7)
    model = RobotModel(profile)

    def link_poses(q: np.ndarray) -> dict[str, np.ndarray]:
        return {name: model.frame_pose(q, name) for name in model.frame_names()}

    q = rng.uniform(profile.lower_rad, profile.upper_rad)
    poses = link_poses(q)
    view.set_link_poses(poses)
    view.set_ghost_poses(link_poses(0.5 * q))
    grasp = np.eye(4)
    grasp[:3, 3] = [0.18, 0.0, 0.05]
    view.set_grasp(grasp)
    renderer = view.renderer
    qtbot.waitUntil(lambda: renderer._grasp_item is not None and renderer._grasp_item.visible()
                    and all(g.visible() for g in renderer._ghost.values()), timeout=5000)

    other_poses = link_poses(rng.uniform(profile.lower_rad, profile.upper_rad))

    def frame(link_poses_now: dict[str, np.ndarray]) -> np.ndarray:
        """The image drawn with these poses: the render thread has taken them, and every frame it
        drew since has reached the view (a frame already in flight would show the poses before)."""
        view.set_link_poses(link_poses_now)
        name = next(n for n in renderer._links if n in link_poses_now)
        item = renderer._links[name]
        qtbot.waitUntil(lambda: np.allclose(np.array(item.transform().data()).reshape(4, 4).T,
                                            link_poses_now[name], atol=1e-5), timeout=5000)
        qtbot.wait(150)
        qtbot.waitUntil(lambda: view.frames_shown == renderer.frames_rendered, timeout=5000)
        return _pixels(view.grab_image()).astype(int)

    frame(other_poses)
    lean = frame(poses)
    assert all(type(item) is robot_render._LitMeshItem for item in renderer._links.values())
    monkeypatch.setattr(robot_render._OffscreenView, "drawItemTree", GLViewMixin.drawItemTree)
    frame(other_poses)
    reference = frame(poses)
    assert np.abs(lean - np.asarray(reference)).max() <= 1
    background = np.array(robot_render.BACKGROUND)
    assert (np.abs(reference - background).sum(axis=2) > 30).sum() > 2000, "the arm and scene are drawn"
