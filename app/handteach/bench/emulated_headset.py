"""An emulated Quest 3 in headless Chromium, opening the app's VR page (for benchmarks and tests).

The page loads its emulator (iwer) only with ``?emulate=1``; this drives it: it puts a hand
where it is wanted (25 joints, as :mod:`handteach.tracking.vr_hand_poses` makes them), hides a
hand, drops and restores the page's connection, and sends raw text over it. Chromium is the
system's (Debian's ``chromium``), driven by Playwright without a browser download of its own.
"""

from __future__ import annotations

import json
import shutil
import tempfile
import time
from typing import Any

from handteach.tracking.vr_hand_poses import hand_offsets_m

CHROMIUM_PATHS = ("/usr/bin/chromium", "/usr/bin/chromium-browser")
# what works headless on a machine without a GPU: SwiftShader gives the WebGL the session needs
CHROMIUM_FLAGS = ("--headless=new", "--no-sandbox", "--enable-unsafe-swiftshader", "--disable-background-networking",
                  "--disable-component-update", "--disable-sync", "--no-first-run")


class HeadsetError(RuntimeError):
    """The browser or the page could not be brought up."""


def find_chromium() -> str:
    for path in CHROMIUM_PATHS:
        if shutil.which(path):
            return path
    found = shutil.which("chromium")
    if found:
        return found
    raise HeadsetError("no chromium found (Debian: apt-get install chromium)")


class EmulatedHeadset:
    def __init__(self, page_url: str, chromium: str | None = None, trust_any_certificate: bool = False) -> None:
        self.page_url = page_url + ("&" if "?" in page_url else "?") + "emulate=1"
        self.chromium = chromium or find_chromium()
        # a self-signed certificate, as a headset's user accepts it once
        self.trust_any_certificate = trust_any_certificate
        self._playwright: Any = None
        self._context: Any = None
        self._profile_dir: tempfile.TemporaryDirectory[str] | None = None
        self.page: Any = None
        self.console: list[str] = []

    def start(self, timeout_s: float = 30.0) -> None:
        try:
            from playwright.sync_api import sync_playwright
        except ImportError as exc:
            raise HeadsetError("the emulated headset needs playwright (uv sync installs the dev group)") from exc
        self._profile_dir = tempfile.TemporaryDirectory(prefix="handteach-chromium-")
        self._playwright = sync_playwright().start()
        try:
            self._context = self._playwright.chromium.launch_persistent_context(
                self._profile_dir.name, executable_path=self.chromium, headless=True, args=list(CHROMIUM_FLAGS),
                ignore_https_errors=self.trust_any_certificate)
            self.page = self._context.new_page()
            self.page.on("console", lambda m: self.console.append(m.text))
            self.page.goto(self.page_url)
            self.page.wait_for_function("window.handteachPage && window.handteachPage.connected "
                                        "&& window.handteachPage.sent > 5", timeout=timeout_s * 1000)
        except Exception as exc:
            status = self.status() if self.page is not None else {}
            self.close()
            raise HeadsetError(f"the VR page did not start streaming: {exc} (page: {status}, "
                               f"console: {self.console[-5:]})") from exc

    def status(self) -> dict[str, Any]:
        raw = self.page.evaluate("JSON.stringify(window.handteachPage || {})")
        return dict(json.loads(raw))

    def set_hand(self, handedness: str, palm_center_m: tuple[float, float, float], pinch: float = 0.0,
                 activation: float = 1.0) -> None:
        """Show that hand (joints from the demo hand's skeleton) with its palm centre there."""
        offsets = hand_offsets_m(pinch, activation).tolist()
        self.page.evaluate("([h, o, j]) => window.handteachEmulator.setHand(h, o, j)",
                           [handedness, list(palm_center_m), offsets])

    def set_tracked(self, handedness: str, tracked: bool) -> None:
        self.page.evaluate("([h, t]) => window.handteachEmulator.setTracked(h, t)", [handedness, tracked])

    def disconnect(self) -> None:
        self.page.evaluate("window.handteachPage.disconnect()")

    def resume(self, timeout_s: float = 10.0) -> None:
        self.page.evaluate("window.handteachPage.resume()")
        self.page.wait_for_function("window.handteachPage.connected", timeout=timeout_s * 1000)

    def send_raw(self, text: str) -> None:
        self.page.evaluate("(t) => window.handteachPage.sendRaw(t)", text)

    def wait(self, seconds: float) -> None:
        """Let the page run (Playwright's own wait keeps its event loop serviced)."""
        end = time.monotonic() + seconds
        while (left := end - time.monotonic()) > 0:
            self.page.wait_for_timeout(min(left, 0.05) * 1000)

    def close(self) -> None:
        for closer in (lambda: self._context.close(), lambda: self._playwright.stop()):
            try:
                closer()
            except Exception:
                pass   # already gone
        self._context = self._playwright = self.page = None
        if self._profile_dir is not None:
            self._profile_dir.cleanup()
            self._profile_dir = None

    def __enter__(self) -> EmulatedHeadset:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
