"""Episode bookkeeping against an independent oracle: a task whose episodes end at known
steps (tests/countdown.py), run through Session and run_trial, must record exactly those
ends and restarts; each off-by-one is caught."""

from __future__ import annotations

import pytest

from ktdfb.experiments.analysis import finished_at
from ktdfb.experiments.runner import TrialConfig, run_trial
from ktdfb.runs.session import Session, SessionConfig

countdown = pytest.importorskip("countdown")
DOMAIN = "countdown:preset"


def test_the_oracle_counts_as_written():
    # 3, 5, 2 end; 9 is cut at 7; 4, 1, 6 end; 12 is cut at 7; 7 ends at the limit (a
    # terminal step, not a restart); then the lengths again
    ends, restarts = countdown.expected(60)
    assert ends == [3, 8, 10, 21, 22, 28, 42, 45, 50, 52] and restarts == [17, 35, 59]


@pytest.mark.parametrize("agent", ["ktd", "ktd-fb"])
def test_a_session_records_the_episode_ends_and_restarts_the_task_has(agent):
    steps = 100
    sess = Session(SessionConfig(DOMAIN, agent))
    trainer = (lambda s, a: True) if agent != "ktd" else None
    for _ in range(steps):
        sess.step(trainer)
    ends, restarts = countdown.expected(steps)
    assert sess.episode_ends == ends and sess.restarts == restarts and sess.finished == len(ends)


def test_a_trial_records_them_and_counts_them_at_any_step():
    steps = 200
    rec = run_trial(TrialConfig.of(DOMAIN, "ktd", steps=steps))
    ends, restarts = countdown.expected(steps)
    assert rec["episode_ends"] == ends and rec["restarts"] == restarts and rec["finished"] == len(ends)
    for t in range(1, steps + 1):
        assert finished_at(rec, t) == sum(1 for e in ends if e <= t)
    # a shorter trial is the same trial's first steps
    short = run_trial(TrialConfig.of(DOMAIN, "ktd", steps=57))
    assert short["episode_ends"] == [e for e in ends if e <= 57]
