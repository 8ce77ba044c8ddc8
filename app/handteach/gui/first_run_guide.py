"""The first-run guide: a short overlay on the camera pane with the three things to know.

The activation pose, the pinch, and R/P/L. Each step lights up while the hand in view (the
demo hand acts them out) is doing it. The guide takes no mouse click and no key: every
shortcut goes on working through it. The window hides it after the first recording; the
Help menu shows it again.
"""

from __future__ import annotations

from PySide6 import QtCore, QtGui, QtWidgets

from handteach.hand.features import HandFeatures

PINCH_RATIO_CLOSED = 0.35   # thumb–index distance over hand size below which the guide calls it a pinch

STEPS = (
    ("pose", "1. Activation pose: hold your hand up, fingers open — the arm follows it. A fist lets go."),
    ("pinch", "2. Pinch thumb and index together: the gripper closes. Open them: it opens."),
    ("keys", "3. R records (R again stops) · P plays it back · L loops · Space or Esc stops the arm."),
)
BACKGROUND_RGBA = (20, 24, 30, 215)
CORNER_RADIUS_PX = 8
IDLE_CSS = "color: #d8dde3;"
LIT_CSS = "color: #ffffff; background: #2e9e4f; border-radius: 4px; font-weight: bold;"


class FirstRunGuide(QtWidgets.QWidget):
    """Sits over the bottom of its parent (the camera pane) and follows its size.

    The pane repaints with every camera frame, and so does whatever lies over it. The guide's
    text (word-wrapped, style-sheeted labels: the costliest widgets to paint) is therefore laid
    out in a widget that is never shown and drawn into a picture when it changes; each frame
    only blends that picture onto the pane.
    """

    def __init__(self, parent: QtWidgets.QWidget) -> None:
        super().__init__(parent)
        self.setObjectName("firstRunGuide")
        # never in the way: clicks go through to the pane, keys to the window's shortcuts
        self.setAttribute(QtCore.Qt.WidgetAttribute.WA_TransparentForMouseEvents)
        self.setFocusPolicy(QtCore.Qt.FocusPolicy.NoFocus)
        self._content = QtWidgets.QWidget(self)   # the text's layout; drawn, never shown
        self._content.hide()
        layout = QtWidgets.QVBoxLayout(self._content)
        layout.setContentsMargins(10, 8, 10, 8)
        layout.setSpacing(3)
        self.title = QtWidgets.QLabel("Getting started")
        self.title.setStyleSheet("color: white; font-weight: bold; font-size: 12pt;")
        self.title.setWordWrap(True)
        layout.addWidget(self.title)
        self.step_labels: dict[str, QtWidgets.QLabel] = {}
        for key, text in STEPS:
            label = QtWidgets.QLabel(text)
            label.setWordWrap(True)
            label.setMargin(2)
            label.setStyleSheet(IDLE_CSS)
            layout.addWidget(label)
            self.step_labels[key] = label
        self._picture: QtGui.QPixmap | None = None
        self.lit: str | None = None
        parent.installEventFilter(self)
        self.set_demo(False)
        self._place()

    def set_demo(self, demo: bool) -> None:
        text = "Getting started — the demo hand shows each step" if demo else "Getting started"
        if text != self.title.text():
            self.title.setText(text)
            self._place()

    def show_hand(self, features: HandFeatures | None, recording: bool = False) -> None:
        """Light the step the hand is doing now (None: no hand in view)."""
        lit: str | None = None
        if recording:
            lit = "keys"
        elif features is not None and features.active:
            lit = "pinch" if features.pinch_ratio < PINCH_RATIO_CLOSED else "pose"
        if lit == self.lit:
            return
        self.lit = lit
        for key, label in self.step_labels.items():
            label.setStyleSheet(LIT_CSS if key == lit else IDLE_CSS)
        self._place()   # a lit (bold) step can wrap onto one more line

    def eventFilter(self, watched: QtCore.QObject, event: QtCore.QEvent) -> bool:
        if watched is self.parent() and event.type() == QtCore.QEvent.Type.Resize:
            self._place()
        return False

    def showEvent(self, event: object) -> None:
        self._place()
        super().showEvent(event)  # type: ignore[arg-type]

    def paintEvent(self, event: QtGui.QPaintEvent) -> None:  # noqa: N802 (Qt's name)
        if self._picture is None:
            self._picture = self._draw_picture()
        painter = QtGui.QPainter(self)
        painter.drawPixmap(0, 0, self._picture)
        painter.end()

    def _draw_picture(self) -> QtGui.QPixmap:
        ratio = self.devicePixelRatioF()
        picture = QtGui.QPixmap(self.size() * ratio)
        picture.setDevicePixelRatio(ratio)
        picture.fill(QtCore.Qt.GlobalColor.transparent)
        painter = QtGui.QPainter(picture)
        painter.setRenderHint(QtGui.QPainter.RenderHint.Antialiasing)
        painter.setPen(QtCore.Qt.PenStyle.NoPen)
        painter.setBrush(QtGui.QColor(*BACKGROUND_RGBA))
        painter.drawRoundedRect(QtCore.QRectF(self.rect()), CORNER_RADIUS_PX, CORNER_RADIUS_PX)
        # the labels only (their own backgrounds included), over the translucent box
        self._content.render(painter, QtCore.QPoint(0, 0), QtGui.QRegion(),
                             QtWidgets.QWidget.RenderFlag.DrawChildren)
        painter.end()
        return picture

    def _place(self) -> None:
        parent = self.parentWidget()
        if parent is None:
            return
        margin = 12
        width = max(parent.width() - 2 * margin, 200)
        layout = self._content.layout()
        # word-wrapped steps: their height for this width (bold text of a lit step included)
        layout.activate()
        height = (layout.totalHeightForWidth(width) + 8 if layout.hasHeightForWidth()
                  else self._content.sizeHint().height())
        self._content.resize(width, height)
        layout.activate()
        self._picture = None     # drawn anew at the next paint
        # the bottom of the pane: the state overlay is at the top left
        self.setGeometry(margin, max(parent.height() - height - margin - 28, margin), width, height)
        self.raise_()
        self.update()
