"""Demonstration files: save and reopen, damaged and foreign files, a full disk, the library."""

from __future__ import annotations

import errno
import io
import random
import time
from pathlib import Path

import numpy as np
import pytest

from handteach.hand.landmarks import NUM_LANDMARKS, HandObservation
from handteach.robot.profile import load_profile
from handteach.teach.demonstration import DemoInfo, Demonstration, DemoStep, RecordedObservation
from handteach.teach.store import (
    DemoFileError,
    DemoLibrary,
    DemoWriter,
    read_demonstration,
    write_demonstration,
)

JOINTS = ("waist", "shoulder", "elbow", "wrist_angle")


def _info() -> DemoInfo:
    return DemoInfo("px100", JOINTS, "0.1.0", "2026-12-12T10:00:00+00:00", source="demo",
                    mapping={"name": "joint", "pinch_threshold_px": 35.0}, calibration={"scale": 1.5})


def _demo(n_steps: int = 60, with_observations: bool = True, seed: int = 1) -> Demonstration:
    rng = np.random.default_rng(seed)
    demo = Demonstration(_info())
    for i in range(n_steps):
        demo.append(DemoStep(i / 30.0, rng.uniform(-1, 1, 4), 20 <= i < 40))
        if with_observations:
            obs = HandObservation(rng.uniform(0, 480, (NUM_LANDMARKS, 3)), rng.uniform(-0.1, 0.1, (NUM_LANDMARKS, 3)),
                                  "Right", 0.97, 100.0 + i / 30.0, (640, 480), i)
            demo.observations.append(RecordedObservation(i / 30.0, obs))
    return demo


def _same_steps(a: list[DemoStep], b: list[DemoStep]) -> bool:
    return len(a) == len(b) and all(
        x.t_s == y.t_s and x.gripper_closed == y.gripper_closed and np.array_equal(x.q_rad, y.q_rad)
        for x, y in zip(a, b, strict=True))


def test_save_and_reopen(tmp_path: Path) -> None:
    demo = _demo()
    path = write_demonstration(tmp_path / "a.mcap", demo)
    back = read_demonstration(path)
    assert not back.recovered and back.damage is None
    assert back.info == demo.info
    assert _same_steps(back.steps, demo.steps)
    assert back.gripper_events == 2 and back.duration_s == pytest.approx(59 / 30)
    assert len(back.observations) == len(demo.observations)
    np.testing.assert_allclose(back.observations[7].observation.image_px, demo.observations[7].observation.image_px,
                               atol=1e-3)
    assert back.observations[7].observation.frame_index == 7


def test_a_recording_never_overwrites(tmp_path: Path) -> None:
    path = write_demonstration(tmp_path / "a.mcap", _demo(5))
    before = path.read_bytes()
    with pytest.raises(FileExistsError):
        write_demonstration(path, _demo(9))
    assert path.read_bytes() == before
    library = DemoLibrary(tmp_path)
    fresh = [library.create_writer(_info(), stem="a") for _ in range(3)]
    for w in fresh:
        w.add_step(DemoStep(0.0, np.zeros(4), False))
        assert w.close() is None
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a-2.mcap", "a-3.mcap", "a-4.mcap", "a.mcap"]
    assert path.read_bytes() == before


def test_a_file_without_summary_is_recovered(tmp_path: Path) -> None:
    """What a killed writer leaves: every record up to the last flush, no data end, no footer."""
    demo = _demo(40, with_observations=False)
    writer = DemoWriter(tmp_path / "live.mcap", demo.info, flush_interval_s=0.05)
    for step in demo.steps:
        writer.add_step(step)
    deadline = time.monotonic() + 5.0
    while writer.steps_written < 40 and time.monotonic() < deadline:
        time.sleep(0.01)
    time.sleep(0.2)                      # past the next flush
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(writer.path.read_bytes())
    writer.close()
    full = writer.path.read_bytes()
    assert len(full) > cut.stat().st_size, "the copy lacks the end of the file"
    back = read_demonstration(cut)
    assert back.recovered and "summary" in (back.damage or "")
    assert _same_steps(back.steps, demo.steps)


def test_a_live_writer_file_is_readable_before_close(tmp_path: Path) -> None:
    """The writer flushes within its interval: what a SIGKILL would leave is on disk."""
    writer = DemoWriter(tmp_path / "live.mcap", _info(), flush_interval_s=0.2)
    for i in range(30):
        writer.add_step(DemoStep(i / 30, np.full(4, 0.01 * i), False))
    deadline = time.monotonic() + 5.0
    back = None
    while time.monotonic() < deadline:
        try:
            back = read_demonstration(writer.path)
            if len(back.steps) == 30:
                break
        except DemoFileError:
            pass
        time.sleep(0.05)
    assert back is not None and len(back.steps) == 30 and back.recovered
    assert writer.close() is None
    assert not read_demonstration(writer.path).recovered


def test_200_damaged_copies_give_an_error_or_a_prefix(tmp_path: Path) -> None:
    demo = _demo(60)
    data = write_demonstration(tmp_path / "orig.mcap", demo).read_bytes()
    rng = random.Random(4)
    errors = shorter = same = 0
    for k in range(200):
        damaged = bytearray(data)
        if k % 2 == 0:
            damaged = damaged[: rng.randrange(0, len(data))]
        else:
            for _ in range(rng.randint(1, 3)):
                i = rng.randrange(len(damaged))
                damaged[i] ^= 1 << rng.randrange(8)
        path = tmp_path / f"copy{k}.mcap"
        path.write_bytes(bytes(damaged))
        try:
            back = read_demonstration(path)
        except DemoFileError as exc:
            assert str(exc).startswith(path.name) and len(str(exc)) > len(path.name) + 5
            errors += 1
            continue
        # a usable demonstration: the recording's first steps, exactly
        assert 0 < len(back.steps) <= len(demo.steps)
        assert _same_steps(back.steps, demo.steps[: len(back.steps)])
        assert back.info == demo.info
        if len(back.steps) < len(demo.steps):
            assert back.recovered and back.damage
            shorter += 1
        else:
            same += 1
    assert errors > 0 and shorter > 0, "the damage should hit both headers and steps"
    assert errors + shorter + same == 200


@pytest.mark.parametrize("content, expected", [
    (b"", "not an MCAP file"),
    (b"hello, this is a text file\n" * 20, "not an MCAP file"),
    (b"\x89MCAP0\r\n", "damaged before its recording info"),
])
def test_foreign_and_empty_files(tmp_path: Path, content: bytes, expected: str) -> None:
    path = tmp_path / "x.mcap"
    path.write_bytes(content)
    with pytest.raises(DemoFileError, match=expected):
        read_demonstration(path)


def test_an_mcap_file_from_another_program_is_refused(tmp_path: Path) -> None:
    from mcap.writer import Writer

    path = tmp_path / "ros.mcap"
    with path.open("wb") as f:
        writer = Writer(f)
        writer.start(profile="ros1", library="someone else")
        schema = writer.register_schema("std_msgs/String", "ros1msg", b"string data")
        channel = writer.register_channel("/chatter", "ros1", schema)
        writer.add_message(channel, log_time=0, data=b"\x05\x00\x00\x00hello", publish_time=0)
        writer.finish()
    with pytest.raises(DemoFileError, match="not a handteach demonstration"):
        read_demonstration(path)
    with pytest.raises(DemoFileError, match="no such file"):
        read_demonstration(tmp_path / "missing.mcap")


class FullDisk(io.BufferedIOBase):
    """A file that accepts a number of bytes, then fails like a full disk."""

    def __init__(self, capacity: int) -> None:
        self.capacity = capacity
        self.data = bytearray()

    def writable(self) -> bool:
        return True

    def write(self, b) -> int:  # type: ignore[override]  # noqa: D401
        if len(self.data) + len(b) > self.capacity:
            raise OSError(errno.ENOSPC, "No space left on device")
        self.data.extend(b)
        return len(b)


def test_a_full_disk_stops_the_recording_and_leaves_live_control_alone(tmp_path: Path) -> None:
    from handteach.devices.null import NullDevice
    from handteach.mapping.seed_b import SeedBMapping
    from handteach.teach.live import LiveController
    from handteach.teach.machine import TeachMachine, TeachState
    from handteach.tracking.demo_hand import DemoHand

    profile = load_profile("px100")
    disk = FullDisk(capacity=6000)
    t_now = 0.0
    errors: list[str] = []

    def make_recorder(info, on_error):
        def report(message: str) -> None:
            errors.append(message)
            on_error(message)
        # unbuffered: every record hits the "disk" at once, so it fills mid-recording
        return DemoWriter(tmp_path / "full.mcap", info, on_error=report, open_file=lambda p: disk)

    teach = TeachMachine(lambda: DemoInfo("px100", profile.arm_joints, "t", "now"), make_recorder)
    device = NullDevice(profile)
    device.connect()
    controller = LiveController(device, SeedBMapping(profile=profile), clock=lambda: t_now)
    controller.add_observer(teach.on_command)
    hand = DemoHand()
    assert teach.press("R").accepted
    sent_after_failure = 0
    for i in range(int(hand.duration_s * 30)):
        t_now = i / 30
        obs = hand.observation_at(t_now, t_now, i)
        result = controller.step(obs)
        if errors and result.status == "sent":
            sent_after_failure += 1
        time.sleep(0.001 if i % 10 else 0.02)   # give the writer thread its turn
    assert errors and "disk full" in errors[0]
    assert teach.state is TeachState.IDLE
    assert "disk full" in teach.snapshot().message
    assert teach.selected is not None and len(teach.selected.steps) > 0, "the steps so far are kept"
    assert sent_after_failure > 50, "the arm kept following the hand after the disk filled"
    assert controller.stats.observer_errors == 0
    # what reached the disk before it filled is a readable demonstration
    partial = tmp_path / "partial.mcap"
    partial.write_bytes(bytes(disk.data))
    back = read_demonstration(partial)
    assert back.recovered and 0 < len(back.steps) <= len(teach.selected.steps)


def test_library_list_show_rename_delete(tmp_path: Path) -> None:
    library = DemoLibrary(tmp_path / "lib")
    assert library.entries() == []
    for n in (3, 5):
        w = library.create_writer(_info(), stem=f"demo{n}")
        for i in range(n):
            w.add_step(DemoStep(i * 0.5, np.zeros(4), False))
        w.close()
    (tmp_path / "lib" / "broken.mcap").write_bytes(b"garbage")
    entries = {e.name: e for e in library.entries()}
    assert set(entries) == {"demo3", "demo5", "broken"}
    assert entries["demo5"].steps == 5 and entries["demo5"].duration_s == pytest.approx(2.0)
    assert entries["broken"].steps is None and "not an MCAP file" in (entries["broken"].error or "")
    library.rename("demo3", "three")
    assert library.load("three").steps[-1].t_s == pytest.approx(1.0)
    with pytest.raises(DemoFileError, match="exists already"):
        library.rename("three", "demo5")
    with pytest.raises(DemoFileError, match="not a usable name"):
        library.rename("three", "../escape")
    library.delete("three")
    assert library.names() == ["broken", "demo5"]
    with pytest.raises(DemoFileError, match="no demonstration"):
        library.delete("three")


def test_the_demos_command(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    import json

    from handteach.cli import main
    from handteach.teach.store import default_library_dir

    write_demonstration(default_library_dir() / "pick.mcap", _demo(12))
    assert main(["demos", "list"]) == 0
    assert "pick" in capsys.readouterr().out
    assert main(["demos", "show", "pick", "--json"]) == 0
    shown = json.loads(capsys.readouterr().out)
    assert shown["steps"] == 12 and shown["robot"] == "px100"
    assert shown["duration_s"] == pytest.approx(11 / 30)
    assert main(["demos", "rename", "pick", "place"]) == 0
    assert main(["demos", "show", "pick"]) == 2
    assert "no demonstration" in capsys.readouterr().err
    assert main(["demos", "delete", "place"]) == 0
    assert main(["demos", "list", "--json"]) == 0
    out = capsys.readouterr().out
    assert "deleted place" in out and json.loads(out[out.index("["):]) == []
