"""The door map panel of the Timeline tab: a robot log seen from above.

It draws, in the log's fixed frame (``map`` when the log has it, else ``odom``), the robot's
trajectory, the camera's pose at the frame on screen, and every door track of the strip's pass
(:func:`rbcdd.doorlog.run_doors`, the same fusion ``rbcdd doors`` prints) as a segment of its
width along its wall, green when the track is ``closed`` and orange when it is not, labelled
with its hit ratio (frames seen shut / frames in view). Choosing a track in the dropdown
below it shows the track's best frame (the one with the largest share of its leaf in view).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import viser

from app.markup import md_text
from app.panels import set_value

STATE_COLOURS = {"closed": "#2f9e44", "not_closed": "#f08c00"}
NONE_CHOSEN = "(choose a door track)"


def track_label(t: dict[str, Any]) -> str:
    """How the dropdown names a track: ``#0 closed 58/71 at (0.15, 10.80)``."""
    x, y, _ = t["position_m"]
    state = "closed" if t["state"] == "closed" else "not closed"
    return f"#{t['id']} {state} {t['frames_closed']}/{t['frames_in_view']} at ({x:.2f}, {y:.2f})"


def track_segment(t: dict[str, Any]) -> np.ndarray:
    """(2, 2) the ends of a track's width along its wall, x and y."""
    nx, ny = t["normal"][:2]
    along = np.array([-ny, nx])
    centre = np.asarray(t["position_m"][:2], dtype=float)
    half = float(t["width_m"]) / 2
    return np.stack([centre - half * along, centre + half * along])


def map_figure(
    frame_id: str | None,
    trajectory: np.ndarray | None,
    pose: np.ndarray | None,
    tracks: Sequence[dict[str, Any]],
) -> Any:
    """The top-down map: the trajectory (x, y), the current pose (``T_fixed_body``, or None)
    and the tracks."""
    import plotly.graph_objects as go

    fig = go.Figure()
    if trajectory is not None:
        ok = np.isfinite(trajectory).all(axis=1)
        fig.add_trace(
            go.Scatter(
                x=trajectory[ok, 0],
                y=trajectory[ok, 1],
                mode="lines",
                line={"color": "#888888", "width": 2},
                name="trajectory",
                hoverinfo="skip",
            )
        )
    for t in tracks:
        seg = track_segment(t)
        colour = STATE_COLOURS.get(t["state"], "#868e96")
        ratio = t["frames_closed"] / max(t["frames_in_view"], 1)
        fig.add_trace(
            go.Scatter(
                x=seg[:, 0],
                y=seg[:, 1],
                mode="lines+text",
                line={"color": colour, "width": 6},
                text=[f"#{t['id']} {t['frames_closed']}/{t['frames_in_view']}", ""],
                textposition="top center",
                name=f"#{t['id']}",
                hovertext=f"{track_label(t)}: {ratio:.0%} of its frames in view saw it shut",
                hoverinfo="text",
            )
        )
    if pose is not None:
        x, y = float(pose[0, 3]), float(pose[1, 3])
        yaw = math.atan2(float(pose[1, 0]), float(pose[0, 0]))
        fig.add_trace(
            go.Scatter(
                x=[x, x + 0.6 * math.cos(yaw)],
                y=[y, y + 0.6 * math.sin(yaw)],
                mode="lines+markers",
                marker={"size": [10, 0], "color": "#1c7ed6"},
                line={"color": "#1c7ed6", "width": 3},
                name="camera",
                hoverinfo="skip",
            )
        )
    title = f"door map ({frame_id})" if frame_id else "door map"
    fig.update_layout(
        margin={"l": 30, "r": 10, "t": 28, "b": 24},
        height=320,
        showlegend=False,
        title={"text": title, "font": {"size": 11}},
        yaxis={"scaleanchor": "x", "scaleratio": 1.0},
    )
    return fig


class DoorMapPanel:
    """The map and its track dropdown, in the Timeline tab (built inside the tab's context).

    Parameters
    ----------
    server : the viser server.
    jump : shows a frame of the log by index.
    """

    def __init__(self, server: viser.ViserServer, jump: Callable[[int], None]) -> None:
        gui = server.gui
        self._jump = jump
        self.tracks: list[dict[str, Any]] = []
        self.status = gui.add_markdown("")
        self.plot = gui.add_plotly(map_figure(None, None, None, []), aspect=1.0, visible=False)
        self.pick = gui.add_dropdown(
            "door track", (NONE_CHOSEN,), initial_value=NONE_CHOSEN, disabled=True
        )
        self.pick.on_update(lambda _: self._picked())

    def reset(self, message: str) -> None:
        """A new log, or a new pass: no tracks yet."""
        self.tracks = []
        self.status.content = message
        self.pick.options = (NONE_CHOSEN,)
        set_value(self.pick, NONE_CHOSEN)
        self.pick.disabled = True

    def set_tracks(self, doc: dict[str, Any]) -> None:
        """The pass's door map (``rbcdd doors --json``)."""
        self.tracks = list(doc["doors"])
        closed = sum(t["state"] == "closed" for t in self.tracks)
        self.status.content = (
            f"door map: {len(self.tracks)} track{'s' * (len(self.tracks) != 1)} in "
            f"`{md_text(str(doc['frame_id']))}`, {closed} closed"
        )
        self.pick.options = (NONE_CHOSEN, *(track_label(t) for t in self.tracks))
        set_value(self.pick, NONE_CHOSEN)
        self.pick.disabled = not self.tracks

    def draw(self, frame_id: str | None, trajectory: Any, pose: Any) -> None:
        self.plot.figure = map_figure(frame_id, trajectory, pose, self.tracks)
        self.plot.visible = True

    def _picked(self) -> None:
        label = self.pick.value
        for t in self.tracks:
            if track_label(t) == label:
                self._jump(int(t["best_frame"]))
                return
