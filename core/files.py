"""Reading user files with one-line errors (layouts, configs, session logs)."""

from __future__ import annotations

from pathlib import Path

from .errors import InputError


def _size(n: int) -> str:
    return f"{n >> 20} MiB" if n >= 1 << 20 else f"{n >> 10} KiB"


def read_bounded(path: str | Path, kind: str, max_bytes: int) -> bytes:
    """The file's bytes, or InputError naming it.

    The read is bounded, so a FIFO or /dev/zero given by mistake neither
    hangs nor fills memory.
    """
    path = Path(path)
    try:
        if path.is_dir():
            raise InputError(path, f"is a directory, not a {kind}")
        with open(path, "rb") as fh:
            raw = fh.read(max_bytes + 1)
    except FileNotFoundError:
        raise InputError(path, "no such file") from None
    except IsADirectoryError:
        raise InputError(path, f"is a directory, not a {kind}") from None
    except PermissionError:
        raise InputError(path, "permission denied") from None
    except (OSError, ValueError) as exc:
        raise InputError(path, f"cannot read ({getattr(exc, 'strerror', None) or exc})") from None
    if len(raw) > max_bytes:
        raise InputError(path, f"file is larger than {_size(max_bytes)}; not a {kind}")
    return raw


def read_text(path: str | Path, kind: str, max_bytes: int) -> str:
    """The file as UTF-8 text, or InputError naming it (and the line of a bad byte)."""
    raw = read_bounded(path, kind, max_bytes)
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw.count(b"\n", 0, exc.start) + 1
        raise InputError(path, f"not a text file (invalid UTF-8 at byte {exc.start})", line) from None
