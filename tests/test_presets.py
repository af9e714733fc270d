"""A user's DomainPreset is checked when it is loaded: each mistake is one line naming the
field (docs/custom_domains.md)."""

from __future__ import annotations

import textwrap

import pytest

from ktdfb.frontends.cli import main

MODULE = textwrap.dedent("""
    import dataclasses
    from ktdfb.domains.examples.cartpole import preset as cartpole

    def with_(**kw):
        return lambda: dataclasses.replace(cartpole(), **kw)

    two_on_three = with_(env_id="MountainCar-v0", n_actions=2, rbf_low=(-1.2, -0.07), rbf_high=(0.5, 0.07),
                         rbf_centres=(3, 3), periodic=(False, False))
    too_many = with_(n_actions=5)
    continuous = with_(env_id="MountainCarContinuous-v0", rbf_low=(-1.2, -0.07), rbf_high=(0.5, 0.07),
                       rbf_centres=(3, 3), periodic=(False, False))
    wins = with_(counts="wins")
    seven = with_(trainer_policy=lambda s: 7)
    centres = with_(rbf_centres=(3, 3, 5))
    low = with_(rbf_low=(-2.4, -3.0, -0.21))
    no_env = with_(env_id="NoSuchEnv-v9")
""")


@pytest.fixture
def mymod(tmp_path, monkeypatch):
    (tmp_path / "mymod.py").write_text(MODULE)
    (tmp_path / "broken.py").write_text("import no_such_module_anywhere\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    yield
    import sys

    for m in ("mymod", "broken"):
        sys.modules.pop(m, None)


def _one_line(e, capsys):
    err = capsys.readouterr().err
    text = err if err.strip() else str(e.value)
    assert len(text.strip().splitlines()) == 1, text
    return text


@pytest.mark.parametrize("name,code,match", [
    ("mymod:two_on_three", 2, "n_actions is 2 but the environment has Discrete(3)"),
    ("mymod:too_many", 2, "n_actions is 5 but the environment has Discrete(2)"),
    ("mymod:continuous", 2, "not Discrete"),
    ("mymod:wins", 2, "counts must be 'failures' or 'successes'"),
    ("mymod:centres", 2, "rbf_centres has 3 entries; it needs 4"),
    ("mymod:low", 2, "rbf_low has 3 entries; it needs 4"),
    ("mymod:no_env", 2, "env_id 'NoSuchEnv-v9'"),
    ("broken:preset", 2, "PYTHONPATH"),
    ("mymod:seven", 1, "the trainer's policy returned 7"),
])
def test_each_preset_mistake_is_one_line_naming_the_field(mymod, capsys, name, code, match):
    with pytest.raises(SystemExit) as e:
        main(["run", name, "ktd-fb", "--steps", "20", "--trials", "1", "--jobs", "1", "--quiet"])
    assert match in _one_line(e, capsys)
    assert e.value.code == code or (code == 1 and isinstance(e.value.code, str))


def test_the_built_in_presets_pass_their_own_check_and_name_what_people_see():
    from ktdfb.domains.presets import PRESETS, check_preset

    for name, preset in PRESETS.items():
        check_preset(preset, name)
        assert preset.goal and len(preset.action_names) == preset.n_actions and preset.state_names


# ------------------------------------------------------------ a setting checked once


def test_the_trainers_accuracy_is_checked_once_on_its_way_to_the_agent(monkeypatch):
    # What a check is counted by: the rule rho_tp, rho_tn obey (AgentConfig's check_rho).
    # The session's configuration checks them when made; the trial, the session and the
    # agent built from it take them as they are, and the agent ends with them.
    import ktdfb.agents.config as config_module
    from ktdfb.experiments.runner import TrialConfig, run_trial
    from ktdfb.domains.presets import resolve_preset
    from ktdfb.runs.session import Session, SessionConfig

    seen = []
    rule = config_module.check_rho

    def counting(tp, tn):
        seen.append((tp, tn))
        return rule(tp, tn)

    monkeypatch.setattr(config_module, "check_rho", counting)
    cfg = TrialConfig(SessionConfig("pendulum", "ktd-fb", 0.8, 0.7, seed=3), steps=5)
    assert seen.count((0.8, 0.7)) == 1
    sess = Session(cfg.session.validate())
    run_trial(cfg.validate())
    assert seen.count((0.8, 0.7)) == 1
    assert (sess.agent.config.rho_tp, sess.agent.config.rho_tn) == (0.8, 0.7)
    # every other agent setting is the preset's
    assert sess.agent.config == resolve_preset("pendulum").agent.changed(rho_tp=0.8, rho_tn=0.7)
    with pytest.raises(ValueError, match=r"rho_tn must be a number in \[0, 1\], got 1.5"):
        SessionConfig("pendulum", "ktd-fb", 0.8, 1.5)


def test_an_agent_config_hands_on_only_the_accuracy_and_names_unknown_settings():
    from ktdfb.agents.config import AgentConfig

    base = AgentConfig(gamma=0.9, ucb_c=1.0, rho_tp=0.6)
    told = base.with_accuracy_of(AgentConfig(gamma=0.5, rho_tp=0.9, rho_tn=0.8))
    assert told == AgentConfig(gamma=0.9, ucb_c=1.0, rho_tp=0.9, rho_tn=0.8)
    assert base.rho_tp == 0.6          # the original is frozen, unchanged
    assert base.with_accuracy_of(AgentConfig(rho_tp=0.6)) is base
    with pytest.raises(ValueError, match="other must be an AgentConfig"):
        base.with_accuracy_of({"rho_tp": 0.9})
    with pytest.raises(ValueError, match=r"unknown agent setting\(s\): \['learning_rate'\]"):
        base.changed(learning_rate=0.1)
    with pytest.raises(ValueError, match="gamma must be in"):
        base.changed(gamma=2.0)
    with pytest.raises(ValueError, match="sigma_r must be"):
        AgentConfig(sigma_r=-1.0)


def test_a_sessions_variant_settings_are_checked_by_the_agent_config():
    from ktdfb.runs.session import Session, SessionConfig

    cfg = SessionConfig("pendulum", "ktd-fb", 0.9, 0.9)
    with pytest.raises(ValueError, match=r"unknown agent setting\(s\): \['nope'\]"):
        Session(cfg, agent_overrides={"nope": 1})
    with pytest.raises(ValueError, match="ucb_c must be"):
        Session(cfg, agent_overrides={"ucb_c": -1.0})
    sess = Session(cfg, agent_overrides={"ucb_c": 8.0})
    assert (sess.agent.config.ucb_c, sess.agent.config.rho_tp) == (8.0, 0.9)
