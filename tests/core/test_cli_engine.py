"""`handover evaluate` and `handover train` end to end (small runs)."""

import json

import pytest

from tui.cli import main


def test_evaluate_writes_results_and_plot(tmp_path, capsys):
    out, fig = tmp_path / "r.json", tmp_path / "f.png"
    code = main(["evaluate", "--envs", "4", "--episodes", "400", "--seed", "3", "--out", str(out), "--plot", str(fig),
                 "--set", "hucb.score=absolute", "--quiet"])
    assert code == 0
    r = json.loads(out.read_text())
    assert r["schema"] == 1 and r["config"]["seed"] == 3 and r["config"]["hucb"]["score"] == "absolute"
    assert fig.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    text = capsys.readouterr().out
    assert "HUCB" in text and "paper" in text and "TNR ranking" in text


def test_evaluate_config_file(tmp_path):
    cfg = tmp_path / "exp.yaml"
    cfg.write_text("train:\n  start: fixed\n  alpha: 0.2\nhucb:\n  history: 10\n")
    out = tmp_path / "r.json"
    assert main(["evaluate", "--envs", "2", "--episodes", "100", "--config", str(cfg), "--out", str(out)]) == 0
    r = json.loads(out.read_text())
    assert r["config"]["train"]["start"] == "fixed" and r["config"]["train"]["alpha"] == 0.2
    assert r["config"]["hucb"]["history"] == 10


@pytest.mark.parametrize("args, needle", [
    (["--set", "train.alpha=banana"], "train.alpha"),
    (["--set", "nosuch.key=1"], "unknown section"),
    (["--set", "train.nokey=1"], "unknown setting"),
    (["--set", "hucb.score=sideways"], "hucb.score"),
    (["--layout", "does-not-exist.yaml"], "no such file"),
    (["--config", "missing.yaml"], "no such file"),
])
def test_bad_settings_one_line_exit_2(args, needle, capsys):
    assert main(["evaluate", "--envs", "1", "--episodes", "10", *args]) == 2
    err = capsys.readouterr().err.strip()
    assert needle in err and len(err.splitlines()) == 1 and "Traceback" not in err


def test_bad_config_file(tmp_path, capsys):
    cfg = tmp_path / "bad.yaml"
    cfg.write_text("train: [1, 2\n")
    assert main(["evaluate", "--config", str(cfg)]) == 2
    err = capsys.readouterr().err
    assert str(cfg) in err and "YAML" in err


def test_train_saves_policy(tmp_path, capsys):
    out = tmp_path / "p.npz"
    assert main(["train", "--seed", "5", "--episodes", "300", "--out", str(out), "--quiet"]) == 0
    assert out.exists() and "accuracy" in capsys.readouterr().out
    from core.sim.policyfile import load_policy

    assert load_policy(out).seed == 5


def test_ctrl_c_is_clean(monkeypatch, capsys):
    import core.sim.evaluate

    def interrupted(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(core.sim.evaluate, "run_evaluation", interrupted)
    assert main(["evaluate", "--quiet"]) == 130
    assert "interrupted" in capsys.readouterr().err
