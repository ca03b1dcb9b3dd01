"""Terminal bytes and render time per robot step of `handover demo`, under a real pseudo-terminal.

    .venv/bin/python benchmarks/bench_render.py [--cols 160 --rows 50] [--seconds 10] [--steps 40]

The parent trains the default policy into a temporary cache, then launches
`handover demo` (the real CLI, in a child process on a pty of the given size,
TERM=xterm-256color) three times: once to time the first frame with the cached
policy, once running on its own clock (--rate 4) to count bytes per robot
step in steady state, and once paused, stepped with the `n` key. The child
wraps Textual's compositor refresh with a timer (nothing else is changed) and
reports the render durations and the engine's tick count when it quits.
Targets: <= 2 KB and <= 5 ms per robot step at 160x50, first frame
<= 1.5 s from launch. Prints figures; asserts nothing.
"""

from __future__ import annotations

import argparse
import fcntl
import json
import os
import select
import struct
import subprocess
import sys
import tempfile
import termios
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
FIRST_FRAME_MARK = b"confidence by heading"


# ---- child: the real CLI with a timing wrapper --------------------------------
def child(stats_path: str, argv: list[str]) -> int:
    sys.path.insert(0, str(ROOT))
    import atexit

    from textual.screen import Screen

    renders: list[tuple[float, float]] = []
    original = Screen._compositor_refresh

    def timed(self):
        t0 = time.monotonic()
        original(self)
        renders.append((t0, time.monotonic() - t0))

    Screen._compositor_refresh = timed
    import tui.demo_app as demo_app

    apps = []
    init = demo_app.DemoApp.__init__

    def keep(self, *a, **k):
        init(self, *a, **k)
        apps.append(self)

    demo_app.DemoApp.__init__ = keep

    def dump():
        ticks = apps[0].engine.stats.ticks if apps and apps[0].engine is not None else 0
        Path(stats_path).write_text(json.dumps({"renders": renders, "ticks": ticks}))

    atexit.register(dump)
    from tui.cli import main

    return main(argv)


# ---- parent ---------------------------------------------------------------------
class PtyRun:
    """One child on a pty of a fixed size; bytes read from the master side."""

    def __init__(self, cols: int, rows: int, cache: str, demo_args: list[str]):
        self.stats_path = tempfile.mktemp(suffix=".json")
        master, slave = os.openpty()
        fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", rows, cols, 0, 0))
        env = dict(os.environ, TERM="xterm-256color", HANDOVER_CACHE=cache, COLUMNS=str(cols), LINES=str(rows))
        env.pop("NO_COLOR", None)
        self.t_launch = time.monotonic()
        self.proc = subprocess.Popen(
            [sys.executable, __file__, "--child", self.stats_path, "--", "demo", *demo_args],
            stdin=slave, stdout=slave, stderr=slave, env=env, cwd=ROOT, start_new_session=True,
        )
        os.close(slave)
        self.master = master
        self.buffer = bytearray()

    def read_for(self, seconds: float) -> int:
        """Read whatever arrives during `seconds`; return the byte count."""
        end = time.monotonic() + seconds
        n = 0
        while (left := end - time.monotonic()) > 0:
            ready, _, _ = select.select([self.master], [], [], left)
            if ready:
                try:
                    chunk = os.read(self.master, 65536)
                except OSError:
                    break
                n += len(chunk)
                self.buffer += chunk
        return n

    def wait_for(self, mark: bytes, timeout: float = 30.0) -> float:
        """Seconds from launch until `mark` shows up in the output."""
        end = time.monotonic() + timeout
        while mark not in self.buffer and time.monotonic() < end:
            self.read_for(0.005)
        if mark not in self.buffer:
            raise SystemExit(f"bench: no {mark!r} within {timeout} s; output tail: {bytes(self.buffer[-400:])!r}")
        return time.monotonic() - self.t_launch

    def send(self, keys: bytes) -> None:
        os.write(self.master, keys)

    def quit(self) -> dict:
        self.send(b"q")
        deadline = time.monotonic() + 10
        while self.proc.poll() is None and time.monotonic() < deadline:
            self.read_for(0.05)
        if self.proc.poll() is None:
            self.proc.kill()
        os.close(self.master)
        try:
            return json.loads(Path(self.stats_path).read_text())
        finally:
            Path(self.stats_path).unlink(missing_ok=True)


def render_ms(stats: dict, t0: float, t1: float) -> float:
    return 1000 * sum(d for t, d in stats["renders"] if t0 <= t <= t1)


def main() -> int:
    if len(sys.argv) > 2 and sys.argv[1] == "--child":
        return child(sys.argv[2], sys.argv[4:])
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cols", type=int, default=160)
    ap.add_argument("--rows", type=int, default=50)
    ap.add_argument("--seconds", type=float, default=10.0, help="steady-state window of the free-running run")
    ap.add_argument("--rate", type=float, default=4.0, help="robot actions per second of the free-running run")
    ap.add_argument("--steps", type=int, default=40, help="single steps (n key) of the stepped run")
    ap.add_argument("--controller", default="autonomous")
    args = ap.parse_args()

    sys.path.insert(0, str(ROOT))
    from core.sim.layout import load_layout
    from core.sim.policyfile import cached_policy
    from core.resources import default_layout_path

    cache = tempfile.mkdtemp(prefix="handover-bench-")
    t = time.monotonic()
    cached_policy(load_layout(default_layout_path()), 0, cache=Path(cache))
    print(f"policy trained into a temporary cache in {time.monotonic() - t:.2f} s (default settings, seed 0)")
    common = ["--controller", args.controller, "--seed", "0"]

    # 1. first frame with the cached policy
    run = PtyRun(args.cols, args.rows, cache, common)
    first = run.wait_for(FIRST_FRAME_MARK)
    run.read_for(0.5)
    run.quit()

    # 2. free-running on its own clock
    run = PtyRun(args.cols, args.rows, cache, [*common, "--rate", str(args.rate)])
    run.wait_for(FIRST_FRAME_MARK)
    run.read_for(1.5)  # settle: first layout, footer, focus
    t0 = time.monotonic()
    n_bytes = run.read_for(args.seconds)
    t1 = time.monotonic()
    stats = run.quit()
    # ticks in the window: the rate times the window (the child reports the total at exit)
    ticks = args.rate * (t1 - t0)
    free_bytes = n_bytes / ticks
    free_ms = render_ms(stats, t0, t1) / ticks

    # 3. paused, single steps with the `n` key
    run = PtyRun(args.cols, args.rows, cache, common)
    run.wait_for(FIRST_FRAME_MARK)
    run.read_for(1.0)
    run.send(b"p")
    run.read_for(1.0)
    per_step: list[int] = []
    t0 = time.monotonic()
    for _ in range(args.steps):
        run.buffer.clear()
        run.send(b"n")
        got = run.read_for(0.15)
        per_step.append(got)
    t1 = time.monotonic()
    stats = run.quit()
    step_ms = render_ms(stats, t0, t1) / args.steps

    steady = sorted(per_step)[len(per_step) // 2]
    print(f"terminal {args.cols}x{args.rows}, TERM=xterm-256color, controller {args.controller}")
    print(f"first frame (cached policy, launch to main screen drawn): {first:.2f} s   [target <= 1.5 s]")
    print(f"free-running at {args.rate:g} Hz for {args.seconds:g} s: {free_bytes:,.0f} bytes and "
          f"{free_ms:.2f} ms render per robot step   [targets <= 2048 bytes, <= 5 ms]")
    print(f"single steps (n key, {args.steps}): median {steady:,} bytes, mean {sum(per_step) / len(per_step):,.0f}, "
          f"max {max(per_step):,} bytes per step; render {step_ms:.2f} ms per step (compositor refresh time)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
