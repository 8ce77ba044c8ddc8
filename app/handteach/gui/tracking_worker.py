"""The tracking worker opens a frame source and runs the MediaPipe tracker off the GUI thread."""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from PySide6 import QtCore

from handteach.gui.worker_thread import MAX_SIGNAL_HZ
from handteach.hand.landmarks import HandObservation
from handteach.mapping.calibration import CalibrationPrompt

FloatArray = NDArray[np.float64]
AUTO_SOURCE = "auto"        # the default: the first webcam, or the demo hand where there is none
AUTO_CAMERA = "webcam:0"

# -- capture + tracking ------------------------------------------------------------------------
@dataclass(frozen=True)
class TrackedFrame:
    """One frame for the camera view (image already converted off the GUI thread)."""

    image: object                     # QtGui.QImage, or None when the source draws nothing
    observation: HandObservation | None
    fps: float                        # tracked frames per second (smoothed)
    frame_index: int
    capture_time_s: float


@dataclass(frozen=True)
class VrStatus:
    """A VR source's state for the source panel, reported twice a second."""

    url: str                          # what to open in the headset's browser
    connected: int                    # pages connected now
    rate_hz: float                    # messages accepted per second
    invalid: int                      # messages refused so far
    qr_png: bytes | None = None       # the URL as a QR code (first report only; made off the GUI thread)


VR_STATUS_PERIOD_S = 0.5

ObservationSink = Callable[[HandObservation | None, float], None]
# makes a demo hand's act for a picture of this size (width, height) [px]
DemoActMaker = Callable[[tuple[int, int]], Any]


def demo_act_for_arm(device: Any, mapping_name: str, workspace: Any, q_start_rad: FloatArray,
                     lead_in_to_start_s: float) -> DemoActMaker | None:
    """The demo hand's act for this arm: where the Cartesian mapping drives it in a scene with a
    cube and a target, that arm's pick-and-place through the mapping's workspace transform
    (``workspace``: the calibration's, None: the mapping's default), from ``q_start_rad``
    (its lead-in lasts ``lead_in_to_start_s`` where the arm is not there yet);
    else None (Seed B's act, a 2D hand driving the joint mapping). The hand watches the arm
    (its state read on the source's thread). Cheap: the act itself is planned on the source's
    thread."""
    scene = getattr(device, "scene", None)   # the simulator's; a real arm's table is not known
    if device is None or mapping_name != "cartesian" or scene is None:
        return None   # before the imports: the kinematics stay off the GUI thread for Seed B's act
    from handteach.mapping.workspace import WorkspaceTransform
    from handteach.tracking.cartesian_demo_hand import PickAndPlaceActPlan, has_pick_and_place

    if not has_pick_and_place(scene):
        return None
    # as the window's Cartesian mapping takes it (its clutch's default when uncalibrated)
    transform = workspace if isinstance(workspace, WorkspaceTransform) else WorkspaceTransform()

    def arm_q_rad() -> FloatArray:
        return np.asarray(device.state().q_rad, dtype=float)

    plan = PickAndPlaceActPlan(device.profile, scene, np.asarray(q_start_rad, dtype=float).copy(), transform,
                               lead_in_to_start_s=lead_in_to_start_s, arm_q_rad=arm_q_rad)
    return plan.build


class TrackingWorker(QtCore.QObject):
    """Opens a source and runs the tracker (handteach.tracking's TrackerThread) off the GUI thread.

    Every observation (or None: no hand) goes to ``sink`` at the tracker's full rate; the
    camera view gets frames through ``frame_ready`` at most ``max_hz`` times a second, with
    the image already converted for Qt.
    """

    frame_ready = QtCore.Signal(object)   # TrackedFrame
    error = QtCore.Signal(str)            # the source failed: a message for the operator
    resolved = QtCore.Signal(str, str)    # "auto" became this source spec; a note for the operator
    ended = QtCore.Signal(str)            # the source ran out (a video's end)
    vr_status = QtCore.Signal(object)     # VrStatus, for a VR headset source
    opened = QtCore.Signal(object)        # the source's nominal frame rate [Hz], or None: it has none
    demo_act_began = QtCore.Signal()      # the demo hand began a run of its act (a restart, a loop)

    def __init__(self, spec: str, sink: ObservationSink | None = None, max_hz: float = MAX_SIGNAL_HZ,
                 loop_demo: bool = True, loop_video: bool = False,
                 fit_size: Callable[[], tuple[int, int] | None] | None = None,
                 demo_act: DemoActMaker | None = None) -> None:
        super().__init__()
        # the camera pane's size in pixels: frames are scaled to it here, not on the GUI thread
        self._fit_size = fit_size
        self.spec = spec
        self._loop_video = loop_video
        self._sink = sink
        self._min_emit_interval_s = 1.0 / min(max_hz, MAX_SIGNAL_HZ)
        self._loop_demo = loop_demo
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._last_emit_s = 0.0
        self._frame_times: deque[float] = deque(maxlen=90)
        self.frames_tracked = 0
        self.frames_emitted = 0
        self._source: Any = None
        # the demo hand's latest direction (a calibration place, or None: its own act), kept
        # for a source still opening; guarded by the lock (GUI thread writes, source opens)
        self._direction_lock = threading.Lock()
        self._direction: tuple[tuple[float, float], float, bool] | None = None
        self._direction_set = False
        # the act the demo hand plays (None: Seed B's), made on the source's thread; same lock
        self._demo_act = demo_act

    def start(self) -> None:
        if self._thread is not None:
            return
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="handteach-source", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Ask the threads to end and return at once (the GUI thread never waits on a camera);
        from now on no observation reaches ``sink``. :meth:`join` waits for the end."""
        self._stop.set()

    def join(self, timeout_s: float = 5.0) -> bool:
        """Stop and wait for the threads (shutdown): True once they have ended."""
        self._stop.set()
        thread = self._thread
        if thread is None:
            return True
        thread.join(timeout_s)
        return not thread.is_alive()

    @property
    def stopping(self) -> bool:
        return self._stop.is_set()

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def _run(self) -> None:
        from handteach.thread_priority import TRACKER_IN_WINDOW_NICE
        from handteach.tracking.mediapipe_tracker import TrackerThread
        from handteach.tracking.sources import open_source

        try:
            if self._stop.is_set():
                return
            if self.spec == AUTO_SOURCE:
                source = self._open_auto_source()
            else:
                source = open_source(self.spec, paced=True, **self._source_options(self.spec))
        except Exception as exc:  # camera missing, file unreadable
            if not self._stop.is_set():
                self.error.emit(str(exc))
            return
        if self._stop.is_set():   # stopped while the camera opened
            source.close()
            return
        with self._direction_lock:
            self._source = source
            if self._demo_act is not None and hasattr(source, "set_act"):
                source.set_act(self._demo_act)
            if self._direction_set:
                self._direct(source, self._direction)
        fps = getattr(source, "fps", None)
        self.opened.emit(float(fps) if isinstance(fps, int | float) and fps > 0 else None)
        tracker = TrackerThread(source, on_result=self._on_result, tracker_nicer_by=TRACKER_IN_WINDOW_NICE)
        server = getattr(source, "server", None)
        next_status_s = 0.0
        acts_seen = 0
        try:
            tracker.start()
            while not self._stop.is_set():
                if server is not None and time.monotonic() >= next_status_s:
                    self._report_vr(server, first=next_status_s == 0.0)
                    next_status_s = time.monotonic() + VR_STATUS_PERIOD_S
                acts_begun = int(getattr(source, "acts_begun", 0))
                if acts_begun != acts_seen:
                    acts_seen = acts_begun
                    self.demo_act_began.emit()
                if tracker.finished.wait(0.05):
                    if tracker.error:
                        self.error.emit(tracker.error)
                    else:
                        self.ended.emit(f"{source.name}: end of the source")
                    break
        except Exception as exc:
            self.error.emit(str(exc))
        finally:
            tracker.stop()

    def direct_demo_hand(self, prompt: CalibrationPrompt | None, profile: Any) -> bool:
        """The demo hand goes to where a calibration prompt wants it and holds still there
        (None: back to its own act). False when the source is not the demo hand."""
        from handteach.tracking.demo_hand import demo_place

        if self.spec not in ("demo", AUTO_SOURCE):
            return False
        size = (640, 480)
        with self._direction_lock:
            source = self._source
            if source is not None and not hasattr(source, "direct"):
                return False   # "auto" found a camera
            if source is not None:
                size = source.image_size
            self._direction = None if prompt is None else demo_place(prompt, profile, size)
            self._direction_set = True
            if source is not None:
                self._direct(source, self._direction)
        return True

    def restart_demo_act(self) -> bool:
        """The demo hand begins its act again, with its lead-in (a fist, then the pose).

        An arm that connects while the hand already holds the activation pose does not follow
        until the hand lets go and takes the pose again, which the act does only at its end
        (~15 s later). False when the source is not the demo hand or a calibration prompt
        directs it; a source not open yet begins with the lead-in anyway.
        """
        if self.spec not in ("demo", AUTO_SOURCE):
            return False
        with self._direction_lock:
            source = self._source
            if source is None or not hasattr(source, "direct") or self._direction is not None:
                return False
            source.direct(None)
        return True

    def set_demo_act(self, make_act: DemoActMaker | None) -> bool:
        """The act the demo hand plays from now on (None: Seed B's pick-and-place), made by
        ``make_act(image_size)`` on the source's thread. It begins from its lead-in at once, or
        when a calibration prompt that directs the hand lets it go; a source not open yet begins
        with it. False when the source is not the demo hand."""
        if self.spec not in ("demo", AUTO_SOURCE):
            return False
        with self._direction_lock:
            self._demo_act = make_act
            source = self._source
            if source is None:
                return True
            if not hasattr(source, "set_act"):
                return False   # "auto" found a camera
            source.set_act(make_act)
        return True

    @staticmethod
    def _direct(source: Any, direction: tuple[tuple[float, float], float, bool] | None) -> None:
        if hasattr(source, "direct"):
            if direction is None:
                source.direct(None)
            else:
                source.direct(direction[0], direction[1], flat=direction[2])

    def _report_vr(self, server: Any, first: bool) -> None:
        from handteach.tracking.vr_source import url_qr_png

        url = server.url
        self.vr_status.emit(VrStatus(url, server.stats.connected, server.rate_hz(), server.stats.invalid,
                                     url_qr_png(url) if first else None))

    def _source_options(self, spec: str) -> dict[str, bool]:
        if spec == "vr" or spec.startswith("vr:"):
            return {"render": True}     # the camera view shows the headset's hand
        is_demo = spec == "demo"
        looped = (is_demo and self._loop_demo) or (not is_demo and self._loop_video
                                                    and not spec.startswith("webcam"))
        return {"loop": True} if looped else {}

    def _open_auto_source(self) -> Any:
        """The first webcam where there is one, else the demo hand (on this worker thread:
        probing a camera can take a moment)."""
        from handteach.tracking.sources import SourceError, open_source

        try:
            source = open_source(AUTO_CAMERA, paced=True)
        except SourceError as exc:
            source = open_source("demo", paced=True, **self._source_options("demo"))
            self.resolved.emit("demo", f"no camera found ({exc}): showing the demo hand")
            return source
        self.resolved.emit(AUTO_CAMERA, "tracking webcam 0")
        return source

    def _on_result(self, result: object) -> None:
        """On the tracking thread: feed the control loop, then (throttled) the camera view."""
        from handteach.gui.camera_view import display_image

        if self._stop.is_set():
            return   # a stopped source must never feed the control loop beside its successor
        frame = result.frame  # type: ignore[attr-defined]
        observation = result.observation  # type: ignore[attr-defined]
        if self._sink is not None:
            self._sink(observation, frame.capture_time_s)
        self.frames_tracked += 1
        self._frame_times.append(frame.capture_time_s)
        now = time.monotonic()
        if now - self._last_emit_s < self._min_emit_interval_s:
            return
        self._last_emit_s = now
        times = self._frame_times
        fps = (len(times) - 1) / (times[-1] - times[0]) if len(times) > 1 and times[-1] > times[0] else 0.0
        self.frames_emitted += 1
        fit = self._fit_size() if self._fit_size is not None else None
        self.frame_ready.emit(TrackedFrame(display_image(frame.image, fit), observation, fps, frame.index,
                                           frame.capture_time_s))
