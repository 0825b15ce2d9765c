"""Text that comes from outside (a file's name, an upload's, a report's fields, a scan's notes)
made safe for viser's Markdown panels.

viser renders Markdown with raw HTML passed through unsanitised, scripts included, to every
connected browser. So every string the debugger did not write itself goes through
:func:`md_text` before it is put into a Markdown panel: HTML's ``& < >`` become entities (shown
as the characters), Markdown's punctuation is backslash-escaped (a name like ``*x*`` or
``[a](b)`` is shown as typed, not as emphasis or a link), and line breaks become spaces (a
name cannot start a heading or a table of its own). Buttons, dropdowns, notifications and 3D
labels show their text as text, and need nothing.
"""

from __future__ import annotations

import re

_MARKDOWN_PUNCTUATION = re.compile(r"([\\`*_{}\[\]()#+\-.!|~])")
_LINE_BREAKS = re.compile(r"[\r\n\t\v\f\u2028\u2029]+")


def md_text(value: object) -> str:
    """``value`` as text that viser's Markdown shows literally (see the module's doc)."""
    text = _LINE_BREAKS.sub(" ", str(value))
    text = text.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")
    return _MARKDOWN_PUNCTUATION.sub(r"\\\1", text)
