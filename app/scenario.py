"""The Scenario tab and its link to the simulator (:mod:`rbcdd.synth`), and the protocol
samples an evaluation report names.

A :class:`Scenario` is what the tab's controls choose: the scene state, where the robot stands
around the door (distance, angle from the wall line), how wrong its reported heading is, and
the sensor noise model. :func:`scenario_scan` draws the scene and sensor pose from the seed as
the evaluation protocol does, sets the reported heading to the true one plus exactly the chosen
error, renders the scan and wraps it with its ground-truth sidecar.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import viser

from app.sources import ScanSource
from rbcdd import synth
from rbcdd.errors import ParamError
from rbcdd.io import make_scan
from rbcdd.regions import band_of, region_of
from rbcdd.scan import Scan


@dataclass(frozen=True)
class Scenario:
    """One simulated capture.

    Attributes
    ----------
    state : "closed", "open", "half_open", "wall" or "niche".
    distance_m : robot to door centre, metres.
    angle_deg : robot position around the door, degrees from the wall line (90 = in front).
    heading_error_deg : reported heading minus true heading, degrees.
    noise : the noise model's kind ("kinect", "gaussian", "none").
    seed : draws the scene and the sensor pose (and the noise).
    """

    state: str = "closed"
    distance_m: float = 2.0
    angle_deg: float = 90.0
    heading_error_deg: float = 0.0
    noise: str = "kinect"
    seed: int = 0

    @property
    def label(self) -> str:
        """GUI name, e.g. ``sim closed 2.0 m 90° err +0.0° kinect #0``."""
        return (
            f"sim {self.state} {self.distance_m:.1f} m {self.angle_deg:.0f}° "
            f"err {self.heading_error_deg:+.1f}° {self.noise} #{self.seed}"
        )


def sample_for(sc: Scenario) -> synth.Sample:
    """The simulator's ``Sample`` of a scenario (the reported heading off by exactly its error)."""
    xy = synth.robot_xy(sc.distance_m, sc.angle_deg)
    pos = synth.GridPosition(
        index=sc.seed,
        x_m=float(xy[0]),
        y_m=float(xy[1]),
        distance_m=float(sc.distance_m),
        angle_deg=float(sc.angle_deg),
        region=region_of(sc.angle_deg),
        band=band_of(sc.distance_m),
    )
    sample = synth.make_sample(sc.state, pos, seed=sc.seed, heading_error_deg=0.0, noise=sc.noise)
    return dataclasses.replace(
        sample, reported_heading_deg=sample.pose.heading_deg + sc.heading_error_deg
    )


def scan_of_sample(sample: synth.Sample, label: str) -> Scan:
    """Render a simulator sample into a body-frame :class:`~rbcdd.scan.Scan` with its sidecar."""
    points, sidecar = synth.simulate(sample)
    return make_scan(
        points,
        frame="body",
        heading_deg=sidecar.get("heading_deg"),
        heading_source="sidecar" if sidecar.get("heading_deg") is not None else None,
        sidecar={**sidecar, "app_label": label},
    )


def scenario_scan(sc: Scenario) -> Scan:
    """Simulate the scenario's scan.

    Raises
    ------
    rbcdd.errors.ParamError : a setting is out of the simulator's range.
    """
    return scan_of_sample(sample_for(sc), sc.label)


def protocol_sample_scan(name: str, protocol: dict[str, Any]) -> Scan:
    """Regenerate a protocol sample an evaluation report names.

    Parameters
    ----------
    name : ``"closed_00012"``: the state and the position's index in the protocol grid.
    protocol : the report's protocol settings (``seed``, ``heading_error_deg``, ``noise``).

    Raises
    ------
    rbcdd.errors.ParamError : the name or the settings cannot be read.
    """
    state, _, number = name.rpartition("_")
    if state not in synth.STATES or not number.isdigit():
        raise ParamError(
            f"cannot read sample name {name[:80]!r} (expected STATE_INDEX, e.g. closed_00012)"
        )
    positions = synth.protocol_positions()
    index = int(number)
    if not 0 <= index < len(positions):
        raise ParamError(
            f"sample index {index} is outside the protocol grid (0..{len(positions) - 1})"
        )
    try:
        seed = int(protocol.get("seed", 0))
        heading_error = float(protocol.get("heading_error_deg", 0.0))
    except (TypeError, ValueError):
        raise ParamError("the report's protocol seed or heading error is not a number") from None
    noise = str(protocol.get("noise", "kinect"))
    sample = synth.make_sample(state, positions[index], seed, heading_error, noise)
    return scan_of_sample(sample, f"{state}_{index:05d}")


class ScenarioTab:
    """The Scenario tab: choose a door state, where the robot stands, how wrong its heading is
    and the noise, and simulate the scan on the spot.

    Parameters
    ----------
    load_source : shows a scan source (:meth:`app.server.DebuggerApp.load_source`).
    gui : the server's GUI.
    tab : the tab's handle, in which the controls are built.
    """

    def __init__(
        self, load_source: Callable[[ScanSource], None], gui: viser.GuiApi, tab: viser.GuiTabHandle
    ) -> None:
        self._load_source = load_source
        states, noises = tuple(synth.STATES), tuple(synth.NOISE_KINDS)
        d = Scenario()
        with tab:
            self.state = gui.add_dropdown("state", states, initial_value=d.state)
            self.distance = gui.add_slider(
                "distance_m", 1.5, 3.5, 0.1, d.distance_m, hint="robot to door centre"
            )
            self.angle = gui.add_slider(
                "angle_deg", 5.0, 175.0, 5.0, d.angle_deg, hint="from the wall line"
            )
            self.heading_error = gui.add_slider(
                "heading_error_deg",
                -15.0,
                15.0,
                0.5,
                d.heading_error_deg,
                hint="reported minus true heading",
            )
            self.noise = gui.add_dropdown("noise", noises, initial_value=d.noise)
            self.seed = gui.add_number("seed", d.seed, min=0, max=1_000_000, step=1)
            simulate = gui.add_button("Simulate scan")
        simulate.on_click(lambda _: self.simulate())

    def scenario(self) -> Scenario:
        """What the controls choose."""
        return Scenario(
            state=str(self.state.value),
            distance_m=float(self.distance.value),
            angle_deg=float(self.angle.value),
            heading_error_deg=float(self.heading_error.value),
            noise=str(self.noise.value),
            seed=int(self.seed.value),
        )

    def simulate(self) -> None:
        """Show the scan of the chosen scenario."""
        sc = self.scenario()
        self._load_source(
            ScanSource(key=f"sim:{sc!r}", label=sc.label, loader=lambda: scenario_scan(sc))
        )
