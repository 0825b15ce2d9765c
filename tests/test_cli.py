"""Tests of the command line's layout (rbcdd.cli): every subcommand is there, one module each,
and a module that fails to import is an error, never a silently missing subcommand."""

from __future__ import annotations

import importlib
import subprocess
import sys

import pytest

import rbcdd
import rbcdd.cli as cli
from rbcdd.cli import COMMANDS, build_parser, main


def test_every_subcommand_has_its_module() -> None:
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    names = set(sub.choices)  # type: ignore[arg-type]
    assert names == {"detect", "doors", "info", "generate", "eval", "sweep", "params", "app"}
    modules = ("detect", "doors", "info", "generate", "evaluate", "sweep", "params", "app")
    assert {m.__name__ for m in COMMANDS} == {f"rbcdd.cli.{m}" for m in modules}


def test_version(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0 and capsys.readouterr().out.strip() == f"rbcdd {rbcdd.__version__}"


def test_a_subcommand_module_that_fails_to_import_is_an_error(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setitem(sys.modules, "rbcdd.cli.sweep", None)  # import of it raises ImportError
    monkeypatch.delattr(cli, "sweep")
    with pytest.raises(ImportError):
        importlib.reload(cli)
    monkeypatch.undo()
    importlib.reload(cli)
    assert "sweep" in build_parser().format_help()


def test_python_m_rbcdd_cli_is_the_command() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "rbcdd.cli", "--help"], capture_output=True, text=True, timeout=60
    )
    assert proc.returncode == 0 and "detect" in proc.stdout and "params" in proc.stdout


def test_params_prints_a_file_that_reads_back_and_the_reference(
    capsys: pytest.CaptureFixture[str],
) -> None:
    from rbcdd.params import (
        DOOR_PARAMS,
        Params,
        TrackParams,
        params_and_tracks,
        reference_markdown,
        toml_tables,
    )

    assert main(["params"]) == 0
    assert params_and_tracks(toml_tables(capsys.readouterr().out)) == (Params(), TrackParams())
    assert main(["params", "--markdown"]) == 0
    assert capsys.readouterr().out == reference_markdown() + "\n" + reference_markdown(DOOR_PARAMS)
