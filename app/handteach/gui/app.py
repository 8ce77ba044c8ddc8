"""Start the operator window: ``handteach gui`` / plain ``handteach``."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path


def _no_display() -> bool:
    return (sys.platform.startswith("linux") and not os.environ.get("DISPLAY")
            and not os.environ.get("WAYLAND_DISPLAY") and not os.environ.get("QT_QPA_PLATFORM"))


def run_gui(args: argparse.Namespace) -> int:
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
    app.setApplicationName("handteach")
    app.setOrganizationName("handteach")
    try:
        # the remembered (or given) source starts at once; a missing camera shows as a message
        window = MainWindow(robot=getattr(args, "robot", None), source=getattr(args, "source", None),
                            backend=getattr(args, "device", None), start_source=True,
                            ros_master=getattr(args, "ros_master", None),
                            ros_robot_name=getattr(args, "robot_name", None))
    except Exception as exc:  # a bad profile must read as a message, not a traceback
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
