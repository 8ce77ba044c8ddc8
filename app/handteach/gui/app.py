"""Start the operator window: ``handteach gui`` / plain ``handteach``."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path


def _no_display() -> bool:
    return (sys.platform.startswith("linux") and not os.environ.get("DISPLAY")
            and not os.environ.get("WAYLAND_DISPLAY") and not os.environ.get("QT_QPA_PLATFORM"))


def _refusal(args: argparse.Namespace) -> str | None:
    """What is wrong with the command line, found before any window opens (None: nothing)."""
    robot = getattr(args, "robot", None)
    if robot is not None:
        from handteach.robot.profile import ProfileError, load_profile

        try:
            load_profile(robot)
        except ProfileError as exc:
            return str(exc)
    source = getattr(args, "source", None)
    if source is not None and source not in ("demo", "auto") and not (source == "vr" or source.startswith("vr:")):
        if source.startswith("webcam"):
            index = source.partition(":")[2] or "0"
            if not index.isdigit():
                return f"bad camera index in '{source}' (use webcam:0, webcam:1, ...)"
        else:
            from handteach.tracking.sources import SourceError, open_source

            try:   # a file must be a video or an image (a quick look, before any window)
                open_source(source, paced=False).close()
            except SourceError as exc:
                return str(exc)
    from handteach.paths import UnwritableFolderError, check_writable_folder
    from handteach.teach.store import default_library_dir

    library = default_library_dir()
    try:   # every recording goes there: a folder that takes none is said before any teaching
        check_writable_folder(library, create=True)
    except UnwritableFolderError as exc:
        return (f"the demonstrations folder cannot be written ({exc}); make it writable, or set "
                "HANDTEACH_DATA_DIR to a folder that is")
    quit_after = getattr(args, "quit_after", None)
    if quit_after is not None and not quit_after >= 0:
        return f"--quit-after must be 0 or more seconds, not {quit_after:g}"
    screenshot = getattr(args, "screenshot", None)
    if screenshot:
        path = Path(screenshot)
        if path.suffix.lower() not in (".png", ".jpg", ".jpeg", ".bmp"):
            return f"--screenshot {screenshot}: give a .png (or .jpg, .bmp) file name"
        if path.is_dir():
            return f"--screenshot {screenshot} is a folder: give a file name"
        try:
            check_writable_folder(path.parent, create=True)
        except UnwritableFolderError as exc:
            return f"--screenshot {screenshot}: {exc}"
    return None


def run_gui(args: argparse.Namespace) -> int:
    refusal = _refusal(args)
    if refusal is not None:
        print(f"handteach gui: {refusal}", file=sys.stderr)
        return 2
    if _no_display():
        print("handteach: no display found (DISPLAY is not set). Start it from a desktop session, or "
              "for screenshots on a headless machine:  xvfb-run -a handteach --screenshot out.png --quit-after 5",
              file=sys.stderr)
        return 2
    from PySide6 import QtCore, QtWidgets

    from handteach.gui.main_window import MainWindow

    # pyqtgraph compiles its shaders once per process: the GL views of every window (main
    # window, calibration wizard) must share one set of GL resources
    QtCore.QCoreApplication.setAttribute(QtCore.Qt.ApplicationAttribute.AA_ShareOpenGLContexts)
    # worker threads (physics, tracking, control) hold the GIL for up to this long at a time;
    # the default 5 ms would show as stutter in the window
    sys.setswitchinterval(0.001)
    app = QtWidgets.QApplication.instance() or QtWidgets.QApplication(sys.argv[:1])
    from handteach.gui.gui_thread_gc import collect_garbage_on_gui_thread

    collect_garbage_on_gui_thread()
    app.setApplicationName("handteach")
    app.setOrganizationName("handteach")
    try:
        # the remembered (or given) source starts at once; a missing camera shows as a message
        window = MainWindow(robot=getattr(args, "robot", None), source=getattr(args, "source", None),
                            backend=getattr(args, "device", None), start_source=True,
                            ros_master=getattr(args, "ros_master", None),
                            ros_robot_name=getattr(args, "robot_name", None),
                            workspace_cameras=getattr(args, "workspace_camera", None))
    except Exception as exc:  # a bad profile must read as a message, not a traceback
        if not (getattr(args, "screenshot", None) or getattr(args, "quit_after", None) is not None):
            # started from a desktop: say it in a dialogue (a scripted run must never block on one)
            QtWidgets.QMessageBox.critical(None, "handteach", f"cannot open the window: {exc}")
        print(f"handteach: {exc}", file=sys.stderr)
        return 1
    window.show()
    screenshot = getattr(args, "screenshot", None)
    quit_after = getattr(args, "quit_after", None)
    status = {"code": 0}
    if screenshot or quit_after is not None:
        delay_ms = int(1000 * (quit_after if quit_after is not None else 3.0))

        def finish() -> None:
            if screenshot:
                path = Path(screenshot)
                path.parent.mkdir(parents=True, exist_ok=True)
                if not window.grab_window().save(str(path)):
                    print(f"handteach: could not save the screenshot to {path}", file=sys.stderr)
                    status["code"] = 1
            window.close()

        QtCore.QTimer.singleShot(delay_ms, finish)
    app.exec()
    window.shutdown()
    # delete the window (and its GL view) while the application and its GL context still exist
    window.deleteLater()
    QtCore.QCoreApplication.sendPostedEvents(None, QtCore.QEvent.Type.DeferredDelete)
    return status["code"]
