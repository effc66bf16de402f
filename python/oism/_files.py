"""Bounded reads of regular files (``Controller.load`` does the same in Rust,
``oism_design::io::read_text``).

A path is ``stat``-ed before it is opened: a FIFO (which would block the open), a device such
as ``/dev/zero`` (which never ends), a directory or a socket is refused, and so is a file over
:data:`MAX_FILE_BYTES`. The open handle is checked again and at most one byte past the cap is
read, so a file that grows meanwhile is refused too."""

from __future__ import annotations

import os
import stat
from typing import Union

from . import _oism

#: The largest file oism reads (the Rust ``oism_design::io::MAX_FILE_BYTES``, 256 MiB).
MAX_FILE_BYTES: int = int(_oism.MAX_FILE_BYTES)


class FileRefused(Exception):
    """The path is not a regular file of at most ``MAX_FILE_BYTES`` (the message says which)."""


def _kind(mode: int) -> str:
    if stat.S_ISDIR(mode):
        return "directory"
    if stat.S_ISFIFO(mode):
        return "FIFO"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "device"
    if stat.S_ISSOCK(mode):
        return "socket"
    return "special file"


def _check(st: os.stat_result) -> None:
    if not stat.S_ISREG(st.st_mode):
        raise FileRefused(f"not a regular file (a {_kind(st.st_mode)}); oism reads regular files only")
    if st.st_size > MAX_FILE_BYTES:
        raise FileRefused(f"{st.st_size} bytes, over the {MAX_FILE_BYTES}-byte cap (MAX_FILE_BYTES)")


def read_bytes(path: Union[str, os.PathLike[str]]) -> bytes:
    """The bytes of a regular file of at most :data:`MAX_FILE_BYTES`. Raises
    :class:`FileRefused` or the ``OSError`` of the file system."""
    try:
        st = os.stat(path)
    except ValueError as e:  # an embedded NUL byte
        raise FileRefused(f"not a valid path ({e})") from None
    _check(st)
    # O_NONBLOCK: should the path have become a FIFO since the stat, the open does not block
    # (the fstat below then refuses it).
    fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_BINARY", 0))
    with os.fdopen(fd, "rb") as f:
        _check(os.fstat(f.fileno()))
        data = f.read(MAX_FILE_BYTES + 1)
    if len(data) > MAX_FILE_BYTES:
        raise FileRefused(f"over the {MAX_FILE_BYTES}-byte cap (MAX_FILE_BYTES)")
    return data
