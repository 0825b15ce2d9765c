"""Sidecars: ``NAME.json`` beside ``NAME.pcd``, with the heading, the frame and ground truth.

Every key is optional; the keys are listed in ``docs/conventions.md``. The types of the keys the
loader uses are checked here, the ground-truth keys in :mod:`rbcdd.eval.dataset`.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from rbcdd.errors import ScanError
from rbcdd.io.limits import MAX_JSON_DEPTH, MAX_SIDECAR_BYTES, json_depth

LABELS = ("closed", "open", "half_open", "wall", "niche", "none")
"""The values a sidecar's ``label`` may take."""


def finite(value: float) -> bool:
    try:
        return math.isfinite(value)
    except OverflowError:  # an int beyond the float range
        return False


def sidecar_path(path: Path) -> Path:
    return path.with_suffix(".json")


def read_sidecar(path: Path) -> dict[str, Any]:
    """Read ``NAME.json`` beside ``NAME.pcd``; ``{}`` when there is none. Types are checked."""
    side = sidecar_path(path)
    if not side.is_file():
        return {}
    try:
        size = side.stat().st_size
        if size > MAX_SIDECAR_BYTES:
            raise ScanError(
                f"sidecar {side.name} is {size} bytes; a sidecar is at most "
                f"{MAX_SIDECAR_BYTES // 1024} kB"
            )
        data = json.loads(side.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ScanError(f"sidecar {side.name} is not valid JSON: {exc}") from None
    except RecursionError:
        raise ScanError(f"sidecar {side.name} is nested too deeply to read") from None
    except ValueError:  # an integer of thousands of digits, beyond Python's conversion limit
        raise ScanError(f"sidecar {side.name} holds a number too long to read") from None
    if not isinstance(data, dict):
        raise ScanError(f"sidecar {side.name} must hold a JSON object")
    if json_depth(data) > MAX_JSON_DEPTH:
        raise ScanError(f"sidecar {side.name} nests deeper than {MAX_JSON_DEPTH} levels")
    if "heading_deg" in data:
        h = data["heading_deg"]
        if isinstance(h, bool) or not isinstance(h, (int, float)) or not finite(h):
            raise ScanError(
                f"sidecar {side.name}: heading_deg must be a finite number of degrees; "
                f"got {h!r:.40}"
            )
    if "frame" in data and data["frame"] not in ("body", "optical"):
        raise ScanError(
            f"sidecar {side.name}: frame must be 'body' or 'optical'; got {data['frame']!r}"
        )
    if "label" in data and data["label"] not in LABELS:
        raise ScanError(
            f"sidecar {side.name}: label must be one of {', '.join(LABELS)}; got {data['label']!r}"
        )
    return data
