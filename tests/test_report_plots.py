"""The report's plots label their axes with plain numbers of few digits: no offset ("1e−5+6.5")
and no power of ten, also when the figures compared differ by almost nothing, and every value
stays in view."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg

from handteach.teach.demo_figures import DemoFigures
from handteach.teach.report import COMPARED, comparison_figure, path_speed_figure


def _figures(rng: np.random.Generator, size: float, relative_spread: float) -> list[DemoFigures]:
    """Demonstrations of every modality whose compared figures are about ``size`` times a typical
    value, spread by ``relative_spread`` of it."""
    def near(typical: float, n: int | None = None) -> np.ndarray | float:
        value = typical * size * (1.0 + relative_spread * rng.uniform(-1.0, 1.0, n))
        return value if n is not None else float(value)

    out = []
    for i, modality in enumerate(["camera", "camera", "vr", "demo", "demo"]):
        time_s = np.linspace(0.0, 2.0, 60)
        # a path straight along x: its y spread is nearly nothing too
        path_m = np.c_[np.linspace(0.1, 0.25, 60), 0.05 + 0.05 * relative_spread * rng.uniform(-1, 1, 60),
                       np.full(60, 0.1)]
        out.append(DemoFigures(f"take-{i}", modality, "px100", 60, near(6.5), near(0.3), near(0.15), near(0.4),
                               near(3.0), 0, 0.0, 2, None, None, time_s, np.asarray(near(0.15, 60)), path_m))
    return out


def _drawn(fig: object) -> list[object]:
    FigureCanvasAgg(fig).draw()   # type: ignore[arg-type]
    return list(fig.axes)          # type: ignore[attr-defined]


def _plain_number(text: str) -> bool:
    try:
        float(text.replace("−", "-"))
    except ValueError:
        return False
    return "e" not in text.lower() and "×" not in text


def _significant_digits(text: str) -> int:
    return len(text.replace("−", "").replace("-", "").replace(".", "").strip("0"))


@pytest.mark.parametrize("relative_spread", [0.0, 1e-9, 1e-6, 1e-3, 0.3])
@pytest.mark.parametrize("size", [1e-4, 1.0, 1e4])
def test_axes_have_plain_tick_labels_and_show_every_value(relative_spread: float, size: float) -> None:
    figures = _figures(np.random.default_rng(int(relative_spread * 1e9) + int(size * 1e4)), size, relative_spread)
    axes = _drawn(comparison_figure(figures)) + _drawn(path_speed_figure(figures[0]))
    assert len(axes) == 4 + 2
    for ax in axes:
        for axis in (ax.xaxis, ax.yaxis):
            assert axis.get_offset_text().get_text() == "", f"{ax.get_title()}: offset {axis.get_offset_text()}"
        labels = [t.get_text() for t in ax.get_yticklabels() if t.get_text()]
        assert labels and all(_plain_number(text) for text in labels), f"{ax.get_title()}: {labels}"
        assert len(set(labels)) == len(labels), f"{ax.get_title()}: labels repeat {labels}"
        # a spread of nearly nothing is not drawn so finely that each label needs many digits
        assert max(_significant_digits(text) for text in labels) <= 4, f"{ax.get_title()}: {labels}"
    # the compared figures all lie inside their box plot's limits
    for ax, (attr, title, _) in zip(axes[:4], COMPARED, strict=False):
        low, high = ax.get_ylim()
        values = [getattr(f, attr) for f in figures]
        assert ax.get_title() == title and low <= min(values) and max(values) <= high
