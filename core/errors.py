"""One error type for bad input, rendered as a single line by the CLI."""

from __future__ import annotations

from pathlib import Path


class InputError(Exception):
    """Bad user input: a layout, config, policy or log that cannot be used.

    ``str(err)`` is one line: ``FILE[:LINE]: what is wrong``. The CLI prints it
    and exits with status 2, without a traceback.
    """

    def __init__(self, source: str | Path | None, message: str, line: int | None = None):
        self.source = str(source) if source is not None else None
        self.line = line
        self.message = " ".join(str(message).split())  # always one line
        super().__init__(str(self))

    def __str__(self) -> str:
        where = self.source or "<input>"
        if self.line is not None:
            where = f"{where}:{self.line}"
        return f"{where}: {self.message}"
