"""Inputs and outputs: from files and arrays to :class:`~rbcdd.scan.Scan` objects, and back.

One module per format or step:

- :mod:`rbcdd.io.files`: :func:`load_scan` and :func:`write_scan`, by the file's ending;
- :mod:`rbcdd.io.pcd`, :mod:`rbcdd.io.ply` (PLY and XYZ), :mod:`rbcdd.io.npz`: the formats;
- :mod:`rbcdd.io.sidecar`: the ``NAME.json`` beside a scan;
- :mod:`rbcdd.io.arrays`: :func:`make_scan`, the checks every reader ends in;
- :mod:`rbcdd.io.organize`: putting an unorganized depth-camera cloud back on its image grid;
- :mod:`rbcdd.io.limits`: the bounds every reader checks before it allocates.

Robot logs, many frames in time order:

- :mod:`rbcdd.io.logs`: one interface over both kinds (:func:`rbcdd.io.logs.open_log`);
- :mod:`rbcdd.io.bag` (with :mod:`rbcdd.io.bag_readers` and :mod:`rbcdd.io.ros1_stream`):
  ROS1 and ROS2 bags, through ``rosbags``;
- :mod:`rbcdd.io.depth_folder`: depth images on disk (TUM RGB-D folders, 16-bit PNGs);
- :mod:`rbcdd.io.ros_messages`: ROS messages to arrays and back; :mod:`rbcdd.io.depth`: depth
  images and cameras; :mod:`rbcdd.io.tf`: transforms over time.
"""

from __future__ import annotations

from rbcdd.io.arrays import make_scan, validate_points
from rbcdd.io.files import SCAN_SUFFIXES, load_scan, write_scan
from rbcdd.io.sidecar import read_sidecar, sidecar_path

__all__ = [
    "SCAN_SUFFIXES",
    "load_scan",
    "make_scan",
    "read_sidecar",
    "sidecar_path",
    "validate_points",
    "write_scan",
]
