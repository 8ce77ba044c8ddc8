"""Sim/ROS parity: one demonstration replayed on the simulated arm directly and through ROS.

Direct: the PyBullet arm on its fast clock. Through ROS: a RosDevice talking over a real
ROS master to the simulated ROS arm (``handteach ros-sim``'s node), on the wall clock. Both
measured trajectories are aligned in time at each command (the k-th move starts at the same
moment on both sides: wall-clock jitter between commands is not the arm's doing) and compared
joint by joint; the gripper events are read from the measured opening.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np

from handteach import __version__
from handteach.devices.base import DeviceError, FloatArray
from handteach.devices.ros.device import RosDevice
from handteach.devices.ros.master import RosMaster
from handteach.devices.ros.sim_arm import RosSimArm
from handteach.devices.sim import SimConfig, SimDevice
from handteach.robot.profile import RobotProfile
from handteach.robot.scene import Scene
from handteach.teach.demonstration import DemoInfo, Demonstration, DemoStep
from handteach.teach.playback import FastSimClock, PlaybackOptions, Player

# free space: contacts with a table would turn tiny timing differences into different motions
FREE_SPACE = Scene("free space", "no objects, no ground", ())
SIM_CONFIG = SimConfig(with_ground=False)


@dataclass(frozen=True)
class ParityResult:
    robot: str
    rms_rad: float
    max_rad: float
    gripper_events_match: bool
    samples: int
    direct_gripper_events: tuple[str, ...]
    ros_gripper_events: tuple[str, ...]
    steps: int
    lag_s: float            # the constant transport lag the alignment took out

    def to_json(self) -> dict[str, object]:
        return {"robot": self.robot, "rms_rad": self.rms_rad, "max_rad": self.max_rad,
                "gripper_events_match": self.gripper_events_match, "samples": self.samples,
                "direct_gripper_events": list(self.direct_gripper_events),
                "ros_gripper_events": list(self.ros_gripper_events), "steps": self.steps, "lag_s": self.lag_s}


def parity_demo(profile: RobotProfile, steps: int = 8, seed: int = 0) -> Demonstration:
    """Random poses around home (within the limits), the gripper closed for the middle third."""
    rng = np.random.default_rng(seed)
    span = 0.25 * (profile.upper_rad - profile.lower_rad)
    low = np.maximum(profile.home_rad - 0.5 * span, profile.lower_rad + 0.05)
    high = np.minimum(profile.home_rad + 0.5 * span, profile.upper_rad - 0.05)
    info = DemoInfo(profile.name, profile.arm_joints, __version__, "1970-01-01T00:00:00Z", source="parity")
    demo_steps = [DemoStep(0.5 * i, rng.uniform(low, high), steps // 3 <= i < 2 * steps // 3) for i in range(steps)]
    return Demonstration(info, demo_steps)


class _LoggedSim(SimDevice):
    """The direct arm, logging its measured state at every slice of time and its command times."""

    def __init__(self, profile: RobotProfile) -> None:
        super().__init__(profile, scene=FREE_SPACE, realtime=False, config=SIM_CONFIG)
        self.samples: list[tuple[float, FloatArray, float]] = []
        self.command_starts_s: list[float] = []

    def advance(self, seconds: float) -> None:
        super().advance(seconds)
        s = self.state()
        self.samples.append((s.time_s, s.q_rad, s.gripper_width_m))

    def move_to(self, q_rad, moving_time_s=2.0, blocking=True):  # type: ignore[no-untyped-def]
        self.command_starts_s.append(self.sim_time_s)
        return super().move_to(q_rad, moving_time_s, blocking)


def gripper_events(profile: RobotProfile, widths: FloatArray) -> tuple[str, ...]:
    """'close'/'open' each time the measured opening crosses the middle of its range."""
    g = profile.gripper
    middle = 0.5 * (g.open_width_m + g.closed_width_m)
    closed = np.asarray(widths) < middle
    events = []
    for previous, now in zip(closed[:-1], closed[1:], strict=True):
        if now != previous:
            events.append("close" if now else "open")
    return tuple(events)


def _align(direct: list[tuple[float, FloatArray, float]], direct_starts: list[float],
           ros: list[tuple[float, FloatArray, float]], ros_starts: list[float],
           max_lag_s: float = 0.03) -> tuple[FloatArray, float]:
    """Differences ROS − direct and the transport lag [s] that best aligns them.

    Time is mapped per command; on top, one constant lag (the streamed setpoints' delay
    through ROS and the servo's one-period hold) is searched within ±max_lag_s.
    """
    best: tuple[float, FloatArray, float] | None = None
    for lag_s in np.arange(-max_lag_s, max_lag_s + 1e-9, 0.001):
        diffs = _diffs(direct, direct_starts, ros, ros_starts, float(lag_s))
        rms = float(np.sqrt(np.mean(diffs**2))) if diffs.size else float("inf")
        if best is None or rms < best[0]:
            best = (rms, diffs, float(lag_s))
    assert best is not None
    return best[1], best[2]


def _diffs(direct: list[tuple[float, FloatArray, float]], direct_starts: list[float],
           ros: list[tuple[float, FloatArray, float]], ros_starts: list[float], lag_s: float) -> FloatArray:
    """Differences ROS − direct at each ROS sample after the first command, time-mapped per command."""
    if len(direct_starts) != len(ros_starts):
        raise RuntimeError(f"the two replays sent {len(direct_starts)} and {len(ros_starts)} commands")
    t_direct = np.array([t for t, _, _ in direct])
    q_direct = np.array([q for _, q, _ in direct])
    diffs = []
    starts = np.asarray(ros_starts)
    for stamp, q, _ in ros:
        k = int(np.searchsorted(starts, stamp, side="right")) - 1
        if k < 0:
            continue
        t = stamp - lag_s - ros_starts[k] + direct_starts[k]
        if k + 1 < len(direct_starts):
            t = min(t, direct_starts[k + 1])   # waiting longer before the next command: the arm is at rest
        if t > t_direct[-1]:
            continue
        expected = np.array([np.interp(t, t_direct, q_direct[:, j]) for j in range(q_direct.shape[1])])
        diffs.append(q - expected)
    return np.array(diffs)


def run_parity(profile: RobotProfile, master_uri: str | None = None, steps: int = 8, seed: int = 0,
               options: PlaybackOptions | None = None) -> ParityResult:
    demo = parity_demo(profile, steps, seed)
    options = options or PlaybackOptions(approach_time_s=2.0, step_time_s=0.6, timing="fixed")
    direct = _LoggedSim(profile)
    direct.connect()
    try:
        result = Player(direct, options, clock=FastSimClock(direct, slice_s=0.005), scene=FREE_SPACE).play(demo)
        if not result.ok:
            raise RuntimeError(f"the direct replay failed: {result.failed}")
    finally:
        direct.disconnect()
    master = RosMaster() if master_uri is None else None
    uri = master.uri if master is not None else master_uri
    try:
        arm = RosSimArm(profile, master_uri=uri, scene=FREE_SPACE, config=SIM_CONFIG)
        arm.start()
        device = RosDevice(profile, master_uri=uri)
        try:
            device.connect()
            device.samples = []
            # the ROS arm stands in free space; parity is itself the comparison with the simulator
            result = Player(device, replace(options, rehearse_on_real_arm=False), scene=FREE_SPACE).play(demo)
            if not result.ok:
                raise DeviceError(f"the replay over ROS failed: {result.failed}")
            time.sleep(0.5)   # the last move's tail
            ros_samples = list(device.samples)
            ros_starts = list(arm.command_starts_s)   # before the hold that disconnecting sends
        finally:
            device.disconnect()
            arm.stop()
    finally:
        if master is not None:
            master.stop()
    # each move's start on the ROS side is when the arm began it (its driver's clock, as measured)
    diffs, lag_s = _align(direct.samples, direct.command_starts_s, ros_samples, ros_starts)
    direct_events = gripper_events(profile, np.array([w for _, _, w in direct.samples]))
    ros_events = gripper_events(profile, np.array([w for _, _, w in ros_samples]))
    return ParityResult(
        robot=profile.name,
        rms_rad=float(np.sqrt(np.mean(diffs**2))) if diffs.size else float("nan"),
        max_rad=float(np.max(np.abs(diffs))) if diffs.size else float("nan"),
        gripper_events_match=bool(direct_events) and direct_events == ros_events,
        samples=int(len(diffs)),
        direct_gripper_events=direct_events, ros_gripper_events=ros_events, steps=len(demo.steps), lag_s=lag_s,
    )
