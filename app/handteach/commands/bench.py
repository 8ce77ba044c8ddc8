"""``handteach bench``: benchmarks, each a section measured side by side in one run.

Sections live in ``handteach.bench.<section>`` with ``run(options) -> dict`` and
``table(result) -> str``. Medians and ratios are reported: these machines are noisy.
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys

# section name -> module
SECTIONS: dict[str, str] = {
    "tracking": "handteach.bench.tracking",
    "retarget": "handteach.bench.retarget",
    "export": "handteach.bench.export",
    "vr": "handteach.bench.vr",
    "modes": "handteach.bench.modes",
    "sim": "handteach.bench.sim",
    "ros": "handteach.bench.ros",
    "latency": "handteach.bench.latency",
    "adapt": "handteach.bench.adapt",
    "workspace_camera": "handteach.bench.workspace_camera",
    "sim_camera": "handteach.bench.sim_camera",
    "gestures": "handteach.bench.gestures",
    "calibration": "handteach.bench.calibration",
    "generate": "handteach.bench.generate",
}
# the window's sections run only with --gui (they need a display)
GUI_SECTIONS = {"gui": "handteach.bench.gui", "soak": "handteach.bench.soak"}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="print one JSON object, a key per section")
    parser.add_argument("--only", action="append", default=[], metavar="SECTION",
                        help="run only this section (repeatable)")
    parser.add_argument("--gui", action="store_true",
                        help="also the window's sections: GUI-thread stalls (gui) and a short soak (soak)")
    parser.add_argument("--quick", action="store_true", help="shorter runs (for smoke tests)")


def machine() -> dict[str, object]:
    """What the figures were measured on: they differ several times between machines."""
    import os
    import platform

    model = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            for line in f:
                if line.startswith("model name"):
                    model = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    load = [round(x, 2) for x in os.getloadavg()] if hasattr(os, "getloadavg") else []
    return {"cpu": model, "cores": os.cpu_count(), "load_average": load}


def run(args: argparse.Namespace) -> int:
    sections = dict(SECTIONS)
    if args.gui:
        sections.update(GUI_SECTIONS)
    if args.only:
        unknown = [name for name in args.only if name not in sections]
        if unknown:
            known = ", ".join(sections) + ("" if args.gui else f" ({', '.join(GUI_SECTIONS)} with --gui)")
            print(f"handteach bench: no section {', '.join(repr(u) for u in unknown)} (sections: {known})",
                  file=sys.stderr)
            return 2
        sections = {k: v for k, v in sections.items() if k in args.only}
    results: dict[str, dict] = {"machine": machine()}
    if not args.json:
        m = results["machine"]
        print(f"machine: {m['cpu']}, {m['cores']} cores, load average {m['load_average']} (1/5/15 min)")
        print()
    for name, module_name in sections.items():
        module = importlib.import_module(module_name)
        results[name] = module.run(args)
        if not args.json:
            print(f"== {name} ==")
            print(module.table(results[name]))
            print()
    if args.json:
        print(json.dumps(results, indent=2))
    if not sections:
        print("no benchmark sections selected")
        return 1
    return 0
