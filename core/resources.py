"""Where the shipped layouts and study configs live, installed or in a checkout."""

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


def default_layout_path() -> Path:
    """The paper's 5 x 12 maze."""
    return layouts_dir() / "default.yaml"


def resolve_layout(name_or_path: str | Path | None) -> Path:
    """A path as given, or the name of a shipped layout (file stem or `name:`)."""
    if name_or_path is None:
        return default_layout_path()
    p = Path(name_or_path)
    if (p.exists() and not p.is_dir()) or p.suffix in (".yaml", ".yml") or len(p.parts) > 1:
        return p
    shipped = sorted(layouts_dir().glob("*.yaml"))
    for cand in shipped:
        if cand.stem == str(name_or_path):
            return cand
    from core.errors import InputError
    from core.sim.layout import load_layout

    for cand in shipped:  # the layout's own `name:` works too (read as YAML: quoted names included)
        try:
            if load_layout(cand).name == str(name_or_path):
                return cand
        except InputError:  # a broken shipped file is reported by `handover layouts`, not here
            continue
    return p


def _not_found_hint(name_or_path: str | Path) -> str:
    p = Path(name_or_path)
    if p.suffix or len(p.parts) > 1:
        return "no such file"
    names = ", ".join(q.stem for q in sorted(layouts_dir().glob("*.yaml")))
    return f"no such file or shipped layout (shipped: {names})"


def load_named_layout(name_or_path: str | Path | None, source: str | Path | None = None):
    """Load a layout given as a path or a shipped name (default: the paper's maze).

    A miss is one InputError listing the shipped names; with `source` (the
    config file that named the layout) the error names that file.
    """
    from core.errors import InputError
    from core.sim.layout import load_layout

    path = resolve_layout(name_or_path)
    if not path.exists() and not path.is_symlink():
        if source is None:
            raise InputError(name_or_path, _not_found_hint(name_or_path))
        raise InputError(source, f"layout {str(name_or_path)!r}: {_not_found_hint(name_or_path)}")
    return load_layout(path)
