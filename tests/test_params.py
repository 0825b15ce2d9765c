"""Tests of :mod:`rbcdd.params`: defaults, validation from the declared metadata, TOML in and out.

The range, type and choice tests are generated from each field's metadata, so a field added to a
section is checked without touching this file.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rbcdd.errors import ParamError
from rbcdd.params import (
    STAGE_PARAMS,
    AlignParams,
    Params,
    RuleParams,
    field_specs,
    load_params,
    parse_params_toml,
    save_params,
)


def _fields(kind: str) -> list[tuple[str, dataclasses.Field[Any]]]:
    out = []
    for section, klass in STAGE_PARAMS.items():
        for f in dataclasses.fields(klass):  # type: ignore[arg-type]
            meta = f.metadata
            what = "range" if "range" in meta else "choices" if "choices" in meta else "flag"
            if what == kind:
                out.append((section, f))
    return out


def _is_int(f: dataclasses.Field[Any]) -> bool:
    return f.type in ("int", int)


def _make(section: str, **values: Any) -> Any:
    return STAGE_PARAMS[section](**values)


# companions that let every rules field reach both ends of its range without a cross-field error
ROOMY = {
    "rules": {
        "recess_min_m": 0.0,
        "recess_max_m": 2.0,
        "door_width_m": 5.0,
        "width_tol_m": 0.0,
        "door_height_m": 5.0,
        "height_tol_m": 0.0,
    }
}


NUMERIC = _fields("range")
CHOICES = _fields("choices")
FLAGS = _fields("flag")
NUMERIC_IDS = [f"{s}.{f.name}" for s, f in NUMERIC]
SECTIONS = ", ".join(STAGE_PARAMS)


# --------------------------------------------------------------------------------------------
# defaults and metadata


def test_defaults_are_the_methods_values() -> None:
    p = Params()
    assert p.normals.k_neighbors == 30
    assert p.segment.smoothness_deg == 3.0
    assert p.segment.curvature == 1.0
    assert p.planes.distance_m == 0.01
    assert p.rules.door_width_m == 0.9
    assert p.rules.door_height_m == 2.0
    assert p.align.heading_deg is None  # no override: the scan's own heading is used


def test_sections_are_the_stages_in_pipeline_order() -> None:
    assert list(STAGE_PARAMS) == ["align", "normals", "segment", "planes", "extents", "rules"]
    p = Params()
    for section, klass in STAGE_PARAMS.items():
        assert type(getattr(p, section)) is klass
        assert klass.section == section
        assert [f.name for f in field_specs(section)] == [f.name for f in dataclasses.fields(klass)]


@pytest.mark.parametrize(("section", "f"), NUMERIC, ids=NUMERIC_IDS)
def test_numeric_metadata_is_complete_and_default_in_range(
    section: str, f: dataclasses.Field[Any]
) -> None:
    lo, hi = f.metadata["range"]
    assert lo < hi
    assert isinstance(f.metadata["unit"], str) and f.metadata["doc"]
    step = f.metadata.get("step")
    assert step is None or 0 < step <= hi - lo  # the app builds a slider from these
    default = f.default
    if f.metadata.get("optional"):
        assert default is None
    else:
        assert lo <= default <= hi
        assert isinstance(default, int) if _is_int(f) else isinstance(default, float)


def test_choice_and_flag_defaults() -> None:
    for section, f in CHOICES:
        assert f.default in f.metadata["choices"], f"{section}.{f.name}"
        assert f.metadata["doc"]
    for section, f in FLAGS:
        assert isinstance(f.default, bool), f"{section}.{f.name}"


def test_params_are_frozen() -> None:
    p = Params()
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.rules.door_width_m = 1.0  # type: ignore[misc]
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.rules = RuleParams()  # type: ignore[misc]


# --------------------------------------------------------------------------------------------
# ranges and types, per field


def _outside(f: dataclasses.Field[Any]) -> list[float]:
    lo, hi = f.metadata["range"]
    margin = max(1, (hi - lo) // 10) if _is_int(f) else max(0.001, (hi - lo) * 0.1)
    return [lo - margin, hi + margin]


@pytest.mark.parametrize(("section", "f"), NUMERIC, ids=NUMERIC_IDS)
def test_out_of_range_names_field_and_range(section: str, f: dataclasses.Field[Any]) -> None:
    lo, hi = f.metadata["range"]
    bad: list[Any] = _outside(f)
    if not _is_int(f):
        bad += [math.nan, math.inf, -math.inf]
    bad += [10**400]  # a TOML integer beyond any float
    for value in bad:
        with pytest.raises(ParamError) as err:
            _make(section, **{f.name: value})
        msg = str(err.value)
        assert f"{section}.{f.name} " in msg and f"[{lo}, {hi}]" in msg, msg
    # the bounds themselves are valid
    for value in (lo, hi):
        made = _make(section, **{**ROOMY.get(section, {}), f.name: value})
        assert getattr(made, f.name) == value


@pytest.mark.parametrize(("section", "f"), NUMERIC, ids=NUMERIC_IDS)
def test_wrong_types_are_refused(section: str, f: dataclasses.Field[Any]) -> None:
    lo, hi = f.metadata["range"]
    bad: list[Any] = [str(f.default or lo), True, False, [lo], {"value": lo}]
    if not f.metadata.get("optional"):
        bad.append(None)
    for value in bad:
        with pytest.raises(ParamError) as err:
            _make(section, **{f.name: value})
        assert (
            str(err.value) == f"{section}.{f.name} must be a number in [{lo}, {hi}]; got {value!r}"
        )


@pytest.mark.parametrize(
    ("section", "f"),
    [(s, f) for s, f in NUMERIC if _is_int(f)],
    ids=[f"{s}.{f.name}" for s, f in NUMERIC if _is_int(f)],
)
def test_int_fields_take_whole_numbers_only(section: str, f: dataclasses.Field[Any]) -> None:
    lo, _ = f.metadata["range"]
    with pytest.raises(ParamError, match=rf"^{section}\.{f.name} must be a whole number in "):
        _make(section, **{f.name: lo + 0.5})
    # a whole float (a slider's 30.0, a TOML 30.0) is taken and stored as an int
    value = getattr(_make(section, **{f.name: float(lo)}), f.name)
    assert value == lo and type(value) is int


def test_float_fields_take_ints() -> None:
    assert Params().replace("segment.smoothness_deg", 4).segment.smoothness_deg == 4.0


@pytest.mark.parametrize(("section", "f"), CHOICES, ids=[f"{s}.{f.name}" for s, f in CHOICES])
def test_choice_fields(section: str, f: dataclasses.Field[Any]) -> None:
    choices = f.metadata["choices"]
    for c in choices:
        assert getattr(_make(section, **{f.name: c}), f.name) == c
    for bad in ("nope", choices[0].upper(), 1, None):
        with pytest.raises(ParamError) as err:
            _make(section, **{f.name: bad})
        assert (
            str(err.value) == f"{section}.{f.name} must be one of {', '.join(choices)}; got {bad!r}"
        )


@pytest.mark.parametrize(("section", "f"), FLAGS, ids=[f"{s}.{f.name}" for s, f in FLAGS])
def test_flag_fields(section: str, f: dataclasses.Field[Any]) -> None:
    for ok in (True, False):
        assert getattr(_make(section, **{f.name: ok}), f.name) is ok
    for bad in (1, 0, "true", None):
        with pytest.raises(ParamError) as err:
            _make(section, **{f.name: bad})
        assert str(err.value) == f"{section}.{f.name} must be true or false; got {bad!r}"


def test_optional_heading_override() -> None:
    assert AlignParams(heading_deg=None).heading_deg is None
    assert AlignParams(heading_deg=-90.0).heading_deg == -90.0
    with pytest.raises(ParamError, match=r"align\.heading_deg must be in \[-180\.0, 180\.0\] deg"):
        AlignParams(heading_deg=181.0)


# --------------------------------------------------------------------------------------------
# values that are fine alone but not together


def test_recess_min_must_not_exceed_recess_max() -> None:
    with pytest.raises(ParamError) as err:
        RuleParams(recess_min_m=0.3, recess_max_m=0.2)
    assert str(err.value) == ("rules.recess_min_m (0.3) must not exceed rules.recess_max_m (0.2)")
    assert RuleParams(recess_min_m=0.3, recess_max_m=0.3).recess_max_m == 0.3  # equal is fine


@pytest.mark.parametrize(
    ("what", "nominal"), [("width", "door_width_m"), ("height", "door_height_m")]
)
def test_tolerance_must_be_below_nominal(what: str, nominal: str) -> None:
    tol = f"{what}_tol_m"
    for bad in (0.5, 0.6):  # equal to, and above, the nominal size
        with pytest.raises(ParamError) as err:
            RuleParams(**{nominal: 0.5, tol: bad})
        msg = str(err.value)
        assert msg.startswith(f"rules.{tol} must be in [0, 0.5) (below rules.{nominal})"), msg
        assert msg.endswith(f"got {bad}")
    assert getattr(RuleParams(**{nominal: 0.5, tol: 0.49}), tol) == 0.49


def test_params_sections_must_have_their_own_type() -> None:
    with pytest.raises(ParamError, match=r"^Params\.rules must be a RuleParams; got AlignParams"):
        Params(rules=AlignParams())  # type: ignore[arg-type]
    with pytest.raises(ParamError, match=r"^Params\.align must be a AlignParams; got 5"):
        Params(align=5)  # type: ignore[arg-type]


# --------------------------------------------------------------------------------------------
# replace


def test_replace_changes_one_field_only() -> None:
    p = Params()
    q = p.replace("segment.smoothness_deg", 4.5)
    assert q.segment.smoothness_deg == 4.5
    assert p.segment.smoothness_deg == 3.0  # the original is untouched
    assert dataclasses.replace(q.segment, smoothness_deg=3.0) == p.segment
    for section in STAGE_PARAMS:
        if section != "segment":
            assert getattr(q, section) is getattr(p, section)


@pytest.mark.parametrize(
    ("dotted", "message"),
    [
        (
            "segmentation.smoothness_deg",
            f"unknown parameter 'segmentation.smoothness_deg'; sections: {SECTIONS}",
        ),
        ("segment.smoothnes_deg", "unknown parameter 'segment.smoothnes_deg'"),
        ("segment", f"unknown parameter 'segment'; sections: {SECTIONS}"),
        ("", f"unknown parameter ''; sections: {SECTIONS}"),
        ("segment.section", "unknown parameter 'segment.section'"),  # a class constant, not a field
        ("segment.smoothness_deg.x", "unknown parameter 'segment.smoothness_deg.x'"),
    ],
)
def test_replace_unknown_names(dotted: str, message: str) -> None:
    with pytest.raises(ParamError) as err:
        Params().replace(dotted, 1.0)
    assert str(err.value) == message


def test_replace_validates_the_value() -> None:
    with pytest.raises(
        ParamError, match=r"^segment\.smoothness_deg must be in \[0\.1, 45\.0\] deg"
    ):
        Params().replace("segment.smoothness_deg", 90.0)
    with pytest.raises(ParamError, match=r"^rules\.recess_min_m \(0\.5\) must not exceed"):
        Params().replace("rules.recess_min_m", 0.5)


# --------------------------------------------------------------------------------------------
# TOML


def test_toml_round_trip_of_defaults_and_changes(tmp_path: Path) -> None:
    p = Params()
    assert parse_params_toml(p.to_toml()) == p
    q = (
        p.replace("align.heading_deg", -12.25)
        .replace("normals.method", "knn")
        .replace("segment.split_layers", False)
        .replace("planes.seed", 7)
        .replace("rules.door_width_m", 0.8125)
    )
    text = q.to_toml()
    assert "heading_deg = -12.25" in text and 'method = "knn"' in text
    assert "split_layers = false" in text and "seed = 7" in text
    back = parse_params_toml(text)
    assert back == q and back != p
    save_params(q, tmp_path / "p.toml")
    assert load_params(tmp_path / "p.toml") == q


def test_toml_leaves_out_an_unset_heading() -> None:
    assert "heading_deg" not in Params().to_toml()  # TOML has no null
    assert Params().to_dict()["align"].get("heading_deg", "absent") == "absent"


def test_toml_may_give_some_keys_only() -> None:
    p = parse_params_toml('[rules]\ndoor_width_m = 1.0\n[segment]\nmode = "classic"\n')
    assert p == Params().replace("rules.door_width_m", 1.0).replace("segment.mode", "classic")
    assert parse_params_toml("") == Params()


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[segmentation]\nmode = 'fast'\n", f"unknown section [segmentation]; known: {SECTIONS}"),
        ("[rules]\ndoor_widht_m = 1.0\n", "unknown parameter rules.door_widht_m; known: "),
        ("width_tol_m = 0.1\n", "width_tol_m = ... must sit under its section: [rules]"),
        ("[planes]\nseed = -4\n", "planes.seed must be in [0, 2147483647]; got -4"),
        (
            "[rules]\ndoor_width_m = '0.9'\n",
            "rules.door_width_m must be a number in [0.1, 5.0]; got '0.9'",
        ),
        (
            "[normals]\nk_neighbors = 30.5\n",
            "normals.k_neighbors must be a whole number in [3, 200]",
        ),
        (
            "[normals]\nk_neighbors = 1" + "0" * 400 + "\n",
            "normals.k_neighbors must be in [3, 200]",
        ),
        ("[rules]\ndoor_width_m = 9.0\n", "rules.door_width_m must be in [0.1, 5.0] m; got 9.0"),
        ("[segment]\nsplit_layers = 1\n", "segment.split_layers must be true or false; got 1"),
        ("[segment]\nmode = 'slow'\n", "segment.mode must be one of fast, classic; got 'slow'"),
        (
            "[rules]\nrecess_min_m = 0.5\nrecess_max_m = 0.4\n",
            "rules.recess_min_m (0.5) must not exceed",
        ),
        ("rules = 3\n", "[rules] must be a table of key = value"),
        ("[rules\ndoor_width_m = 1.0\n", "not valid TOML"),
        ("[rules]\ndoor_width_m = \n", "not valid TOML"),
        ("[rules]\ndoor_width_m = 1.0\ndoor_width_m = 1.1\n", "not valid TOML"),
    ],
)
def test_load_params_errors_name_the_source_and_field(
    tmp_path: Path, text: str, message: str
) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(ParamError) as err:
        load_params(path)
    msg = str(err.value)
    assert msg.startswith(f"{path}: "), msg
    assert message in msg, msg
    assert "\n" not in msg  # one line, for the CLI
    with pytest.raises(ParamError) as err:
        parse_params_toml(text)
    assert str(err.value).startswith("<toml>: ")


def test_load_params_unreadable_files(tmp_path: Path) -> None:
    with pytest.raises(ParamError) as err:
        load_params(tmp_path / "missing.toml")
    assert (
        str(err.value)
        == f"{tmp_path / 'missing.toml'}: cannot read parameters: No such file or directory"
    )
    with pytest.raises(ParamError, match="cannot read parameters"):
        load_params(tmp_path)
    (tmp_path / "latin1.toml").write_bytes(b"# caf\xe9\n")
    with pytest.raises(ParamError, match=r"latin1\.toml: not a UTF-8 text file$"):
        load_params(tmp_path / "latin1.toml")


def test_from_dict_needs_tables() -> None:
    with pytest.raises(ParamError, match=r"^parameters must be a table of sections$"):
        Params.from_dict([])  # type: ignore[arg-type]
    assert Params.from_dict({}) == Params()


# --------------------------------------------------------------------------------------------
# property: every valid combination survives TOML


def _value(f: dataclasses.Field[Any]) -> st.SearchStrategy[Any]:
    meta = f.metadata
    if "choices" in meta:
        return st.sampled_from(meta["choices"])
    if "range" not in meta:
        return st.booleans()
    lo, hi = meta["range"]
    whole = st.integers(math.ceil(lo), math.floor(hi))
    if _is_int(f):
        s = whole
    elif math.ceil(lo) <= math.floor(hi):  # a float field given an int (TOML writes it as one)
        s = st.one_of(st.floats(lo, hi), whole)
    else:
        s = st.floats(lo, hi)
    return st.one_of(st.none(), s) if meta.get("optional") else s


@st.composite
def valid_params(draw: st.DrawFn) -> Params:
    sections = {}
    for section, klass in STAGE_PARAMS.items():
        values = {f.name: draw(_value(f)) for f in dataclasses.fields(klass)}  # type: ignore[arg-type]
        if section == "rules":  # the cross-field rules of RuleParams
            values["recess_max_m"] = draw(st.floats(values["recess_min_m"], 2.0))
            for what in ("width", "height"):
                nominal = values[f"door_{what}_m"]
                values[f"{what}_tol_m"] = draw(st.floats(0.0, min(2.0, nominal), exclude_max=True))
        sections[section] = klass(**values)
    return Params(**sections)


@settings(max_examples=200, deadline=None)
@given(valid_params())
def test_any_valid_combination_round_trips_through_toml(p: Params) -> None:
    text = p.to_toml()
    back = parse_params_toml(text)
    assert back == p
    assert back.to_toml() == text  # and the text is stable


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[rules]\nwidth_tol_m = " + "[" * 100_000 + "]" * 100_000, "nested too deeply"),
        ("[rules]\nmin_door_points = " + "9" * 5000, "holds a number too long to read"),
        ("# " + "x" * (2**20 + 10), "characters; a parameter file is at most 1024 kB"),
        ("[rules]\nmin_door_points = " + "9" * 200, "got a huge number"),
    ],
)
def test_hostile_parameter_text_is_refused_with_the_reason(text: str, message: str) -> None:
    with pytest.raises(ParamError, match=f"^hostile.toml: .*{message}"):
        parse_params_toml(text, "hostile.toml")


def test_a_huge_parameter_file_is_refused_before_it_is_read(tmp_path: Path) -> None:
    path = tmp_path / "huge.toml"
    with path.open("wb") as fh:
        fh.truncate(300 * 2**20)
    with pytest.raises(ParamError, match="314572800 bytes; a parameter file is at most"):
        load_params(path)
