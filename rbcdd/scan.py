"""The :class:`Scan` type and its frames: what every reader produces and the pipeline consumes.

The library works in the sensor *body* frame (x forward, y left, z up, ``docs/conventions.md``);
a scan stored in the camera *optical* frame (x right, y down, z forward, as OpenNI and PCL
captures are) is converted on load with ``x_b = z_o, y_b = -x_o, z_b = -y_o`` and converted
back for every coordinate reported in the input's own frame. Reading files and wrapping arrays
live in :mod:`rbcdd.io`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from rbcdd.errors import ScanError

FRAMES = ("body", "optical")
"""The frames a scan may be stored in."""


@dataclass(frozen=True)
class Scan:
    """One scan, in the sensor body frame.

    Attributes
    ----------
    points : (H, W, 3) or (N, 3) float32, metres, body frame; NaN where there was no return.
    source_frame : "body" or "optical", the frame the input was stored in.
    heading_deg : the heading given with the scan (CLI or sidecar), or None.
    heading_source : "cli", "sidecar" or None (the pipeline then estimates it).
    sidecar : the sidecar JSON, as read (ground truth keys for datasets).
    rgb : (H, W, 3) or (N, 3) uint8 colours, or None.
    path : where it was read from, if anywhere.
    notes : what the loader did to the data (a grid recovered, subsampling, invalid values
        set to NaN).
    """

    points: np.ndarray
    source_frame: str = "body"
    heading_deg: float | None = None
    heading_source: str | None = None
    sidecar: dict[str, Any] = field(default_factory=dict)
    rgb: np.ndarray | None = None
    path: str | None = None
    notes: tuple[str, ...] = ()

    @property
    def organized(self) -> bool:
        """True for an (H, W, 3) image-shaped scan."""
        return self.points.ndim == 3

    @property
    def name(self) -> str:
        return Path(self.path).name if self.path else "<array>"

    def body_to_source(self, xyz: np.ndarray) -> np.ndarray:
        """Convert body-frame coordinates ``(..., 3)`` to the scan's own frame."""
        return body_to_frame(xyz, self.source_frame)


def optical_to_body(xyz: np.ndarray) -> np.ndarray:
    """Camera optical frame (x right, y down, z forward) to body frame (x fwd, y left, z up)."""
    out = np.empty_like(xyz)
    out[..., 0] = xyz[..., 2]
    out[..., 1] = -xyz[..., 0]
    out[..., 2] = -xyz[..., 1]
    return out


def body_to_optical(xyz: np.ndarray) -> np.ndarray:
    """Inverse of :func:`optical_to_body`."""
    out = np.empty_like(xyz)
    out[..., 0] = -xyz[..., 1]
    out[..., 1] = -xyz[..., 2]
    out[..., 2] = xyz[..., 0]
    return out


def body_to_frame(xyz: np.ndarray, frame: str) -> np.ndarray:
    """Body-frame coordinates into ``frame`` ("body" or "optical")."""
    if frame == "optical":
        return body_to_optical(xyz)
    if frame == "body":
        return np.array(xyz, copy=True)
    raise ScanError(f"unknown frame {frame!r}; use 'body' or 'optical'")


def wrap_deg(angle: float) -> float:
    """An angle in degrees brought into [-180, 180) (a robot's yaw may run on past a turn)."""
    return (angle + 180.0) % 360.0 - 180.0
