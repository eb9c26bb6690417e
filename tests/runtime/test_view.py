"""The live view: a WebSocket client gets the channel advertisements and at least one
message on each of robots, clouds, paths and health (Foxglove WebSocket protocol)."""

from __future__ import annotations

import json
import struct
import time

import numpy as np
import pytest

pytest.importorskip("foxglove", reason="the view extra (foxglove-sdk) is not installed")
ws_client = pytest.importorskip("websockets.sync.client", reason="websockets is not installed")

from covis.runtime import msgs  # noqa: E402
from covis.runtime.bus import Bus  # noqa: E402
from covis.runtime.convert import cloud_msg, health_msg, path_msg  # noqa: E402
from covis.runtime.qos import QosProfile  # noqa: E402
from covis.runtime.source import TeamLayout  # noqa: E402
from covis.runtime.topics import HEALTH, TF, robot_topic  # noqa: E402
from covis.runtime.view import LiveView  # noqa: E402


def test_live_view_serves_robots_clouds_paths_and_health(bus_config) -> None:
    team = TeamLayout({"ugv0": "ugv", "mav0": "mav"})
    with Bus(bus_config) as bus:
        view = LiveView(bus, team, port=0)
        try:
            w_tf = bus.writer(TF, msgs.TFMessage)
            w_h = bus.writer(HEALTH, msgs.DiagnosticArray, QosProfile.RELIABLE)
            w_c = bus.writer(robot_topic("ugv0", "lidar/points"), msgs.PointCloud2)
            w_p = bus.writer(robot_topic("mav0", "plan"), msgs.Path, QosProfile.LATCHED)
            t = 1_700_000_000 * 10**9
            with ws_client.connect(f"ws://127.0.0.1:{view.port}",
                                   subprotocols=["foxglove.sdk.v1",
                                                 "foxglove.websocket.v1"]) as ws:
                channels: dict[int, str] = {}
                # deadlines only catch a hang (a loaded machine); no fixed sleeps: the
                # messages are re-sent until each subscription has received one
                deadline = time.monotonic() + 120.0
                while len(channels) < 5 and time.monotonic() < deadline:
                    m = ws.recv(timeout=5)
                    if isinstance(m, str) and json.loads(m).get("op") == "advertise":
                        channels.update({c["id"]: c["topic"] for c in json.loads(m)["channels"]})
                assert set(channels.values()) >= {"/covis/robots", "/covis/clouds",
                                                  "/covis/paths", "/covis/health"}
                sub = {k + 1: cid for k, cid in enumerate(channels)}
                ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                    {"id": sid, "channelId": cid} for sid, cid in sub.items()]}))
                got: dict[str, bytes] = {}
                deadline = time.monotonic() + 120.0
                while len(got) < len(sub) and time.monotonic() < deadline:
                    tf = msgs.TFMessage(transforms=[msgs.TransformStamped(
                        header=msgs.header(t, "common"), child_frame_id="mav0/base_link",
                        transform=msgs.Transform(translation=msgs.Vector3(x=1.0, y=2.0)))])
                    w_tf.write(tf)
                    w_h.write(health_msg(t, {"phase": "fly", "state": "TRACKING"},
                                         {"ugv0": (0, "OK"), "mav0": (2, "LOST")}))
                    w_c.write(cloud_msg(np.array([[1.0, 0.0, 0.5], [2.0, 1.0, 0.2]]), t,
                                        "ugv0/lidar"))
                    w_p.write(path_msg(np.array([[0.0, 0, 0, 1, 0], [1.0, 1, 0, 1, 0]]), t))
                    view.poll(0.2)
                    try:
                        while True:
                            m = ws.recv(timeout=0.05)
                            if isinstance(m, bytes) and m[0] == 0x01:
                                (sid,) = struct.unpack_from("<I", m, 1)
                                got.setdefault(channels[sub[sid]], m[13:])
                    except TimeoutError:
                        pass
        finally:
            view.close()
    for name in ("/covis/robots", "/covis/clouds", "/covis/paths", "/covis/health"):
        assert name in got, (name, sorted(got))
    health = json.loads(got["/covis/health"])
    assert health["team"]["state"] == "TRACKING"
    assert health["robots"]["mav0"] == {"level": 2, "state": "LOST"}
