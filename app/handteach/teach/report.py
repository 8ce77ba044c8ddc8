"""A self-contained HTML report of a set of demonstrations: figures per demonstration, a
comparison per modality (camera, VR, demo hand) with box plots. Plots are PNGs drawn with
matplotlib's Agg canvas (no display, no global backend) and embedded as base64, so the page
is one file that opens anywhere."""

from __future__ import annotations

import base64
import html
import io
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from handteach.teach.demo_figures import MODALITIES, DemoFigures

# (attribute, column title, format) of the comparison
COMPARED = (("duration_s", "duration [s]", "{:.1f}"), ("path_length_m", "path [m]", "{:.3f}"),
            ("mean_speed_m_s", "mean speed [m/s]", "{:.3f}"), ("rms_jerk_m_s3", "RMS jerk [m/s³]", "{:.1f}"),
            ("holds", "holds", "{:.1f}"), ("gripper_events", "gripper events", "{:.1f}"))


# The per-demonstration table has 16 columns: in a smaller font, with headers that wrap, figures
# that do not ("0.582 ± 0.118" on one line) and names that break where they must (room for a
# default name, demo-YYYYmmdd-HHMMSS), it fits a page 1280 px wide; on a narrower page it
# scrolls inside its own box, and the page never grows wider than the window.
STYLE = ("body{font-family:sans-serif;margin:2em;color:#222}"
         ".table-box{max-width:100%;overflow-x:auto;margin:1em 0}"
         "table{border-collapse:collapse;font-size:0.85em}"
         "td,th{border:1px solid #ccc;padding:2px 4px;text-align:right}td{white-space:nowrap}"
         "th{background:#f3f3f3;vertical-align:bottom}td:first-child,th:first-child{text-align:left}"
         "td:first-child{white-space:normal;overflow-wrap:anywhere}.demos td:first-child{min-width:13em}"
         "img{max-width:100%}.bad{color:#c62828}")


@dataclass(frozen=True)
class Unreadable:
    name: str
    reason: str


def _png(fig: object) -> str:
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(fig)  # type: ignore[arg-type]
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=90, bbox_inches="tight")  # type: ignore[attr-defined]
    return base64.b64encode(buffer.getvalue()).decode("ascii")


def plain_tick_labels(ax: Any, y_values: Sequence[float] | np.ndarray | None = None) -> None:
    """Tick labels as plain numbers, never an offset or a power of ten ("1e−5+6.5"), which
    matplotlib falls back to when the spread is nearly nothing next to the values.

    A spread under a twentieth of the values' size is drawn over a tenth of it (±1 around 0),
    so the plain labels need few digits; a wider one keeps matplotlib's own limits.
    """
    from matplotlib.ticker import ScalarFormatter

    for axis in (ax.xaxis, ax.yaxis):
        formatter = axis.get_major_formatter()
        if isinstance(formatter, ScalarFormatter):     # not the box plots' category names
            formatter.set_useOffset(False)
            formatter.set_scientific(False)
    if y_values is None:
        return
    values = np.asarray(y_values, dtype=float)
    values = values[np.isfinite(values)]
    if not values.size:
        return
    low, high = float(values.min()), float(values.max())
    least_span = 0.1 * max(abs(low), abs(high)) or 2.0
    if high - low < least_span / 2:
        middle = 0.5 * (low + high)
        ax.set_ylim(middle - least_span / 2, middle + least_span / 2)


def path_speed_figure(fig_data: DemoFigures) -> Any:
    """Top view of the end-effector path and its speed over time."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7.0, 2.6))
    top, speed = fig.subplots(1, 2)
    top.plot(fig_data.path_m[:, 0], fig_data.path_m[:, 1], color="#1565c0", lw=1.2)
    top.plot(*fig_data.path_m[0, :2], "o", color="#2e7d32", label="start")
    top.plot(*fig_data.path_m[-1, :2], "s", color="#c62828", label="end")
    top.set_xlabel("x [m]")
    top.set_ylabel("y [m]")
    top.set_aspect("equal", adjustable="datalim")
    top.legend(fontsize=7, loc="best")
    top.set_title("end-effector path (top view)", fontsize=9)
    plain_tick_labels(top)
    speed.plot(fig_data.time_s, fig_data.speed_m_s, color="#6a1b9a", lw=1.0)
    speed.set_xlabel("time [s]")
    speed.set_ylabel("speed [m/s]")
    speed.set_title("end-effector speed", fontsize=9)
    plain_tick_labels(speed, fig_data.speed_m_s)
    return fig


def path_speed_png(fig_data: DemoFigures) -> str:
    return _png(path_speed_figure(fig_data))


def comparison_figure(figures: Sequence[DemoFigures]) -> Any:
    """Box plots of the compared figures, one box per modality present."""
    from matplotlib.figure import Figure

    present = [m for m in MODALITIES if any(f.modality == m for f in figures)]
    fig = Figure(figsize=(10.0, 2.8), layout="tight")
    axes = fig.subplots(1, 4)
    for ax, (attr, title, _) in zip(axes, COMPARED[:4], strict=False):
        groups = [[float(getattr(f, attr)) for f in figures if f.modality == m] for m in present]
        ax.boxplot(groups)
        ax.set_xticks(range(1, len(present) + 1), present)
        ax.set_title(title, fontsize=9)
        plain_tick_labels(ax, [v for group in groups for v in group])
    return fig


def comparison_png(figures: Sequence[DemoFigures]) -> str:
    return _png(comparison_figure(figures))


def _cell(value: object, fmt: str = "{}") -> str:
    if value is None:
        return "<td>—</td>"
    if isinstance(value, bool):
        return f"<td>{'yes' if value else 'no'}</td>"
    return f"<td>{html.escape(fmt.format(value))}</td>"


def build_report(figures: Sequence[DemoFigures], unreadable: Sequence[Unreadable] = (),
                 title: str = "Demonstrations") -> str:
    parts = [f"<!doctype html><html lang='en'><head><meta charset='utf-8'><title>{html.escape(title)}</title>",
             f"<style>{STYLE}</style>",
             f"</head><body><h1>{html.escape(title)}</h1>",
             f"<p>{len(figures)} demonstration(s). Path, speed and jerk of the end effector from the arm's joint "
             "positions; holds are gaps of more than 0.25 s between recorded steps (hand lost or control pose let "
             "go); success and placement error from the recorded object poses (sim recordings); replayed: played "
             "back on the simulated arm and judged like the validation (handteach report --replay N).</p>"]
    if figures:
        parts.append("<h2>By modality</h2><div class='table-box'><table><tr><th>modality</th><th>demos</th>"
                     + "".join(f"<th>{html.escape(t)} (mean ± sd)</th>" for _, t, _ in COMPARED)
                     + "<th>success</th><th>placement error [mm] (mean)</th><th>replayed: successes</th>"
                     "<th>replayed: placement error [mm] (mean)</th></tr>")
        for m in MODALITIES:
            group = [f for f in figures if f.modality == m]
            if not group:
                continue
            cells = []
            for attr, _, fmt in COMPARED:
                values = np.array([float(getattr(f, attr)) for f in group])
                cells.append(f"<td>{fmt.format(values.mean())} ± {fmt.format(values.std())}</td>")
            known = [f for f in group if f.success is not None]
            success = f"{sum(bool(f.success) for f in known)}/{len(known)}" if known else "—"
            errors = [f.placement_error_m for f in group if f.placement_error_m is not None]
            error = f"{1000 * float(np.mean(errors)):.1f}" if errors else "—"
            cycles = sum(f.replay_cycles for f in group)
            replayed = f"{sum(f.replay_successes for f in group)}/{cycles}" if cycles else "—"
            replay_errors = [f.replay_error_m for f in group if f.replay_error_m is not None]
            replay_error = f"{1000 * float(np.mean(replay_errors)):.1f}" if replay_errors else "—"
            parts.append(f"<tr><td>{m}</td><td>{len(group)}</td>{''.join(cells)}<td>{success}</td><td>{error}</td>"
                         f"<td>{replayed}</td><td>{replay_error}</td></tr>")
        parts.append("</table></div>")
        parts.append(f"<img class='plot' alt='comparison by modality' src='data:image/png;base64,"
                     f"{comparison_png(figures)}'>")
        parts.append("<h2>Demonstrations</h2><div class='table-box'><table class='demos'>"
                     "<tr><th>name</th><th>modality</th><th>robot</th><th>steps</th>"
                     "<th>duration [s]</th><th>path [m]</th><th>mean speed [m/s]</th><th>peak speed [m/s]</th>"
                     "<th>RMS jerk [m/s³]</th><th>holds</th><th>hold time [s]</th><th>gripper events</th>"
                     "<th>success</th><th>placement error [mm]</th><th>replayed: successes</th>"
                     "<th>replayed: placement error [mm]</th></tr>")
        for f in figures:
            error_mm = None if f.placement_error_m is None else 1000 * f.placement_error_m
            replayed_cell: str | None = f"{f.replay_successes}/{f.replay_cycles}" if f.replay_cycles else None
            replay_mm = None if f.replay_error_m is None else 1000 * f.replay_error_m
            parts.append("<tr>" + _cell(f.name) + _cell(f.modality) + _cell(f.robot) + _cell(f.steps)
                         + _cell(f.duration_s, "{:.2f}") + _cell(f.path_length_m, "{:.3f}")
                         + _cell(f.mean_speed_m_s, "{:.3f}") + _cell(f.peak_speed_m_s, "{:.3f}")
                         + _cell(f.rms_jerk_m_s3, "{:.1f}") + _cell(f.holds) + _cell(f.hold_time_s, "{:.2f}")
                         + _cell(f.gripper_events) + _cell(f.success) + _cell(error_mm, "{:.1f}")
                         + _cell(replayed_cell) + _cell(replay_mm, "{:.1f}") + "</tr>")
        parts.append("</table></div>")
        for f in figures:
            parts.append(f"<h3>{html.escape(f.name)}</h3><img class='plot' alt='path and speed of "
                         f"{html.escape(f.name)}' src='data:image/png;base64,{path_speed_png(f)}'>")
    if unreadable:
        parts.append("<h2>Not included</h2><ul>")
        parts.extend(f"<li class='bad'>{html.escape(u.name)}: {html.escape(u.reason)}</li>" for u in unreadable)
        parts.append("</ul>")
    parts.append("</body></html>")
    return "\n".join(parts)
