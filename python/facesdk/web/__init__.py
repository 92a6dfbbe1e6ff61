"""The local web tools: the marking tool (``facesdk mark``) and the viewer
(``facesdk view``), served on 127.0.0.1 behind a random token (see :mod:`.server`)."""

from __future__ import annotations

from .server import Server

__all__ = ["Server"]
