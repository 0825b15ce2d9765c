"""A size limit on browser uploads, enforced while the bytes arrive.

viser 1.1 uploads a file as one ``FileTransferStartUpload`` message that declares the size,
then 512 KiB ``FileTransferPart`` messages that the server buffers until the last one arrives;
only then does it call ``on_upload`` with the whole file. It has no size limit of its own.
:class:`UploadLimit` watches both (through :func:`app.viser_compat.intercept_uploads`): a
transfer that declares more than the limit is never registered, and one whose parts add up to
more than the smaller of its declared size and the limit (a client that lies about its size)
is ended at that part, and what viser buffered of it is freed. The browser may still send the
rest (its sender does not wait for acknowledgements), but the server keeps none of it.

When this viser's handlers are not reachable, :meth:`UploadLimit.install` returns False and the
app falls back to checking the size in its ``on_upload`` callbacks, once the file is complete.
"""

from __future__ import annotations

from collections.abc import Callable

import viser

from app.viser_compat import UploadStart, intercept_uploads

MB = 1024 * 1024


def describe_size(n_bytes: int) -> str:
    """``n_bytes`` for people: ``70.0 MB``, ``12.5 kB`` or ``10 bytes``."""
    if n_bytes >= MB:
        return f"{n_bytes / MB:.1f} MB"
    if n_bytes >= 1024:
        return f"{n_bytes / 1024:.1f} kB"
    return f"{n_bytes} bytes"


def too_large_message(name: str, n_bytes: int, max_bytes: int) -> str:
    """The notification body for a refused upload: the size and the limit (and how to raise it)."""
    return (
        f"{name}: {describe_size(n_bytes)}; uploads are limited to {max_bytes / MB:g} MB "
        "(start the app with --max-upload-mb to change the limit)"
    )


def lying_message(name: str, declared: int, received: int) -> str:
    """The notification body for an upload that sent more than it declared."""
    return (
        f"{name}: sent more than the {describe_size(declared)} it declared "
        f"({describe_size(received)} so far); the upload was stopped"
    )


class UploadLimit:
    """Refuse uploads larger than ``max_bytes``, as soon as the browser announces them or as
    soon as their bytes pass the smaller of the declared size and the limit.

    Parameters
    ----------
    server : the viser server whose (server-level) upload buttons are guarded.
    max_bytes : largest accepted upload, bytes.
    on_refused : ``on_refused(file name, bytes declared, bytes received or None)``; runs on
        viser's event loop, so it must only queue GUI messages (a notification), never block.
    """

    def __init__(
        self,
        server: viser.ViserServer,
        max_bytes: int,
        on_refused: Callable[[str, int, int | None], None],
    ) -> None:
        self.max_bytes = int(max_bytes)
        self._server = server
        self._on_refused = on_refused
        self.refused = 0

    def install(self) -> bool:
        """Watch every upload's start and parts; False if this viser does not allow it."""
        return intercept_uploads(self._server, self._start, self._part)

    def _start(self, info: UploadStart) -> bool:
        if 0 <= info.size_bytes <= self.max_bytes:
            return True
        self.refused += 1
        self._on_refused(info.filename, info.size_bytes, None)
        return False

    def _part(self, info: UploadStart, received: int) -> bool:
        if received <= min(info.size_bytes, self.max_bytes):
            return True
        self.refused += 1
        self._on_refused(info.filename, info.size_bytes, received)
        return False
