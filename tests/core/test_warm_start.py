"""The suite's warm start: what it imports ahead of the test processes."""

from __future__ import annotations

from warm_start import imported_by_tests


def test_the_warm_start_imports_what_the_test_modules_import_but_not_their_helpers(tmp_path):
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "shared_steps.py").write_text("import json\n")
    (tmp_path / "sub" / "test_one.py").write_text(
        "from __future__ import annotations\nimport numpy as np\nfrom scipy import stats\n"
        "from shared_steps import thing\nfrom . import sibling\n\ndef test_x():\n    import pandas\n")
    names = imported_by_tests(tmp_path)
    assert {"numpy", "scipy", "scipy.stats"} <= set(names)
    # a helper of the tests' folders, a relative import, `__future__` and an import inside a test: left out
    assert not {"shared_steps", "shared_steps.thing", "sibling", "__future__", "pandas", "json"} & set(names)


def test_the_suite_s_own_list_holds_its_heavy_libraries():
    names = set(imported_by_tests())
    assert {"scipy.stats", "textual.app", "hypothesis", "tui.study_app"} <= names
