"""``handteach report`` on a recorded set, opened in a real headless Chromium: every plot loads,
and the tables fit the page."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from handteach.cli import main
from handteach.robot.pick_place import seed_b_pick_and_place_targets
from handteach.runs.sim_recording import record_on_sim

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
FLAGS = ["--headless=new", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
         "--disable-component-update", "--disable-sync", "--no-first-run"]
# appended to a copy of the page: after load, write what each <img> decoded into the DOM
PROBE = """<script>
window.addEventListener('load', () => {
  const images = [...document.images].map(i => ({alt: i.alt, complete: i.complete,
                                                  width: i.naturalWidth, height: i.naturalHeight}));
  const out = document.createElement('pre');
  out.id = 'probe';
  out.textContent = JSON.stringify(images);
  document.body.appendChild(out);
});
</script>"""
# appended to a copy of the page: after load, how wide the page and each table's box are laid
# out and how wide their content is (measured before the answer is added to the page)
LAYOUT_PROBE = """<script>
window.addEventListener('load', () => {
  const root = document.documentElement;
  const tables = [...document.querySelectorAll('table')].map(t => ({
    rows: t.rows.length, right: t.getBoundingClientRect().right,
    box: t.parentElement.clientWidth, box_content: t.parentElement.scrollWidth}));
  const layout = {viewport: window.innerWidth, room: root.clientWidth, page: root.scrollWidth, tables: tables};
  const out = document.createElement('pre');
  out.id = 'layout';
  out.textContent = JSON.stringify(layout);
  document.body.appendChild(out);
});
</script>"""


@pytest.fixture(scope="module")
def recorded_set(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    folder = tmp_path_factory.mktemp("set")
    rng = np.random.default_rng()
    files = [record_on_sim(folder / "pick-place.mcap", 0, seed_b_pick_and_place_targets(), source="demo")]
    for i, source in enumerate(["webcam:0", "vr", "webcam:0"]):
        files.append(record_on_sim(folder / f"take-{i}.mcap", int(rng.integers(1 << 30)),
                                   int(rng.integers(2, 4)), source=source))
    return files


def _chromium_dom(page: Path, tmp_path: Path, window_size: tuple[int, int] | None = None) -> str:
    if not Path(CHROMIUM).exists():
        if os.environ.get("CI"):
            pytest.fail("chromium is not installed (.ci/run installs Debian's chromium)")
        pytest.skip("chromium is not installed")
    size = [f"--window-size={window_size[0]},{window_size[1]}"] if window_size else []
    done = subprocess.run([CHROMIUM, *FLAGS, *size, f"--user-data-dir={tmp_path / 'profile'}", "--dump-dom",
                           page.as_uri()], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    return done.stdout


def test_report_plots_load_in_chromium(recorded_set: list[Path], tmp_path: Path,
                                       capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "report.html"
    assert main(["report", *map(str, recorded_set), "--out", str(out), "--json"]) == 0
    printed = capsys.readouterr().out
    figures = json.loads(printed[printed.index("["): printed.rindex("]") + 1])
    by_name = {f["name"]: f for f in figures}
    assert {f["modality"] for f in figures} == {"camera", "vr", "demo"}
    # the pick-and-place reached the target; placement error from the recorded cube pose
    pick = by_name["pick-place"]
    assert pick["success"] is True and pick["placement_error_m"] < 0.01
    assert pick["gripper_events"] >= 2 and pick["path_length_m"] > 0.1
    page = out.read_text()
    assert "http://" not in page and "https://" not in page   # self-contained
    probe_page = tmp_path / "probe.html"
    probe_page.write_text(page.replace("</body>", PROBE + "</body>"))
    dom = _chromium_dom(probe_page, tmp_path)
    found = re.search(r'<pre id="probe">(.*?)</pre>', dom, re.S)
    assert found, "the page did not finish loading"
    images = json.loads(found.group(1).replace("&quot;", '"').replace("&amp;", "&"))
    # one comparison plot and one path/speed plot per demonstration, all decoded
    assert len(images) == 1 + len(recorded_set)
    for image in images:
        assert image["complete"] and image["width"] > 100 and image["height"] > 100, image
    for f in figures:
        assert f"<h3>{f['name']}</h3>" in dom


def _probed(dom: str, probe_id: str) -> object:
    found = re.search(rf'<pre id="{probe_id}">(.*?)</pre>', dom, re.S)
    assert found, "the page did not finish loading"
    return json.loads(found.group(1).replace("&quot;", '"').replace("&amp;", "&"))


def test_report_tables_fit_the_page_in_chromium(recorded_set: list[Path], tmp_path: Path) -> None:
    # the longest name a table usually shows: the one the window gives a recording
    default_name = tmp_path / "demo-20261224-184700.mcap"
    shutil.copy(recorded_set[1], default_name)
    out = tmp_path / "report.html"
    assert main(["report", *map(str, recorded_set), str(default_name), "--out", str(out)]) == 0
    probe_page = tmp_path / "layout.html"
    probe_page.write_text(out.read_text().replace("</body>", LAYOUT_PROBE + "</body>"))
    for width, whole in ((1280, True), (800, False)):
        layout = _probed(_chromium_dom(probe_page, tmp_path, (width, 900)), "layout")
        assert isinstance(layout, dict) and layout["viewport"] == width
        # by modality, then one row per demonstration (each with its header row)
        assert [t["rows"] for t in layout["tables"]] == [1 + 3, 1 + len(recorded_set) + 1], layout
        assert layout["page"] <= layout["room"], f"the page is wider than a {width} px window: {layout}"
        for table in layout["tables"]:
            if whole:   # the whole table in view, nothing to scroll to inside its box
                assert table["box_content"] <= table["box"] and table["right"] <= layout["room"], layout


def test_report_refuses_to_replace_and_names_unreadable(recorded_set: list[Path], tmp_path: Path,
                                                        capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "r.html"
    out.write_text("older report")
    assert main(["report", str(recorded_set[0]), "--out", str(out)]) == 2
    assert out.read_text() == "older report" and "not replaced" in capsys.readouterr().out
    broken = tmp_path / "broken.mcap"
    broken.write_bytes(b"not a recording")
    assert main(["report", str(recorded_set[1]), str(broken), "--out", str(out), "--force"]) == 0
    assert "broken" in capsys.readouterr().out
    page = out.read_text()
    assert "Not included" in page and "broken" in page and "take-0" in page
    assert main(["report", str(broken), "--out", str(tmp_path / "none.html")]) == 2
    assert not (tmp_path / "none.html").exists()


def test_report_replays_the_pick_and_place(recorded_set: list[Path], tmp_path: Path,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "replayed.html"
    assert main(["report", str(recorded_set[0]), "--out", str(out), "--replay", "1", "--json"]) == 0
    printed = capsys.readouterr().out
    (figures,) = json.loads(printed[printed.index("["): printed.rindex("]") + 1])
    assert figures["replay_cycles"] == 1 and figures["replay_successes"] == 1
    assert figures["replay_error_m"] < 0.01
    assert "1/1" in out.read_text()
    assert main(["report", str(recorded_set[0]), "--out", str(tmp_path / "x.html"), "--replay", "-1"]) == 2
