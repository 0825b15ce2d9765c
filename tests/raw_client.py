"""A websocket client that speaks viser's protocol itself, as a hostile script would: the
tests of the debugger's limits drive it (``tests/test_viser_compat.py``,
``tests/test_app_security.py``)."""

from __future__ import annotations

import time
from typing import Any

import msgspec
import viser
from viser import _messages
from websockets.sync.client import connect

PART = 512 * 1024
"""The size of the parts a browser sends a file in."""


class RawClient:
    """A websocket client that sends viser's messages itself, as a hostile script would."""

    def __init__(self, server: viser.ViserServer) -> None:
        url = f"ws://127.0.0.1:{server.get_port()}"
        protocol = f"viser-v{viser.__version__}"
        self.ws = connect(url, subprotocols=[protocol], max_size=None)  # type: ignore[list-item]
        # viser counts a connection as a client once it has sent its first camera
        self.send(
            _messages.ViewerCameraMessage(
                wxyz=(1.0, 0.0, 0.0, 0.0),
                position=(0.0, 0.0, 3.0),
                fov=1.0,
                near=0.01,
                far=100.0,
                image_height=480,
                image_width=640,
                look_at=(0.0, 0.0, 0.0),
                up_direction=(0.0, 0.0, 1.0),
            )
        )
        assert until(lambda: len(server.get_clients()) >= 1), "the raw client did not connect"

    def send(self, message: Any) -> None:
        self.ws.send(msgspec.msgpack.encode(message.as_serializable_dict()))

    def close(self) -> None:
        self.ws.close()


def until(condition: Any, seconds: float = 10.0) -> bool:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(0.01)
    return bool(condition())


def start_upload(component_uuid: str, transfer: str, size: int, parts: int, name: str) -> Any:
    """The message that starts an upload, declaring ``size`` bytes in ``parts`` parts."""
    return _messages.FileTransferStartUpload(
        source_component_uuid=component_uuid,
        transfer_uuid=transfer,
        filename=name,
        mime_type="application/octet-stream",
        part_count=parts,
        size_bytes=size,
    )


def upload_part(component_uuid: str, transfer: str, index: int, content: bytes) -> Any:
    """One part of an upload."""
    return _messages.FileTransferPart(
        source_component_uuid=component_uuid,
        transfer_uuid=transfer,
        part_index=index,
        content=content,
    )
