"""YAML maze layouts (SPEC 1, "Layout files"), validated into a frozen dataclass."""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from .errors import InputError

HEADINGS = ("N", "NE", "E", "SE", "S", "SW", "W", "NW")
"""Headings clockwise from north; the index is the heading number."""

# Row/column step of a forward move for each heading (row 0 is the top).
DROW = (-1, -1, 0, 1, 1, 1, 0, -1)
DCOL = (0, 1, 1, 1, 0, -1, -1, -1)

CELL_CHARS = {".": "free", "#": "obstacle", "S": "start", "G": "goal", "T": "trap"}
KNOWN_KEYS = ("name", "description", "start_heading", "map")
REQUIRED_KEYS = ("name", "start_heading", "map")
MIN_SIZE, MAX_SIZE = 2, 256
MAX_FILE_BYTES = 1 << 20

Cell = tuple[int, int]


@dataclass(frozen=True)
class Layout:
    """A validated maze layout."""

    name: str
    """Short identifier (`name:`)."""
    description: str
    """Free text."""
    rows: int
    """Grid height."""
    cols: int
    """Grid width."""
    grid: tuple[str, ...]
    """The map rows, one character a cell, exactly as written (`.#SGT`)."""
    start: Cell
    """(row, col) of the start cell."""
    start_heading: int
    """Start heading, 0=N .. 7=NW."""
    goal: Cell | None
    """Fixed goal cell, or None to draw one per environment."""
    trap: Cell | None
    """Fixed trap cell, or None to draw one per environment."""
    source: str = "<memory>"
    """Where the layout came from (for messages)."""

    def is_free(self, r: int, c: int) -> bool:
        """True for every non-obstacle cell inside the grid."""
        return 0 <= r < self.rows and 0 <= c < self.cols and self.grid[r][c] != "#"

    @property
    def free_cells(self) -> list[Cell]:
        """All non-obstacle cells, row-major."""
        return [(r, c) for r in range(self.rows) for c in range(self.cols) if self.grid[r][c] != "#"]

    @property
    def map_text(self) -> str:
        """The map as one string, a row a line."""
        return "\n".join(self.grid)

    def to_dict(self) -> dict[str, Any]:
        """The layout as written in a session log or a policy file."""
        return {
            "name": self.name,
            "description": self.description,
            "map": self.map_text,
            "start_heading": HEADINGS[self.start_heading],
        }


def reachable(layout: Layout, src: Cell, dst: Cell, blocked: Cell | None = None) -> bool:
    """Can the robot drive from src to dst without entering `blocked`?

    Turning is free, so this is a search over cells with the eight forward
    moves; a diagonal step needs only its target cell free (SPEC 1).
    """
    if src == dst:
        return True
    seen = {src}
    queue = deque([src])
    while queue:
        r, c = queue.popleft()
        for dr, dc in zip(DROW, DCOL):
            nxt = (r + dr, c + dc)
            if nxt in seen or not layout.is_free(*nxt) or nxt == blocked:
                continue
            if nxt == dst:
                return True
            seen.add(nxt)
            queue.append(nxt)
    return False


def _key_lines(text: str) -> dict[str, tuple[int, Any]]:
    """Line (1-based) of each top-level key's value node, and the node."""
    try:
        root = yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.YAMLError:
        return {}
    out: dict[str, tuple[int, Any]] = {}
    if isinstance(root, yaml.MappingNode):
        for k, v in root.value:
            if isinstance(k, yaml.ScalarNode):
                out[str(k.value)] = (k.start_mark.line + 1, v)
    return out


def _map_row_line(lines: dict[str, tuple[int, Any]], row: int) -> int | None:
    """Best-effort file line of a map row."""
    if "map" not in lines:
        return None
    key_line, node = lines["map"]
    if isinstance(node, yaml.ScalarNode) and node.style in ("|", ">"):
        return node.start_mark.line + 2 + row
    return key_line


def parse_layout(text: str, source: str | Path = "<memory>") -> Layout:
    """Validate layout YAML text into a Layout, or raise InputError."""
    src = str(source)
    if "\x00" in text:
        raise InputError(src, "not a text file (binary data)")
    if not text.strip():
        raise InputError(src, "empty file: expected a layout mapping with name, start_heading and map")
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        problem = getattr(exc, "problem", None) or "syntax error"
        raise InputError(src, f"not valid YAML ({problem})", None if mark is None else mark.line + 1) from None
    if not isinstance(data, dict):
        raise InputError(src, f"a layout must be a YAML mapping, got {type(data).__name__}")
    lines = _key_lines(text)

    def line_of(key: str) -> int | None:
        return lines.get(key, (None, None))[0]

    for key in data:
        if key not in KNOWN_KEYS:
            raise InputError(src, f"unknown key {key!r} (known: {', '.join(KNOWN_KEYS)})", line_of(str(key)))
    for key in REQUIRED_KEYS:
        if key not in data:
            raise InputError(src, f"missing required key {key!r}")

    name = data["name"]
    if not isinstance(name, str) or not name.strip() or len(name) > 64 or any(ch.isspace() for ch in name.strip()):
        raise InputError(src, "name must be a short identifier without spaces", line_of("name"))
    description = data.get("description") or ""
    if not isinstance(description, str):
        raise InputError(src, "description must be text", line_of("description"))

    heading = data["start_heading"]
    if not isinstance(heading, str) or heading.strip().upper() not in HEADINGS:
        raise InputError(
            src, f"start_heading must be one of {' '.join(HEADINGS)}, got {heading!r}", line_of("start_heading")
        )
    start_heading = HEADINGS.index(heading.strip().upper())

    raw_map = data["map"]
    if not isinstance(raw_map, str):
        raise InputError(src, "map must be a block of text, one line a grid row (use 'map: |')", line_of("map"))
    grid = tuple(row.strip() for row in raw_map.strip("\n").split("\n"))
    grid = tuple(row for row in grid)
    if not grid or not grid[0]:
        raise InputError(src, "map is empty", line_of("map"))
    width = len(grid[0])
    for i, row in enumerate(grid):
        if not row:
            raise InputError(src, f"map row {i + 1} is empty", _map_row_line(lines, i))
        if len(row) != width:
            raise InputError(
                src,
                f"map row {i + 1} has {len(row)} cells, row 1 has {width} (rows must have equal length)",
                _map_row_line(lines, i),
            )
        for j, ch in enumerate(row):
            if ch not in CELL_CHARS:
                raise InputError(
                    src,
                    f"map row {i + 1}, column {j + 1}: unknown cell character {ch!r} (use . # S G T)",
                    _map_row_line(lines, i),
                )
    rows, cols = len(grid), width
    if not (MIN_SIZE <= rows <= MAX_SIZE and MIN_SIZE <= cols <= MAX_SIZE):
        raise InputError(src, f"map is {rows} x {cols}; rows and columns must be {MIN_SIZE}..{MAX_SIZE}", line_of("map"))

    def find(ch: str) -> list[Cell]:
        return [(r, c) for r in range(rows) for c in range(cols) if grid[r][c] == ch]

    starts, goals, traps = find("S"), find("G"), find("T")
    if not starts:
        raise InputError(src, "map has no start cell 'S'", line_of("map"))
    if len(starts) > 1:
        where = ", ".join(f"row {r + 1} col {c + 1}" for r, c in starts)
        raise InputError(src, f"map has {len(starts)} start cells 'S' ({where}); exactly one is allowed", line_of("map"))
    if len(goals) > 1:
        raise InputError(src, f"map has {len(goals)} goal cells 'G'; at most one is allowed", line_of("map"))
    if len(traps) > 1:
        raise InputError(src, f"map has {len(traps)} trap cells 'T'; at most one is allowed", line_of("map"))

    layout = Layout(
        name=name.strip(),
        description=description.strip(),
        rows=rows,
        cols=cols,
        grid=grid,
        start=starts[0],
        start_heading=start_heading,
        goal=goals[0] if goals else None,
        trap=traps[0] if traps else None,
        source=src,
    )
    free = layout.free_cells
    needed = 2 + (layout.goal is None) + (layout.trap is None)  # start, and room for goal/trap draws
    if len(free) < max(needed, 3):
        raise InputError(src, f"map has {len(free)} free cells; a start, a goal and a trap need at least 3", line_of("map"))
    if layout.goal is not None and not reachable(layout, layout.start, layout.goal, layout.trap):
        raise InputError(src, "the goal 'G' cannot be reached from the start 'S' without entering the trap", line_of("map"))
    if layout.goal is None:
        # Some goal draw must be reachable, or no environment can ever be made.
        cands = [c for c in free if c != layout.start and c != layout.trap]
        if not any(reachable(layout, layout.start, g, layout.trap) for g in cands):
            raise InputError(src, "no free cell is reachable from the start 'S' (the start is walled in)", line_of("map"))
    return layout


def load_layout(path: str | Path) -> Layout:
    """Read and validate a layout file, or raise InputError naming it."""
    path = Path(path)
    try:
        if path.is_dir():
            raise InputError(path, "is a directory, not a layout file")
        if path.stat().st_size > MAX_FILE_BYTES:
            raise InputError(path, f"file is larger than {MAX_FILE_BYTES // 1024} KiB; not a layout")
        raw = path.read_bytes()
    except FileNotFoundError:
        raise InputError(path, "no such file") from None
    except PermissionError:
        raise InputError(path, "permission denied") from None
    except OSError as exc:
        raise InputError(path, f"cannot read ({exc.strerror or exc})") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise InputError(path, "not a text file (invalid UTF-8)") from None
    return parse_layout(text, path)
