"""The source panel's VR headset: the URL and its QR code, connected and rate, the arm follows."""

from __future__ import annotations

import asyncio
import json
import socket
import threading

import numpy as np
import pytest

pytest.importorskip("pytestqt")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _decode_qr(pixmap) -> str:
    import cv2

    image = pixmap.toImage().convertToFormat(pixmap.toImage().Format.Format_RGB888)
    w, h = image.width(), image.height()
    data = np.frombuffer(image.constBits(), dtype=np.uint8).reshape(h, image.bytesPerLine())[:, : w * 3]
    text, _, _ = cv2.QRCodeDetector().detectAndDecode(np.ascontiguousarray(data.reshape(h, w, 3)))
    return str(text)


def test_vr_choice_shows_url_qr_connection_and_rate(main_window, qtbot):
    from handteach.tracking.vr_hand_poses import hand_joints_m

    w = main_window
    panel = w.source_panel
    specs = [panel.combo.itemData(i) for i in range(panel.combo.count())]
    assert "vr:8765" in specs and "vr:8765:lan" in specs
    port = _free_port()
    w.start_source(f"vr:{port}")
    assert panel.vr_box.isVisibleTo(panel)
    qtbot.waitUntil(lambda: f"http://localhost:{port}/" in panel.vr_url_label.text(), timeout=10000)
    qtbot.waitUntil(lambda: panel.vr_qr_label.pixmap() is not None and not panel.vr_qr_label.pixmap().isNull(),
                    timeout=5000)
    assert _decode_qr(panel.vr_qr_label.pixmap()) == f"http://localhost:{port}/"
    assert "waiting for the headset" in panel.vr_status_label.text()

    stop = threading.Event()

    async def headset() -> None:
        import aiohttp

        async with aiohttp.ClientSession() as session, session.ws_connect(f"http://127.0.0.1:{port}/ws") as ws:
            seq = 0
            while not stop.is_set():
                x = 0.1 * np.sin(seq / 30.0)
                # a fist first: the window arms live control only once the pose is taken anew
                joints = hand_joints_m((x, 1.2, -0.45), activation=0.0 if seq < 40 else 1.0).tolist()
                await ws.send_str(json.dumps({"type": "hands", "seq": seq, "t": seq / 60.0,
                                              "hands": [{"handedness": "right", "joints": joints}]}))
                if seq % 50 == 0:
                    await ws.send_str("{broken")
                seq += 1
                await asyncio.sleep(1 / 60)

    sender = threading.Thread(target=lambda: asyncio.run(headset()))
    sender.start()
    try:
        qtbot.waitUntil(lambda: panel.vr_connected and panel.vr_rate_hz > 20, timeout=10000)
        assert "headset connected" in panel.vr_status_label.text()
        qtbot.waitUntil(lambda: "refused" in panel.vr_status_label.text(), timeout=5000)
        qtbot.waitUntil(lambda: w._control.control_active, timeout=10000)   # the arm follows the headset
    finally:
        stop.set()
        sender.join(5.0)
    qtbot.waitUntil(lambda: not panel.vr_connected, timeout=5000)
    assert "waiting for the headset" in panel.vr_status_label.text()
    w.stop_source()
    assert panel.vr_status_label.text() == ""
