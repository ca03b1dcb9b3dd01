"""`handover pilot` (placeholder until its issue lands)."""

from __future__ import annotations


def register(sub) -> None:
    p = sub.add_parser("pilot", help="(not yet available)")
    p.set_defaults(run=run)


def run(args) -> int:
    from core.errors import InputError

    raise InputError("pilot", "this command is not available yet")
