"""Where the shipped layouts, study configs and sweep files live, installed or in a checkout."""

from __future__ import annotations

from pathlib import Path

_PKG = Path(__file__).resolve().parent


def _data_dir(name: str) -> Path:
    # A wheel carries the top-level folder inside the package (hatch
    # force-include); an editable install or a checkout has it beside `core/`.
    inside = _PKG / name
    if inside.is_dir():
        return inside
    return _PKG.parent / name


def layouts_dir() -> Path:
    """Folder of the shipped YAML layouts."""
    return _data_dir("layouts")


def studies_dir() -> Path:
    """Folder of the shipped study configs."""
    return _data_dir("studies")


def sweeps_dir() -> Path:
    """Folder of the shipped sweep files."""
    return _data_dir("sweeps")


def default_layout_path() -> Path:
    """The paper's 5 x 12 maze."""
    return layouts_dir() / "default.yaml"
