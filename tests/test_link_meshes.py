"""Link meshes for the 3D view come from the URDF's visual geometry, whatever the mesh format."""

from __future__ import annotations

import re
import shutil
import struct
from pathlib import Path

import numpy as np
import pytest

from handteach.robot.kinematics import RobotModel
from handteach.robot.meshes import load_link_meshes
from handteach.robot.profile import available_robots, load_profile


def write_binary_stl(path: Path, vertices: np.ndarray, faces: np.ndarray) -> None:
    """A binary STL file (80-byte header, triangle count, 50 bytes a triangle)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("wb") as f:
        f.write(b"handteach test mesh".ljust(80, b" "))
        f.write(struct.pack("<I", len(faces)))
        for a, b, c in faces:
            f.write(struct.pack("<3f", 0.0, 0.0, 0.0))
            for v in (vertices[a], vertices[b], vertices[c]):
                f.write(struct.pack("<3f", *v))
            f.write(b"\0\0")


def unit_cube() -> tuple[np.ndarray, np.ndarray]:
    v = np.array([[x, y, z] for x in (-0.5, 0.5) for y in (-0.5, 0.5) for z in (-0.5, 0.5)])
    faces = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                      [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])
    return v, faces


@pytest.mark.parametrize("robot", ["px100", "panda"])
def test_every_link_with_a_visual_has_a_mesh(robot: str) -> None:
    profile = load_profile(robot)
    meshes = load_link_meshes(profile.urdf_path, profile.package_dir)
    names = {m.link for m in meshes}
    assert {"shoulder_link", "upper_arm_link", "forearm_link"} <= names if robot == "px100" else \
        {f"panda_link{i}" for i in range(8)} <= names
    for m in meshes:
        assert len(m.mesh.faces) > 0 and np.all(np.isfinite(m.mesh.vertices_m))
        assert m.mesh.faces.max() < len(m.mesh.vertices_m)
        # a link's mesh sits near the link (nothing flung far off by a wrong frame)
        assert np.max(np.abs(m.mesh.vertices_m)) < 0.3


def test_an_arm_folder_with_stl_meshes_shows(tmp_path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A third arm whose upper arm and forearm are STL files, one by package:// and one by a
    relative path, with a visual origin and a scale: the meshes land where the URDF puts them."""
    robots = tmp_path / "robots"
    folder = robots / "px100_stl"
    shutil.copytree(load_profile("px100").folder, folder)
    profile_text = (folder / "profile.toml").read_text().replace('name = "px100"', 'name = "px100_stl"')
    (folder / "profile.toml").write_text(profile_text)
    v, f = unit_cube()
    write_binary_stl(folder / "meshes" / "upper_arm.stl", v, f)
    write_binary_stl(folder / "meshes" / "forearm.stl", v, f)
    urdf = (folder / "px100.urdf").read_text()

    def replace_visual(text: str, link: str, geometry: str, origin: str) -> str:
        pattern = re.compile(rf'(<link name="{link}">.*?<visual>\s*)<origin[^>]*/>\s*<geometry>.*?</geometry>', re.S)
        new, n = pattern.subn(rf'\g<1><origin {origin}/>\n      <geometry>{geometry}</geometry>', text, count=1)
        assert n == 1, link
        return new

    urdf = replace_visual(urdf, "upper_arm_link",
                          '<mesh filename="package://px100_stl/meshes/upper_arm.stl" scale="0.03 0.04 0.1"/>',
                          'xyz="0.0175 0 0.05" rpy="0 0 0"')
    urdf = replace_visual(urdf, "forearm_link", '<mesh filename="meshes/forearm.stl" scale="0.1 0.02 0.02"/>',
                          'xyz="0.05 0 0" rpy="0 0 0"')
    (folder / "px100.urdf").write_text(urdf)
    reference = RobotModel(load_profile("px100"))
    monkeypatch.setenv("HANDTEACH_ROBOTS_DIR", str(robots))
    assert available_robots() == ["px100_stl"]
    profile = load_profile("px100_stl")

    meshes = {m.link: m.mesh for m in load_link_meshes(profile.urdf_path, profile.package_dir)}
    upper, fore = meshes["upper_arm_link"], meshes["forearm_link"]
    assert len(upper.faces) == 12 and len(fore.faces) == 12
    # box from the scaled unit cube, shifted by the visual origin, in the link frame
    assert np.allclose(upper.vertices_m.min(axis=0), [0.0175 - 0.015, -0.02, 0.0], atol=1e-6)
    assert np.allclose(upper.vertices_m.max(axis=0), [0.0175 + 0.015, 0.02, 0.1], atol=1e-6)
    assert np.allclose(fore.vertices_m.min(axis=0), [0.0, -0.01, -0.01], atol=1e-6)
    # the model still drives: the arm's kinematics are unchanged by the visuals
    model = RobotModel(profile)
    assert np.allclose(model.frame_position(np.zeros(4)), reference.frame_position(np.zeros(4)))


def test_simplified_meshes_keep_their_shape_with_fewer_triangles() -> None:
    from handteach.robot.meshes import VIEW_FACES_PER_LINK, simplified

    profile = load_profile("panda")
    full = {m.link: m.mesh for m in load_link_meshes(profile.urdf_path, profile.package_dir)}
    drawn = {m.link: m.mesh for m in load_link_meshes(profile.urdf_path, profile.package_dir, VIEW_FACES_PER_LINK)}
    assert full.keys() == drawn.keys()
    assert max(len(m.faces) for m in full.values()) > 3 * VIEW_FACES_PER_LINK   # there was something to simplify
    for link, mesh in drawn.items():
        original = full[link]
        assert 0 < len(mesh.faces) <= VIEW_FACES_PER_LINK
        assert mesh.faces.max() < len(mesh.vertices_m)
        # the outline stays: the same bounding box within 5 % of the link's size
        extent_m = float(np.max(np.ptp(original.vertices_m, axis=0)))
        assert np.allclose(mesh.vertices_m.min(axis=0), original.vertices_m.min(axis=0), atol=0.05 * extent_m), link
        assert np.allclose(mesh.vertices_m.max(axis=0), original.vertices_m.max(axis=0), atol=0.05 * extent_m), link
        # every kept vertex lies near the original surface's vertices
        rng = np.random.default_rng(0)
        sample = mesh.vertices_m[rng.choice(len(mesh.vertices_m), min(200, len(mesh.vertices_m)), replace=False)]
        nearest = np.min(np.linalg.norm(sample[:, None, :] - original.vertices_m[None, :, :], axis=2), axis=1)
        assert nearest.max() < 0.01, link
    small = full["panda_link0"] if len(full["panda_link0"].faces) < 10_000 else None
    if small is not None:
        assert simplified(small, 10**9) is small   # under the budget: untouched
