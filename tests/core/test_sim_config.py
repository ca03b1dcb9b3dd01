"""Simulation settings (core.sim.config): experiment config files and `--set` overrides, refused with file and line."""

import pytest

from core.errors import InputError
from core.sim.config import Settings, apply_overrides, load_config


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


def test_int_settings_accept_yaml_1_1_exponents():
    assert apply_overrides(Settings(), ["train.max_steps=1e3"]).train.max_steps == 1000
    with pytest.raises(InputError, match="expected a whole number"):
        apply_overrides(Settings(), ["train.max_steps=1.5"])
