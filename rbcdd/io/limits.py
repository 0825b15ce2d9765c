"""The bounds every reader checks before it allocates: points, decoded bytes, text files.

A file can ask for far more memory than it occupies: a compressed PCD whose header declares
millions of points with wide padding fields, an NPZ member that inflates a thousandfold, a PLY
header that promises more vertices than the file holds. Every reader computes what decoding
would allocate from the header alone (points times bytes per point, a member's inflated size)
and refuses the file with the figure and the limit before decoding anything.
"""

from __future__ import annotations

from rbcdd.errors import ScanError

MAX_POINTS = 20_000_000
"""Largest number of points a file may declare; larger files are refused before decoding."""

MAX_DECODED_BYTES = 1 << 30
"""Largest number of bytes decoding a file may allocate (1 GiB): 20 million points of x, y, z,
colour, normals and curvature fit; a header asking for more is refused."""

MAX_SIDECAR_BYTES = 1 << 20
"""Largest sidecar read (1 MiB; the simulator's are about 2 kB)."""

MAX_JSON_DEPTH = 32
"""Deepest nesting of objects and lists a sidecar may have."""


def check_points(n: int, what: str = "points") -> None:
    """Refuse a declared number of points beyond :data:`MAX_POINTS`."""
    if n > MAX_POINTS:
        raise ScanError(f"{n} {what} declared; the limit is {MAX_POINTS}")


def check_decoded(n_bytes: int, what: str) -> None:
    """Refuse decoding that would allocate more than :data:`MAX_DECODED_BYTES`.

    ``what`` says what asks for them ("the PCD's 20000000 points of 76 bytes").
    """
    if n_bytes > MAX_DECODED_BYTES:
        raise ScanError(
            f"{what} need {n_bytes / 2**20:.0f} MiB to decode; the limit is "
            f"{MAX_DECODED_BYTES / 2**20:.0f} MiB"
        )


def json_depth(value: object) -> int:
    """How deeply ``value``'s dicts and lists nest (0 for a scalar), without recursion."""
    deepest, todo = 0, [(value, 0)]
    while todo:
        item, depth = todo.pop()
        if isinstance(item, dict):
            todo.extend((v, depth + 1) for v in item.values())
        elif isinstance(item, list):
            todo.extend((v, depth + 1) for v in item)
        else:
            continue
        deepest = max(deepest, depth + 1)
        if deepest > MAX_JSON_DEPTH:
            break
    return deepest
