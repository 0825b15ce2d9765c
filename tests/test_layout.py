"""The house rules a newcomer can rely on: modules and functions stay readable, every document
the code or the docs cite is in the repository, the parameter reference in the docs is the
code's own, and the README stays a user's page."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

from rbcdd.params import DOOR_PARAMS, reference_markdown

ROOT = Path(__file__).resolve().parents[1]
SOURCES = sorted(p for d in ("rbcdd", "app", "benchmarks") for p in (ROOT / d).rglob("*.py"))
DOCS = sorted([ROOT / "README.md", ROOT / "CHANGELOG.md", *(ROOT / "docs").glob("*.md")])
MAX_MODULE_LINES = 800
MAX_FUNCTION_LINES = 120


def _is_kernel(node: ast.FunctionDef | ast.AsyncFunctionDef) -> bool:
    return any("jit" in ast.unparse(d) for d in node.decorator_list)


@pytest.mark.parametrize("path", SOURCES, ids=lambda p: str(p.relative_to(ROOT)))
def test_modules_and_functions_stay_short(path: Path) -> None:
    text = path.read_text(encoding="utf-8")
    assert text.count("\n") <= MAX_MODULE_LINES, f"{path.name} is over {MAX_MODULE_LINES} lines"
    long = [
        (node.name, node.end_lineno - node.lineno + 1)  # type: ignore[operator]
        for node in ast.walk(ast.parse(text))
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef)
        and node.end_lineno - node.lineno + 1 > MAX_FUNCTION_LINES  # type: ignore[operator]
        and not _is_kernel(node)
    ]
    assert not long, f"functions over {MAX_FUNCTION_LINES} lines: {long}"


_CITED = re.compile(r"(?<![\w/.-])((?:docs/)?[\w.-]+\.md)\b")
_OUTSIDE = ("METHOD.md", "CONVENTIONS.md", "STYLE.md", "seed-paper")


def _texts() -> list[tuple[Path, str]]:
    tests = [p for p in sorted((ROOT / "tests").glob("*.py")) if p.name != "test_layout.py"]
    files = [*SOURCES, *DOCS, *tests, ROOT / "assets/README.md"]
    return [(p, p.read_text(encoding="utf-8")) for p in files if p.is_file()]


def test_every_cited_document_is_in_the_repository() -> None:
    missing = []
    for path, text in _texts():
        for name in set(_CITED.findall(text)):
            here = (path.parent / name) if path.parent.name == "docs" else None
            if not ((ROOT / name).is_file() or (here is not None and here.is_file())):
                missing.append((str(path.relative_to(ROOT)), name))
    assert not missing, missing


def test_nothing_cites_files_outside_the_repository() -> None:
    found = [
        (str(path.relative_to(ROOT)), word)
        for path, text in _texts()
        for word in _OUTSIDE
        if word in text
    ]
    assert not found, found


def test_the_docs_parameter_reference_is_the_codes() -> None:
    method = (ROOT / "docs" / "method.md").read_text(encoding="utf-8")
    assert reference_markdown() in method, "regenerate it: rbcdd params --markdown"
    logs = (ROOT / "docs" / "logs.md").read_text(encoding="utf-8")
    assert reference_markdown(DOOR_PARAMS) in logs, "regenerate it: rbcdd params --markdown"


def test_the_readme_is_a_users_page() -> None:
    readme = (ROOT / "README.md").read_bytes()
    assert len(readme) <= 10 * 1024
    text = readme.decode("utf-8")
    for needed in ("make demo", "make test", "rbcdd detect", "rbcdd app", "docs/"):
        assert needed in text, needed
    for history in ("session", "tried and dropped", "commit "):
        assert history not in text.lower(), history
    images = re.findall(r"!\[[^]]*\]\(([^)]+)\)", text)
    assert images and all((ROOT / i).is_file() for i in images), images
