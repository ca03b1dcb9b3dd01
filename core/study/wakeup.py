"""Ask the kernel to run a waiting thread soon after what it waits for arrives.

The threads that stamp a study's events (the terminal's input thread when a
key's bytes come in, the output thread when a bell goes out) spend
almost all their time asleep. When one wakes while another process holds the
core, Linux's scheduler (EEVDF, since 6.6) runs it at once only if its time
slice is shorter than the running task's; with the default slice (0.7 ms
times a factor for the core count) it may wait its turn, and its stamp is
late by as much. The bytes themselves cross a pseudo-terminal in the
kernel's own worker threads, which wait for a turn the same way. Since Linux
6.12 a thread of the normal policy may choose its own slice (`sched_setattr`
with `sched_runtime`, 0.1 to 100 ms) without any privilege: a slice gives a
thread no more CPU time, only shorter and earlier turns (or longer and later
ones).

So the stamping threads ask for a short slice (`SLICE_S`): with several
participants' sessions on one host, they take their turn soon after a key
comes or a bell has gone out, ahead of the other sessions' drawing.
Elsewhere (another system, an older kernel, a libc without `syscall`) the
request is refused or ignored and nothing changes; `ask_slice` says which.
"""

from __future__ import annotations

import ctypes
import platform
import sys
from pathlib import Path

SLICE_S = 0.0003
"""The slice the stamping threads ask for. Taking a stamp is far shorter; writing a large frame may take
several turns, which costs a few switches and nothing else."""

_SYSCALLS = {"x86_64": (314, 315), "aarch64": (274, 275)}
"""(sched_setattr, sched_getattr) by machine."""
_NORMAL_POLICIES = (0, 3)  # SCHED_OTHER, SCHED_BATCH: the policies whose slice sched_runtime sets


class _SchedAttr(ctypes.Structure):
    # struct sched_attr as of Linux 3.14 (SCHED_ATTR_SIZE_VER0, 48 bytes): every later kernel accepts it.
    _fields_ = [("size", ctypes.c_uint32), ("sched_policy", ctypes.c_uint32), ("sched_flags", ctypes.c_uint64),
                ("sched_nice", ctypes.c_int32), ("sched_priority", ctypes.c_uint32),
                ("sched_runtime", ctypes.c_uint64), ("sched_deadline", ctypes.c_uint64),
                ("sched_period", ctypes.c_uint64)]


def _syscall():
    numbers = _SYSCALLS.get(platform.machine())
    if not sys.platform.startswith("linux") or numbers is None:
        return None
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return libc.syscall, numbers
    except (OSError, AttributeError):
        return None


def _get(call, number: int) -> _SchedAttr | None:
    attr = _SchedAttr()
    if call(number, 0, ctypes.byref(attr), ctypes.sizeof(attr), 0) != 0:
        return None
    return attr


def current_slice_s() -> float | None:
    """The calling thread's time slice as the kernel reports it (None where it cannot be read)."""
    found = _syscall()
    if found is None:
        return None
    call, (_, get) = found
    attr = _get(call, get)
    if attr is None or attr.sched_policy not in _NORMAL_POLICIES or attr.sched_runtime == 0:
        return None  # kernels before 6.12 report no slice for the normal policies
    return attr.sched_runtime / 1e9


def ask_slice(slice_s: float = SLICE_S) -> bool:
    """Ask for a time slice of `slice_s` for the calling thread (and threads it starts later); True when the
    kernel now reports it.

    The thread keeps its policy and niceness (read from the kernel, written back as they were).
    """
    found = _syscall()
    if found is None:
        return False
    call, (set_, get) = found
    attr = _get(call, get)
    if attr is None or attr.sched_policy not in _NORMAL_POLICIES:
        return False
    wanted = round(slice_s * 1e9)
    attr.size = ctypes.sizeof(attr)
    attr.sched_flags = 0
    attr.sched_runtime = wanted
    attr.sched_deadline = attr.sched_period = 0
    if call(set_, 0, ctypes.byref(attr), 0) != 0:
        return False
    after = _get(call, get)
    return after is not None and after.sched_runtime == wanted


def threads_with_slice(pid: int, slice_s: float = SLICE_S) -> int:
    """How many threads of process `pid` the kernel runs with a slice of `slice_s` (Linux's /proc; 0 elsewhere)."""
    wanted = str(round(slice_s * 1e9))
    count = 0
    for task in Path(f"/proc/{pid}/task").glob("*"):
        try:
            lines = (task / "sched").read_text().splitlines()
        except OSError:
            continue  # the thread ended meanwhile
        count += any(line.startswith("se.slice") and line.split(":")[1].strip() == wanted for line in lines)
    return count
