"""The grasp mode machine: every transition, on the real PyBullet PX100 and on kinematics alone."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from handteach.devices.sim import SimDevice
from handteach.mapping.retarget.held_object import HeldObject
from handteach.mapping.retarget.retargeter import RetargetConfig, Retargeter
from handteach.robot.kinematics import RobotModel
from handteach.robot.pick_place import pick_and_place_targets, solve_wrist_fixed
from handteach.robot.profile import load_profile
from handteach.robot.scene import Scene, load_scene
from handteach.teach.modes import Mode, ModeMachine


@pytest.fixture(scope="module")
def px100():
    return load_profile("px100")


@pytest.fixture(scope="module")
def seed_b() -> Scene:
    return load_scene("seed_b")


class _Arm:
    """The real sim arm driven pose by pose, with the mode machine updated at 30 Hz."""

    def __init__(self, profile, scene: Scene, machine_factory) -> None:
        self.device = SimDevice(profile, scene=scene)
        self.device.connect()
        self.machine: ModeMachine = machine_factory(self.device)
        self.q = np.asarray(self.device.state().q_rad, dtype=float)
        self.pinch = False
        self.modes: list[Mode] = [self.machine.mode]

    def run(self, seconds: float) -> None:
        for _ in range(max(1, int(round(seconds * 30)))):
            self.device.advance(1.0 / 30.0)
            snap = self.machine.update(self.q, self.pinch, self.device.sim_time_s)
            if snap.mode is not self.modes[-1]:
                self.modes.append(snap.mode)

    def move(self, q, seconds: float = 1.0) -> None:
        self.q = np.asarray(q, dtype=float)
        self.device.move_to(self.q, seconds, blocking=False)
        self.run(seconds + 0.3)

    def set_pinch(self, closed: bool, seconds: float = 0.8) -> None:
        self.pinch = closed
        if closed:
            self.device.close_gripper(blocking=False)
        else:
            self.device.open_gripper(blocking=False)
        self.run(seconds)

    def close(self) -> None:
        self.device.disconnect()


@pytest.fixture()
def arm(px100, seed_b):
    model = RobotModel(px100)
    held: list[HeldObject | None] = []

    class _Retargeter(Retargeter):
        """The real QP, remembering what the mode machine gave its grasp constraint."""

        def set_held_object(self, held_object: HeldObject | None) -> None:
            held.append(held_object)
            super().set_held_object(held_object)

    retargeter = _Retargeter(model, seed_b, RetargetConfig(gripper_clearance_m=0.005))
    a = _Arm(px100, seed_b, lambda device: ModeMachine(model, seed_b, retargeter, device))
    a.held = held  # type: ignore[attr-defined]
    a.retargeter = retargeter  # type: ignore[attr-defined]
    yield a
    a.close()


def _poses(px100, seed_b):
    t = pick_and_place_targets(px100, seed_b)
    return {"pre": t[0].q_rad, "grasp": t[1].q_rad, "lift": t[3].q_rad, "above": t[4].q_rad, "place": t[5].q_rad}


def _cube_pairs_active(retargeter: Retargeter) -> set[str]:
    c = retargeter.collision
    assert c is not None
    return {p.first for k, p in enumerate(c.pairs) if p.second == "cube" and c._active[k]}


def test_pick_and_place_goes_through_every_mode(arm, px100, seed_b) -> None:
    p = _poses(px100, seed_b)
    arm.move(p["pre"], 1.0)
    arm.move(p["grasp"], 1.0)
    assert arm.machine.snapshot().feasible, "F(q) holds with the open fingers around the cube"
    arm.set_pinch(True)
    snap = arm.machine.snapshot()
    assert snap.mode is Mode.TRANSPORT, snap.reason
    assert snap.held_object == "cube"
    held = arm.held[-1]
    assert isinstance(held, HeldObject) and held.name == "cube"
    cube = seed_b.get("cube")
    assert held.mass_kg == cube.mass_kg and held.mu == cube.friction
    # the pads 4 cm apart across the cube, the COM where the sim holds it (EE frame)
    pads = np.array([c.position_m for c in held.contacts])
    assert abs(abs(pads[0, 1] - pads[1, 1]) - 0.04) < 2e-3
    T_ee = arm.machine.robot.frame_pose(arm.device.state().q_rad)
    com_sim = np.linalg.inv(T_ee) @ np.append(arm.device.object_pose("cube")[0], 1.0)
    assert np.allclose(held.com_m, com_sim[:3], atol=2e-3)
    # the constraint is active: a QP step gives a margin, and the mode machine reports it
    arm.retargeter.reset(arm.q)
    arm.retargeter.step()
    margin = arm.retargeter.grasp_margin
    assert margin is not None and 0.0 < margin <= 1.0
    assert arm.machine.update(arm.q, True, arm.device.sim_time_s).grasp_margin == pytest.approx(margin)
    # carried: no arm link keeps its clearance from the cube any more
    assert _cube_pairs_active(arm.retargeter) == set()
    arm.move(p["lift"], 1.0)
    arm.move(p["above"], 1.8)
    arm.move(p["place"], 1.0)
    assert arm.machine.mode is Mode.TRANSPORT
    arm.set_pinch(False, 1.0)
    snap = arm.machine.snapshot()
    assert arm.modes == [Mode.APPROACH, Mode.GRASP, Mode.TRANSPORT, Mode.RELEASE, Mode.APPROACH]
    assert snap.placed_in_target is True, snap.reason
    assert "in the target" in snap.reason
    assert arm.held[-1] is None
    # an obstacle again where it landed, for the arm (the gripper may reach around it)
    landed = arm.device.object_pose("cube")[0]
    assert np.allclose(arm.machine.object_pose("cube")[:3, 3], landed, atol=1e-6)
    assert _cube_pairs_active(arm.retargeter) and not any(
        link.rsplit("_", 1)[0] in arm.retargeter.collision.gripper_links for link in _cube_pairs_active(arm.retargeter))


def test_pinch_away_from_the_cube_grasps_nothing(arm, px100, seed_b) -> None:
    p = _poses(px100, seed_b)
    arm.move(p["pre"], 1.0)
    arm.set_pinch(True)
    snap = arm.machine.snapshot()
    assert snap.mode is Mode.APPROACH and "F(q) = 0 for cube" in snap.reason
    # the pinch held while moving onto the cube is no grasp: it must close there
    arm.move(p["grasp"], 1.0)
    assert arm.machine.mode is Mode.APPROACH


def test_failed_grasp_returns_to_approach_with_a_reason(arm, px100, seed_b) -> None:
    p = _poses(px100, seed_b)
    arm.move(p["pre"], 1.0)
    arm.move(p["grasp"], 1.0)
    # the cube is taken away as the pinch closes: the fingers close on nothing
    arm.pinch = True
    arm.run(1.0 / 30.0)
    assert arm.machine.mode is Mode.GRASP
    arm.device.reset_object("cube", np.array([0.25, -0.05, 0.02]))
    arm.device.close_gripper(blocking=False)
    arm.run(0.8)
    snap = arm.machine.snapshot()
    assert snap.mode is Mode.APPROACH
    assert snap.reason.startswith("grasp failed: 0 finger(s) on cube"), snap.reason
    assert arm.modes == [Mode.APPROACH, Mode.GRASP, Mode.APPROACH]
    assert np.allclose(arm.machine.object_pose("cube")[:3, 3], arm.device.object_pose("cube")[0], atol=1e-6)


def test_drop_in_transport_is_a_failed_grasp(arm, px100, seed_b) -> None:
    p = _poses(px100, seed_b)
    arm.move(p["pre"], 1.0)
    arm.move(p["grasp"], 1.0)
    arm.set_pinch(True)
    arm.move(p["lift"], 1.0)
    assert arm.machine.mode is Mode.TRANSPORT
    arm.device.open_gripper(blocking=False)   # the gripper lets go while the operator still pinches
    arm.move(p["above"], 1.8)
    snap = arm.machine.snapshot()
    assert snap.mode is Mode.APPROACH and snap.reason.startswith("cube dropped"), snap.reason
    assert arm.held[-1] is None


def test_release_outside_the_target(arm, px100, seed_b) -> None:
    p = _poses(px100, seed_b)
    arm.move(p["pre"], 1.0)
    arm.move(p["grasp"], 1.0)
    arm.set_pinch(True)
    arm.move(p["lift"], 1.0)
    arm.set_pinch(False, 1.0)        # let go over the platform: the cube falls back onto it
    snap = arm.machine.snapshot()
    assert arm.modes[-2:] == [Mode.RELEASE, Mode.APPROACH]
    assert snap.placed_in_target is False and "outside the target" in snap.reason
    # and it can be picked again from where it fell
    assert snap.target_object == "cube"


def _two_cube_scene(seed_b: Scene) -> Scene:
    cube = seed_b.get("cube")
    a = dataclasses.replace(cube, name="cube_a", position_m=(0.2, 0.0, 0.02), yaw_rad=0.0)
    b = dataclasses.replace(cube, name="cube_b", position_m=(0.15, 0.12, 0.02), yaw_rad=0.0)
    target = dataclasses.replace(seed_b.get("destination"), position_m=(0.17, -0.15, 0.0))
    return Scene("two_cubes", "", (a, b, target), 0.01)


def test_pick_a_place_a_pick_b_place_b_kinematic(px100, seed_b) -> None:
    """Without a sensor the grasp is rigid: the objects go where the gripper takes them."""
    scene = _two_cube_scene(seed_b)
    model = RobotModel(px100)
    retargeter = Retargeter(model, scene, RetargetConfig(gripper_clearance_m=0.005))
    machine = ModeMachine(model, scene, retargeter)
    q = np.asarray(px100.sleep_rad, dtype=float)
    t = 0.0

    def at(position, pinch: bool, seconds: float = 0.6):
        nonlocal q, t
        q, err = solve_wrist_fixed(model, np.asarray(position, dtype=float), q)
        assert err < 1e-3
        snap = machine.update(q, pinch, t)
        for _ in range(int(seconds * 30)):
            t += 1.0 / 30.0
            snap = machine.update(q, pinch, t)
        return snap

    goals = {"cube_a": np.array([0.17, -0.15, 0.02]), "cube_b": np.array([0.22, -0.15, 0.02])}
    for name, goal in goals.items():
        start = scene.get(name).position_m
        at(np.add(start, [0, 0, 0.06]), False)
        assert at(start, False).target_object == name
        assert at(start, True).mode is Mode.TRANSPORT
        at(np.add(goal, [0, 0, 0.06]), True)
        snap = at(goal, False)
        assert snap.mode is Mode.APPROACH
        assert np.allclose(machine.object_pose(name)[:3, 3], goal, atol=2e-3)
        assert snap.placed_in_target is (name == "cube_a")
    kinds = [(tr.before, tr.after, tr.object_name) for tr in machine.transitions]
    assert kinds == [(Mode.APPROACH, Mode.GRASP, "cube_a"), (Mode.GRASP, Mode.TRANSPORT, "cube_a"),
                     (Mode.TRANSPORT, Mode.RELEASE, "cube_a"), (Mode.RELEASE, Mode.APPROACH, "cube_a"),
                     (Mode.APPROACH, Mode.GRASP, "cube_b"), (Mode.GRASP, Mode.TRANSPORT, "cube_b"),
                     (Mode.TRANSPORT, Mode.RELEASE, "cube_b"), (Mode.RELEASE, Mode.APPROACH, "cube_b")]


ALLOWED = {(Mode.APPROACH, Mode.GRASP), (Mode.GRASP, Mode.TRANSPORT), (Mode.GRASP, Mode.APPROACH),
           (Mode.TRANSPORT, Mode.RELEASE), (Mode.TRANSPORT, Mode.APPROACH), (Mode.RELEASE, Mode.APPROACH)}


@pytest.mark.parametrize("seed", range(5))
def test_fuzzed_steps_only_take_allowed_transitions(px100, seed_b, seed: int) -> None:
    rng = np.random.default_rng(seed)
    model = RobotModel(px100)
    machine = ModeMachine(model, seed_b)
    q_grasp = np.asarray(pick_and_place_targets(px100, seed_b)[1].q_rad, dtype=float)
    pinch = False
    for i in range(400):
        # near the grasp pose half the time, anywhere within the limits otherwise
        q = (q_grasp + rng.normal(0.0, 0.01, 4) if rng.uniform() < 0.5
             else rng.uniform(px100.lower_rad, px100.upper_rad))
        if rng.uniform() < 0.15:
            pinch = not pinch
        machine.update(q, pinch, i / 30.0)
    assert all((tr.before, tr.after) in ALLOWED for tr in machine.transitions)
    with pytest.raises(ValueError, match="4 finite values"):
        machine.update(np.array([0.0, np.nan, 0.0, 0.0]), False, 99.0)


def test_reset_lets_go_of_a_held_object(px100, seed_b) -> None:
    model = RobotModel(px100)
    retargeter = Retargeter(model, seed_b, RetargetConfig(gripper_clearance_m=0.005))
    machine = ModeMachine(model, seed_b, retargeter)
    q_grasp = np.asarray(pick_and_place_targets(px100, seed_b)[1].q_rad, dtype=float)
    machine.update(q_grasp, False, 0.0)
    machine.update(q_grasp, True, 0.1)
    assert machine.update(q_grasp, True, 1.0).mode is Mode.TRANSPORT
    assert not _cube_pairs_active(retargeter)
    machine.reset(2.0)
    snap = machine.snapshot()
    assert snap.mode is Mode.APPROACH and snap.held_object is None
    assert _cube_pairs_active(retargeter) and retargeter.held_object is None


def test_modes_bench_section_grasps_and_reports(capsys: pytest.CaptureFixture[str]) -> None:
    """``handteach bench --only modes``: every case really enters TRANSPORT (it raises otherwise)
    and prints its table."""
    from handteach.cli import main

    assert main(["bench", "--only", "modes", "--quick"]) == 0
    out = capsys.readouterr().out
    assert "grasp mode machine" in out
    rows = [line.split() for line in out.splitlines() if line.strip().startswith(("px100", "panda"))]
    assert [(r[0], r[2]) for r in rows] == [("px100", "none"), ("px100", "sim"), ("panda", "none"),
                                           ("panda", "sim")]
    assert all(float(v) > 0 for r in rows for v in r[3:])


def test_pinch_opened_while_closing_is_a_failed_grasp(px100, seed_b) -> None:
    model = RobotModel(px100)
    machine = ModeMachine(model, seed_b)
    q_grasp = np.asarray(pick_and_place_targets(px100, seed_b)[1].q_rad, dtype=float)
    machine.update(q_grasp, False, 0.0)
    assert machine.update(q_grasp, True, 0.1).mode is Mode.GRASP
    snap = machine.update(q_grasp, False, 0.2)
    assert snap.mode is Mode.APPROACH and snap.reason == "pinch opened before the gripper closed on cube"
