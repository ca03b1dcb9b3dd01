"""A bug while learning between rounds ends the session with one line and the resume command, not a crash."""

from __future__ import annotations

import pytest

from tui.study_app import StudyApp


@pytest.mark.parametrize("error", [RuntimeError("boom"), ValueError("bad")])
def test_an_internal_error_while_learning_is_one_line_with_the_resume_hint(monkeypatch, error, tmp_path):
    import core.study.learning as learning

    posted = []

    def broken(*args, **kwargs):
        raise error

    monkeypatch.setattr(learning, "round_policies", broken)
    app = StudyApp.__new__(StudyApp)  # only the worker's body is exercised: no event loop needed
    app.policy, app.config, app.participant, app.sessions_dir = object(), object(), "P07", tmp_path
    app.post_message = posted.append
    StudyApp._learn_rounds.__wrapped__(app, 1, [], str(tmp_path / "P07.jsonl"))
    (message,) = posted
    assert isinstance(message, StudyApp.PolicyFailed)
    assert "internal error while learning between rounds" in message.error
    assert "handover study --resume P07" in message.error and "\n" not in message.error
