"""QA: bad inputs and outputs of evaluate / train give one line and exit 2; outputs are safe."""

import json
import os
import stat
import threading

import numpy as np
import pytest

from core.sim.config import Settings, apply_overrides, load_config
from core.errors import InputError
from core.files import check_writable, write_output
from core.sim.layout import parse_layout
from tui.cli import main


def _one_line_exit_2(capsys, argv, *needles):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    for needle in needles:
        assert needle in err, err
    return err


def _no_run(monkeypatch):
    import core.sim.evaluate

    def fail(*a, **k):
        raise AssertionError("the run should have been refused before it started")

    monkeypatch.setattr(core.sim.evaluate, "run_evaluation", fail)


# --- experiment configs ------------------------------------------------------------------


def test_config_duplicate_setting_is_refused_with_its_line(tmp_path, capsys):
    cfg = tmp_path / "dup.yaml"
    cfg.write_text("train:\n  alpha: 0.1\n  alpha: 0.2\n")
    err = _one_line_exit_2(capsys, ["evaluate", "--config", str(cfg)], f"{cfg}:3:", "duplicate setting 'train.alpha'")
    assert "line 2" in err


def test_config_duplicate_section_is_refused(tmp_path):
    cfg = tmp_path / "dup.yaml"
    cfg.write_text("train:\n  alpha: 0.1\ntrain:\n  gamma: 0.9\n")
    with pytest.raises(InputError, match="duplicate section 'train'") as exc:
        load_config(cfg)
    assert exc.value.line == 3


def test_config_errors_name_the_line_and_the_value(tmp_path):
    cfg = tmp_path / "c.yaml"
    cfg.write_text("# experiment\ntrain:\n  gamma: 0.9\n  alpha: -0.1\n")
    with pytest.raises(InputError) as exc:
        load_config(cfg)
    assert exc.value.line == 4 and "train.alpha" in str(exc.value) and "-0.1" in str(exc.value)


def test_config_yaml_error_says_what_is_wrong(tmp_path):
    cfg = tmp_path / "c.yaml"
    cfg.write_text("train:\n\talpha: 0.1\n")
    with pytest.raises(InputError, match="tabs") as exc:
        load_config(cfg)
    assert exc.value.line == 2


def test_config_directory_message_reads_well(tmp_path):
    with pytest.raises(InputError, match="is a directory, not an experiment config"):
        load_config(tmp_path)


@pytest.mark.parametrize("override, needle", [
    ("evaluate.seed=-3", "evaluate.seed must be >= 0"),
    ("gaussian.z=nan", "gaussian.z"),
    ("gaussian.z=.inf", "gaussian.z"),
    ("hucb.samples=10000000000", "hucb.samples"),
    ("hucb.history=100000", "hucb.history"),
    ("train.max_steps=100000000000000000000", "train.max_steps"),
    ("train.episodes=100000000000000000000", "train.episodes"),
    ("evaluate.autonomy_starts=100000000000000000000", "evaluate.autonomy_starts"),
    ("evaluate.envs=100000000000000000000", "evaluate.envs"),
    ("evaluate.sweep=[true]", "evaluate.sweep"),
])
def test_out_of_range_settings_are_input_errors(override, needle, capsys, monkeypatch):
    _no_run(monkeypatch)
    _one_line_exit_2(capsys, ["evaluate", "--quiet", "--set", override], "--set:", needle)


def test_negative_seed_options_are_input_errors(capsys, monkeypatch, tmp_path):
    _no_run(monkeypatch)
    _one_line_exit_2(capsys, ["evaluate", "--quiet", "--seed", "-1"], "evaluate.seed must be >= 0")
    _one_line_exit_2(capsys, ["train", "--quiet", "--seed", "-1", "--out", str(tmp_path / "p.npz")], "--seed")


def test_int_settings_accept_yaml_1_1_exponents():
    assert apply_overrides(Settings(), ["train.max_steps=1e3"]).train.max_steps == 1000
    with pytest.raises(InputError, match="expected a whole number"):
        apply_overrides(Settings(), ["train.max_steps=1.5"])


def test_huge_horizon_is_capped_at_the_state_count():
    from core.sim.layout import load_layout
    from core.sim.oracle import rollout_accuracy
    from core.resources import default_layout_path
    from core.sim.world import World, draw_envs

    layout = load_layout(default_layout_path())
    world = World(layout)
    envs = draw_envs(layout, 2, np.random.default_rng(0))
    actions = np.random.default_rng(1).integers(0, 3, size=(2, world.n_states))
    big = rollout_accuracy(world, envs, actions, 10**15)  # would never finish uncapped
    assert np.array_equal(big, rollout_accuracy(world, envs, actions, world.n_states))


def test_tables_too_big_for_memory_are_refused_up_front():
    from core.sim.train import check_table_memory
    from core.sim.world import World

    rows = "\n".join("  " + "." * 256 for _ in range(255)) + "\n  S" + "." * 255
    layout = parse_layout(f"name: huge\nstart_heading: N\nmap: |\n{rows}\n", "huge.yaml")
    settings = apply_overrides(Settings(), ["hucb.history=1000"])
    with pytest.raises(InputError, match="GiB") as exc:
        check_table_memory(World(layout), settings)
    assert str(exc.value).startswith("huge.yaml: ")


# --- outputs -----------------------------------------------------------------------------


def test_out_is_a_directory_is_refused_before_the_run(tmp_path, capsys, monkeypatch):
    _no_run(monkeypatch)
    _one_line_exit_2(capsys, ["evaluate", "--quiet", "--out", str(tmp_path)], "is a directory")
    _one_line_exit_2(capsys, ["evaluate", "--quiet", "--plot", str(tmp_path)], "is a directory")
    _one_line_exit_2(capsys, ["train", "--quiet", "--out", str(tmp_path)], "is a directory")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("argv, needle", [
    (["--plot", "fig.txt"], "unsupported figure format '.txt'"),
    (["--out", "r.json", "--plot", "r.png", "--out", "same.png", "--plot", "same.png"], "same file"),
    (["--out", ""], "--out: empty file name"),
    (["--out", "no/such/folder/r.json"], "does not exist"),
])
def test_bad_output_paths_are_refused_before_the_run(argv, needle, tmp_path, capsys, monkeypatch):
    _no_run(monkeypatch)
    monkeypatch.chdir(tmp_path)
    _one_line_exit_2(capsys, ["evaluate", "--quiet", *argv], needle)


def test_plot_without_suffix_is_a_png_at_exactly_that_path(tmp_path):
    out = tmp_path / "figure"
    assert main(["evaluate", "--envs", "2", "--episodes", "50", "--quiet", "--plot", str(out)]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["figure"]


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


# --- policies ----------------------------------------------------------------------------


@pytest.mark.parametrize("name", ['"#1"', '"yes"', '"2024"', "maze:one"])
def test_policy_round_trips_names_yaml_would_retype(name, tmp_path):
    from core.sim.policyfile import load_policy, save_policy, train_policy

    layout = parse_layout(f"name: {name}\nstart_heading: E\nmap: |\n  ....\n  S..#\n", "n.yaml")
    settings = apply_overrides(Settings(), ["train.episodes=20"])
    path = save_policy(train_policy(layout, 0, settings), tmp_path / "p.npz")
    loaded = load_policy(path, layout)
    assert loaded.layout.name == layout.name


def test_policy_directory_is_named_clearly(tmp_path):
    from core.sim.policyfile import load_policy

    with pytest.raises(InputError, match="is a directory, not a policy file"):
        load_policy(tmp_path)


def test_policy_cache_stays_inside_its_folder(tmp_path):
    from core.sim.policyfile import cached_policy

    layout = parse_layout("name: ../../escape\nstart_heading: N\nmap: |\n  ...\n  S..\n", "e.yaml")
    cache = tmp_path / "a" / "b" / "cache"
    cached_policy(layout, 0, apply_overrides(Settings(), ["train.episodes=10"]), cache=cache)
    written = [p for p in tmp_path.rglob("*.npz")]
    assert len(written) == 1 and written[0].parent == cache


# --- layouts -----------------------------------------------------------------------------


def test_folded_map_block_says_to_use_a_literal_block():
    with pytest.raises(InputError, match=r"map: \|") as exc:
        parse_layout("name: f\nstart_heading: N\nmap: >\n  ...\n  S..\n", "f.yaml")
    assert exc.value.line == 3


@pytest.mark.parametrize("value, kind", [("2024", "int"), ("2020-01-01", "date"), ("yes", "bool")])
def test_name_read_as_another_type_suggests_quotes(value, kind):
    with pytest.raises(InputError, match=f"read as {kind}; put it in quotes"):
        parse_layout(f"name: {value}\nstart_heading: N\nmap: |\n  ...\n  S..\n", "n.yaml")


def test_unknown_layout_name_lists_the_shipped_ones(capsys, monkeypatch):
    _no_run(monkeypatch)
    _one_line_exit_2(capsys, ["evaluate", "--layout", "no-such-maze"], "no-such-maze:", "shipped: default")


# --- the command itself ------------------------------------------------------------------


def test_internal_error_is_one_line(capsys, monkeypatch):
    import core.sim.evaluate

    def broken(*a, **k):
        raise ValueError("first line\nsecond line\n   third")

    monkeypatch.setattr(core.sim.evaluate, "run_evaluation", broken)
    assert main(["evaluate", "--quiet"]) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "first line second line third" in err


def test_swallowed_ctrl_c_still_exits_130(capsys, monkeypatch, tmp_path):
    # Python drops a KeyboardInterrupt raised in some internal callbacks, and
    # numpy turns one during its import into ImportError: the exit is still 130.
    import core.sim.evaluate
    import tui.cli

    def swallowed(*a, **k):
        try:
            tui.cli._sigint(2, None)
        except KeyboardInterrupt:
            pass
        raise ImportError("Importing the numpy C-extensions failed")

    monkeypatch.setattr(core.sim.evaluate, "run_evaluation", swallowed)
    assert main(["evaluate", "--quiet", "--out", str(tmp_path / "r.json")]) == 130
    assert "interrupted" in capsys.readouterr().err
    assert not (tmp_path / "r.json").exists()
    assert main(["layouts"]) == 0  # the flag does not outlive its command


def test_no_progress_bar_residue_when_stderr_is_not_a_terminal(capsys, tmp_path):
    assert main(["evaluate", "--envs", "2", "--episodes", "50", "--out", str(tmp_path / "r.json")]) == 0
    assert capsys.readouterr().err == ""
    assert json.loads((tmp_path / "r.json").read_text())["config"]["envs"] == 2


# --- determinism -------------------------------------------------------------------------


def test_results_do_not_depend_on_the_batch_size():
    # evaluate.chunk (or the automatic batch of a large layout) is a memory
    # knob: the autonomy rollouts' starts used to be drawn batch by batch.
    from core.sim.evaluate import run_evaluation
    from core.sim.layout import load_layout
    from core.resources import default_layout_path

    layout = load_layout(default_layout_path())
    base = ["evaluate.envs=5", "train.episodes=150", "evaluate.autonomy_starts=30", "evaluate.seed=4"]
    runs = []
    for chunk in (0, 1, 2):
        r = run_evaluation(layout, apply_overrides(Settings(), base + [f"evaluate.chunk={chunk}"]))
        r.pop("train_seconds"), r.pop("wall_seconds"), r["config"]["evaluate"].pop("chunk")
        runs.append(r)
    assert runs[0]["metrics"]["hucb"]["autonomy"] is not None
    assert runs[0] == runs[1] == runs[2]
