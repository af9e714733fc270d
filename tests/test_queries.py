"""Asking for labels under a budget (ktdfb.agents.queries): the score against brute force and
Monte Carlo, the pacer's share of asked steps, and a trial that asks only what it may."""

from __future__ import annotations

import itertools
import json
import math

import numpy as np
import pytest

from ktdfb.experiments.runner import TrialConfig, run_trial
from ktdfb.experiments.store import Store, read_csv_export
from ktdfb.agents.queries import SPEND, Asker, allowance, binary_entropy, label_information, prob_action_optimal


def _mutual_information(p, rho_tp, rho_tn):
    """I(O; L) from the joint table of (O = a is optimal, L = good) by enumeration."""
    joint = {(1, 1): p * rho_tp, (1, 0): p * (1 - rho_tp), (0, 1): (1 - p) * (1 - rho_tn), (0, 0): (1 - p) * rho_tn}
    po = {1: p, 0: 1 - p}
    pl = {1: joint[1, 1] + joint[0, 1], 0: joint[1, 0] + joint[0, 0]}
    return sum(v * math.log2(v / (po[o] * pl[lab])) for (o, lab), v in joint.items() if v > 0)


@pytest.mark.parametrize("p,rho_tp,rho_tn", list(itertools.product([0.01, 0.3, 0.5, 0.93], [0.6, 0.8, 1.0],
                                                                   [0.55, 0.7, 1.0])))
def test_the_label_information_is_the_mutual_information_of_label_and_optimality(p, rho_tp, rho_tn):
    assert label_information(p, rho_tp, rho_tn) == pytest.approx(_mutual_information(p, rho_tp, rho_tn), abs=1e-12)


def test_the_information_vanishes_for_an_uninformative_trainer_and_is_the_entropy_for_a_perfect_one():
    for p in (0.1, 0.5, 0.8):
        assert label_information(p, 0.5, 0.5) == pytest.approx(0.0, abs=1e-15)
        assert label_information(p, 1.0, 1.0) == pytest.approx(binary_entropy(p), abs=1e-15)
        # a flipped trainer tells as much as a perfect one (the likelihood's symmetry)
        assert label_information(p, 0.0, 0.0) == pytest.approx(binary_entropy(p), abs=1e-15)


@pytest.mark.parametrize("M", [3, 5])
def test_the_probability_that_the_action_is_optimal_matches_monte_carlo(M):
    rng = np.random.default_rng(M)
    A = rng.standard_normal((M, M))
    q_cov, q_mean = A @ A.T + 0.1 * np.eye(M), rng.standard_normal(M)
    draws = rng.multivariate_normal(q_mean, q_cov, size=400_000)
    for a in range(M):
        mc = np.mean(draws.argmax(axis=1) == a)
        got = prob_action_optimal(q_mean, q_cov, a, np.random.default_rng(0))
        assert abs(got - mc) < 5 * math.sqrt(mc * (1 - mc) / draws.shape[0]) + 2e-3, (a, got, mc)


class _Fixed:
    """An agent stand-in whose scores come from a list (the pacer sees nothing else)."""

    def __init__(self, p):
        self.p = iter(p)

    def q_of_last_act(self, state):
        p = next(self.p)      # q_1 - q_0 ~ N(m, 1) with Pr(> 0) = p: a 2-action posterior
        from scipy.stats import norm

        return np.array([0.0, norm.ppf(p)]), np.array([[0.5, 0.0], [0.0, 0.5]])

    def trainer_accuracy(self):
        return 1.0, 1.0


def test_the_schedule_spends_early_and_reaches_the_budget_at_the_horizon():
    H, B = 2000, 0.1
    A = np.array([allowance(t, B, H)[0] for t in range(1, 3 * H)])
    assert A[H - 1] == pytest.approx(B * H) and np.all(np.diff(A) > 0)
    assert np.allclose(A[H:], B * np.arange(H + 1, 3 * H))          # even pacing after the horizon
    assert A[H // 4 - 1] == pytest.approx(B * H * 0.25 ** SPEND)    # half the budget by about a sixth
    assert allowance(100, B, H, early=False) == (B * 100, B)
    t = np.arange(1, H)                     # the rate is the schedule's slope, capped at one step per step
    rate = np.array([allowance(int(x), B, H)[1] for x in t])
    assert np.allclose(rate, np.minimum(1.0, B * SPEND * (t / H) ** (SPEND - 1.0)))


@pytest.mark.parametrize("budget", [0.02, 0.05, 0.1, 0.2, 0.5])
@pytest.mark.parametrize("scores", ["random", "rising", "falling", "constant", "bursts"])
@pytest.mark.parametrize("query", ["uncertainty", "random"])
def test_the_pacer_spends_its_budget_within_ten_percent_and_never_overspends(budget, scores, query):
    T = 2000
    rng = np.random.default_rng(7)
    p = {"random": rng.uniform(0.01, 0.99, T), "rising": np.linspace(0.5, 0.999, T),
         "falling": np.linspace(0.999, 0.5, T), "constant": np.full(T, 0.7),
         "bursts": np.where((np.arange(T) // 100) % 5 == 0, 0.5, 0.999)}[scores]
    asker, agent = Asker(budget, query, seed=1, horizon=T), _Fixed(p)
    asked = []
    for t in range(1, T + 1):
        asked.append(asker.ask(agent, None, 1))
        # at most the schedule's allowance: early for a score, even for the random rule
        assert sum(asked) <= allowance(t, budget, T, early=query != "random")[0] + 1e-9
    assert abs(sum(asked) - budget * T) <= 0.1 * budget * T, sum(asked)


def test_the_pacer_asks_about_the_highest_scoring_steps():
    rng = np.random.default_rng(3)
    p = rng.uniform(0.5, 0.9999, 5000)
    asker = Asker(0.1, "uncertainty", seed=0, horizon=p.size)
    agent = _Fixed(p)
    asked = np.array([asker.ask(agent, None, 1) for _ in range(p.size)])
    h = np.array([binary_entropy(x) for x in p])
    # the schedule opens by asking every step; over the last four fifths, where it asks
    # about (1 - 0.2^SPEND) / 0.8 B of the steps (6%), the asked steps are the top scores
    late = np.arange(p.size) >= p.size // 5
    share = (1 - 0.2**SPEND) / 0.8 * 0.1
    assert asked[:50].all() and abs(asked[late].mean() - share) < 0.1 * share
    assert h[asked & late].mean() > np.quantile(h[late], 0.8)


@pytest.mark.parametrize("agent", ["ktd-fb", "ktd-fb-unknown", "bql-ps"])
@pytest.mark.parametrize("query", ["active", "early", "random"])
def test_a_trial_under_a_budget_asks_its_share_and_its_trainer_answers_only_that(agent, query):
    cfg = TrialConfig.of("pendulum", agent, 0.8, 0.7, seed=2, steps=600, label_budget=0.1, query=query)
    rec = run_trial(cfg)
    assert abs(rec["labels"] - 60) <= 6           # rho < 1 trainers answer every question asked
    key = json.loads(cfg.key)
    assert key["label_budget"] == 0.1 and key["query"] == query
    assert rec["config"]["label_budget"] == 0.1 and rec["config"]["query"] == query


def test_a_budget_of_one_is_the_papers_trial_bit_for_bit():
    plain = run_trial(TrialConfig.of("pendulum", "ktd-fb", seed=4, steps=400))
    explicit = run_trial(TrialConfig.of("pendulum", "ktd-fb", seed=4, steps=400, label_budget=1.0, query="random"))
    assert plain["key"] == explicit["key"] and "label_budget" not in json.loads(plain["key"])
    assert plain["episode_ends"] == explicit["episode_ends"] and plain["labels"] == explicit["labels"] == 400


def test_an_agent_without_feedback_takes_no_budget():
    with pytest.raises(ValueError, match="takes no labels"):
        TrialConfig.of("pendulum", "ktd", label_budget=0.5).validate()
    with pytest.raises(ValueError, match="label_budget must be"):
        TrialConfig.of("pendulum", "ktd-fb", label_budget=0.0).validate()
    with pytest.raises(ValueError, match="query must be one of"):
        TrialConfig.of("pendulum", "ktd-fb", label_budget=0.5, query="psychic").validate()


def test_budget_rule_and_labels_survive_the_store_and_its_export(tmp_path):
    recs = [run_trial(TrialConfig.of("pendulum", "ktd-fb", seed=0, steps=200, label_budget=b, query=q))
            for b, q in ((1.0, "active"), (0.2, "active"), (0.2, "random"))]
    assert len({r["key"] for r in recs}) == 3
    with Store(tmp_path / "s.sqlite") as st:
        for r in recs:
            st.put(r)
        st.export_csv(tmp_path / "s.csv")
        back = {r["key"]: r for r in st.records()}
    for r in recs:
        assert back[r["key"]]["labels"] == r["labels"] and back[r["key"]]["config"] == r["config"]
    again = {r["key"]: r for r in read_csv_export(tmp_path / "s.csv")}
    assert again == back


def test_an_adversarial_trainer_under_a_budget_teaches_as_much_as_a_perfect_one():
    # the score is the same for rho and 1 - rho, so the same steps are asked, and a label
    # flipped with its accuracy flipped is the same likelihood: the same trial
    runs = [run_trial(TrialConfig.of("pendulum", "ktd-fb", r, r, seed=5, steps=600, label_budget=0.2))
            for r in (0.0, 1.0)]
    assert runs[0]["episode_ends"] == runs[1]["episode_ends"] and runs[0]["labels"] == runs[1]["labels"]
