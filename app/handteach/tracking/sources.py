"""Frame sources: a webcam, a video file, a still image, the built-in demo hand, or a VR headset.

Every source is opened explicitly (never at import), reads one frame at a time from the
thread that owns it, and closes cleanly. A camera that is missing or unplugged raises
:class:`SourceError` with a message for the operator, never a bare OpenCV failure.
"""

from __future__ import annotations

import threading
import time
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from handteach.hand.landmarks import HandObservation

BGRImage = NDArray[np.uint8]

_NO_CHANGE = "no change"       # DemoSource.direct: nothing new to apply
_HOLD_FOREVER_S = 24 * 3600.0  # a directed demo hand holds its place this long
_NOT_YET_SHOWN = 1 << 62       # DemoSource.directed_from_index while a direction waits for its first frame

IMAGE_SUFFIXES = {".jpg", ".jpeg", ".png", ".bmp", ".webp", ".tif", ".tiff"}


class SourceError(RuntimeError):
    """A source cannot deliver frames (camera missing or unplugged, unreadable file)."""


@dataclass(frozen=True)
class Frame:
    image: BGRImage                  # (h, w, 3) BGR, as OpenCV delivers
    capture_time_s: float            # time.monotonic() when the frame was captured
    index: int                       # 0, 1, 2, ... within its source
    # Landmarks known without tracking (the demo hand): the tracker passes them on as they are.
    observation: HandObservation | None = None
    # True: the source has tracked this frame itself; ``observation`` is the answer (None: no hand)
    tracked: bool = False

    @property
    def size(self) -> tuple[int, int]:
        """(width, height) [px]."""
        return int(self.image.shape[1]), int(self.image.shape[0])


class FrameSource(ABC):
    """A stream of frames. ``read()`` returns None at the end of a finite stream."""

    name: str = "source"
    fps: float | None = None        # nominal frame rate, if the source has one
    # True: frames carry their landmarks (no tracker needed)
    provides_landmarks: bool = False

    @abstractmethod
    def open(self) -> None: ...

    @abstractmethod
    def read(self) -> Frame | None: ...

    @abstractmethod
    def close(self) -> None: ...

    @property
    @abstractmethod
    def is_open(self) -> bool: ...

    def interrupt(self) -> None:
        """Wake a read() that waits for input (a network source) so that it returns None."""
        return None

    def __enter__(self) -> FrameSource:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __iter__(self) -> Iterator[Frame]:
        while True:
            frame = self.read()
            if frame is None:
                return
            yield frame


DECODER_THREADS = 1


def scale_image(image: BGRImage, size: tuple[int, int]) -> BGRImage:
    """The image at ``size`` (width, height), averaged where it shrinks.

    Area averaging at a factor that is not a whole fraction cost 8-17 ms a 720p or 1080p frame
    on one core; halvings (its fast case) and then bilinear, which averages 2x2 pixels and so
    does not alias above half size, cost about 1 ms and give the same picture to within a
    grey level on average.
    """
    import cv2

    width, height = int(size[0]), int(size[1])
    while image.shape[1] // 2 >= width and image.shape[0] // 2 >= height:
        image = np.asarray(cv2.resize(image, (image.shape[1] // 2, image.shape[0] // 2), interpolation=cv2.INTER_AREA),
                           dtype=np.uint8)
    if (image.shape[1], image.shape[0]) == (width, height):
        return image
    # one axis still shrinks by more than half (a new aspect): only area averaging keeps it whole
    shrinks_a_lot = image.shape[1] // 2 >= width or image.shape[0] // 2 >= height
    interpolation = cv2.INTER_AREA if shrinks_a_lot else cv2.INTER_LINEAR
    return np.asarray(cv2.resize(image, (width, height), interpolation=interpolation), dtype=np.uint8)


def _resize(image: BGRImage, size: tuple[int, int] | None) -> BGRImage:
    if size is None or (image.shape[1], image.shape[0]) == tuple(size):
        return image
    return scale_image(image, size)


class _CaptureSource(FrameSource):
    """A source read through an OpenCV VideoCapture (``self._capture``, None when closed)."""

    _capture: Any = None

    def close(self) -> None:
        if self._capture is not None:
            self._capture.release()
            self._capture = None

    @property
    def is_open(self) -> bool:
        return self._capture is not None


class WebcamSource(_CaptureSource):
    """A camera by OpenCV index."""

    def __init__(self, index: int = 0, size: tuple[int, int] | None = None) -> None:
        self.index = index
        self.size = size
        self.name = f"webcam:{index}"
        self._capture: Any = None
        self._count = 0

    def open(self) -> None:
        import cv2

        capture = cv2.VideoCapture(self.index)
        if not capture.isOpened():
            capture.release()
            raise SourceError(f"camera {self.index} could not be opened: is a camera connected, "
                              "and not in use by another program?")
        if self.size is not None:
            capture.set(cv2.CAP_PROP_FRAME_WIDTH, self.size[0])
            capture.set(cv2.CAP_PROP_FRAME_HEIGHT, self.size[1])
        fps = float(capture.get(cv2.CAP_PROP_FPS) or 0.0)
        self.fps = fps if fps > 0 else None
        self._capture = capture
        self._count = 0

    def read(self) -> Frame | None:
        if self._capture is None:
            raise SourceError(f"{self.name} is not open")
        ok, image = self._capture.read()
        t = time.monotonic()
        if not ok or image is None:
            raise SourceError(f"camera {self.index} stopped delivering frames (unplugged?)")
        frame = Frame(_resize(image, self.size), t, self._count)
        self._count += 1
        return frame


class VideoSource(_CaptureSource):
    """A video file, paced at its own frame rate (like a camera) or as fast as it decodes."""

    def __init__(self, path: str | Path, paced: bool = True, size: tuple[int, int] | None = None,
                 loop: bool = False, max_frames: int | None = None, start_frame: int = 0) -> None:
        if start_frame < 0:
            raise SourceError(f"start frame must be 0 or more, not {start_frame}")
        self.path = Path(path)
        self.paced = paced
        self.size = size
        self.loop = loop
        self.max_frames = max_frames      # stop after this many frames (short benchmark runs)
        self.start_frame = int(start_frame)   # the first frame read (a loop rewinds to it)
        self.name = str(self.path.name)
        self._capture: Any = None
        self._count = 0
        self._start_s = 0.0
        self.frame_count = 0

    def open(self) -> None:
        import cv2

        if not self.path.is_file():
            raise SourceError(f"video file not found: {self.path}")
        # One decoder thread: it decodes the 720p reference clip at ~400 fps, more than any
        # tracker takes, with less CPU than FFmpeg's frame threads (~10 % less) and one thread,
        # not three, runnable beside MediaPipe's two on a 2-core machine
        capture = cv2.VideoCapture(str(self.path), cv2.CAP_ANY, [cv2.CAP_PROP_N_THREADS, DECODER_THREADS])
        if not capture.isOpened():
            capture.release()
            raise SourceError(f"cannot read video {self.path} (not a video, or an unsupported codec)")
        # some back ends "open" any file: a video must give its first frame (then rewind)
        ok, _first = capture.read()
        if not ok:
            capture.release()
            raise SourceError(f"cannot read video {self.path} (not a video, or an unsupported codec)")
        fps = float(capture.get(cv2.CAP_PROP_FPS) or 0.0)
        self.fps = fps if fps > 0 else 30.0
        self.frame_count = int(capture.get(cv2.CAP_PROP_FRAME_COUNT) or 0)
        if self.frame_count and self.start_frame >= self.frame_count:
            capture.release()
            raise SourceError(f"{self.path.name} has {self.frame_count} frames: "
                              f"cannot start at frame {self.start_frame}")
        capture.set(cv2.CAP_PROP_POS_FRAMES, self.start_frame)
        self._capture = capture
        self._count = 0
        self._start_s = time.monotonic()

    def read(self) -> Frame | None:
        if self._capture is None:
            raise SourceError(f"{self.name} is not open")
        if self.max_frames is not None and self._count >= self.max_frames:
            return None
        if self._count == 0:
            self._start_s = time.monotonic()   # pacing starts with the first frame read
        if self.paced and self.fps:
            # frame i is "captured" at start + i / fps, like a camera would deliver it
            due = self._start_s + self._count / self.fps
            delay = due - time.monotonic()
            if delay > 0:
                time.sleep(delay)
        ok, image = self._capture.read()
        if not ok and self.loop and self._count > 0:
            import cv2

            self._capture.set(cv2.CAP_PROP_POS_FRAMES, self.start_frame)
            ok, image = self._capture.read()
        if not ok or image is None:
            return None
        frame = Frame(_resize(image, self.size), time.monotonic(), self._count)
        self._count += 1
        return frame


class ImageSource(FrameSource):
    """A still image, delivered ``repeat`` times (a fresh capture time each)."""

    def __init__(self, path: str | Path, repeat: int = 1, size: tuple[int, int] | None = None) -> None:
        self.path = Path(path)
        self.repeat = repeat
        self.size = size
        self.name = str(self.path.name)
        self._image: BGRImage | None = None
        self._count = 0

    def open(self) -> None:
        import cv2

        if not self.path.is_file():
            raise SourceError(f"image file not found: {self.path}")
        image = cv2.imread(str(self.path), cv2.IMREAD_COLOR)
        if image is None:
            raise SourceError(f"cannot read image {self.path}")
        self._image = _resize(np.asarray(image, dtype=np.uint8), self.size)
        self._count = 0

    def read(self) -> Frame | None:
        if self._image is None:
            raise SourceError(f"{self.name} is not open")
        if self._count >= self.repeat:
            return None
        frame = Frame(self._image.copy(), time.monotonic(), self._count)
        self._count += 1
        return frame

    def close(self) -> None:
        self._image = None

    @property
    def is_open(self) -> bool:
        return self._image is not None


class DemoSource(FrameSource):
    """The built-in synthetic hand (see handteach.tracking.demo_hand).

    Its frames carry the hand's landmarks, so the tracker passes them on without running
    MediaPipe; the drawn image is the preview. Script time advances by 1/fps a frame whether
    the source is paced or not, so a fast run acts out the same motion. ``act``: a ready hand
    played instead of the Seed-B script (e.g. a CartesianDemoHand: anything with
    ``observation_at``, ``image_state_at``, ``render`` and ``duration_s``); :meth:`set_act`
    changes it while the source runs.
    """

    provides_landmarks = True

    def __init__(self, script: Sequence[Any] | None = None, image_size: tuple[int, int] = (640, 480),
                 fps: float = 30.0, paced: bool = True, loop: bool = False, render: bool = True,
                 act: Any = None) -> None:
        self.image_size = image_size
        self._act = act
        self.fps: float = fps
        self.paced = paced
        self.loop = loop
        self.render = render          # False: no preview image (benchmarks, tests), a blank frame
        self.name = "demo"
        self._script = script
        self._hand: Any = None
        self._count = 0
        self._start_s = 0.0
        # direct() and set_act(): a place to go to and an act to play, handed over from another
        # thread; the frame count at which the present script started (script time runs from there)
        self._direct_lock = threading.Lock()
        self._pending: tuple[tuple[float, float], float, bool] | None | str = _NO_CHANGE
        self._pending_act_maker: Callable[[tuple[int, int]], Any] | None | str = _NO_CHANGE
        self._act_maker: Callable[[tuple[int, int]], Any] | None = None
        self._made_act: Any = None    # what the maker made (once: a restart plays it again)
        self.act_error = ""           # why the last act could not be made (the own act plays instead)
        self._directed = False        # the hand holds a place it was sent to
        # the first frame index that shows the latest direction: frames before it, still on their
        # way through a tracker, show where the hand was
        self.directed_from_index = 0
        self._script_start_count = 0
        self._move_s = 1.0
        # how many runs of its own act the hand has begun (a restart or a loop begins one; a place it
        # was directed to does not): a window sets the simulated parts out afresh for each run
        self.acts_begun = 0
        self._run_key: tuple[int, int] | None = None

    @property
    def hand(self) -> Any:
        return self._hand

    def _new_act(self) -> Any:
        from handteach.tracking.demo_hand import DemoHand

        if self._act_maker is not None and self._made_act is None:
            try:
                self._made_act = self._act_maker(self.image_size)
                self.act_error = ""
            except Exception as exc:   # an act that cannot be planned must not end the source
                self.act_error = str(exc)
                self._act_maker = None
        if self._made_act is not None:
            return self._made_act
        return self._act if self._act is not None else DemoHand(self._script, image_size=self.image_size)

    def open(self) -> None:
        self._hand = self._new_act()
        self._count = 0
        self._script_start_count = 0
        self._start_s = time.monotonic()

    def direct(self, center_px: tuple[float, float] | None, prof_px: float = 0.0, move_s: float = 1.0,
               flat: bool = False) -> None:
        """From any thread: the hand moves to this place and holds still there until told
        otherwise (a calibration prompt; ``flat``: an open hand pressed flat, seen exactly as a
        pinhole camera would); None: back to the source's own act, from its start."""
        with self._direct_lock:
            self._pending = None if center_px is None else ((float(center_px[0]), float(center_px[1])),
                                                            float(prof_px), bool(flat))
            self._move_s = float(move_s)
            self.directed_from_index = _NOT_YET_SHOWN   # until a frame shows the new direction

    def set_act(self, make_act: Callable[[tuple[int, int]], Any] | None) -> None:
        """From any thread: the act to play from now on, made by ``make_act(image_size)`` on the
        reading thread (None: the source's own act). It begins from its start at the next frame,
        or, while the hand holds a place it was directed to, when it is sent back to its act."""
        with self._direct_lock:
            self._pending_act_maker = make_act

    def _apply_pending(self, t_script: float) -> None:
        from handteach.tracking.demo_hand import DemoHand, DemoKeyframe

        with self._direct_lock:
            pending, self._pending = self._pending, _NO_CHANGE
            maker, self._pending_act_maker = self._pending_act_maker, _NO_CHANGE
            move_s = self._move_s
            if not isinstance(pending, str):
                self.directed_from_index = self._count   # this frame is the first to show it
        restart = False
        if not isinstance(maker, str):
            self._act_maker, self._made_act = maker, None
            restart = not self._directed
        if pending is None:
            self._directed = False
            restart = True
        elif not isinstance(pending, str):
            now = self._hand.image_state_at(t_script)
            (cx, cy), prof, flat = pending
            here = DemoKeyframe((float(now.center_px[0]), float(now.center_px[1])), now.prof_px,
                                now.pinch > 0.5, now.activation > 0.5, True, 0.0, 0.0, now.flat)
            # a long hold: the hand stays put until the next direction
            there = DemoKeyframe((cx, cy), prof, False, True, True, move_s, _HOLD_FOREVER_S, flat)
            self._hand = DemoHand([here, there], image_size=self.image_size)
            self._directed = True
            self._script_start_count = self._count
            return
        if restart:
            self._hand = self._new_act()
            self._script_start_count = self._count

    def _changes_pending(self) -> bool:
        return not (isinstance(self._pending, str) and isinstance(self._pending_act_maker, str))

    def read(self) -> Frame | None:
        hand = self._hand
        if hand is None:
            raise SourceError("demo source is not open")
        if self._changes_pending():
            t_now = (self._count - self._script_start_count) / self.fps
            if self.loop and hand.duration_s > 0:
                t_now %= hand.duration_s
            self._apply_pending(t_now)
            hand = self._hand
        t_script = (self._count - self._script_start_count) / self.fps
        run = 0
        if t_script > hand.duration_s:
            if not self.loop or hand.duration_s <= 0:   # a script of no length ends at once
                return None
            run = int(t_script // hand.duration_s)
            t_script %= hand.duration_s
        if not self._directed and self._run_key != (self._script_start_count, run):
            self._run_key = (self._script_start_count, run)
            self.acts_begun += 1
        if self._count == 0:
            self._start_s = time.monotonic()
        if self.paced:
            delay = self._start_s + self._count / self.fps - time.monotonic()
            if delay > 0:
                time.sleep(delay)
        capture = time.monotonic()
        observation = hand.observation_at(t_script, capture, self._count)
        if self.render:
            image = hand.render(observation)
        else:
            w, h = self.image_size
            image = np.zeros((h, w, 3), dtype=np.uint8)
        frame = Frame(image, capture, self._count, observation)
        self._count += 1
        return frame

    def close(self) -> None:
        self._hand = None

    @property
    def is_open(self) -> bool:
        return self._hand is not None


def _is_text_file(path: Path) -> bool:
    """True for a file whose start is plain text: every video and image format has binary
    headers (NUL bytes), so this never refuses a real one."""
    try:
        with path.open("rb") as f:
            head = f.read(4096)
    except OSError:
        return False   # unreadable: the source's own open says so
    if not head or b"\x00" in head:
        return False
    try:
        head.decode("utf-8")
    except UnicodeDecodeError as exc:
        return exc.start >= len(head) - 3   # a character cut at the 4 KiB boundary
    return True


def open_source(spec: str, paced: bool = True, size: tuple[int, int] | None = None, **options: Any) -> FrameSource:
    """Build (and open) a source: ``webcam:N``, ``demo``, ``vr[:PORT][:lan]``, or a video or image path."""
    if spec == "vr" or spec.startswith("vr:"):
        from handteach.tracking.vr_source import VrSource, parse_vr_spec

        port, lan = parse_vr_spec(spec)
        source: FrameSource = VrSource(port, lan=lan, **options)
    elif spec == "demo":
        source = DemoSource(paced=paced, image_size=size or (640, 480), **options)
    elif spec.startswith("webcam:") or spec == "webcam":
        index_text = spec.partition(":")[2] or "0"
        if not index_text.isdigit():
            raise SourceError(f"bad camera index in '{spec}' (use webcam:0, webcam:1, ...)")
        source = WebcamSource(int(index_text), size=size)
    else:
        path = Path(spec)
        if not path.exists():
            raise SourceError(f"no such file: {spec} (a source is webcam:N, demo, vr:PORT, or a video/image path)")
        if _is_text_file(path):
            # FFmpeg would "play" a text file as a picture of its characters
            raise SourceError(f"{spec} is a text file, not a video or an image")
        if path.suffix.lower() in IMAGE_SUFFIXES:
            source = ImageSource(path, size=size, **options)
        else:
            source = VideoSource(path, paced=paced, size=size, **options)
    source.open()
    return source
