"""The page over HTTPS (the network's way in), with the key its address carries."""

from __future__ import annotations

from handteach.bench.emulated_headset import EmulatedHeadset
from handteach.tracking.vr_server import VrServer


def test_the_page_streams_over_https_with_its_key_and_not_without(chromium_path, tmp_path):
    server = VrServer(0, lan=True, host="127.0.0.1", cert_folder=tmp_path)   # loopback only in tests
    server.start()
    try:
        key = server.url.split("?key=", 1)[1]
        with EmulatedHeadset(f"https://localhost:{server.port}/?key={key}", chromium_path,
                             trust_any_certificate=True) as headset:
            assert headset.page.evaluate("window.isSecureContext")
            headset.wait(0.5)
            status = headset.status()
            assert status["sessionMode"] == "immersive-vr" and status["connected"]
            assert server.stats.accepted >= 20 and server.stats.invalid == 0
            bare = headset.page.context.new_page()
            headset.page.close()                 # the keyed page leaves
            bare.wait_for_timeout(300)
            # the same page without the key is turned away: nothing it sends is taken
            accepted = server.stats.accepted
            bare.goto(f"https://localhost:{server.port}/?emulate=1")
            bare.wait_for_function("window.handteachPage && window.handteachPage.state.startsWith('in ')",
                                   timeout=15000)
            bare.wait_for_timeout(1000)
            assert not bare.evaluate("window.handteachPage.connected")
            assert server.stats.accepted == accepted
            assert server.stats.invalid >= 1 and "key" in server.stats.last_refusal
    finally:
        server.stop()
