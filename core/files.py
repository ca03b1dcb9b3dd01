"""Reading user files with one-line errors (layouts, configs, session logs)."""

from __future__ import annotations

from pathlib import Path

from core.errors import InputError


def _size(n: int) -> str:
    return f"{n >> 20} MiB" if n >= 1 << 20 else f"{n >> 10} KiB"


def _a(kind: str) -> str:
    return f"an {kind}" if kind[:1].lower() in "aeiou" else f"a {kind}"


def read_bounded(path: str | Path, kind: str, max_bytes: int) -> bytes:
    """The file's bytes, or InputError naming it.

    The read is bounded, so /dev/zero given by mistake does not fill memory.
    A FIFO is read like a file (so `--config <(...)` works); one that nobody
    writes to waits for a writer, and Ctrl+C ends the wait.
    """
    path = Path(path)
    try:
        if path.is_dir():
            raise InputError(path, f"is a directory, not {_a(kind)}")
        with open(path, "rb") as fh:
            raw = fh.read(max_bytes + 1)
    except FileNotFoundError:
        raise InputError(path, "no such file") from None
    except IsADirectoryError:
        raise InputError(path, f"is a directory, not {_a(kind)}") from None
    except PermissionError:
        raise InputError(path, "permission denied") from None
    except (OSError, ValueError) as exc:
        raise InputError(path, f"cannot read ({getattr(exc, 'strerror', None) or exc})") from None
    if len(raw) > max_bytes:
        raise InputError(path, f"file is larger than {_size(max_bytes)}; not {_a(kind)}")
    return raw


def read_text(path: str | Path, kind: str, max_bytes: int) -> str:
    """The file as UTF-8 text, or InputError naming it (and the line of a bad byte)."""
    raw = read_bounded(path, kind, max_bytes)
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw.count(b"\n", 0, exc.start) + 1
        raise InputError(path, f"not a text file (invalid UTF-8 at byte {exc.start})", line) from None


def check_writable(path: str | Path, kind: str, option: str | None = None) -> Path:
    """Refuse, before any work is done, an output path that cannot be written.

    The folder must exist and be writable; the path itself must not be a
    directory. option (e.g. "--out") names an empty path. Returns the path.
    """
    import os

    if not str(path).strip():
        raise InputError(option or kind, f"empty file name for the {kind}")
    path = Path(path)
    if path.is_dir():
        raise InputError(path, f"is a directory; give a file name for the {kind}")
    parent = path.resolve().parent
    if not parent.is_dir():
        raise InputError(path, f"folder {str(parent)!r} does not exist")
    if path.exists() and not os.access(path, os.W_OK):
        raise InputError(path, "permission denied (file is not writable)")
    if not path.exists() and not os.access(parent, os.W_OK | os.X_OK):
        raise InputError(path, f"permission denied (cannot create files in {str(parent)!r})")
    return path


def write_output(path: str | Path, data: bytes, kind: str) -> Path:
    """Write data to path, atomically for a regular file, or InputError naming it.

    A regular file (or a new one) is replaced through a temporary file beside
    it, so a reader never sees half a file. An existing non-regular target
    (``/dev/stdout``, a FIFO, a device) is written in place: replacing it would
    swap a device node for a plain file.
    """
    import os
    import stat

    path = Path(path)
    try:
        st = os.stat(path)
    except FileNotFoundError:
        st = None
    except OSError as exc:
        raise InputError(path, f"cannot write the {kind} ({exc.strerror or exc})") from None
    if st is not None and stat.S_ISDIR(st.st_mode):
        raise InputError(path, f"is a directory; give a file name for the {kind}")
    tmp = None
    try:
        if st is not None and not stat.S_ISREG(st.st_mode):
            with open(path, "wb") as fh:
                fh.write(data)
            return path
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        with open(tmp, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
        tmp = None
        _fsync_dir(path.parent)
    except OSError as exc:
        raise InputError(path, f"cannot write the {kind} ({exc.strerror or exc})") from None
    finally:
        if tmp is not None:
            try:
                os.unlink(tmp)
            except OSError:
                pass
    return path


def _fsync_dir(folder: Path) -> None:
    """Make a rename durable: sync the folder that holds the new name."""
    import os

    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass  # some filesystems cannot sync a directory; the rename still happened
    finally:
        os.close(fd)


def json_default(obj):
    """JSON encoder hook: numpy scalars and arrays become plain numbers and lists."""
    for attr in ("item", "tolist"):
        if hasattr(obj, attr):
            return getattr(obj, attr)()
    raise TypeError(f"not JSON-serialisable: {type(obj).__name__}")


def write_json(path: str | Path, data, kind: str, indent: int | None = None) -> Path:
    """`data` as JSON through `write_output` (atomic), compact unless `indent` is given.

    Compact by default on purpose: json's C encoder only runs without indent,
    and a session record is rewritten after every round and survey.
    """
    import json

    separators = None if indent else (",", ":")
    text = json.dumps(data, indent=indent, separators=separators, allow_nan=False, default=json_default,
                      ensure_ascii=False)
    return write_output(path, (text + "\n").encode("utf-8"), kind)


def temporary_path(path: str | Path) -> Path:
    """A hidden temporary name beside `path`, for a file written in pieces and then `commit_temporary`'d."""
    import os

    path = Path(path)
    return path.with_name(f".{path.name}.{os.getpid()}.tmp")


def commit_temporary(tmp: str | Path, path: str | Path, kind: str) -> Path:
    """Move a finished temporary file into place atomically (fsync, rename, sync the folder), or InputError."""
    import os

    tmp, path = Path(tmp), Path(path)
    try:
        fd = os.open(tmp, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, path)
    except OSError as exc:
        raise InputError(path, f"cannot write the {kind} ({exc.strerror or exc})") from None
    _fsync_dir(path.parent)
    return path
