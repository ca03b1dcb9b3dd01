"""What every test process would otherwise do for itself on a fresh clone: compile the numba kernels and the
Python bytecode of the libraries the tests load.

numba compiles a kernel the first time a process calls it and caches the machine code on disk; Python does the
same with bytecode (in the suite's shared cache, `make test`). On a fresh clone the test processes start at once
and each of them, and every command a test runs for real before the caches exist, compiles the same kernels and
modules again: about 90 s of CPU on top of the suite's own, measured on a 2-core machine. Run once in pytest's
controlling process before the test processes start (conftest.py), this costs about 13 s of CPU on a fresh clone
and 3.5 s once the caches exist (the imports below add about 5 s on a fresh clone).

The test processes also import every test module when they collect the tests: from a fresh clone, 15 s of CPU
each (compiling what they import) instead of 5 s. `import_what_the_tests_import` imports those modules' own
imports here first, so that the bytecode is compiled once.
"""

from __future__ import annotations

import ast
import contextlib
import importlib
import io
import os
import tempfile
from pathlib import Path

import numpy as np

import tui.study_app  # noqa: F401  (what the test processes and the study app import: compiled here, once)
from core.resources import default_layout_path
from core.sim.budget import resolve_budget
from core.sim.config import Settings, TrainConfig
from core.sim.layout import load_layout
from core.sim.metrics import hucb_bound
from core.sim.policyfile import load_policy, save_policy, train_policy
from tui.cli import main


def _policy_file_and_bootstrap(folder: Path) -> None:
    """The two kernels RUNS leave out: the oracle on a loaded policy's read-only arrays, and HUCB's bootstrap."""
    layout = load_layout(default_layout_path())
    settings, _ = resolve_budget(Settings(train=TrainConfig(episodes=200)), layout)
    load_policy(save_policy(train_policy(layout, 0, settings), folder / "policy.npz"))
    rng = np.random.default_rng(0)
    hucb_bound(rng.random((4, 8)), np.full(4, 8), group=4, samples=16, percentile=90.0, rng=rng)


RUNS = (
    # train, the oracle, every metric, the threshold rules and their rollouts
    ["evaluate", "--envs", "2", "--episodes", "200", "--quiet", "--out", os.devnull],
    # continued training and the human-gated supervisor's rollouts
    ["lifelong", "--envs", "2", "--sessions", "1", "--episodes", "200", "--quiet"],
    # the slip kernels of training, the oracle and the rollouts
    ["evaluate", "--envs", "2", "--episodes", "200", "--quiet", "--set", "world.slip=0.1", "--out", os.devnull],
)


TESTS = Path(__file__).resolve().parent


def imported_by_tests(tests: Path = TESTS) -> list[str]:
    """The modules the test modules import at their top (helpers of the tests' own folders left out)."""
    helpers = {p.stem for p in tests.rglob("*.py")}
    names: set[str] = set()
    for path in sorted(tests.rglob("test_*.py")):
        for node in ast.parse(path.read_text(encoding="utf-8")).body:
            if isinstance(node, ast.Import):
                names.update(alias.name for alias in node.names)
            elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
                names.add(node.module)
                # `from scipy import stats`: the names may be modules of their own (tried; a name that is not
                # a module fails to import, which costs nothing)
                names.update(f"{node.module}.{alias.name}" for alias in node.names)
    return sorted(name for name in names if name.split(".")[0] not in helpers and name != "__future__")


def import_what_the_tests_import() -> None:
    """Import each module of `imported_by_tests` (one an extra leaves out is skipped: its tests skip too)."""
    for name in imported_by_tests():
        with contextlib.suppress(ImportError):
            importlib.import_module(name)


def warm_start() -> None:
    """Run each of RUNS in this process, quietly, with a policy cache of its own (nothing of the user's)."""
    before = os.environ.get("HANDOVER_CACHE")
    with tempfile.TemporaryDirectory(prefix="handover-warm-") as cache:
        os.environ["HANDOVER_CACHE"] = cache
        try:
            for argv in RUNS:
                with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
                    code = main(argv)
                if code != 0:
                    raise RuntimeError(f"warm start: handover {' '.join(argv)} exited {code}")
            _policy_file_and_bootstrap(Path(cache))
            import_what_the_tests_import()
        finally:
            if before is None:
                os.environ.pop("HANDOVER_CACHE", None)
            else:
                os.environ["HANDOVER_CACHE"] = before
