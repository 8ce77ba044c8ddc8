"""Which scenes an arm is offered, and that each arm's default scene gives a new operator
something to pick and a place to put it."""

from __future__ import annotations

from pathlib import Path

import pytest

from handteach.robot import scene as scene_module
from handteach.robot.profile import available_robots, load_profile
from handteach.robot.scene import available_scenes, load_scene, scenes_for_robot


@pytest.mark.parametrize("robot", available_robots())
def test_every_arms_default_scene_has_an_object_to_pick_and_a_destination(robot: str) -> None:
    profile = load_profile(robot)
    scene = load_scene(profile.default_scene)
    assert scene.graspables, f"{robot}'s default scene {scene.name} has nothing to pick"
    assert scene.target is not None, f"{robot}'s default scene {scene.name} has no destination"
    assert scene.fits(robot), f"{scene.name} is laid out for {scene.robots}, not {robot}"


@pytest.mark.parametrize("robot", available_robots())
def test_an_arm_is_offered_its_default_scene_first_and_every_scene_that_fits_it(robot: str) -> None:
    profile = load_profile(robot)
    offered = scenes_for_robot(robot, profile.default_scene)
    assert next(iter(offered)) == profile.default_scene
    fitting = {name for name in available_scenes() if load_scene(name).fits(robot)}
    assert set(offered) == fitting | {profile.default_scene}
    # a scene laid out for other arms only is not offered
    for name in set(available_scenes()) - set(offered):
        assert load_scene(name).robots and robot not in load_scene(name).robots


def test_a_scene_names_the_arms_it_fits_or_fits_every_arm(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    (tmp_path / "bench.toml").write_text('name = "bench"\nobjects = []\n')
    (tmp_path / "shelf.toml").write_text('name = "shelf"\nrobots = ["arm-a"]\nobjects = []\n')
    (tmp_path / "broken.toml").write_text('name = "broken"\nrobots = [\n')
    monkeypatch.setattr(scene_module, "scenes_dir", lambda: tmp_path)
    assert list(scenes_for_robot("arm-a", "shelf")) == ["shelf", "bench"]
    assert list(scenes_for_robot("arm-b", "bench")) == ["bench"]
    # an arm's own default is offered even when the scene names other arms; a broken file never is
    assert list(scenes_for_robot("arm-b", "shelf")) == ["shelf", "bench"]
