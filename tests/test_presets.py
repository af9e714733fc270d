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
