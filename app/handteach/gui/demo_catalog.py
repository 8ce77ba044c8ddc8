"""The demonstration library as the window sees it, on the control thread: list, select (its path,
figures and review), rename, delete, save a review, drop the last take. The disk work happens
here; the window gets entries and results back as signals."""

from __future__ import annotations

from typing import TYPE_CHECKING

from PySide6 import QtCore

from handteach.gui.demo_views import DemoViews

if TYPE_CHECKING:
    from handteach.teach.demonstration import Demonstration
    from handteach.teach.machine import TeachMachine
    from handteach.teach.store import DemoLibrary


class DemoCatalog:
    """What the demonstrations panel asks for, answered from the library."""

    def __init__(self, library: DemoLibrary, teach: TeachMachine, views: DemoViews, *,
                 message: QtCore.SignalInstance, demos_listed: QtCore.SignalInstance,
                 path_ready: QtCore.SignalInstance, figures_ready: QtCore.SignalInstance,
                 episode_loaded: QtCore.SignalInstance, preview_ready: QtCore.SignalInstance) -> None:
        self.library = library
        self.teach = teach
        self.views = views
        self._message = message
        self._demos_listed = demos_listed
        self._path_ready = path_ready
        self._figures_ready = figures_ready
        self._episode_loaded = episode_loaded
        self._preview_ready = preview_ready
        self.reviewed: Demonstration | None = None   # the selected one, as loaded (what the cursor scrubs)

    def refresh(self, select: str | None = None) -> None:
        try:
            entries = self.library.entries()
        except Exception as exc:
            self._message.emit("error", f"cannot list the demonstrations: {exc}")
            return
        if select is None:
            select = self.teach.snapshot().selected
        self._demos_listed.emit(entries, select)

    def select(self, name: str) -> Demonstration | None:
        """What P plays from now on; the loaded demonstration, or None (nothing or unreadable)."""
        teach = self.teach
        if not name:
            teach.select(None)
            self._path_ready.emit(None)
            self._figures_ready.emit(None)
            return None
        try:
            demo = self.library.load(name)
        except Exception as exc:
            self._message.emit("error", f"cannot open '{name}': {exc}")
            return None
        result = teach.select(demo, name)
        if not result.accepted:
            self._message.emit("info", result.reason)
        self._path_ready.emit(self.views.ee_path(demo))
        self._figures_ready.emit(self.views.figures(name, demo))
        self.reviewed = demo
        self.emit_episode(name)
        return demo

    def emit_episode(self, name: str) -> None:
        demo = self.reviewed
        try:
            review = self.library.review(name)
        except Exception as exc:
            self._message.emit("error", str(exc))
            return
        times = [s.t_s for s in demo.steps] if demo is not None else []
        self._episode_loaded.emit(name, times, review.tag, review.trim_s, review.note)

    def preview(self, index: int) -> None:
        demo = self.reviewed
        if demo is None:
            return
        poses = self.views.pose_at(demo, index)
        if poses is not None:
            self._preview_ready.emit(poses)

    def save_review(self, name: str, tag: str | None, trim_s: tuple[float, float] | None, note: str) -> None:
        library = self.library
        try:
            library.set_tag(name, tag)
            if trim_s is None:
                library.clear_trim(name)
            else:
                start, end = trim_s
                library.set_trim(name, start, end)
            library.set_note(name, note)
        except Exception as exc:
            self._message.emit("error", str(exc))
            return
        self._message.emit("info", f"review of '{name}' saved (the recording itself is unchanged)")
        self.refresh(select=name)
        self.emit_episode(name)

    def rename(self, old: str, new: str) -> None:
        try:
            target = self.library.rename(old, new)
        except Exception as exc:
            self._message.emit("error", str(exc))
            return
        self._message.emit("info", f"renamed '{old}' to '{target.stem}'")
        self.refresh(select=target.stem)

    def delete(self, name: str) -> None:
        try:
            self.library.delete(name)
        except Exception as exc:
            self._message.emit("error", str(exc))
            return
        self._forget_selection(name)
        self._message.emit("info", f"deleted '{name}'")
        self.refresh()

    def delete_last(self) -> None:
        try:
            name = self.library.delete_last()
        except Exception as exc:
            self._message.emit("error", str(exc))
            return
        self._forget_selection(name)
        self._message.emit("info", f"moved '{name}' to the .deleted folder of the library")
        self.refresh()

    def _forget_selection(self, name: str) -> None:
        """A removed demonstration that was selected: nothing is selected, its path, figures and review go."""
        teach = self.teach
        if teach.snapshot().selected == name:
            teach.select(None)
            self._path_ready.emit(None)
            self._figures_ready.emit(None)
            self._episode_loaded.emit(None, [], None, None, "")
