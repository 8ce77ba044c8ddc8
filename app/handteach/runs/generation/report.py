"""A generation's HTML report: where its scenes put the part on the table (kept and failed), its
success by the part's distance from the source's placement, and why attempts failed."""

from __future__ import annotations

import html
from collections import Counter
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from handteach.robot.scene import load_scene
from handteach.runs.generation.campaign import read_generation
from handteach.runs.generation.episode import AttemptResult
from handteach.teach.report import STYLE, _png

FAILURE_COLOURS = {"refused": "#8e24aa", "not_picked": "#e53935", "dropped": "#fb8c00", "outside_target": "#fdd835",
                   "stopped": "#6d4c41", "limit": "#3949ab", "error": "#000000"}
DISTANCE_BINS_M = (0.0, 0.01, 0.02, 0.03, 0.04, 0.05, 0.06, 0.08)


def placement_map_figure(attempts: Sequence[AttemptResult], scene_name: str,
                         sources_xy: Sequence[Sequence[float]]) -> Any:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6.4, 5.2))
    ax = fig.add_subplot(1, 1, 1)
    kept = [a for a in attempts if a.ok]
    ax.scatter([a.part_xy_m[0] for a in kept], [a.part_xy_m[1] for a in kept], s=14, c="#43a047",
               label=f"part, kept ({len(kept)})")
    for reason, colour in FAILURE_COLOURS.items():
        failed = [a for a in attempts if a.outcome == reason]
        if failed:
            ax.scatter([a.part_xy_m[0] for a in failed], [a.part_xy_m[1] for a in failed], s=22, c=colour,
                       marker="x", label=f"part, {reason.replace('_', ' ')} ({len(failed)})")
    targets = [a.target_xy_m for a in attempts if a.target_xy_m != (0.0, 0.0)]
    if targets:
        ax.scatter([t[0] for t in targets], [t[1] for t in targets], s=8, c="#90a4ae", label="destination")
    if sources_xy:
        ax.scatter([p[0] for p in sources_xy], [p[1] for p in sources_xy], s=120, facecolors="none",
                   edgecolors="#1e88e5", linewidths=2, label="source's part")
    ax.scatter([0.0], [0.0], s=80, marker="s", c="#424242", label="arm base")
    try:
        for obj in load_scene(scene_name).obstacles:
            ax.add_patch(_footprint(obj))
    except (FileNotFoundError, ValueError):
        pass
    ax.set_aspect("equal")
    ax.set_xlabel("x [m] (arm base frame)")
    ax.set_ylabel("y [m]")
    ax.set_title("Scenes of the generation, seen from above")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.02, 0.5))
    return fig


def _footprint(obj: Any) -> Any:
    from matplotlib.patches import Rectangle
    from matplotlib.transforms import Affine2D

    hx, hy = obj.half_extents_m[0], obj.half_extents_m[1]
    patch = Rectangle((-hx, -hy), 2 * hx, 2 * hy, fill=False, ec="#a1887f", ls="--", lw=1)
    patch.set_transform(Affine2D().rotate(obj.yaw_rad).translate(obj.position_m[0], obj.position_m[1]))
    return patch


def success_by_distance(attempts: Sequence[AttemptResult]) -> list[tuple[float, float, int, int]]:
    """(from m, to m, kept, attempts) per band of the part's distance from the source's placement."""
    bands = []
    edges = list(DISTANCE_BINS_M) + [np.inf]
    for low, high in zip(edges, edges[1:], strict=False):
        inside = [a for a in attempts if low <= a.distance_from_source_m < high]
        if inside:
            bands.append((low, high, sum(a.ok for a in inside), len(inside)))
    return bands


def distance_figure(attempts: Sequence[AttemptResult]) -> Any:
    from matplotlib.figure import Figure

    bands = success_by_distance(attempts)
    fig = Figure(figsize=(6.4, 3.2))
    ax = fig.add_subplot(1, 1, 1)
    labels = [f"{100 * lo:.0f}–{100 * hi:.0f}" if np.isfinite(hi) else f"≥ {100 * lo:.0f}" for lo, hi, _, _ in bands]
    rates = [100 * k / n for _, _, k, n in bands]
    bars = ax.bar(labels, rates, color="#43a047")
    for bar, (_, _, k, n) in zip(bars, bands, strict=True):
        ax.annotate(f"{k}/{n}", (bar.get_x() + bar.get_width() / 2, bar.get_height()), ha="center", va="bottom",
                    fontsize=8)
    ax.set_ylim(0, 110)
    ax.set_xlabel("the part's distance from where the source found it [cm]")
    ax.set_ylabel("kept [%]")
    ax.set_title("Success by distance from the source's placement")
    return fig


def build_generation_report(folder: Path) -> tuple[str, dict[str, Any]]:
    """The page and its figures (JSON) for a generation folder."""
    header, attempts = read_generation(folder)
    settings = header.get("settings", {})
    kept = [a for a in attempts if a.ok]
    reasons = Counter(a.outcome for a in attempts if not a.ok)
    sources = {str(raw.get("name")): raw for raw in header.get("sources", [])}
    sources_xy = [raw["object_xy_m"] for raw in sources.values() if "object_xy_m" in raw]
    # which arm each kept episode's source demonstration was made on
    source_arms = Counter(str(sources.get(a.source, {}).get("source_robot", settings.get("robot"))) for a in kept)
    figures = {
        "requested": header.get("requested"), "kept": len(kept), "attempts": len(attempts),
        "success_rate": round(len(kept) / len(attempts), 4) if attempts else 0.0,
        "failures": dict(reasons), "robot": settings.get("robot"), "scene": settings.get("scene"),
        "source_arms": dict(source_arms), "sources": settings.get("sources", []),
        "success_by_distance": [{"from_m": lo, "to_m": None if not np.isfinite(hi) else hi, "kept": k, "attempts": n}
                                for lo, hi, k, n in success_by_distance(attempts)],
    }
    title = f"Generation in {folder.name}"
    parts = [f"<!doctype html><html lang='en'><head><meta charset='utf-8'><title>{html.escape(title)}</title>",
             f"<style>{STYLE}</style></head><body><h1>{html.escape(title)}</h1>",
             f"<p>{len(kept)} of {header.get('requested')} requested episodes kept from {len(attempts)} attempts "
             f"({100 * figures['success_rate']:.1f} % success) on the simulated "
             f"{html.escape(str(settings.get('robot')))}"
             f" in scene {html.escape(str(settings.get('scene')))}; placement noise "
             f"{1000 * float(settings.get('placement_noise_m', 0)):.0f} mm, ±{settings.get('yaw_noise_deg', 0):g}°"
             f"{', destination moved' if settings.get('move_target') else ''}; seed {settings.get('seed')}. "
             f"Sources: {html.escape(', '.join(settings.get('sources', [])))} "
             f"(episodes by source arm: {html.escape(', '.join(f'{k} {v}' for k, v in source_arms.items()) or '—')}"
             ").</p>"]
    parts.append("<img class='plot' alt='map of the placements' src='data:image/png;base64,"
                 f"{_png(placement_map_figure(attempts, str(settings.get('scene', '')), sources_xy))}'>")
    if attempts:
        parts.append("<img class='plot' alt='success by distance' src='data:image/png;base64,"
                     f"{_png(distance_figure(attempts))}'>")
    parts.append("<h2>Why attempts failed</h2>")
    if reasons:
        parts.append("<div class='table-box'><table><tr><th>reason</th><th>attempts</th>"
                     "<th style='text-align:left'>one of them, in words</th></tr>")
        for reason, n in reasons.most_common():
            example = next((a.reason or "" for a in attempts if a.outcome == reason), "")
            parts.append(f"<tr><td style='white-space:nowrap'>{html.escape(reason.replace('_', ' '))}</td><td>{n}</td>"
                         f"<td style='text-align:left;white-space:normal'>{html.escape(example[:160])}</td></tr>")
        parts.append("</table></div>")
    else:
        parts.append("<p>None failed.</p>")
    parts.append("</body></html>")
    return "\n".join(parts), figures


__all__ = ["build_generation_report", "success_by_distance"]
