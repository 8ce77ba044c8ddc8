"""The GRASP tile: the grasp mode, the margin during transport, the object gone for."""

from __future__ import annotations

import pytest

pytest.importorskip("pytestqt")

from handteach.gui.mode_indicator import GRASP_COLORS, GREY, IndicatorState, ModeIndicator  # noqa: E402


def test_grasp_tile_shows_mode_margin_and_object(qtbot) -> None:
    indicator = ModeIndicator()
    qtbot.addWidget(indicator)
    tile = indicator.grasp
    assert tile.value == "—" and tile.color == GREY     # the joint mapping: no grasp modes
    indicator.set_state(IndicatorState(mapping="cartesian", grasp_mode="approach", grasp_object="cube"))
    assert (tile.value, tile.hint) == ("APPROACH", "→ cube")
    indicator.set_state(IndicatorState(mapping="cartesian", grasp_mode="approach", grasp_object="cube",
                                       grasp_feasible=True))
    assert tile.hint == "around cube: pinch"
    indicator.set_state(IndicatorState(mapping="cartesian", grasp_mode="transport", grasp_margin=0.4237,
                                       grasp_object="cube"))
    assert (tile.value, tile.hint, tile.color) == ("TRANSPORT", "margin 0.42", GRASP_COLORS["transport"])
    assert "margin 0.42" in tile.text()
    # no margin known (a retargeter without the wrench constraint): the object instead
    indicator.set_state(IndicatorState(mapping="cartesian", grasp_mode="transport", grasp_object="cube"))
    assert tile.hint == "cube"
    indicator.set_state(IndicatorState(mapping="cartesian", grasp_mode="release"))
    assert tile.value == "RELEASE" and tile.color == GRASP_COLORS["release"]


def test_window_shows_the_live_grasp_mode_and_records_it(main_window, qtbot) -> None:
    """The Cartesian mapping in the Seed-B scene runs the mode machine: the tile shows it and
    every step recorded meanwhile carries it."""
    from handteach.teach.store import DemoLibrary, read_demonstration

    w = main_window
    w.mapping_combo.setCurrentIndex(w.mapping_combo.findData("cartesian"))
    qtbot.waitUntil(lambda: w.mode_indicator.state.mapping == "cartesian", timeout=5000)
    # the loop is rebuilt on the worker: the demo hand's opening fist must come after that
    qtbot.waitUntil(lambda: getattr(getattr(w.control_worker._live, "mapping", None), "name", "") == "cartesian",
                    timeout=10000)
    w.start_source("demo")
    qtbot.waitUntil(lambda: w._control.control_active, timeout=40000)
    qtbot.waitUntil(lambda: w.mode_indicator.state.grasp_mode == "approach"
                    and w.mode_indicator.grasp.hint == "→ cube", timeout=5000)
    w.press_key("r")
    qtbot.waitUntil(lambda: w._steps >= 5, timeout=10000)
    w.press_key("r")
    library = DemoLibrary()
    qtbot.waitUntil(lambda: len(library.entries()) == 1 and bool(library.entries()[0].steps), timeout=5000)
    demo = read_demonstration(library.entries()[0].path)
    assert demo.steps and all(step.mode in ("approach", "grasp", "transport", "release") for step in demo.steps)
