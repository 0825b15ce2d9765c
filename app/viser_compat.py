"""The viser internals the debugger relies on, all in this one module.

viser (pinned to ``>=1.1.1,<1.2`` in ``pyproject.toml``) has no public API for three things the
debugger needs, so it reaches into these private parts, each checked by
``tests/test_viser_compat.py`` against the installed viser:

- running a script in every browser, now and on later connections:
  ``viser._messages.RunJavascriptMessage`` through ``server._websock_server.queue_message``
  (what ``gui.add_plotly`` uses to load plotly.js); :func:`run_javascript`;
- knowing when every connection has taken the messages queued so far:
  ``server._websock_server.get_message_buffer()``, its ``message_counter`` and
  ``generator_cursors``; :func:`wait_sent`;
- watching uploads as they arrive, before viser has buffered a whole file:
  the handlers of ``FileTransferStartUpload`` and ``FileTransferPart`` in
  ``server._websock_server._incoming_handlers``, viser's ``_handle_file_transfer_start`` /
  ``_handle_file_transfer_part`` and its table of transfers
  ``server.gui._current_file_upload_states``; :func:`intercept_uploads` and
  :func:`end_upload`.

Where a part is missing (another viser), each function says so by its return value and the
caller falls back to what the public API allows.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import viser

VISER_RANGE = ">=1.1.1,<1.2"
"""The viser versions this module was written and tested for (as pinned in pyproject.toml)."""


def run_javascript(server: viser.ViserServer, source: str) -> bool:
    """Run ``source`` in every browser, now and in each later connection (viser keeps the
    message for replay). False when this viser lacks the message."""
    try:
        from viser._messages import RunJavascriptMessage

        queue = server._websock_server.queue_message
    except (ImportError, AttributeError):
        return False
    queue(RunJavascriptMessage(source=source))
    return True


def wait_sent(server: viser.ViserServer, timeout: float) -> bool:
    """Return once every browser's connection has taken the messages queued so far.

    Then the next messages travel in a websocket message of their own (viser groups what is
    queued between two sends). Gives up after ``timeout`` seconds; returns False when this
    viser's buffer cannot be read (after a short pause, one send window).
    """
    server.flush()
    deadline = time.monotonic() + timeout
    try:
        # each connection's cursor is the id of the last message it has taken for sending
        buffer = server._websock_server.get_message_buffer()
        last = buffer.message_counter - 1
        cursors = buffer.generator_cursors
    except AttributeError:
        time.sleep(min(timeout, 0.03))
        return False
    while time.monotonic() < deadline:
        if all(cursor >= last for cursor in tuple(cursors.values())):
            return True
        time.sleep(0.001)
    return True


@dataclass(frozen=True)
class UploadStart:
    """What a browser declares when it starts sending a file.

    Attributes
    ----------
    client_id : the sending connection.
    transfer_uuid : the transfer's id, repeated in each of its parts.
    component_uuid : the upload button's id.
    filename : the name the browser gives (not to be trusted).
    size_bytes : the size it declares (not to be trusted either).
    """

    client_id: Any
    transfer_uuid: str
    component_uuid: str
    filename: str
    size_bytes: int


UploadDecision = Callable[[UploadStart], bool]
"""``accept(start)``: True lets viser register the transfer."""

PartDecision = Callable[[UploadStart, int], bool]
"""``accept(start, bytes_after_this_part)``: True lets viser buffer the part."""


class _Interceptor:
    def __init__(self, server: viser.ViserServer, on_start: UploadDecision, on_part: PartDecision):
        self.server = server
        self.on_start = on_start
        self.on_part = on_part
        self.starts: dict[str, UploadStart] = {}
        self.received: dict[str, int] = {}
        gui = server.gui
        self.original_start = gui._handle_file_transfer_start
        self.original_part = gui._handle_file_transfer_part

    def start(self, client_id: Any, message: Any) -> None:
        info = UploadStart(
            client_id,
            str(message.transfer_uuid),
            str(message.source_component_uuid),
            str(message.filename),
            int(message.size_bytes),
        )
        # transfers viser dropped without completing them (their client left) are forgotten
        live = _transfers(self.server)
        for tid in [t for t in self.starts if t not in live]:
            self.forget(tid)
        if not self.on_start(info):
            end_upload(self.server, info)
            return
        self.starts[info.transfer_uuid] = info
        self.received[info.transfer_uuid] = 0
        self.original_start(client_id, message)

    def part(self, client_id: Any, message: Any) -> None:
        tid = str(message.transfer_uuid)
        info = self.starts.get(tid)
        if info is None:  # unknown or refused transfer: viser ignores it too
            return
        total = self.received[tid] + len(message.content)
        if not self.on_part(info, total):
            self.forget(tid)
            end_upload(self.server, info)
            return
        self.received[tid] = total
        self.original_part(client_id, message)
        if tid not in _transfers(self.server):  # complete (or dropped by viser)
            self.forget(tid)

    def forget(self, tid: str) -> None:
        self.starts.pop(tid, None)
        self.received.pop(tid, None)


def _transfers(server: viser.ViserServer) -> dict[str, Any]:
    return server.gui._current_file_upload_states


def intercept_uploads(
    server: viser.ViserServer, on_start: UploadDecision, on_part: PartDecision
) -> bool:
    """Put ``on_start`` in front of viser's start-of-upload handler and ``on_part`` in front of
    its part handler, for the server-level upload buttons.

    A refused start is never registered, so viser ignores its parts as they arrive; a refused
    part ends the transfer there, and viser's buffered parts are freed. Both callbacks run on
    viser's event loop: they must only decide, and queue messages, never block. False when this
    viser's handlers are not where this module expects them (nothing is changed then).
    """
    from viser import _messages

    ws = getattr(server, "_websock_server", None)
    handlers = getattr(ws, "_incoming_handlers", None)
    gui = server.gui
    start = getattr(gui, "_handle_file_transfer_start", None)
    part = getattr(gui, "_handle_file_transfer_part", None)
    if ws is None or not isinstance(handlers, dict) or start is None or part is None:
        return False
    if start not in handlers.get(_messages.FileTransferStartUpload, []):
        return False
    if part not in handlers.get(_messages.FileTransferPart, []):
        return False
    if not isinstance(getattr(gui, "_current_file_upload_states", None), dict):
        return False
    guard = _Interceptor(server, on_start, on_part)
    ws.unregister_handler(_messages.FileTransferStartUpload, start)
    ws.register_handler(_messages.FileTransferStartUpload, guard.start)
    ws.unregister_handler(_messages.FileTransferPart, part)
    ws.register_handler(_messages.FileTransferPart, guard.part)
    return True


def end_upload(server: viser.ViserServer, info: UploadStart) -> None:
    """End a transfer the server refuses: free what viser buffered of it, tell the uploading
    browser (only it) that the transfer is over, so its upload button is enabled again, and
    take down its progress notification."""
    from viser import _messages

    _transfers(server).pop(info.transfer_uuid, None)
    client = server.get_clients().get(info.client_id)
    connection = getattr(client, "_websock_connection", None)
    if connection is None:
        return
    connection.queue_message(
        _messages.FileTransferPartAck(
            source_component_uuid=info.component_uuid,
            transfer_uuid=info.transfer_uuid,
            transferred_bytes=max(0, info.size_bytes),
            total_bytes=max(0, info.size_bytes),
        )
    )
    connection.queue_message(_messages.RemoveNotificationMessage(f"upload-{info.transfer_uuid}"))
