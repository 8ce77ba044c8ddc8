"""What the window remembers between runs: source, robot, backend, each arm's scene,
calibration, how P replays (adapted or as recorded, its pace), geometry.

Stored with QSettings in an INI file in the user's config folder (HANDTEACH_CONFIG_DIR
overrides it, so tests never touch the operator's own settings).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from PySide6 import QtCore

from handteach.paths import user_config_path


@dataclass
class GuiSettings:
    source: str = "auto"             # auto (webcam 0, else the demo hand), webcam:N, a video path, or demo
    robot: str = "px100"
    backend: str = "sim"
    calibration: str = ""            # name of the current calibration profile ("" = defaults)
    mapping: str = "joint"           # joint | cartesian
    # the scene each arm was last connected in (robot → scene name); an arm not here gets its default
    scenes: dict[str, str] = field(default_factory=dict)
    guide_done: bool = False         # the first-run guide was followed to a first recording
    # P replays the joints as recorded instead of adapting them to where the objects are now
    replay_as_recorded: bool = False
    replay_timing: str = "recorded"  # recorded (each step when it was recorded) | fixed (Seed B's 0.6 s a step)
    geometry: QtCore.QByteArray | None = None


def _store() -> QtCore.QSettings:
    folder = user_config_path()
    folder.mkdir(parents=True, exist_ok=True)
    return QtCore.QSettings(str(folder / "gui.ini"), QtCore.QSettings.Format.IniFormat)


def load_settings() -> GuiSettings:
    s = _store()
    defaults = GuiSettings()

    def text(key: str, default: str) -> str:
        value = s.value(key, default)
        return str(value) if value is not None else default

    geometry = s.value("window/geometry")
    s.beginGroup("scene")
    scenes = {robot: text(robot, "") for robot in s.childKeys()}
    s.endGroup()
    return GuiSettings(
        source=text("source", defaults.source),
        robot=text("robot", defaults.robot),
        backend=text("backend", defaults.backend),
        calibration=text("calibration", defaults.calibration),
        mapping=text("mapping", defaults.mapping),
        scenes={robot: scene for robot, scene in scenes.items() if scene},
        guide_done=text("guide_done", "false").lower() in ("true", "1"),
        replay_as_recorded=text("replay/as_recorded", "false").lower() in ("true", "1"),
        replay_timing="fixed" if text("replay/timing", defaults.replay_timing) == "fixed" else "recorded",
        geometry=geometry if isinstance(geometry, QtCore.QByteArray) else None,
    )


def save_settings(settings: GuiSettings) -> None:
    s = _store()
    s.setValue("source", settings.source)
    s.setValue("robot", settings.robot)
    s.setValue("backend", settings.backend)
    s.setValue("calibration", settings.calibration)
    s.setValue("mapping", settings.mapping)
    s.remove("scene")      # an arm whose scene was forgotten keeps no stale entry
    s.beginGroup("scene")
    for robot, scene in settings.scenes.items():
        s.setValue(robot, scene)
    s.endGroup()
    s.setValue("guide_done", "true" if settings.guide_done else "false")
    s.setValue("replay/as_recorded", "true" if settings.replay_as_recorded else "false")
    s.setValue("replay/timing", settings.replay_timing)
    if settings.geometry is not None:
        s.setValue("window/geometry", settings.geometry)
    s.sync()
