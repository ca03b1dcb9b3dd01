"""Study config loading, validation and condition order."""

from __future__ import annotations

from pathlib import Path

import pytest

from core.errors import InputError
from core.resources import studies_dir
from core.study.config import (
    StudyConfig,
    apply_study_overrides,
    check_participant,
    condition_order,
    load_study_config,
    parse_study_config,
)


def write(tmp_path: Path, text: str, name: str = "study.yaml") -> Path:
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


def test_paper_yaml_is_the_paper():
    cfg = load_study_config(studies_dir() / "paper.yaml")
    assert cfg.round_s == 120.0 and cfg.metric == "hucb" and cfg.handover_fraction == 0.15
    assert cfg.layout == "default" and cfg.action_rate_hz == 2.0
    assert cfg == StudyConfig()  # the defaults are the paper's settings


def test_empty_file_gives_defaults(tmp_path):
    assert load_study_config(write(tmp_path, "")) == StudyConfig()


def test_unknown_key_names_file_and_line(tmp_path):
    p = write(tmp_path, "round_s: 60\n\nround_length: 30\n")
    with pytest.raises(InputError) as err:
        load_study_config(p)
    assert err.value.line == 3 and "round_length" in str(err.value) and str(p) in str(err.value)


@pytest.mark.parametrize(
    "text, words, line",
    [
        ("seed: 0\nround_s: fast\n", "round_s: expected a number", 2),
        ("card_pairs: 2.5\n", "card_pairs: expected a whole number", 1),
        ("metric: luck\n", "unknown metric 'luck'", 1),
        ("handover_fraction: 1.5\n", "handover_fraction: must be in (0, 1)", 1),
        ("round_s: 0\n", "round_s: must be > 0", 1),
        ("alarm_beeps: true\n", "alarm_beeps: expected a whole number", 1),
        ("order: random\n", "order: must be one of", 1),
        ("practice_controller: wizard\n", "unknown controller 'wizard'", 1),
        ("card_pairs: 1\n", "card_pairs: must be 2..", 1),
        ("- 1\n- 2\n", "must be a YAML mapping", None),
        ("round_s: [1,\n", "not valid YAML", 2),
    ],
)
def test_bad_values(tmp_path, text, words, line):
    with pytest.raises(InputError) as err:
        load_study_config(write(tmp_path, text))
    assert words in str(err.value) and err.value.line == line and "\n" not in str(err.value)


def test_missing_and_binary_files(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        load_study_config(tmp_path / "nope.yaml")
    (tmp_path / "bin.yaml").write_bytes(b"\xff\xfe\x00")
    with pytest.raises(InputError, match="not a text file"):
        load_study_config(tmp_path / "bin.yaml")
    with pytest.raises(InputError, match="directory"):
        load_study_config(tmp_path)


def test_threshold_and_controller_params(tmp_path):
    cfg = load_study_config(write(tmp_path, "handover_threshold: -2.5\nmetric: count\n"))
    assert cfg.controller_params("robot") == {"metric": "count", "threshold": -2.5}
    assert StudyConfig().controller_params("robot") == {"metric": "hucb", "fraction": 0.15}
    assert StudyConfig().controller_params("human") == {}


def test_relative_layout_path_is_relative_to_the_config(tmp_path):
    (tmp_path / "sub").mkdir()
    cfg = load_study_config(write(tmp_path / "sub", "layout: ../maze.yaml\n"))
    assert Path(cfg.layout) == tmp_path / "sub" / ".." / "maze.yaml"
    assert load_study_config(write(tmp_path, "layout: large-10x20\n")).layout == "large-10x20"


def test_round_config_from_study():
    cfg = apply_study_overrides(StudyConfig(), ["round_s=5", "practice_s=0", "trap_penalty_s=1"])
    assert cfg.round_config().duration_s == 5.0 and cfg.round_config().trap_penalty_s == 1.0
    assert cfg.round_config(practice=True).duration_s == 0.0
    with pytest.raises(InputError, match="--set"):
        apply_study_overrides(cfg, ["round_s"])
    with pytest.raises(InputError, match="unknown setting"):
        apply_study_overrides(cfg, ["nope=1"])
    assert parse_study_config("seed: 3").seed == 3


def test_condition_order_counterbalanced():
    assert condition_order("P01") == ["robot", "human"]
    assert condition_order("P02") == ["human", "robot"]
    assert condition_order("P07") == ["robot", "human"]
    assert condition_order("p10") == ["human", "robot"]
    assert condition_order("P02", "robot-first") == ["robot", "human"]
    assert condition_order("X", "human-first") == ["human", "robot"]
    with pytest.raises(InputError, match="no number"):
        condition_order("Alice")


@pytest.mark.parametrize("bad", ["", "../P01", "P 01", "a" * 33, "-P1", "P01.json"])
def test_participant_ids_are_safe_file_names(bad):
    with pytest.raises(InputError):
        check_participant(bad)
