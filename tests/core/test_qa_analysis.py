"""QA regressions of `handover analyze` / `power` on logs from outside the repo.

Each test pins a defect found by abusing the commands: a crash (exit 1) where
a one-line refusal (exit 2) was due, data silently left out, or a session log
destroyed by the report.
"""

from __future__ import annotations

import json
import math
import os

import pytest

from core.analysis import logs as analysis
from core.analysis import stats
from core.errors import InputError
from tui.cli import main

from test_analysis import make_log, write_study


def one_line_error(err: str, *needles: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("handover: error: "), err
    assert "Traceback" not in err
    for n in needles:
        assert n in lines[0], (n, lines[0])
    return lines[0]


# -- reading ----------------------------------------------------------------

def test_integer_of_thousands_of_digits_is_a_refusal_not_a_crash(tmp_path, capsys):
    log = json.dumps(make_log("P01")).replace('"targets_found": 24', '"targets_found": 1' + "0" * 5000, 1)
    bad = tmp_path / "huge.json"
    bad.write_text(log)
    with pytest.raises(InputError, match=r"huge.json(:\d+)?: not a usable session log"):
        analysis.load_session(bad)
    assert main(["analyze", str(bad)]) == 2
    one_line_error(capsys.readouterr().err, str(bad))
    # and --skip-bad goes on past it
    write_study(tmp_path, n=3)
    assert main(["analyze", str(tmp_path), "--skip-bad"]) == 0
    assert "skipped bad file: " + str(bad) in capsys.readouterr().out


def test_byte_order_mark_is_accepted(tmp_path):
    f = tmp_path / "P01.json"
    f.write_bytes(b"\xef\xbb\xbf" + json.dumps(make_log("P01")).encode())
    assert analysis.load_session(f).participant == "P01"


def test_journal_given_by_name_says_what_to_give_instead(tmp_path):
    f = tmp_path / "P01.jsonl"
    f.write_text('{"kind": "header"}\n{"kind": "close"}\n')
    with pytest.raises(InputError, match=r"session journal \(\*\.jsonl\).*P01\.json instead"):
        analysis.load_session(f)


def test_schema_as_a_string_is_named_as_a_type_problem(tmp_path):
    log = make_log("P01")
    log["schema"] = "1"
    with pytest.raises(InputError, match="schema must be a whole number.*got '1'"):
        analysis.parse_session(log, "x.json")


def test_device_is_not_called_missing(capsys):
    assert main(["analyze", "/dev/null"]) == 2
    one_line_error(capsys.readouterr().err, "/dev/null", "not a regular file")


# -- folders ----------------------------------------------------------------

def test_unreadable_subfolder_is_never_silently_left_out(tmp_path, monkeypatch, capsys):
    write_study(tmp_path, n=3)
    locked = tmp_path / "locked"
    locked.mkdir()
    (locked / "P09.json").write_text(json.dumps(make_log("P09")))
    real_scandir = os.scandir

    def scandir(path="."):  # what a folder without read permission does (tests may run as root)
        if os.fspath(path) == os.fspath(locked):
            raise PermissionError(13, "Permission denied", os.fspath(path))
        return real_scandir(path)

    monkeypatch.setattr(os, "scandir", scandir)
    with pytest.raises(InputError, match="locked: cannot read this directory: Permission denied"):
        analysis.load_sessions([tmp_path])
    loaded = analysis.load_sessions([tmp_path], skip_bad=True)
    assert len(loaded.sessions) == 3
    assert any("locked: cannot read this directory" in s for s in loaded.skipped_bad)
    with pytest.raises(InputError, match="cannot read this directory"):
        analysis.load_sessions([locked])
    assert main(["analyze", str(tmp_path)]) == 2
    one_line_error(capsys.readouterr().err, "locked")


def test_hidden_folders_are_not_searched(tmp_path):
    write_study(tmp_path, n=3)
    ck = tmp_path / ".ipynb_checkpoints"
    ck.mkdir()
    (ck / "P01-checkpoint.json").write_text(json.dumps(make_log("P01")))  # would be a duplicate participant
    assert len(analysis.load_sessions([tmp_path]).sessions) == 3


def test_skip_bad_with_nothing_left_names_every_skipped_file(tmp_path, capsys):
    (tmp_path / "package.json").write_text('{"name": "x"}')
    (tmp_path / "data.json").write_text("[1, 2]")
    assert main(["analyze", str(tmp_path), "--skip-bad"]) == 2
    err = capsys.readouterr().err
    assert "skipped bad file: " + str(tmp_path / "package.json") in err
    assert "skipped bad file: " + str(tmp_path / "data.json") in err
    assert err.strip().splitlines()[-1].startswith("handover: error: ") and "2 bad file(s) skipped" in err
    assert main(["power", str(tmp_path), "--skip-bad"]) == 2
    assert "skipped bad file: " + str(tmp_path / "data.json") in capsys.readouterr().err


def test_skipped_file_line_is_not_wrapped(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("COLUMNS", "80")
    write_study(tmp_path, n=3)
    bad = tmp_path / ("a-rather-long-file-name-for-a-broken-session-log-" + "x" * 30 + ".json")
    bad.write_text('{"schema": 1, "rounds": [')
    assert main(["analyze", str(tmp_path), "--skip-bad"]) == 0
    out = capsys.readouterr().out
    line = next(ln for ln in out.splitlines() if ln.startswith("skipped bad file:"))
    assert str(bad) in line and "truncated JSON" in line


# -- writing ----------------------------------------------------------------

def test_out_never_overwrites_a_session_log(tmp_path, capsys):
    write_study(tmp_path, n=3)
    target = tmp_path / "P02.json"
    before = target.read_bytes()
    assert main(["analyze", str(tmp_path), "--out", str(target)]) == 2
    one_line_error(capsys.readouterr().err, str(target), "refusing to overwrite")
    assert target.read_bytes() == before
    other = tmp_path.parent / f"{tmp_path.name}-copy.json"  # a log that is not among the inputs
    other.write_bytes(before)
    assert main(["analyze", str(tmp_path / "P01.json"), "--out", str(other)]) == 2
    assert "holds a session log" in capsys.readouterr().err
    assert other.read_bytes() == before


def test_report_in_the_sessions_folder_is_left_out_next_time(tmp_path, capsys):
    write_study(tmp_path, n=3)
    out = tmp_path / "report.json"
    assert main(["analyze", str(tmp_path), "--out", str(out)]) == 0
    first = json.loads(out.read_text())
    assert main(["analyze", str(tmp_path), "--out", str(out)]) == 0  # overwriting its own report is fine
    text = capsys.readouterr().out
    assert "left out analysis report: " + str(out) in text
    assert json.loads(out.read_text())["sessions"] == first["sessions"] == 3


@pytest.mark.parametrize("opt", ["--out", "--plots"])
def test_unwritable_outputs_are_one_line_errors(tmp_path, capsys, opt):
    write_study(tmp_path, n=3)
    blocker = tmp_path.parent / f"{tmp_path.name}-plain-file"
    blocker.write_text("x")
    target = blocker / "r.json" if opt == "--out" else blocker
    assert main(["analyze", str(tmp_path), opt, str(target)]) == 2
    one_line_error(capsys.readouterr().err, str(blocker))


def test_a_bad_plots_folder_leaves_no_report_behind(tmp_path, capsys):
    (tmp_path / "s").mkdir()
    write_study(tmp_path / "s", n=3)
    blocker = tmp_path / "plain-file"
    blocker.write_text("x")
    report = tmp_path / "report.json"
    assert main(["analyze", str(tmp_path / "s"), "--out", str(report), "--plots", str(blocker / "figs")]) == 2
    one_line_error(capsys.readouterr().err, str(blocker))
    assert not report.exists()


def test_out_is_a_directory(tmp_path, capsys):
    write_study(tmp_path, n=3)
    assert main(["analyze", str(tmp_path / "P01.json"), "--out", str(tmp_path)]) == 2
    one_line_error(capsys.readouterr().err, "is a directory")


def test_report_is_written_even_if_stdout_is_closed(tmp_path, monkeypatch):
    write_study(tmp_path, n=3)
    from tui.commands import analyze as cmd

    def closed(*a, **k):  # `handover analyze ... --out r.json | head -1`
        raise BrokenPipeError

    monkeypatch.setattr(cmd, "print_report", closed)
    out = tmp_path.parent / f"{tmp_path.name}-r.json"
    assert main(["analyze", str(tmp_path), "--out", str(out)]) == 1
    assert json.loads(out.read_text())["sessions"] == 3


# -- statistics -------------------------------------------------------------

TLX_LIKE = [29.166666666666668, 41.666666666666664, 35.833333333333336, 48.333333333333336, 30.0,
            44.166666666666664]


def test_constant_difference_up_to_rounding_is_treated_as_constant():
    robot = [x + 10 / 6 * 3 for x in TLX_LIKE]  # "+5", with last-bit rounding in each difference
    assert len({r - h for r, h in zip(robot, TLX_LIKE)}) > 1  # the premise: not exactly constant
    c = stats.compare(robot, TLX_LIKE, robot, TLX_LIKE, "greater")
    # Before: t ~ 8e15, d_z ~ 3e15, n_for_80_power = 4 from a rounding error.
    assert c.paired.t == math.inf and c.paired.p == 0.0 and c.paired.df == 5
    assert math.isnan(c.dz) and c.n_for_80_power is None
    same = stats.compare(TLX_LIKE, TLX_LIKE, TLX_LIKE, TLX_LIKE, "less")
    assert math.isnan(same.paired.t) and math.isnan(same.paired.p)
    # ... the exact-constant case agrees with it
    exact = stats.compare([20.0] * 4, [17.0] * 4, [20.0] * 4, [17.0] * 4, "greater")
    assert exact.paired.t == math.inf and exact.paired.p == 0.0 and math.isnan(exact.dz)


def test_small_real_spread_is_still_tested():
    from scipy import stats as ss

    a, b = [5.0, 5.0, 5.001, 5.0], [0.0, 0.0, 0.0, 0.0]
    r = stats.paired_t(a, b, "greater")
    ref = ss.ttest_rel(a, b, alternative="greater")
    assert math.isfinite(r.t) and r.t == pytest.approx(ref.statistic) and r.p == pytest.approx(ref.pvalue)
    assert stats.cohens_dz(a, b) == pytest.approx(5.00025 / 0.0005)


def test_power_table_fits_80_columns(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("COLUMNS", "80")
    for i in range(6):  # SUS lower under robot-initiated handover: H3 is "never"
        log = make_log(f"P{i + 1:02d}", robot=(20 + i, 18, 40.0 + i, 60.0 + 2.5 * (i % 3)),
                       human=(18 + i % 4, 17, 55.0 - i % 2, 75.0 + 2.5 * (i % 2)))
        (tmp_path / f"P{i + 1:02d}.json").write_text(json.dumps(log))
    assert main(["power", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "never" in out
    rows = [ln for ln in out.splitlines() if ln.startswith("│")]
    assert len(rows) == 4 and all(r.startswith("│ H") for r in rows)  # one line per hypothesis, nothing wrapped
    assert all(len(ln) <= 80 for ln in out.splitlines())


# -- pilot ------------------------------------------------------------------

def test_pilot_refuses_the_same_simulated_people_at_another_id_width(tmp_path):
    from core.analysis.pilot import run_pilot

    (tmp_path / "SIM001.json").write_text("{}")  # participant 1 of an earlier 100-participant run
    with pytest.raises(InputError, match="already holds session SIM001"):
        run_pilot(12, policy=None, cfg=None, seed=1, sessions_dir=tmp_path)  # would write SIM01
    (tmp_path / "SIM001.json").rename(tmp_path / "SIM013.json")  # outside 1..12: no clash, the check passes
    with pytest.raises(AttributeError):  # ... and it goes on to use the (missing) policy
        run_pilot(12, policy=None, cfg=None, seed=1, sessions_dir=tmp_path)
