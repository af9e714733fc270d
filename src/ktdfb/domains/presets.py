"""Per-domain settings as data: Table 1 and every setting the paper leaves open.

Each field says where its value comes from.  One preset per domain; every agent of a
domain uses the same preset (nothing is tuned per agent).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass

from ..agents import AgentConfig
from .envs.octopus import OCTOPUS_INPUT_HIGH, OCTOPUS_INPUT_LOW, octopus_inputs
from ..agents.features import ActionBlockedAdditiveRBF, ActionBlockedRBF

__all__ = ["DomainPreset", "PRESETS", "DOMAINS", "CLASSIC_DOMAINS", "fewer_is_better", "resolve_preset", "is_domain", "preset_named_by_data", "check_preset"]


@dataclass(frozen=True)
class DomainPreset:
    """Settings of one domain."""

    env_id: str
    """registered Gymnasium id"""
    env_kwargs: dict
    """keyword arguments of the environment"""
    n_actions: int
    """M"""
    rbf_low: tuple
    """lower bounds of the RBF normalisation, per state variable"""
    rbf_high: tuple
    """upper bounds"""
    rbf_centres: tuple
    """centres per state variable (Table 1: 5x5 = 25, 5x5 = 25, 4^4 = 256; octopus 4 per input)"""
    periodic: tuple
    """state variables that are angles (wrapped distances)"""
    agent: AgentConfig = AgentConfig()
    """the agent settings of the domain (every agent of it alike; a trial adds the trainer's
    accuracy, a variant its changes): Table 1's prior N(prior_mean, prior_var I) and reward
    noise sigma_r, the discount gamma (the paper gives 0.95 for the pendulum only; the same
    is used everywhere), and, on the octopus, the cost settings ``bqlps_refit_labels`` and
    ``grid_prune`` (the ``PRESETS`` entry says why)"""
    counts: str = "successes"
    """what Table 2 counts: 'failures' (pendulum) or 'successes' (goal reached); run lengths
    (Table 2: 2000 steps, Fig. 2: 5000, Fig. 3: 2000) and the paper's values live in
    :mod:`ktdfb.experiments`"""
    rbf_inputs: Callable | None = None
    """None: a full RBF grid over the state; else the octopus' additive 1-D RBFs over
    ``rbf_inputs(state)`` (normalised to sum 1)"""
    episode_limit: int | None = None
    """forced restart after this many steps without finishing (octopus: 1500, Fig. 2 caption):
    not counted as a finished episode, and not terminal for the agent"""
    rbf_width: float = 1.0
    """RBF width in units of the centre spacing: not given by the paper; 1 everywhere"""
    state_names: tuple | None = None
    """a short name per state variable, for people (the live page, docs); None: s[0], s[1], ..."""
    action_names: tuple | None = None
    """a short name per action, for people (the live page); None: 0, 1, ..."""
    goal: str | None = None
    """the task in one line, for people (the live page, ``ktdfb run``)"""
    trainer_policy: Callable | None = None
    """the policy whose verdicts a simulated trainer gives, ``state -> action`` (a label
    says whether the agent's action is this policy's); None for the built-in domains,
    whose reference policies live in :mod:`ktdfb.domains.references`"""

    def state_name(self, i: int) -> str:
        return self.state_names[i] if self.state_names and i < len(self.state_names) else f"s[{i}]"

    def action_name(self, a: int) -> str:
        return self.action_names[a] if self.action_names and a < len(self.action_names) else str(a)

    @property
    def better(self) -> str:
        """What counts as better in this domain, in words (for people watching)."""
        return ("fewer failures are better (each is a fall and a restart)" if self.counts == "failures"
                else "more successes are better (each is the goal reached)")

    def features(self) -> ActionBlockedRBF | ActionBlockedAdditiveRBF:
        """The Table 1 features: Gaussian RBFs per action, width = rbf_width x centre spacing."""
        if self.rbf_inputs is not None:
            return ActionBlockedAdditiveRBF(self.rbf_low, self.rbf_high, self.rbf_centres[0], self.n_actions,
                                            inputs=self.rbf_inputs, periodic=self.periodic, width=self.rbf_width)
        return ActionBlockedRBF(self.rbf_low, self.rbf_high, self.rbf_centres, self.n_actions,
                                periodic=self.periodic, width=self.rbf_width)


# the octopus' observation (envs/octopus.py): the base's angle and angular speed, then
# (x, y, vx, vy) of upper nodes 1..10 and of lower nodes 1..10
OCTOPUS_STATE_NAMES = ("theta", "omega") + tuple(
    f"{side}{i} {q}" for side in ("upper", "lower") for i in range(1, 11) for q in ("x", "y", "vx", "vy"))

PRESETS = {
    "pendulum": DomainPreset(
        env_id="ktdfb/InvertedPendulum-v0", env_kwargs={"noise": 10.0}, n_actions=3,
        # theta over the non-failed range; theta_dot: balancing stays within +-2, a
        # falling pendulum reaches ~5.5 rad/s: +-3 covers the states that matter
        rbf_low=(-math.pi / 2, -3.0), rbf_high=(math.pi / 2, 3.0), rbf_centres=(5, 5),
        periodic=(False, False), counts="failures",
        state_names=("theta", "theta_dot"), action_names=("push left", "no push", "push right"),
        goal="keep the pendulum upright by pushing its cart (a fall, |theta| > pi/2, is a failure)"),
    "mountain-car": DomainPreset(
        env_id="ktdfb/MountainCar-v0", env_kwargs={"start": "1998"}, n_actions=3,
        rbf_low=(-1.2, -0.07), rbf_high=(0.5, 0.07), rbf_centres=(5, 5),
        periodic=(False, False), agent=AgentConfig(prior_var=0.1),
        state_names=("position", "velocity"), action_names=("throttle left", "coast", "throttle right"),
        goal="drive the underpowered car up the right hill to the flag (x >= 0.5), rocking to gain speed"),
    "acrobot": DomainPreset(
        env_id="ktdfb/Acrobot-v0", env_kwargs={"integrator": "rk4", "start": "gymnasium"}, n_actions=3,
        rbf_low=(-math.pi, -math.pi, -4 * math.pi, -9 * math.pi),
        rbf_high=(math.pi, math.pi, 4 * math.pi, 9 * math.pi), rbf_centres=(4, 4, 4, 4),
        periodic=(True, True, False, False),
        state_names=("theta1", "theta2", "theta1_dot", "theta2_dot"),
        action_names=("torque -1", "torque 0", "torque +1"),
        goal="swing the two-link arm's tip above the bar by torquing its middle joint"),
    # Table 1: 332 features per action, N(-20, I), sigma_r = sqrt(10).  BQL+PS refits after
    # every label while it holds at most 500, then after every (labels / 500)-th: a 12000-step
    # trial's history reaches 12000 labels, and a refit after every label would cost 29 x its
    # cost at 500 labels per label (docs/performance.md, "BQL+PS").  The unknown-accuracy
    # agent's lazy grid drops a point below 1e-9 of the largest weight (the other domains:
    # 1e-30): each surviving point costs about a known-accuracy step (d = 2656), 1e-30 keeps
    # 6 and 1e-9 3, and no threshold up to 1e-6 changed the greedy action in the trials
    # measured; at 1e-12 the acrobot's already differs in 1.5% of its steps
    # (docs/performance.md, "Lazy accuracy grid").  332 = 4 x 83: four
    # 1-D RBFs on each of the 82 observations (theta wrapped, periodic) and the tip-to-target
    # distance (octopus_inputs; ranges in envs/octopus.py), normalised to sum 1 (GUESS,
    # docs/octopus.md Sec. 11).  Fig. 2 caption: restart with a failure after 1500 steps.
    "octopus": DomainPreset(
        env_id="ktdfb/OctopusArm-v0", env_kwargs={}, n_actions=8,
        rbf_low=tuple(OCTOPUS_INPUT_LOW), rbf_high=tuple(OCTOPUS_INPUT_HIGH), rbf_centres=(4,),
        periodic=(True,) + (False,) * 82,
        agent=AgentConfig(prior_mean=-20.0, sigma_r=math.sqrt(10.0), bqlps_refit_labels=500, grid_prune=1e-9),
        rbf_inputs=octopus_inputs, episode_limit=1500,
        state_names=OCTOPUS_STATE_NAMES,
        action_names=("rotate CCW", "rotate CW", "dorsal base half", "transverse base half", "ventral base half",
                      "dorsal tip half", "transverse tip half", "ventral tip half"),
        goal="touch the target with the arm's tip by contracting its muscles (1500 steps, then a restart)"),
}
DOMAINS = tuple(PRESETS)
"""the built-in domains, in the paper's order"""
CLASSIC_DOMAINS = ("pendulum", "mountain-car", "acrobot")
"""the paper's three classic domains (the octopus, much larger, is run apart)"""


def fewer_is_better(domain: str) -> bool:
    """Whether a built-in domain's count is of failures (fewer is better), from its preset."""
    return PRESETS[domain].counts == "failures"


def resolve_preset(domain: str) -> DomainPreset:
    """The preset of ``domain``: a key of :data:`PRESETS`, or ``"package.module:name"``
    naming a :class:`DomainPreset` or a function of no arguments returning one (a user's
    Gymnasium task: ``docs/custom_domains.md``).  ValueError, naming the domain, if it is
    neither."""
    if not isinstance(domain, str):
        raise ValueError(f"domain must be a string, got {domain!r}")
    if domain in PRESETS:
        return PRESETS[domain]
    return _import_preset(domain)


def preset_named_by_data(named, *, domain: str | None = None, source: str = "the file") -> DomainPreset:
    """The preset of the domain that a file or a store names (``named``), which is data and
    is never imported: a built-in name is looked up in :data:`PRESETS`; a user's own
    domain (``package.module:name``) is resolved only when the caller names it itself as
    ``domain`` (from the command line, or in Python), and ``named`` must then be that
    same domain.  ValueError in one line otherwise, naming ``source``; nothing is
    imported or called before the check."""
    shown = _shown(named)
    if not isinstance(named, str):
        raise ValueError(f"{source} names the domain {shown}, which is not a domain name")
    if domain is not None:
        if domain != named:
            raise ValueError(f"{source} is of the domain {shown}, not of --domain {_shown(domain)}")
        return resolve_preset(domain)
    if named in PRESETS:
        return PRESETS[named]
    raise ValueError(f"{source} names the domain {shown}, which is not built in; a domain named by a file "
                     f"is never imported: if you trust {shown}, name it yourself with --domain (in Python, "
                     "domain=...)")


def _shown(value, limit: int = 80) -> str:
    """``value`` as an error message shows it: its repr, cut to ``limit`` characters."""
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def is_domain(domain) -> bool:
    """``domain`` names a preset (built in, or importable as module:name)."""
    try:
        resolve_preset(domain)
    except ValueError:
        return False
    return True


@functools.lru_cache(maxsize=32)
def _import_preset(domain: str) -> DomainPreset:
    import importlib

    module_name, sep, attr = domain.partition(":")
    if not sep or not module_name or not attr:
        raise ValueError(f"domain must be one of {', '.join(PRESETS)} or 'package.module:name' naming a "
                         f"DomainPreset, got {domain!r}")
    try:
        module = importlib.import_module(module_name)
    except ImportError as e:
        raise ValueError(f"domain {domain!r}: cannot import {module_name} ({e}); a module of your own must be "
                         "importable: put the folder that holds it on PYTHONPATH (PYTHONPATH=FOLDER ktdfb ...) or "
                         "install its package") from None
    try:
        obj = functools.reduce(getattr, attr.split("."), module)
    except AttributeError:
        raise ValueError(f"domain {domain!r}: {module_name} has no {attr}") from None
    preset = obj
    if callable(obj) and not isinstance(obj, DomainPreset):
        try:
            preset = obj()
        except TypeError as e:   # a function that needs arguments: not a preset factory
            raise ValueError(f"domain {domain!r} is not a DomainPreset nor a function of no arguments "
                             f"returning one ({e})") from None
    if not isinstance(preset, DomainPreset):
        raise ValueError(f"domain {domain!r} gives a {type(preset).__name__}, not a DomainPreset")
    check_preset(preset, f"domain {domain!r}")
    return preset


def check_preset(preset: DomainPreset, name: str = "the preset") -> None:
    """ValueError, one line naming the field, where a preset cannot work: ``counts`` is not
    'failures' or 'successes'; ``n_actions`` is not an int >= 2; the environment cannot be
    made, its action space is not ``Discrete(n_actions)`` or its observations are not a
    vector; the RBF fields (``rbf_low``, ``rbf_high``, ``rbf_centres``, ``periodic``) do
    not have one entry per state variable (per feature input with ``rbf_inputs``)."""
    import gymnasium as gym

    if preset.counts not in ("failures", "successes"):
        raise ValueError(f"{name}: counts must be 'failures' or 'successes', got {preset.counts!r}")
    if isinstance(preset.n_actions, bool) or not isinstance(preset.n_actions, int) or preset.n_actions < 2:
        raise ValueError(f"{name}: n_actions must be an int >= 2, got {preset.n_actions!r}")
    try:
        env = gym.make(preset.env_id, **dict(preset.env_kwargs))
    except Exception as e:   # a user's id or keywords: whatever Gymnasium raises, one line
        raise ValueError(f"{name}: env_id {preset.env_id!r} with env_kwargs {preset.env_kwargs!r} cannot be made "
                         f"({type(e).__name__}: {e})"[:400]) from None
    try:
        space, obs = env.action_space, env.observation_space
    finally:
        env.close()
    if not isinstance(space, gym.spaces.Discrete):
        raise ValueError(f"{name}: the environment's action space is {space}, not Discrete: ktdfb's agents choose "
                         "among n_actions discrete actions")
    if int(space.n) != preset.n_actions:
        raise ValueError(f"{name}: n_actions is {preset.n_actions} but the environment has Discrete({space.n})")
    shape = getattr(obs, "shape", None)
    if shape is None or len(shape) != 1:
        raise ValueError(f"{name}: the observations must be a vector (a Box of shape (k,)), got {obs}")
    for field, n in (("state_names", shape[0]), ("action_names", preset.n_actions)):
        names = getattr(preset, field)
        if names is not None and (len(names) != n or not all(isinstance(x, str) for x in names)):
            raise ValueError(f"{name}: {field} must be None or {n} strings, got {names!r}"[:300])
    if preset.goal is not None and not isinstance(preset.goal, str):
        raise ValueError(f"{name}: goal must be None or one line of text, got {preset.goal!r}"[:300])
    k = len(preset.rbf_low) if preset.rbf_inputs is not None else shape[0]
    want = {"rbf_low": k, "rbf_high": k, "periodic": k,
            "rbf_centres": 1 if preset.rbf_inputs is not None else k}
    for field, n in want.items():
        got = len(getattr(preset, field))
        if got != n:
            per = ("feature input: rbf_low's length" if preset.rbf_inputs is not None
                   else f"state variable: the observations have {shape[0]}")
            raise ValueError(f"{name}: {field} has {got} entries; it needs {n} (one per {per})"
                             if field != "rbf_centres" or preset.rbf_inputs is None
                             else f"{name}: rbf_centres must hold one count (the same for every input), got {got}")
