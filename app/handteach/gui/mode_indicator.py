"""Big coloured tiles that say what the system is doing, readable from across a bench.

Teach state, control active (activation pose) or not, mapping mode, the grasp mode
(approach / grasp / transport with its grasp margin / release), tracking, device, and the hand's
gesture (with its confidence; green once it has been held long enough to count).
Colour carries the meaning at a distance; the word confirms it up close.
"""

from __future__ import annotations

from dataclasses import dataclass

from PySide6 import QtCore, QtGui, QtWidgets

from handteach.hand.gestures import PROGRAM_GESTURES

GREEN, RED, BLUE, AMBER, GREY, PURPLE = "#2e9e4f", "#d63a3a", "#2f7de0", "#e09a1f", "#6d737d", "#8e5bd6"

TEACH_COLORS = {"Idle": GREY, "Recording": RED, "Playing": BLUE, "Looping": BLUE}
GRASP_COLORS = {"approach": GREY, "grasp": AMBER, "transport": GREEN, "release": PURPLE}
DEVICE_COLORS = {"connected": GREEN, "moving": BLUE, "stopped": AMBER, "error": RED, "disconnected": GREY}


@dataclass(frozen=True)
class IndicatorState:
    teach: str = "Idle"              # Idle | Recording | Playing
    control_active: bool = False     # the activation pose is held: the hand drives the arm
    mapping: str = "joint"           # joint | cartesian
    tracking_ok: bool = False
    device: str = "disconnected"     # connected | moving | stopped | error | disconnected
    control_paused: bool = False     # STOP (or a playback's end): a fist, then fingers up, re-arms
    control_suspended: bool = False  # the calibration wizard is open: the hand does not drive the arm
    grasp_mode: str | None = None    # approach | grasp | transport | release; None: no grasp modes
    grasp_margin: float | None = None  # during transport: how far the required wrench is inside the GWS
    grasp_object: str | None = None  # what the operator goes for, or holds
    grasp_feasible: bool = False     # F(q): the open fingers are around it (a pinch now grasps)
    device_hint: str = ""            # why the arm is in error, in two words ("master lost")
    gesture: str | None = None       # the hand's gesture now (hand.gestures names), None: none
    gesture_confidence: float = 0.0
    gesture_held: bool = False       # held long enough: it has fired


def gesture_words(name: str) -> str:
    """A gesture's name as the tile shows it: "thumbs_up" → "THUMBS UP", "fingers_3" → "3 FINGERS"."""
    if name.startswith("fingers_"):
        count = name.removeprefix("fingers_")
        return f"{count} FINGER{'S' if count != '1' else ''}"
    return name.replace("_", " ").upper()


class _Tile(QtWidgets.QLabel):
    VALUE_PT = 22      # the word read from across the bench
    MIN_VALUE_PT = 10  # a narrow window shrinks the word down to this rather than cutting it

    def __init__(self, caption: str) -> None:
        super().__init__()
        self.caption = caption
        self.setAlignment(QtCore.Qt.AlignmentFlag.AlignCenter)
        # room for a hint line (a tile that shows one does not jump); narrow enough that seven tiles,
        # the strip chart and the panel fit a 1600 px screen: the word and hint shrink to fit
        self.setMinimumSize(104, 82)
        self.setSizePolicy(QtWidgets.QSizePolicy.Policy.Expanding, QtWidgets.QSizePolicy.Policy.Fixed)
        self.value = ""
        self.color = ""
        self.hint = ""
        self.value_pt = self.VALUE_PT
        self._explanation = ""

    def show_value(self, value: str, color: str, hint: str = "", explanation: str = "") -> None:
        if (value, color, hint) == (self.value, self.color, self.hint):
            return
        self.value, self.color, self.hint = value, color, hint
        # the hint is short enough for the narrowest tile; the tooltip says it in full
        self._explanation = explanation or hint
        self.setStyleSheet(f"QLabel {{ background: {color}; color: white; border-radius: 8px; padding: 4px; }}")
        self._render()

    def minimumSizeHint(self) -> QtCore.QSize:
        return self.minimumSize()   # the word shrinks to fit: the tile never needs more

    def resizeEvent(self, event: QtGui.QResizeEvent) -> None:
        super().resizeEvent(event)
        self._render()

    def _fitting_pt(self, text: str | None = None, largest_pt: int | None = None,
                    smallest_pt: int | None = None) -> int:
        """The largest point size, down to the smallest, at which the text fits the tile's width."""
        text = self.value if text is None else text
        largest_pt = self.VALUE_PT if largest_pt is None else largest_pt
        smallest_pt = self.MIN_VALUE_PT if smallest_pt is None else smallest_pt
        room = self.contentsRect().width() - 6
        font = QtGui.QFont(self.font())
        font.setBold(True)
        for pt in range(largest_pt, smallest_pt - 1, -1):
            font.setPointSize(pt)
            if QtGui.QFontMetrics(font).horizontalAdvance(text) <= room:
                return pt
        return smallest_pt

    def _render(self) -> None:
        pt = self._fitting_pt()
        text = self._html(pt)
        if text != self.text():
            self.value_pt = pt
            self.setText(text)
        # in the narrowest window a long word ("DISCONNECTED") may still be cut: the tooltip says it
        cut = pt == self.MIN_VALUE_PT and not self._fits(self.value, pt)
        tip = "\n".join(t for t in ((f"{self.caption}: {self.value}" if cut else ""), self._explanation) if t)
        if tip != self.toolTip():
            self.setToolTip(tip)

    def _fits(self, text: str, pt: int) -> bool:
        font = QtGui.QFont(self.font())
        font.setBold(True)
        font.setPointSize(pt)
        return QtGui.QFontMetrics(font).horizontalAdvance(text) <= self.contentsRect().width() - 6

    def _html(self, value_pt: int) -> str:
        # the hint shrinks like the word (10 pt down to 7 pt) rather than run past the tile's edge
        hint_pt = self._fitting_pt(self.hint, 10, 7) if self.hint else 10
        hint_html = f"<div style='font-size:{hint_pt}pt; font-weight:bold'>{self.hint}</div>" if self.hint else ""
        return (f"<div style='font-size:11pt'>{self.caption}</div>"
                f"<div style='font-size:{value_pt}pt; font-weight:bold'>{self.value}</div>{hint_html}")


class ModeIndicator(QtWidgets.QWidget):
    def __init__(self, parent: QtWidgets.QWidget | None = None) -> None:
        super().__init__(parent)
        layout = QtWidgets.QHBoxLayout(self)
        layout.setContentsMargins(0, 0, 0, 0)
        layout.setSpacing(8)
        self.teach = _Tile("TEACH")
        self.control = _Tile("CONTROL")
        self.mapping = _Tile("MAPPING")
        self.grasp = _Tile("GRASP")
        self.tracking = _Tile("TRACKING")
        self.device = _Tile("ARM")
        self.gesture = _Tile("GESTURE")
        self.gesture.setMinimumWidth(92)   # the smallest tile: the words shrink to fit
        for tile in (self.teach, self.control, self.mapping, self.grasp, self.tracking, self.device, self.gesture):
            layout.addWidget(tile)
        self._state: IndicatorState | None = None
        self.set_state(IndicatorState())

    @property
    def state(self) -> IndicatorState:
        assert self._state is not None
        return self._state

    def set_state(self, state: IndicatorState) -> None:
        if state == self._state:
            return
        self._state = state
        self.teach.show_value(state.teach.upper(), TEACH_COLORS.get(state.teach, GREY))
        if state.control_suspended:
            self.control.show_value("OFF", GREY, "calibrating")
        elif state.control_active:
            self.control.show_value("ACTIVE", GREEN)
        elif state.control_paused:
            # after STOP the hand is still in the pose: say what re-arms the arm
            self.control.show_value("PAUSED", AMBER, "fist, then fingers up",
                                    "paused: make a fist, then raise the fingers to drive the arm again")
        else:
            self.control.show_value("OFF", GREY)
        self.mapping.show_value(state.mapping.upper(), PURPLE if state.mapping == "cartesian" else GREY)
        mode = state.grasp_mode
        if mode is None:
            self.grasp.show_value("—", GREY)
        else:
            if mode == "transport" and state.grasp_margin is not None:
                hint = f"margin {state.grasp_margin:.2f}"
            elif mode == "approach" and state.grasp_object and state.grasp_feasible:
                hint = f"around {state.grasp_object}: pinch"
            else:
                hint = f"→ {state.grasp_object}" if mode == "approach" and state.grasp_object else \
                    state.grasp_object or ""
            self.grasp.show_value(mode.upper(), GRASP_COLORS.get(mode, GREY), hint)
        self.tracking.show_value("OK" if state.tracking_ok else "LOST", GREEN if state.tracking_ok else AMBER)
        self.device.show_value(state.device.upper(), DEVICE_COLORS.get(state.device, GREY),
                               state.device_hint if state.device == "error" else "")
        self._show_gesture(state)

    def _show_gesture(self, state: IndicatorState) -> None:
        name = state.gesture if state.tracking_ok else None
        if name is None:
            self.gesture.show_value("—", GREY)
            return
        hint = f"{state.gesture_confidence:.0%}" + (" · held" if state.gesture_held else "")
        if name not in PROGRAM_GESTURES:
            # the live loop's own poses (the open hand steers, the fist lets go): shown, not a command
            self.gesture.show_value(gesture_words(name), GREY, hint, f"{name}: a teaching pose, not a program gesture")
        else:
            self.gesture.show_value(gesture_words(name), GREEN if state.gesture_held else BLUE, hint,
                                    f"{name}, confidence {state.gesture_confidence:.0%}"
                                    + (": held long enough to count" if state.gesture_held else ""))
