"""Registering the world with Gymnasium, so `gymnasium.make` finds it without importing this project.

``gymnasium.make("confidence_handover/HandoverGrid-v0")`` works in a fresh
interpreter. The registration is declared as an entry point of the
``gymnasium.envs`` group (pyproject.toml) pointing to `register_envs`.
Gymnasium 0.26-0.29 ran that group's functions on ``import gymnasium``;
Gymnasium 1.0 dropped its plugin loader, so this package brings its own,
for its own entry point only:

* the wheel installs ``confidence_handover_gymnasium.pth`` into
  site-packages; Python's `site` module runs its one line at start-up,
  which calls `install()`;
* `install()` puts a finder at the front of `sys.meta_path` that answers
  nothing itself: it waits for the first ``import gymnasium``, lets it run
  to the end, then loads this distribution's ``gymnasium.envs`` entry points
  and calls them, and takes itself out of `sys.meta_path`.

Start-up pays for importing this module only (it needs nothing beyond
`sys`); gymnasium, numpy and the environment are imported only when a
program imports gymnasium itself, which then also reads the entry point's
metadata and the simulation settings (about 35 ms on top of Gymnasium's own
200 ms or so, measured on a shared 2-core machine). Importing `core.sim.env` registers too, and
``gymnasium.make("core.sim.env:confidence_handover/HandoverGrid-v0")`` (Gymnasium's own
``module:id`` form) works where start-up hooks are off (``python -S``).
Nothing here may raise into an import: a failure is a warning.
"""

from __future__ import annotations

import sys

ENV_ID = "confidence_handover/HandoverGrid-v0"
"""The id `gymnasium.make` knows the environment by."""
ENTRY_POINT = "core.sim.env:HandoverGridEnv"
"""Where Gymnasium finds the environment class (imported at the first `make`)."""
DISTRIBUTION = "confidence-handover"
"""This project's distribution name, whose entry points the hook runs."""
ENTRY_POINT_GROUP = "gymnasium.envs"
"""The entry-point group Gymnasium 0.26-0.29 read for plugins."""


def register_envs() -> None:
    """Register HandoverGrid-v0 (idempotent): truncated at `train.max_steps` actions, the paper's cap of 100."""
    import gymnasium

    from core.sim.config import TrainConfig

    if ENV_ID in gymnasium.registry:
        return
    gymnasium.register(id=ENV_ID, entry_point=ENTRY_POINT, max_episode_steps=TrainConfig.max_steps)


def run_entry_points() -> None:
    """Call this distribution's `gymnasium.envs` entry points, warning instead of raising."""
    try:
        from importlib.metadata import distribution

        for ep in distribution(DISTRIBUTION).entry_points:
            if ep.group == ENTRY_POINT_GROUP:
                ep.load()()
    except Exception as exc:  # an import must not fail because of a plugin
        import warnings

        warnings.warn(f"{DISTRIBUTION}: could not register {ENV_ID} with Gymnasium: {exc}", RuntimeWarning, 2)


class _AfterGymnasium:
    """Meta-path finder that runs the entry points once ``import gymnasium`` has finished."""

    def find_spec(self, name, path=None, target=None):
        if name != "gymnasium":
            return None
        _uninstall()
        spec = _find_elsewhere(name, path, target)  # raises where a plain import would
        loader = getattr(spec, "loader", None)
        original = getattr(loader, "exec_module", None)
        if original is None:
            return spec

        def exec_module(module):
            try:
                original(module)
            finally:
                vars(loader).pop("exec_module", None)
            run_entry_points()

        try:
            # The loader of a package's __init__ is made for this one import, so
            # wrapping its method touches nothing else.
            loader.exec_module = exec_module
        except Exception:  # a loader without attributes: gymnasium then lacks the id, nothing worse
            pass
        return spec


def _find_elsewhere(name, path, target):
    """The spec the other finders give `name` (this finder is out of sys.meta_path by now)."""
    for finder in sys.meta_path:
        find = getattr(finder, "find_spec", None)
        if find is None:
            continue
        spec = find(name, path, target)
        if spec is not None:
            return spec
    return None


def _uninstall() -> None:
    sys.meta_path[:] = [f for f in sys.meta_path if not isinstance(f, _AfterGymnasium)]


def install() -> None:
    """Arrange for the entry points to run when gymnasium is imported (called by the .pth line; idempotent)."""
    try:
        if "gymnasium" in sys.modules:
            run_entry_points()
        elif not any(isinstance(f, _AfterGymnasium) for f in sys.meta_path):
            sys.meta_path.insert(0, _AfterGymnasium())
    except Exception:
        pass
