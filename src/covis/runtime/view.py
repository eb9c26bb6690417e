"""Live view of a running team in Foxglove (``covis view``; ``view`` extra: ``foxglove-sdk``).

Subscribes to the team's products on the bus and serves them with Foxglove's own SDK
(its WebSocket protocol; open ``ws://HOST:PORT`` in Foxglove):

=====================  ==============================  =========================================
Foxglove channel       schema                          from the bus
=====================  ==============================  =========================================
``/covis/robots``      ``foxglove.SceneUpdate``        ``/tf`` (a sphere and a label per robot)
``/covis/tf``          ``foxglove.FrameTransforms``    ``/tf``
``/covis/clouds``      ``foxglove.PointCloud``         ``/{ugv}/lidar/points`` (UGV body frame)
``/covis/paths``       ``foxglove.PosesInFrame``       ``/{mav}/plan``
``/covis/health``      JSON                            ``/team/health`` (team and robot states)
=====================  ==============================  =========================================
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from covis.runtime import msgs
from covis.runtime.bus import Bus, Waiter
from covis.runtime.convert import health_fields, points_from_cloud
from covis.runtime.qos import QosProfile
from covis.runtime.source import TeamLayout
from covis.runtime.topics import HEALTH, TF, robot_topic

__all__ = ["VIEW_CHANNELS", "LiveView"]

VIEW_CHANNELS = ("/covis/robots", "/covis/tf", "/covis/clouds", "/covis/paths", "/covis/health")


class LiveView:
    """The Foxglove server plus the bus readers that feed it; ``poll()`` forwards."""

    def __init__(self, bus: Bus, team: TeamLayout, *, host: str = "127.0.0.1",
                 port: int = 8765) -> None:
        import foxglove
        from foxglove.channels import (
            FrameTransformsChannel,
            PointCloudChannel,
            PosesInFrameChannel,
            SceneUpdateChannel,
        )

        self._fg = foxglove
        self.server = foxglove.start_server(name="covis", host=host, port=port)
        self.port = int(self.server.port)
        self._robots = SceneUpdateChannel("/covis/robots")
        self._tf = FrameTransformsChannel("/covis/tf")
        self._clouds = PointCloudChannel("/covis/clouds")
        self._paths = PosesInFrameChannel("/covis/paths")
        self._health = foxglove.Channel("/covis/health", message_encoding="json")
        self._readers = [bus.reader(TF, msgs.TFMessage, QosProfile.RECORD),
                         bus.reader(HEALTH, msgs.DiagnosticArray, QosProfile.RELIABLE_DEEP)]
        self._readers += [bus.reader(robot_topic(u, "lidar/points"), msgs.PointCloud2,
                                     QosProfile.RECORD) for u in team.with_role("ugv")]
        self._readers += [bus.reader(robot_topic(m, "plan"), msgs.Path, QosProfile.LATCHED)
                          for m in team.with_role("mav")]
        self._waiter = Waiter(bus, self._readers)
        self.forwarded: dict[str, int] = dict.fromkeys(VIEW_CHANNELS, 0)

    def poll(self, timeout_s: float) -> int:
        if not self._waiter.wait(timeout_s):
            return 0
        n = 0
        for r in self._readers:
            for rec in r.take():
                self._forward(rec.topic, rec.msg)
                n += 1
        return n

    def _count(self, channel: str) -> None:
        self.forwarded[channel] += 1

    def _forward(self, topic: str, msg: Any) -> None:
        from foxglove.messages import (
            Color,
            FrameTransform,
            FrameTransforms,
            PackedElementField,
            PackedElementFieldNumericType,
            Pose,
            PosesInFrame,
            Quaternion,
            SceneEntity,
            SceneUpdate,
            SpherePrimitive,
            TextPrimitive,
            Timestamp,
            Vector3,
        )

        stamp = Timestamp(sec=int(msg.header.stamp.sec), nsec=int(msg.header.stamp.nanosec)) \
            if hasattr(msg, "header") else None
        if topic == TF:
            ents, tfs = [], []
            for t in msg.transforms:
                tr, q = t.transform.translation, t.transform.rotation
                pose = Pose(position=Vector3(x=tr.x, y=tr.y, z=tr.z),
                            orientation=Quaternion(x=q.x, y=q.y, z=q.z, w=q.w))
                translation = Vector3(x=tr.x, y=tr.y, z=tr.z)
                rotation = Quaternion(x=q.x, y=q.y, z=q.z, w=q.w)
                ts = Timestamp(sec=int(t.header.stamp.sec), nsec=int(t.header.stamp.nanosec))
                tfs.append(FrameTransform(timestamp=ts, parent_frame_id=t.header.frame_id,
                                          child_frame_id=t.child_frame_id,
                                          translation=translation, rotation=rotation))
                name = t.child_frame_id.split("/")[0]
                ents.append(SceneEntity(
                    timestamp=ts, frame_id=t.header.frame_id, id=name,
                    spheres=[SpherePrimitive(pose=pose, size=Vector3(x=0.4, y=0.4, z=0.4),
                                             color=Color(r=0.1, g=0.6, b=1.0, a=1.0))],
                    texts=[TextPrimitive(pose=pose, billboard=True, font_size=14.0,
                                         scale_invariant=True, text=name,
                                         color=Color(r=1.0, g=1.0, b=1.0, a=1.0))]))
            self._tf.log(FrameTransforms(transforms=tfs))
            self._count("/covis/tf")
            self._robots.log(SceneUpdate(entities=ents))
            self._count("/covis/robots")
        elif topic == HEALTH:
            team, robots = health_fields(msg)
            self._health.log({"t_s": msgs.ns_from_time(msg.header.stamp) * 1e-9, "team": team,
                              "robots": {r: {"level": lv, "state": s}
                                         for r, (lv, s) in robots.items()}})
            self._count("/covis/health")
        elif topic.endswith("/lidar/points"):
            pts = points_from_cloud(msg).astype("<f4")
            f32 = PackedElementFieldNumericType.Float32
            from foxglove.messages import PointCloud

            self._clouds.log(PointCloud(
                timestamp=stamp, frame_id=msg.header.frame_id, point_stride=12,
                fields=[PackedElementField(name=a, offset=4 * k, type=f32)
                        for k, a in enumerate("xyz")],
                data=np.ascontiguousarray(pts).tobytes()))
            self._count("/covis/clouds")
        elif topic.endswith("/plan"):
            poses = [Pose(position=Vector3(x=p.pose.position.x, y=p.pose.position.y,
                                           z=p.pose.position.z),
                          orientation=Quaternion(x=p.pose.orientation.x, y=p.pose.orientation.y,
                                                 z=p.pose.orientation.z, w=p.pose.orientation.w))
                     for p in msg.poses]
            self._paths.log(PosesInFrame(timestamp=stamp, frame_id=msg.header.frame_id,
                                         poses=poses))
            self._count("/covis/paths")

    def close(self) -> None:
        self.server.stop()

    def spin(self, should_stop: Any) -> None:
        while not should_stop():
            self.poll(0.1)
            time.sleep(0.0)
