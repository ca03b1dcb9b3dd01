"""`handover pilot`, `analyze` and `power` end to end, in-process through the CLI."""

from __future__ import annotations

import json

import pytest

from tui.cli import main

FAST = ["--set", "round_s=20", "--set", "episodes=600"]


@pytest.fixture(scope="module")
def pilot_dir(tmp_path_factory):
    cache = tmp_path_factory.mktemp("cache")
    d = tmp_path_factory.mktemp("cli") / "sessions"
    mp = pytest.MonkeyPatch()
    mp.setenv("HANDOVER_CACHE", str(cache))  # never touch the user's policy cache
    try:
        assert main(["pilot", "--participants", "4", "--seed", "3", "--sessions-dir", str(d), *FAST]) == 0
    finally:
        mp.undo()
    return d


def test_pilot_then_analyze_writes_report_and_figures(pilot_dir, tmp_path, capsys):
    capsys.readouterr()
    out, plots = tmp_path / "report.json", tmp_path / "plots"
    rc = main(["analyze", str(pilot_dir), "--include-pilot", "--out", str(out), "--plots", str(plots)])
    text = capsys.readouterr().out
    assert rc == 0
    assert "H1-H4" in text and "Forced choice" in text and "pilot logs included" in text
    report = json.loads(out.read_text())
    assert report["schema"] == 1 and report["sessions"] == 4 and report["pilot_included"] is True
    assert sorted(report["hypotheses"]) == ["H1", "H2", "H3", "H4"]
    assert len(report["table"]) == 8
    for name in ("fig6.png", "fig7.png"):
        data = (plots / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000


def test_pilot_logs_left_out_without_flag(pilot_dir, capsys):
    rc = main(["analyze", str(pilot_dir)])
    err = capsys.readouterr().err
    assert rc == 2
    assert "no sessions to analyse" in err and "--include-pilot" in err and "Traceback" not in err


def test_power_command(pilot_dir, capsys):
    assert main(["power", str(pilot_dir), "--include-pilot"]) == 0
    text = capsys.readouterr().out
    assert "H1" in text and "H4" in text and "n needed" in text


BAD = {
    "empty.json": b"",
    "binary.json": b"\x89PNG\r\n\x1a\n\x00\x00",
    "junk.json": b"hello",
    "truncated.json": b'{"schema": 1, "participant": "P0',
    "schema9.json": b'{"schema": 9}',
}


@pytest.mark.parametrize("name", sorted(BAD))
def test_bad_log_is_one_line_exit_2(pilot_dir, tmp_path, capsys, name):
    bad = tmp_path / name
    bad.write_bytes(BAD[name])
    rc = main(["analyze", str(pilot_dir), str(bad), "--include-pilot"])
    err = capsys.readouterr().err
    assert rc == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("handover: error: ") and str(bad) in lines[0]
    assert "Traceback" not in err


def test_skip_bad_names_the_file_and_goes_on(pilot_dir, tmp_path, capsys):
    bad = tmp_path / "broken.json"
    bad.write_bytes(b'{"schema": 1, "rounds": [')
    out = tmp_path / "r.json"
    rc = main(["analyze", str(pilot_dir), str(bad), "--include-pilot", "--skip-bad", "--out", str(out)])
    text = capsys.readouterr().out
    assert rc == 0
    assert "skipped bad file" in text and "broken.json" in text
    assert json.loads(out.read_text())["sessions"] == 4


def test_missing_path_and_bad_arguments(tmp_path, capsys):
    assert main(["analyze", str(tmp_path / "nope")]) == 2
    assert "no such file or directory" in capsys.readouterr().err
    assert main(["pilot", "--participants", "0", "--sessions-dir", str(tmp_path)]) == 2
    assert "--participants" in capsys.readouterr().err
