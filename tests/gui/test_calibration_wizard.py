"""The calibration wizard, driven by the demo hand placed at known points, recovers the known
Seed-B mapping; degenerate captures and fits are refused with their messages."""

from __future__ import annotations

import numpy as np
import pytest
from PySide6 import QtCore, QtWidgets

from handteach.gui.calibration_wizard import CalibrationWizard
from handteach.gui.camera_view import bgr_to_qimage
from handteach.gui.tracking_worker import TrackedFrame
from handteach.hand.features import HandFeatures
from handteach.mapping.calibration import calibrations_dir, load_profile_named
from handteach.mapping.seed_b import SeedBConfig, SeedBMapping
from handteach.tracking.demo_hand import DemoHand, DemoKeyframe

pytest.importorskip("pytestqt")

KNOWN = SeedBConfig(center_x_px=(100.0, 540.0), waist_rad=(1.6, -1.6), prof_px=(70.0, 150.0),
                    shoulder_rad=(-1.2, 1.2), center_y_px=(60.0, 420.0), elbow_rad=(1.2, -1.5))


class Feed(QtCore.QObject):
    frame_ready = QtCore.Signal(object)

    def __init__(self) -> None:
        super().__init__()
        self.t_s = 0.0
        self.index = 0

    def show_hand(self, center_px, prof_px: float | None, seconds: float = 1.4, fps: float = 30.0) -> None:
        """The demo hand held still at a place (None: no hand) for a while of frame time."""
        hand = None
        if prof_px is not None:
            hand = DemoHand([DemoKeyframe((float(center_px[0]), float(center_px[1])), float(prof_px), hold_s=60.0)])
        for _ in range(int(seconds * fps)):
            observation = hand.observation_at(0.0, self.t_s, self.index) if hand is not None else None
            image = hand.render(observation) if hand is not None else np.zeros((480, 640, 3), np.uint8)
            self.frame_ready.emit(TrackedFrame(bgr_to_qimage(image), observation, fps, self.index, self.t_s))
            self.t_s += 1.0 / fps
            self.index += 1


@pytest.fixture
def wizard(qtbot):
    feed = Feed()
    wizard = CalibrationWizard("px100", "demo", feed=feed)
    qtbot.addWidget(wizard)
    wizard.show()
    qtbot.waitExposed(wizard)
    wizard.next()
    assert wizard.currentPage() is wizard.capture_page
    yield wizard, feed
    wizard.close()


def _place(q_rad) -> tuple[np.ndarray, float]:
    return SeedBMapping(KNOWN).features_for_joints(q_rad)


def test_wizard_recovers_the_known_mapping_and_saves_it(wizard, qtbot) -> None:
    wiz, feed = wizard
    page = wiz.capture_page
    prompts = wiz.shared.prompts
    assert len(prompts) >= 6

    feed.show_hand(None, None, seconds=0.5)
    assert "no hand" in page.message_label.text()
    assert len(wiz.shared.points) == 0

    center, prof = _place(prompts[0].q_rad)
    feed.show_hand(center, prof)
    assert len(wiz.shared.points) == 1
    # still at point 1's place while point 2 is prompted: refused, with what to do
    feed.show_hand(center, prof)
    assert len(wiz.shared.points) == 1
    assert "where point 1 was captured" in page.message_label.text()

    for prompt in prompts[1:]:
        center, prof = _place(prompt.q_rad)
        feed.show_hand(center, prof)
    assert page.isComplete()
    wiz.next()
    assert wiz.currentPage() is wiz.fit_page
    qtbot.waitUntil(lambda: not wiz.fit_page.fitting, timeout=10000)   # the fit runs off the GUI thread
    result = wiz.shared.result
    assert result is not None, wiz.fit_page.error_label.text()
    assert wiz.fit_page.table.rowCount() == len(prompts)
    assert "overall" in wiz.fit_page.overall_label.text()
    known, fitted = SeedBMapping(KNOWN), SeedBMapping(result.joint.config)
    for x, y, p in [(200, 150, 90), (320, 240, 110), (450, 330, 135)]:
        f = HandFeatures(np.array([x, y], float), float(p), 100.0, 1.0, True, (640, 480), 0.0)
        assert np.max(np.abs(known.joints_for_features(f)[:3] - fitted.joints_for_features(f)[:3])) < 0.05

    # live check: the ghost follows the hand with the new mapping
    wiz.next()
    assert wiz.currentPage() is wiz.live_page
    center, prof = _place(prompts[3].q_rad)
    feed.show_hand(center, prof, seconds=0.2)
    assert np.max(np.abs(wiz.live_page.last_ghost_q[:3] - prompts[3].q_rad[:3])) < 0.05

    wiz.next()
    wiz.save_page.name_edit.setText("bench A")
    with qtbot.waitSignal(wiz.calibrated, timeout=5000) as signal:
        wiz.button(QtWidgets.QWizard.WizardButton.FinishButton).click()
    profile, make_current = signal.args
    assert make_current and profile.name == "bench A"
    assert (calibrations_dir() / "bench A.json").is_file()
    assert load_profile_named("bench A").seed_b == result.joint.config


def test_wizard_refuses_a_hand_that_only_moves_sideways(wizard, qtbot) -> None:
    wiz, feed = wizard
    for i, _prompt in enumerate(wiz.shared.prompts):
        # the hand moves left to right from point to point; height and distance never change
        feed.show_hand((100.0 + 70.0 * (i % 7), 240.0), 110.0)
    assert wiz.capture_page.isComplete()
    wiz.next()
    qtbot.waitUntil(lambda: not wiz.fit_page.fitting, timeout=10000)
    assert wiz.shared.result is None
    assert "hardly moved nearer and farther" in wiz.fit_page.error_label.text()
    assert not wiz.fit_page.isComplete()


def test_wizard_draws_the_target_arm_from_meshes_read_off_the_gui_thread(wizard, qtbot) -> None:
    wiz, _feed = wizard
    view = wiz.capture_page.target_view
    qtbot.waitUntil(lambda: {"base_link", "forearm_link", "gripper_link"} <= set(view.link_names), timeout=10000)
    assert wiz.shared.meshes
