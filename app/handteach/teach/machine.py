"""The teach state machine: record (R), play (P), loop (L), stop — Seed B's three keys.

States: IDLE, RECORDING, PLAYING (whose first phase is the approach to the first pose).
Every key is defined in every state; a key that makes no sense is ignored and the reason
is returned and shown (``TeachSnapshot.message``). The machine knows no Qt: the GUI calls
``press`` from its key handlers and subscribes to snapshots; the console does the same.

While RECORDING, the live loop's observers feed ``on_command`` (every command sent while
the activation pose is held) and ``on_observation`` (every hand seen); each command becomes
a step, written to disk on the recorder's own thread. Playback runs on a worker thread
(or inline, for the simulator's fast clock) and is stopped at once by P or stop.

Wiring (as ``handteach record`` does it; a window does the same from its key handlers)::

    library = DemoLibrary()
    teach = TeachMachine(make_info, lambda info, on_error: library.create_writer(info, on_error=on_error),
                         player=Player(device))
    controller.add_observer(teach.on_command)       # LiveController: every command sent
    controller.add_state_observer(teach.on_state_seen)  # ... and when the joints showed it
    # per observation: teach.on_observation(obs); controller.step(obs)
    teach.add_listener(show)                        # gets a TeachSnapshot after every change
    teach.press("R")  # or "P", "L", "stop"

Listeners run on whichever thread made the change (key handler, live loop, writer or
playback thread); a Qt window forwards them through a queued signal.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass
from enum import Enum
from pathlib import Path
from typing import Protocol

import numpy as np

from handteach.devices.cameras.base import CameraFrame
from handteach.hand.landmarks import HandObservation
from handteach.mapping.base import FloatArray
from handteach.teach.camera_record import CameraTrack
from handteach.teach.demonstration import DemoInfo, Demonstration, DemoStep, RecordedObservation
from handteach.teach.latency import StateSeen
from handteach.teach.playback import PlaybackEvent, PlaybackResult, Player
from handteach.teach.step_probe import StepContext, StepProbe


class TeachState(Enum):
    IDLE = "idle"
    RECORDING = "recording"
    PLAYING = "playing"


class Key(Enum):
    RECORD = "R"
    PLAY = "P"
    LOOP = "L"
    STOP = "stop"      # Space / Esc in the GUI


KEY_NAMES = {"r": Key.RECORD, "p": Key.PLAY, "l": Key.LOOP, "stop": Key.STOP, "space": Key.STOP,
             "esc": Key.STOP, "escape": Key.STOP, " ": Key.STOP}


@dataclass(frozen=True)
class TeachSnapshot:
    """What the overlay and the console show."""

    state: TeachState
    phase: str | None              # PLAYING: "approach" or "steps"; None otherwise
    steps_recorded: int            # of the recording in progress, else of the selected demonstration
    loop: bool
    selected: str | None           # name of the demonstration P would play
    cycle: int                     # PLAYING: cycles completed
    message: str                   # the last thing that happened, or why a key was ignored
    grasp_mode: str | None = None  # PLAYING: the recorded grasp mode the replay is in

    def overlay_text(self) -> str:
        state = self.state.value.capitalize()
        if self.state is TeachState.PLAYING and self.phase == "approach":
            state += " (approach)"
        return f"{state} | steps: {self.steps_recorded} | loop: {'on' if self.loop else 'off'}"


@dataclass(frozen=True)
class KeyResult:
    key: Key
    accepted: bool
    reason: str


class CommandLike(Protocol):
    """What a step is made of: an ArmCommand, or the live loop's CommandEvent (what was sent)."""

    @property
    def q_rad(self) -> FloatArray: ...

    @property
    def gripper_closed(self) -> bool: ...

    @property
    def capture_time_s(self) -> float: ...


class Recorder(Protocol):
    """Where steps go while recording (a DemoWriter, or anything with these methods)."""

    path: Path

    def add_step(self, step: DemoStep) -> None: ...

    def add_observation(self, record: RecordedObservation) -> None: ...

    def close(self, wait: bool = True, timeout_s: float = 10.0) -> str | None: ...


# the grasp mode and margin to store with each step (the mode machine's snapshot), or None
ModeSource = Callable[[], "tuple[str | None, float | None]"]
# make_recorder(info, on_error) -> Recorder; raises OSError/DemoFileError when no file can be made
RecorderFactory = Callable[[DemoInfo, Callable[[str], None]], Recorder]
Spawn = Callable[[Callable[[], None]], None]


def spawn_thread(fn: Callable[[], None]) -> None:
    threading.Thread(target=fn, name="teach-playback", daemon=True).start()


class TeachMachine:
    """IDLE / RECORDING / PLAYING. Thread-safe: keys, live-loop observers and the playback
    thread may call in from different threads."""

    def __init__(
        self,
        make_info: Callable[[], DemoInfo],
        make_recorder: RecorderFactory | None = None,
        player: Player | None = None,
        spawn: Spawn = spawn_thread,
        keep_observations: bool = True,
        probe: StepProbe | None = None,
        mode_source: ModeSource | None = None,
    ) -> None:
        self._make_info = make_info
        self.probe = probe          # measured state + object poses beside each step; None: commands only
        self.mode_source = mode_source
        self._make_recorder = make_recorder
        self.player = player
        self._spawn = spawn
        self._keep_observations = keep_observations
        self._lock = threading.RLock()
        self._listeners: list[Callable[[TeachSnapshot], None]] = []
        self._state = TeachState.IDLE
        self._phase: str | None = None
        self._grasp_mode: str | None = None
        self._loop = False
        self._cycle = 0
        self._message = "ready: R records, P plays, L loops"
        self._recording: Demonstration | None = None
        self._recorder: Recorder | None = None
        self._t0_s: float | None = None
        self._step_of_command: dict[int, int] = {}   # live command seq → its step in the recording
        self._selected: Demonstration | None = None
        self._selected_name: str | None = None
        self.last_path: Path | None = None
        self._last_recorder: Recorder | None = None
        self.last_result: PlaybackResult | None = None
        self._active_player: Player | None = None    # the player of the last replay (it may be self.player)
        self.played: Demonstration | None = None     # what the last replay played (an adapted copy, or the selection)
        self._playback_done = threading.Event()
        self._playback_done.set()
        self._playback_id = 0

    # -- observation -----------------------------------------------------------------------
    def add_listener(self, listener: Callable[[TeachSnapshot], None]) -> Callable[[], None]:
        """Called with a snapshot after every change (from the thread that made it)."""
        with self._lock:
            self._listeners.append(listener)
        return lambda: self._listeners.remove(listener) if listener in self._listeners else None

    def snapshot(self) -> TeachSnapshot:
        with self._lock:
            if self._recording is not None:
                steps = len(self._recording.steps)
            else:
                steps = len(self._selected.steps) if self._selected is not None else 0
            return TeachSnapshot(self._state, self._phase, steps, self._loop, self._selected_name,
                                 self._cycle, self._message,
                                 self._grasp_mode if self._state is TeachState.PLAYING else None)

    @property
    def state(self) -> TeachState:
        return self._state

    @property
    def loop(self) -> bool:
        return self._loop

    @property
    def selected(self) -> Demonstration | None:
        return self._selected

    def _notify(self) -> None:
        snap = self.snapshot()
        for listener in list(self._listeners):
            try:
                listener(snap)
            except Exception:
                pass  # a broken view must not break teaching

    # -- selection -----------------------------------------------------------------------
    def select(self, demo: Demonstration | None, name: str | None = None) -> KeyResult:
        """Choose what P plays (the GUI's demonstrations panel)."""
        with self._lock:
            if self._state is not TeachState.IDLE:
                return self._ignored(Key.PLAY, f"cannot change the demonstration while {self._state.value}")
            self._selected = demo
            self._selected_name = name if demo is not None else None
            self._message = f"selected {name}" if demo is not None else "no demonstration selected"
        self._notify()
        return KeyResult(Key.PLAY, True, self._message)

    # -- keys ------------------------------------------------------------------------------
    def press(self, key: Key | str) -> KeyResult:
        if isinstance(key, str):
            parsed = KEY_NAMES.get(key.lower())
            if parsed is None:
                return KeyResult(Key.STOP, False, f"unknown key '{key}'")
            key = parsed
        if key is Key.RECORD:
            return self._key_record()
        if key is Key.PLAY:
            return self._key_play()
        if key is Key.LOOP:
            return self._key_loop()
        return self._key_stop()

    def _ignored(self, key: Key, reason: str) -> KeyResult:
        self._message = f"{key.value} ignored: {reason}"
        return KeyResult(key, False, self._message)

    def _accepted(self, key: Key, message: str) -> KeyResult:
        self._message = message
        return KeyResult(key, True, message)

    def _key_record(self) -> KeyResult:
        with self._lock:
            if self._state is TeachState.PLAYING:
                result = self._ignored(Key.RECORD, "stop the playback first (P or Esc)")
            elif self._state is TeachState.RECORDING:
                result = self._finish_recording(Key.RECORD)
            else:
                result = self._start_recording()
        self._notify()
        return result

    def _key_play(self) -> KeyResult:
        return self.play()

    def play(self, demo: Demonstration | None = None, player: Player | None = None, note: str = "") -> KeyResult:
        """P. From IDLE a replay may play another demonstration on another player than the selected
        one on ``self.player`` (the selection adapted to where the objects are now, on a player in
        the scene as it stands); the selection stays. note: how it plays, for the message."""
        run: Callable[[], None] | None = None
        with self._lock:
            player = player or self.player
            if self._state is TeachState.RECORDING:
                result = self._ignored(Key.PLAY, "recording; press R to stop it first")
            elif self._state is TeachState.PLAYING:
                result = self._stop_playback(Key.PLAY)
            elif self._selected is None or not self._selected.steps:
                result = self._ignored(Key.PLAY, "nothing recorded yet (R records)")
            elif player is None:
                result = self._ignored(Key.PLAY, "no arm connected")
            elif player.playing or (self._active_player is not None and self._active_player.playing):
                result = self._ignored(Key.PLAY, "the last playback is still stopping; press P again")
            else:
                result, run = self._start_playback(demo or self._selected, player, note)
        self._notify()
        if run is not None:
            self._spawn(run)   # outside the lock: an inline run must not block stop()
        return result

    def _key_loop(self) -> KeyResult:
        with self._lock:
            self._loop = not self._loop
            when = " (from the end of this cycle)" if self._state is TeachState.PLAYING else ""
            result = self._accepted(Key.LOOP, f"loop {'on' if self._loop else 'off'}{when}")
        self._notify()
        return result

    def _key_stop(self) -> KeyResult:
        with self._lock:
            if self._state is TeachState.PLAYING:
                result = self._stop_playback(Key.STOP)
            elif self._state is TeachState.RECORDING:
                result = self._finish_recording(Key.STOP)
            else:
                result = self._ignored(Key.STOP, "nothing to stop")
        self._notify()
        return result

    # -- recording -------------------------------------------------------------------------
    def _start_recording(self) -> KeyResult:
        info = self._make_info()
        recorder: Recorder | None = None
        if self._make_recorder is not None:
            try:
                recorder = self._make_recorder(info, self._recorder_failed)
            except Exception as exc:  # no file: say so, stay idle, live control goes on
                return self._ignored(Key.RECORD, f"cannot start a recording file: {exc}")
        self._recording = Demonstration(info)
        if recorder is not None:
            self._recording.source_path = recorder.path     # where its camera frames are read back from
        self._recorder = recorder
        self._t0_s = None
        self._step_of_command = {}
        self._state = TeachState.RECORDING
        where = f" to {recorder.path.name}" if recorder is not None else ""
        return self._accepted(Key.RECORD, f"recording{where}: steps are added while the hand is active")

    def _finish_recording(self, key: Key, error: str | None = None) -> KeyResult:
        demo, recorder = self._recording, self._recorder
        assert demo is not None
        self._recording = None
        self._recorder = None
        self._state = TeachState.IDLE
        name = recorder.path.stem if recorder is not None else "recording"
        if recorder is not None:
            # the writer finishes on its own thread; the caller (often the GUI) never waits on disk
            recorder.close(wait=False)
            self.last_path = recorder.path
            self._last_recorder = recorder
        if not demo.steps:
            if recorder is not None:
                self._discard_empty(recorder)
            return self._accepted(key, "recording discarded: no steps (the hand was never active)")
        self._selected = demo
        self._selected_name = name
        if error:
            return self._accepted(key, f"{error}; {len(demo.steps)} steps kept as {name}")
        return self._accepted(key, f"recorded {len(demo.steps)} steps ({demo.duration_s:.1f} s) as {name}")

    def _discard_empty(self, recorder: Recorder) -> None:
        def remove() -> None:
            waiter = getattr(recorder, "wait_closed", None)
            if waiter is not None:
                waiter(10.0)
            try:
                recorder.path.unlink()
            except OSError:
                pass
        threading.Thread(target=remove, name="demo-discard", daemon=True).start()

    def _recorder_failed(self, message: str) -> None:
        """From the writer thread (e.g. disk full): end the recording, keep the steps."""
        with self._lock:
            if self._state is not TeachState.RECORDING:
                return
            self._finish_recording(Key.RECORD, error=message)
        self._notify()

    def recording_progress(self) -> tuple[int, float]:
        """(steps, time of the newest step [s]) of the recording in progress; (0, 0) if none."""
        with self._lock:
            demo = self._recording
            if demo is None or not demo.steps:
                return 0, 0.0
            return len(demo.steps), demo.steps[-1].t_s

    def wait_recorder_closed(self, timeout_s: float = 10.0) -> bool:
        """Block until the last recording's file is finished (the console, tests, validation)."""
        recorder = self._last_recorder
        waiter = getattr(recorder, "wait_closed", None)
        return True if waiter is None else bool(waiter(timeout_s))

    def on_command(self, command: CommandLike) -> None:
        """Live-loop observer: a command was sent to the arm (control active)."""
        with self._lock:
            if self._state is not TeachState.RECORDING or self._recording is None:
                return
            if self._t0_s is None:
                self._t0_s = command.capture_time_s
            context = self._probe_context()
            mode, margin = self.mode_source() if self.mode_source is not None else (None, None)
            step = DemoStep(max(command.capture_time_s - self._t0_s, 0.0), np.array(command.q_rad, dtype=float),
                            bool(command.gripper_closed), context.measured_q_rad, context.gripper_width_m,
                            context.objects, mode=mode, grasp_margin=margin,
                            latency_s=dict(getattr(command, "stages_s", {}) or {}))
            try:
                self._recording.append(step)
            except ValueError:
                return  # out-of-order or malformed command: not a step
            if self._recorder is not None:
                self._recorder.add_step(step)
            count = len(self._recording.steps)
            seq = getattr(command, "seq", -1)
            if isinstance(seq, int) and seq >= 0:
                self._step_of_command[seq] = count - 1
                if len(self._step_of_command) > 1024:   # a live loop that never resolves its commands
                    self._step_of_command.pop(next(iter(self._step_of_command)))
        # the overlay needs the count; at most every 5th step to keep listeners cheap
        if count == 1 or count % 5 == 0:
            self._notify()

    def on_state_seen(self, seen: StateSeen) -> None:
        """Live-loop state observer: a recorded command's last latency stage is known now."""
        with self._lock:
            if self._state is not TeachState.RECORDING or self._recording is None:
                return
            index = self._step_of_command.pop(seen.seq, None)
            if index is None or index >= len(self._recording.steps):
                return
            steps = self._recording.steps
            steps[index] = steps[index].with_state_seen(seen.state_s, seen.unseen)
            add = getattr(self._recorder, "add_step_state", None)
            if add is not None:
                add(index, seen.state_s, seen.unseen)

    def _probe_context(self) -> StepContext:
        if self.probe is None:
            return StepContext()
        try:
            return self.probe()
        except Exception:  # a device that cannot answer leaves the step with its command only
            return StepContext()

    def on_camera_frame(self, frame: CameraFrame, nominal_rate_hz: float | None = None) -> None:
        """A workspace camera's frame (its capture thread): kept while recording, from the first step on.

        The frame's time is its capture time on the recording's clock, so an exporter pairs it with
        the arm's state of that moment; frames before the first step belong to no step and are left out.
        """
        with self._lock:
            demo, recorder, t0 = self._recording, self._recorder, self._t0_s
            if self._state is not TeachState.RECORDING or demo is None or t0 is None:
                return
            t_s = frame.capture_time_s - t0
            if t_s < 0:
                return
            add = getattr(recorder, "add_camera_frame", None)
            if add is not None and not add(t_s, frame, nominal_rate_hz):
                return
            track = demo.cameras.get(frame.camera)
            if track is None:
                track = demo.cameras[frame.camera] = CameraTrack(frame.camera, frame.frame_id, frame.width_px,
                                                                 frame.height_px, nominal_rate_hz)
            track.times_s.append(t_s)

    def on_observation(self, observation: HandObservation) -> None:
        """Live-loop observer: a hand was seen (whether or not control is active)."""
        if not self._keep_observations:
            return
        if not (np.all(np.isfinite(observation.image_px)) and np.all(np.isfinite(observation.world_m))
                and np.isfinite(observation.score)):
            return  # a tracker glitch; JSON has no NaN and the step stream never used it
        with self._lock:
            if self._state is not TeachState.RECORDING or self._recording is None:
                return
            t0 = self._t0_s if self._t0_s is not None else observation.capture_time_s
            if self._t0_s is None:
                self._t0_s = t0
            record = RecordedObservation(observation.capture_time_s - t0, observation)
            self._recording.observations.append(record)
            if self._recorder is not None:
                self._recorder.add_observation(record)

    # -- playback --------------------------------------------------------------------------
    def _start_playback(self, demo: Demonstration, player: Player,
                        note: str = "") -> tuple[KeyResult, Callable[[], None]]:
        self._active_player = player
        self.played = demo
        player.reserve()    # now, under the lock: a stop that comes before the thread runs still counts
        self._state = TeachState.PLAYING
        self._phase = "approach"
        self._cycle = 0
        self._playback_id += 1
        playback_id = self._playback_id
        self._playback_done.clear()

        def run() -> None:
            try:
                result = player.play(demo, cycles=None, loop=lambda: self._loop,
                                     on_event=lambda e: self._on_playback_event(playback_id, e))
            except Exception as exc:  # e.g. the device was lost: report, return to IDLE
                result = PlaybackResult(failed=str(exc))
            self._on_playback_end(playback_id, result)

        how = f" {note}" if note else ""
        return self._accepted(Key.PLAY, f"playing {self._selected_name}{how}: approaching the first pose"), run

    def _stop_playback(self, key: Key) -> KeyResult:
        player = self._active_player or self.player
        assert player is not None
        player.stop()        # returns at once; the arm holds where it is
        self._state = TeachState.IDLE
        self._phase = None
        self._playback_id += 1     # events still coming from the old run are ignored
        return self._accepted(key, "playback stopped; the arm holds its position")

    def _on_playback_event(self, playback_id: int, event: PlaybackEvent) -> None:
        with self._lock:
            if playback_id != self._playback_id or self._state is not TeachState.PLAYING:
                return
            if event.kind == "approach":
                self._phase = "approach"
                self._message = f"approaching the first pose{'' if event.cycle == 0 else ' (loop)'}"
            elif event.kind == "cycle_start":
                self._phase = "steps"
                self._grasp_mode = None
                self._message = f"playing cycle {event.cycle + 1}"
            elif event.kind == "cycle_done":
                self._cycle = event.cycle + 1
            elif event.kind == "mode":
                self._grasp_mode = event.mode
            elif event.kind == "rehearsal":
                self._phase = "rehearsal"
                self._message = "rehearsing in simulation… (the arm waits)"
            elif event.kind == "rehearsal_done":
                self._message = f"{event.message}; the arm approaches the first pose"
            else:
                return
        self._notify()

    def _on_playback_end(self, playback_id: int, result: PlaybackResult) -> None:
        with self._lock:
            self.last_result = result
            self._playback_done.set()
            if playback_id != self._playback_id:
                return  # stopped by a key; that already moved the state on
            self._state = TeachState.IDLE
            self._phase = None
            if result.failed:
                self._message = f"playback failed: {result.failed}"
            elif result.stopped:
                self._message = "playback stopped; the arm holds its position"
            else:
                self._message = f"playback done ({result.cycles_done} cycle{'s' if result.cycles_done != 1 else ''})"
        self._notify()

    def wait_playback(self, timeout_s: float | None = None) -> bool:
        """Block until the playback thread has ended (tests, the console)."""
        return self._playback_done.wait(timeout_s)

    def shutdown(self) -> None:
        """Stop whatever runs: playback stops, a recording is finished and kept."""
        with self._lock:
            if self._state is TeachState.PLAYING:
                self._stop_playback(Key.STOP)
            elif self._state is TeachState.RECORDING:
                self._finish_recording(Key.STOP)
        self._notify()
