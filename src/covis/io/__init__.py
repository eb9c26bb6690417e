"""covis.io: file formats and recordings (nothing here runs the pipeline).

- ``BagReader``, ``bag_info``, ``iter_messages``: ROS 2 bags (rosbag2 sqlite3 / MCAP);
- ``McapRunWriter``: a run as ROS 2 messages in one MCAP file (Foxglove opens it);
- ``read_ply``, ``write_ply``, ``read_pcd``, ``write_pcd``: point clouds;
- ``read_tum``, ``write_tum``, ``format_tum``: TUM trajectories (for evo);
- ``read_redwood``: a Redwood RGB-D folder (depth frames, intrinsics, poses);
- ``write_atomic``: every output file is written through it (temp file + rename).

Names are imported lazily (rosbags and mcap are only loaded when used).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from covis._lazy import lazy_exports

if TYPE_CHECKING:
    from covis.io.atomic import write_atomic
    from covis.io.bag import BagReader, bag_info, iter_messages
    from covis.io.mcap_writer import McapRunWriter
    from covis.io.pointcloud import read_pcd, read_ply, write_pcd, write_ply
    from covis.io.redwood import read_redwood
    from covis.io.tum import format_tum, read_tum, write_tum

_EXPORTS = {
    "write_atomic": "covis.io.atomic",
    "BagReader": "covis.io.bag",
    "bag_info": "covis.io.bag",
    "iter_messages": "covis.io.bag",
    "McapRunWriter": "covis.io.mcap_writer",
    "read_pcd": "covis.io.pointcloud",
    "read_ply": "covis.io.pointcloud",
    "write_pcd": "covis.io.pointcloud",
    "write_ply": "covis.io.pointcloud",
    "read_redwood": "covis.io.redwood",
    "format_tum": "covis.io.tum",
    "read_tum": "covis.io.tum",
    "write_tum": "covis.io.tum",
}

__all__ = [
    "BagReader",
    "McapRunWriter",
    "bag_info",
    "format_tum",
    "iter_messages",
    "read_pcd",
    "read_ply",
    "read_redwood",
    "read_tum",
    "write_atomic",
    "write_pcd",
    "write_ply",
    "write_tum",
]

__getattr__, __dir__ = lazy_exports(__name__, globals(), _EXPORTS)
