"""The GUI side of the debugger: parameter controls built from the parameter metadata, and the
markdown of the verdict, timings, scan and plane-details panels.

Controls come from :func:`rbcdd.params.field_specs` of every section of
:data:`rbcdd.params.STAGE_PARAMS`: a field with ``choices`` becomes a dropdown, a bool a
checkbox, an ``optional`` number a text box (empty for None), a number with a range a slider
(or a number box where the range holds too many steps for a slider). A new parameter field
therefore gets its control, hint (doc, unit, range) and folder without touching the app.

The markdown builders are pure functions of a :class:`~rbcdd.pipeline.PipelineResult`, so the
unit tests check them without a browser.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import viser

from app.markup import md_text
from app.viser_compat import run_javascript
from rbcdd.errors import ParamError
from rbcdd.params import STAGE_PARAMS, Params, field_specs
from rbcdd.pipeline import PipelineResult
from rbcdd.rules import Candidate, Check

MAX_SLIDER_STEPS = 2000
"""A numeric range with more steps than this gets a number box instead of a slider."""

MAX_CANDIDATE_TABLES = 5
"""Rule tables shown in the verdict panel (best candidates first); the rest are listed."""

PASS, FAIL = "✓ pass", "✗ FAIL"

SLIDER_KEYS_JS = """(() => {
  if (window.__rbcddSliderKeys) return;
  window.__rbcddSliderKeys = true;
  const arrows = new Set(["ArrowLeft", "ArrowRight", "ArrowUp", "ArrowDown"]);
  document.documentElement.addEventListener("keydown", (event) => {
    const t = event.target;
    if (arrows.has(event.code) && t instanceof Element && t.getAttribute("role") === "slider") {
      event.stopPropagation();
    }
  });
})();"""
"""Keeps the arrow keys of a focused slider thumb away from viser's camera keys.

viser's client (``src/CameraControls.tsx``) listens for keydown on ``document`` and turns the
arrow keys into camera rotation unless the target is an INPUT, TEXTAREA, SELECT or editable
element (``src/utils/isFormElement.ts``). A slider thumb is a ``<div role="slider">``, so every
arrow-key step of a slider also swung the camera, and under software WebGL the frames of that
motion held the page's main thread for 0.3-0.6 s before the new verdict could be shown. The
slider handles the key first (React listens on the app's root element, below ``<html>``); this
listener on ``<html>`` then stops the event before it reaches ``document``. Idempotent: viser
replays it to every (re)connecting client.
"""


# --------------------------------------------------------------------------------------------
# parameter controls


@dataclass(frozen=True)
class ControlSpec:
    """How one parameter field is shown.

    Attributes
    ----------
    section, name : the field (``section.name`` is its dotted name).
    kind : "slider", "number", "checkbox", "dropdown" or "optional" (a text box, empty = None).
    default : the field's default.
    lo, hi, step : numeric range and step (None where not numeric).
    choices : dropdown options.
    is_int : whole numbers only.
    hint : the field's doc, unit and range, shown on hover.
    """

    section: str
    name: str
    kind: str
    default: Any
    lo: float | None = None
    hi: float | None = None
    step: float | None = None
    choices: tuple[str, ...] = ()
    is_int: bool = False
    hint: str = ""

    @property
    def dotted(self) -> str:
        return f"{self.section}.{self.name}"


def _nice_step(lo: float, hi: float) -> float:
    raw = (hi - lo) / 200.0
    if raw <= 0:
        return 1.0
    exp = math.floor(math.log10(raw))
    return float(10.0**exp)


def control_specs(sections: Sequence[str] | None = None) -> list[ControlSpec]:
    """One :class:`ControlSpec` per field of every section (in pipeline and declaration order).

    Parameters
    ----------
    sections : which sections; all of :data:`~rbcdd.params.STAGE_PARAMS` by default.
    """
    out: list[ControlSpec] = []
    for section in sections or list(STAGE_PARAMS):
        for f in field_specs(section):
            meta = f.metadata
            default = f.default
            unit = meta.get("unit") or ""
            doc = meta.get("doc", "")
            if "choices" in meta:
                out.append(
                    ControlSpec(
                        section, f.name, "dropdown", default, choices=tuple(meta["choices"]),
                        hint=f"{doc} ({', '.join(meta['choices'])})",
                    )
                )  # fmt: skip
                continue
            if "range" not in meta:
                out.append(ControlSpec(section, f.name, "checkbox", bool(default), hint=doc))
                continue
            lo, hi = (float(v) for v in meta["range"])
            is_int = f.type in ("int", int)
            step = meta.get("step")
            step = float(step) if step else (1.0 if is_int else _nice_step(lo, hi))
            hint = f"{doc} [{lo:g}, {hi:g}]{' ' + unit if unit else ''}"
            if meta.get("optional"):
                kind = "optional"
                hint += "; empty: none"
            else:
                kind = "slider" if (hi - lo) / step <= MAX_SLIDER_STEPS else "number"
            out.append(ControlSpec(section, f.name, kind, default, lo, hi, step, (), is_int, hint))
    return out


def coerce(spec: ControlSpec, raw: Any) -> Any:
    """A control's value as the parameter value (rounding float noise, parsing the text box).

    Raises
    ------
    ParamError : the text of an optional number is not a number.
    """
    if spec.kind == "checkbox":
        return bool(raw)
    if spec.kind == "dropdown":
        return str(raw)
    if spec.kind == "optional":
        text = str(raw).strip()
        if not text:
            return None
        try:
            value = float(text)
        except ValueError:
            raise ParamError(f"{spec.dotted} must be a number or empty; got {text!r}") from None
        return int(value) if spec.is_int and value.is_integer() else value
    if spec.is_int:
        return round(float(raw))
    return round(float(raw), 9)


def gui_value(spec: ControlSpec, value: Any) -> Any:
    """A parameter value as its control shows it."""
    if spec.kind == "optional":
        return "" if value is None else f"{value:g}"
    if spec.kind in ("slider", "number"):
        return int(value) if spec.is_int else float(value)
    return value


def keep_slider_keys_off_camera(server: viser.ViserServer) -> bool:
    """Send :data:`SLIDER_KEYS_JS` to every browser, now and on each later connection
    (:func:`app.viser_compat.run_javascript`); False when this viser cannot."""
    return run_javascript(server, SLIDER_KEYS_JS)


def set_value(handle: Any, value: Any) -> None:
    """Assign a GUI handle's value (viser's setter, which its type stubs show as read-only)."""
    handle.value = value


class ParamControls:
    """The parameter folders: one per stage, one control per field.

    Parameters
    ----------
    gui : ``server.gui`` (server-level: every browser shares the controls).
    params : the values to start from.
    on_change : ``on_change(dotted, value)`` when someone changes a control; values that fail
        :func:`coerce` go to ``on_error`` instead.
    on_error : ``on_error(spec, message)``.
    specs : the controls to build; :func:`control_specs` by default.
    """

    def __init__(
        self,
        gui: viser.GuiApi,
        params: Params,
        on_change: Callable[[str, Any], None],
        on_error: Callable[[ControlSpec, str], None],
        specs: Sequence[ControlSpec] | None = None,
    ) -> None:
        self.specs = list(specs or control_specs())
        self.handles: dict[str, Any] = {}
        self.folders: dict[str, viser.GuiFolderHandle] = {}
        self._on_change = on_change
        self._on_error = on_error
        for spec in self.specs:
            if spec.section not in self.folders:
                self.folders[spec.section] = gui.add_folder(spec.section, expand_by_default=True)
            with self.folders[spec.section]:
                value = getattr(getattr(params, spec.section), spec.name)
                handle = _add_control(gui, spec, value)
            handle.on_update(lambda event, spec=spec: self._changed(spec, event.target.value))
            self.handles[spec.dotted] = handle

    def _changed(self, spec: ControlSpec, raw: Any) -> None:
        try:
            value = coerce(spec, raw)
        except ParamError as exc:
            self._on_error(spec, str(exc))
            return
        self._on_change(spec.dotted, value)

    def show(self, params: Params) -> None:
        """Make every control show ``params`` (callbacks then see no change and do nothing)."""
        for spec in self.specs:
            value = gui_value(spec, getattr(getattr(params, spec.section), spec.name))
            handle = self.handles[spec.dotted]
            if handle.value != value:
                set_value(handle, value)


def _add_control(gui: viser.GuiApi, spec: ControlSpec, value: Any) -> Any:
    label, hint = spec.name, spec.hint
    if spec.kind == "dropdown":
        return gui.add_dropdown(label, spec.choices, initial_value=value, hint=hint)
    if spec.kind == "checkbox":
        return gui.add_checkbox(label, bool(value), hint=hint)
    if spec.kind == "optional":
        return gui.add_text(label, gui_value(spec, value), hint=hint)
    assert spec.lo is not None and spec.hi is not None and spec.step is not None
    if spec.is_int:
        lo, hi, step, v = int(spec.lo), int(spec.hi), max(1, int(spec.step)), int(value)
        if spec.kind == "slider":
            return gui.add_slider(label, lo, hi, step, v, hint=hint)
        return gui.add_number(label, v, min=lo, max=hi, step=step, hint=hint)
    if spec.kind == "slider":
        return gui.add_slider(label, spec.lo, spec.hi, spec.step, float(value), hint=hint)
    return gui.add_number(label, float(value), min=spec.lo, max=spec.hi, step=spec.step, hint=hint)


# --------------------------------------------------------------------------------------------
# markdown


def fmt_num(value: float | None, unit: str = "", signed: bool = False) -> str:
    """A number for a table: 3 significant decimals, ``∞`` for infinities, ``–`` for None."""
    if value is None:
        return "–"
    if math.isinf(value):
        return ("+" if signed and value > 0 else "-" if value < 0 else "") + "∞"
    if math.isnan(value):
        return "–"
    text = f"{value:+.3f}" if signed else f"{value:.3f}"
    text = text.rstrip("0").rstrip(".") if "." in text else text
    if text in ("-0", "+0"):
        text = "0"
    return f"{text} {unit}".strip()


def fmt_threshold(check: Check) -> str:
    """The threshold with its sense (``≤``, ``≥`` or a band) read off the check's margin."""
    t, unit = check.threshold, check.unit
    if isinstance(t, tuple):
        return f"{fmt_num(t[0])}–{fmt_num(t[1])} {unit}".strip()
    sense = ""
    if check.value is not None and check.margin is not None and math.isfinite(check.margin):
        if math.isclose(check.margin, t - check.value, abs_tol=1e-6):
            sense = "≤ "
        elif math.isclose(check.margin, check.value - t, abs_tol=1e-6):
            sense = "≥ "
    return f"{sense}{fmt_num(t, unit)}"


def rule_table(candidate: Candidate, detail: bool = False) -> str:
    """The candidate's rule-by-rule markdown table: value, threshold, pass/fail, margin."""
    head = "| rule | value | threshold | result | margin |" + (" detail |" if detail else "")
    sep = "|---|---|---|---|---|" + ("---|" if detail else "")
    rows = [head, sep]
    for c in candidate.checks:
        row = (
            f"| {c.rule} {c.name} | {fmt_num(c.value, c.unit)} | {fmt_threshold(c)} | "
            f"{PASS if c.passed else FAIL} | {fmt_num(c.margin, c.unit, signed=True)} |"
        )
        if detail:
            row += f" {md_text(c.detail)} |"
        rows.append(row)
    return "\n".join(rows)


def verdict_word(result: PipelineResult) -> str:
    """``CLOSED DOOR`` or ``no closed door``: the words the headline and the tests look for."""
    return "CLOSED DOOR" if result.decision.closed_door else "no closed door"


def headline_markdown(result: PipelineResult | None, scan_label: str, run_note: str = "") -> str:
    """The line above the tabs: the verdict, the scan and which run it came from."""
    if result is None:
        return f"**Verdict: …** {md_text(scan_label)}"
    text = f"### Verdict: {verdict_word(result)}\n\n**{md_text(scan_label)}**"
    if result.decision.doors:
        d = result.decision.doors[0]
        text += f" · plane {d.plane_id}: {d.size_text(brief=True, times='×')}"
    if run_note:
        text += f"\n\n<small>{md_text(run_note)}</small>"
    return text


def verdict_markdown(result: PipelineResult, max_tables: int = MAX_CANDIDATE_TABLES) -> str:
    """The verdict panel: the reason, then a rule table per candidate (best first)."""
    d = result.decision
    a = result.align
    lines = [
        f"**{md_text(d.reason)}**",
        "",
        f"heading {a.heading_deg:.1f}° ({a.heading_source}), tilt {a.tilt_deg:.1f}°, "
        f"{len(result.planes.planes)} planes, {len(d.candidates)} candidates",
        "",
    ]
    if not d.candidates:
        lines.append("_No plane was evaluated as a door: nothing to tabulate._")
    for c in d.candidates[:max_tables]:
        role = d.roles.get(c.plane_id, "")
        status = "passes every rule" if c.is_door else f"fails rule {_first_fail(c)}"
        lines += [
            f"**Plane {c.plane_id}** ({role}, {status}): "
            + c.size_text(brief=not c.is_door, times="×"),
            "",
        ]
        lines += [rule_table(c), ""]
    rest = d.candidates[max_tables:]
    if rest:
        names = ", ".join(f"P{c.plane_id} ({c.n_passed}/{len(c.checks)})" for c in rest)
        lines.append(f"Other candidates (checks passed): {names}. Pick one under *Plane details*.")
    return "\n".join(lines)


def _first_fail(c: Candidate) -> str:
    f = c.first_failure()
    return "–" if f is None else f"{f.rule} ({f.name})"


def timings_markdown(result: PipelineResult) -> str:
    """Per-stage wall time of the last run, marking the stages reused from the cache."""
    rows = ["| stage | ms | |", "|---|---|---|"]
    for stage, ms in result.timings_ms.items():
        if stage == "total":
            continue
        note = "computed" if stage in result.recomputed else "cached"
        rows.append(f"| {stage} | {ms:.1f} | {note} |")
    rows.append(
        f"| **total** | **{result.timings_ms.get('total', 0.0):.1f}** | "
        f"this run {recomputed_ms(result):.1f} |"
    )
    return "\n".join(rows)


def recomputed_ms(result: PipelineResult) -> float:
    """Wall time (ms) of the stages this run computed, the cached ones left out."""
    return sum(result.timings_ms.get(s, 0.0) for s in result.recomputed)


def _vec(v: Any, nd: int = 3) -> str:
    return "(" + ", ".join(f"{float(x):.{nd}f}" for x in v) + ")"


def plane_details_markdown(result: PipelineResult, plane_id: int) -> str:
    """Everything about one plane: equation, extents and clipped sides, points, role, rules."""
    plane = next((p for p in result.planes.planes if p.id == plane_id), None)
    if plane is None:
        return f"_Plane {plane_id} is not in this result._"
    ext = next((e for e in result.extents.extents if e.plane_id == plane_id), None)
    role = result.decision.roles.get(plane_id, "–")
    lines = [
        f"#### Plane {plane_id}: {role}",
        "",
        f"- normal {_vec(plane.normal)}, offset {plane.offset:.3f} m",
        f"- {plane.n_points} points (region {plane.region}), rms {plane.rms * 1000:.1f} mm, "
        f"inlier distance {plane.threshold * 1000:.1f} mm",
        f"- centroid {_vec(plane.centroid, 2)} m",
    ]
    if ext is not None:
        w, h, t = (float(x) for x in ext.size)
        lines.append(
            f"- box ({ext.method}): {w:.3f} × {h:.3f} × {t:.3f} m at {_vec(ext.center, 2)}"
        )
        clipped = [f"{s} ({ext.clip_reason.get(s) or 'cut'})" for s, v in ext.clipped.items() if v]
        lines.append(f"- clipped sides: {', '.join(clipped) if clipped else 'none'}")
    cand = next((c for c in result.decision.candidates if c.plane_id == plane_id), None)
    lines.append("")
    if cand is None:
        lines.append(f"_Not evaluated as a door candidate (role: {role})._")
    else:
        walls = ", ".join(
            f"{side} P{w}"
            for side, w in (("left", cand.wall_left), ("right", cand.wall_right))
            if w is not None
        )
        verdict = "passes every rule" if cand.is_door else f"fails rule {_first_fail(cand)}"
        lines += [
            f"Door candidate: {verdict}; "
            f"walls: {walls or 'none'}; size {cand.size_text(times='×')}",
            "",
            rule_table(cand, detail=True),
        ]
    return "\n".join(lines)


def scan_markdown(result: PipelineResult, label: str) -> str:
    """What was loaded: shape, frame, heading source, what the loader and alignment noted."""
    s = result.scan
    # width x height, as cameras and the method give it (the array is rows x columns)
    shape = "×".join(str(x) for x in s.points.shape[-2::-1])
    lines = [
        f"**{md_text(label)}**: {shape} points ({'organized' if s.organized else 'unorganized'}), "
        f"{s.source_frame} frame, {'RGB' if s.rgb is not None else 'no colour'}",
        "",
        f"heading: {result.align.heading_deg:.1f}° ({result.align.heading_source}, "
        f"{result.align.heading_choice}): {md_text(result.align.heading_reason)}",
    ]
    truth = s.sidecar.get("label")
    if truth is not None:
        lines.append(f"ground truth: {md_text(truth)}")
    notes = [*s.notes, *result.align.notes]
    if notes:
        lines += ["", *(f"- {md_text(n)}" for n in notes)]
    return "\n".join(lines)


def plane_choices(result: PipelineResult) -> tuple[str, ...]:
    """Dropdown options of the plane picker: ``P5 door`` ..., the door(s) first."""
    roles = result.decision.roles
    order = sorted(result.planes.planes, key=lambda p: (roles.get(p.id) != "door", p.id))
    return tuple(f"P{p.id} {roles.get(p.id, '–')}" for p in order) or ("(no planes)",)


def plane_from_choice(choice: str) -> int | None:
    """The plane id of a :func:`plane_choices` option."""
    head = choice.split(" ", 1)[0]
    if head.startswith("P") and head[1:].isdigit():
        return int(head[1:])
    return None
