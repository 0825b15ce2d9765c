"""Tests of app/viser_compat.py against the installed viser: each private part it relies on is
where it expects it and does what it expects, the uploads checked with a raw websocket client
that speaks viser's protocol (and lies about its file's size)."""

from __future__ import annotations

import time
from collections.abc import Iterator
from typing import Any

import pytest
import viser
from raw_client import PART, RawClient, until
from viser import _messages

from app import viser_compat
from app.viser_compat import UploadStart, end_upload, intercept_uploads, run_javascript, wait_sent


@pytest.fixture
def server() -> Iterator[viser.ViserServer]:
    s = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    yield s
    s.stop()


def test_the_pinned_range_holds_the_installed_viser() -> None:
    major, minor = (int(p) for p in viser.__version__.split(".")[:2])
    assert (major, minor) == (1, 1), viser_compat.VISER_RANGE


def test_run_javascript_queues_a_script_kept_for_later_browsers(
    server: viser.ViserServer,
) -> None:
    assert run_javascript(server, "window.__compat = 1;")
    buffer = server._websock_server.get_message_buffer()
    kept = [
        m
        for m in buffer.message_from_id.values()
        if isinstance(m, _messages.RunJavascriptMessage) and "__compat" in m.source
    ]
    assert len(kept) == 1


def test_wait_sent_reads_the_buffer_and_returns(server: viser.ViserServer) -> None:
    buffer = server._websock_server.get_message_buffer()
    assert isinstance(buffer.message_counter, int)
    assert isinstance(buffer.generator_cursors, dict)
    client = RawClient(server)
    try:
        assert until(lambda: len(server.get_clients()) == 1)
        server.gui.add_markdown("hello")
        assert wait_sent(server, 5.0)
        last = buffer.message_counter - 1
        assert all(c >= last for c in buffer.generator_cursors.values())
    finally:
        client.close()


def _start(button: Any, tid: str, size: int, parts: int, name: str = "x.pcd") -> Any:
    return _messages.FileTransferStartUpload(
        source_component_uuid=button._impl.uuid,
        transfer_uuid=tid,
        filename=name,
        mime_type="application/octet-stream",
        part_count=parts,
        size_bytes=size,
    )


def _part(button: Any, tid: str, index: int, content: bytes) -> Any:
    return _messages.FileTransferPart(
        source_component_uuid=button._impl.uuid,
        transfer_uuid=tid,
        part_index=index,
        content=content,
    )


def test_uploads_are_watched_from_their_start_and_through_their_parts(
    server: viser.ViserServer,
) -> None:
    button = server.gui.add_upload_button("upload")
    received: list[viser.UploadedFile] = []
    button.on_upload(lambda event: received.append(event.target.value))
    starts: list[UploadStart] = []
    parts: list[int] = []
    limit = 2 * PART

    def on_start(info: UploadStart) -> bool:
        starts.append(info)
        return info.size_bytes <= limit

    def on_part(info: UploadStart, total: int) -> bool:
        parts.append(total)
        return total <= min(info.size_bytes, limit)

    handlers = server._websock_server._incoming_handlers
    assert intercept_uploads(server, on_start, on_part)
    assert server.gui._handle_file_transfer_start not in handlers[_messages.FileTransferStartUpload]
    assert server.gui._handle_file_transfer_part not in handlers[_messages.FileTransferPart]
    states = server.gui._current_file_upload_states
    client = RawClient(server)
    try:
        # an honest upload within the limit arrives whole
        client.send(_start(button, "ok", PART + 10, 2, "good.pcd"))
        client.send(_part(button, "ok", 0, b"a" * PART))
        client.send(_part(button, "ok", 1, b"b" * 10))
        assert until(lambda: len(received) == 1)
        assert received[0].name == "good.pcd" and len(received[0].content) == PART + 10
        # a declared size over the limit is never registered
        client.send(_start(button, "big", 10 * PART, 10))
        assert until(lambda: len(starts) == 2)
        client.send(_part(button, "big", 0, b"c" * PART))
        time.sleep(0.2)
        assert "big" not in states
        # a liar: declares 10 bytes, sends megabytes; ended at its first part, nothing kept
        client.send(_start(button, "liar", 10, 1000))
        assert until(lambda: "liar" in states)
        for i in range(8):
            client.send(_part(button, "liar", i, b"d" * PART))
        assert until(lambda: "liar" not in states)
        time.sleep(0.2)
        assert "liar" not in states and len(received) == 1
        assert parts[-1] == PART, "the parts after the refused one are not even counted"
    finally:
        client.close()


def test_end_upload_frees_the_transfer(server: viser.ViserServer) -> None:
    button = server.gui.add_upload_button("upload")
    states = server.gui._current_file_upload_states
    server.gui._handle_file_transfer_start(0, _start(button, "t", 10, 1))  # type: ignore[arg-type]
    assert "t" in states
    end_upload(server, UploadStart(0, "t", button._impl.uuid, "x.pcd", 10))
    assert "t" not in states
