"""A closed terminal, SIGTERM or Ctrl+C end a viewer app from inside its own event loop.

`tui.cli` turns SIGINT, SIGHUP and SIGTERM into a call of the hook the
running app pushed (`tui.cli.push_signal_hook`); the app then exits with
status 130 (the command line reports 128 + the signal). Without it a replay
or a live view whose terminal went away (an SSH connection dropped, a tmux
server killed) could go on running with nobody to see it.
"""

from __future__ import annotations

import sys


class SignalExit:
    """Mix into an App: call `hook_signals()` in `on_mount` and `unhook_signals()` in `on_unmount`."""

    _signal_hook = None

    def hook_signals(self) -> None:
        import asyncio

        cli = sys.modules.get("tui.cli")
        if cli is None or self._signal_hook is not None:
            return
        loop = asyncio.get_running_loop()

        def hook(signum: int) -> None:
            loop.call_soon_threadsafe(self._on_signal, signum)

        self._signal_hook = hook
        cli.push_signal_hook(hook)

    def unhook_signals(self) -> None:
        """Signals raise KeyboardInterrupt again (the app's loop has ended); idempotent."""
        cli = sys.modules.get("tui.cli")
        if cli is not None and self._signal_hook is not None:
            cli.pop_signal_hook(self._signal_hook)
        self._signal_hook = None

    def _on_signal(self, signum: int) -> None:
        self.exit(130, return_code=130)
