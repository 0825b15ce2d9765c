"""Write the bundled simulated samples: ``python assets/make_samples.py`` (from the repository).

Three 640 x 480 scans from rbcdd's simulator (Kinect noise model), each with its ground-truth
sidecar: a closed door seen straight on from 2.5 m, an open door seen at 60° from 2.5 m, and a
plain wall. Deterministic: the same files every time.
"""

from __future__ import annotations

from pathlib import Path

from rbcdd import synth
from rbcdd.io import write_scan

OUT = Path(__file__).resolve().parent / "sim"
CASES = (("closed", 2.5, 90.0), ("open", 2.5, 60.0), ("wall", 2.5, 90.0))


def main() -> None:
    positions = synth.protocol_positions()
    for state, distance, angle in CASES:
        pos = min(
            positions,
            key=lambda p: (p.distance_m - distance) ** 2 + ((p.angle_deg - angle) / 30) ** 2,
        )
        sample = synth.make_sample(state, pos, 0, 0.0, "kinect", None)
        points, sidecar = synth.simulate(sample)
        path = write_scan(
            OUT / f"{state}_door.pcd" if state != "wall" else OUT / "plain_wall.pcd",
            points,
            sidecar=sidecar,
        )
        print(
            path.relative_to(OUT.parent.parent),
            sidecar["label"],
            f"{sidecar['distance_m']:.2f} m",
            f"{sidecar['angle_deg']:.0f}°",
        )


if __name__ == "__main__":
    main()
