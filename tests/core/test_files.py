"""core.files: the atomic output writer and the up-front check that a target can be written."""

import os
import stat
import threading

import pytest

from core.errors import InputError
from core.files import check_writable, write_output


def test_unwritable_target_is_an_input_error_and_leaves_no_temporary(tmp_path):
    target = tmp_path / "sub"
    target.mkdir()
    with pytest.raises(InputError, match="is a directory"):
        write_output(target, b"x", "results JSON")
    with pytest.raises(InputError, match="cannot write the results JSON"):
        write_output(tmp_path / "missing" / "r.json", b"x", "results JSON")
    assert [p.name for p in tmp_path.iterdir()] == ["sub"]


def test_write_output_writes_into_a_fifo_instead_of_replacing_it(tmp_path):
    # A device or a FIFO (/dev/stdout, /dev/null) must be written, never swapped
    # for a regular file by the atomic rename (as root that would replace /dev/null).
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    got = []
    reader = threading.Thread(target=lambda: got.append(open(fifo, "rb").read()))
    reader.start()
    write_output(fifo, b'{"ok": true}\n', "results JSON")
    reader.join(5)
    assert got == [b'{"ok": true}\n']
    assert stat.S_ISFIFO(os.stat(fifo).st_mode)


def test_check_writable_accepts_a_new_file(tmp_path):
    assert check_writable(tmp_path / "new.json", "results JSON") == tmp_path / "new.json"
