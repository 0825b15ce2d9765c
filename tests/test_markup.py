"""Tests of app/markup.py: text from outside, made literal for viser's Markdown."""

from __future__ import annotations

from hypothesis import given
from hypothesis import strategies as st

from app.markup import md_text

HOSTILE = (
    "<iframe srcdoc='<img src=x onerror=parent.__xss=1>'>",
    "<script>window.__xss=2</script>",
    "[click](javascript:alert(1))",
    "**bold** _it_ `code` # heading | cell |",
    "line one\n# a heading\n| a | table |",
)


def test_html_is_entities_and_markdown_is_escaped() -> None:
    assert md_text("<b>&</b>") == "&lt;b&gt;&amp;&lt;/b&gt;"
    assert md_text("*x* [a](b)") == r"\*x\* \[a\]\(b\)"
    assert md_text("a\nb\r\nc") == "a b c"
    assert md_text(3.5) == r"3\.5"


@given(st.one_of(st.sampled_from(HOSTILE), st.text()))
def test_no_tag_or_line_break_survives(text: str) -> None:
    out = md_text(text)
    assert "<" not in out and ">" not in out and "\n" not in out and "\r" not in out
    # every markdown punctuation mark is escaped: none stands unescaped after the escape
    i = 0
    while i < len(out):
        if out[i] == "\\":
            i += 2
            continue
        assert out[i] not in "`*_{}[]()#+-.!|~", (text, out)
        i += 1
