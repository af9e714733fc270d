"""The ``ktdfb`` command: run trials and reproduce the paper's Table 2 and Figures 2-3.

    ktdfb run DOMAIN AGENT [--steps N] [--trials N] [--rho-tp X] [--rho-tn Y] [--seed S]
              [--jobs J] [--store PATH] [--address tcp://HOST:PORT] [--json]
    ktdfb reproduce {table2,figure2,figure3,all,paper-scale,fewer-labels} --out DIR
              [--domains ...] [--trials N] [--quick] [--jobs J] [--store PATH] [--address A]
    ktdfb live DOMAIN [--agent A] [--host H [--allow-remote]] [--port P] [--store PATH]
              [--steps-per-second N] [--window W]
    ktdfb replay SESSION --store PATH
    ktdfb report --store PATH... --out DIR [--domains ...] [--results]
    ktdfb export --store PATH --out FILE.csv|FILE.parquet

Bad arguments give a one-line error and exit status 2 before any store is opened; a run
that fails (a store that refuses a trial, a cluster that does not answer, a port in use)
gives a one-line error and exit status 1; an interrupted sweep exits 130 and resumes from
its store.  What survives which fault: docs/faults.md.
"""

from __future__ import annotations

import argparse
import errno
import json
import math
import os
import pathlib
import sys
import time

from ._paths import REPORT_FILES, overlap, written_whole
from ..agents import AGENTS
from ..agents.queries import DEFAULT_QUERY, QUERY_RULES
from ..experiments.plan import reproduce_plan
from ..runs.evaluation import MAX_EPISODE_STEPS, MAX_EPISODES, MAX_FRAMES
from ..experiments.runner import MAX_STEPS
from ..domains.presets import CLASSIC_DOMAINS, DOMAINS
from ..runs.session import SEED_MAX

__all__ = ["main"]

# the choices come from the registries: the agents by name, the domain presets
AGENT_NAMES = tuple(AGENTS)


def _bad_argument(message: str) -> SystemExit:
    """A one-line error about an argument: printed, exit status 2 (a run that failed for
    another reason exits 1 with its message)."""
    print(f"ktdfb: error: {message}", file=sys.stderr, flush=True)
    e = SystemExit(f"ktdfb: error: {message}")
    e.code = 2
    return e


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2
        self.exit(2, f"{self.prog}: error: {message}\n")


def _bounded(cast, lo, hi, what):
    """An argparse type: ``cast(text)`` within [lo, hi] (None: unbounded)."""
    def parse(text):
        try:
            v = cast(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be {what}, got {text!r}") from None
        if cast is float and not math.isfinite(v):   # NaN passes every comparison below
            raise argparse.ArgumentTypeError(f"must be {what}, got {text!r}")
        if (lo is not None and v < lo) or (hi is not None and v > hi):
            if cast is int and lo is not None and lo > 0:   # a count: its floor or its documented limit
                rng = f"> {lo - 1}" if v < lo else f"at most {hi} (the documented limit: docs/faults.md)"
            else:
                rng = f"in [{lo}, {hi}]" if hi is not None else f">= {lo}"
            raise argparse.ArgumentTypeError(f"must be {rng}, got {v}")
        return v
    return parse


def _cores() -> int:
    try:
        return len(os.sched_getaffinity(0)) or 1
    except AttributeError:   # not Linux
        return os.cpu_count() or 1


# the documented limits of the commands' sizes (docs/faults.md, "Bounded resources"):
# each is far beyond any run the paper or a person needs, and checked before anything runs
MAX_TRIALS = 100_000
"""--trials: a sweep's plan is held in memory (45 MB for 100 000 pendulum trials, measured)"""
MAX_JOBS = _cores()
"""--jobs: at most one worker per core this process may use (each holds a copy of the
agent's state: 0.3 GB for the octopus' KTD+FB, 2 GB for its unknown-accuracy agent)"""


def _number(text: str) -> float:
    """An argparse type: a number, parsed only; the configuration it goes into checks its
    range (:func:`_config_error` names the option)."""
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number, got {text!r}") from None


def _integer(text: str) -> int:
    """An argparse type: an integer, parsed only (as :func:`_number`)."""
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer, got {text!r}") from None


_OPTIONS = ("rho_tp", "rho_tn", "seed", "steps", "variant", "window", "label_budget", "query")
"""configuration fields the commands take as options of the same name (``--rho-tp``)"""


def _config_error(e: ValueError) -> SystemExit:
    """A configuration's ValueError as a one-line argument error naming the option, where it
    names one of :data:`_OPTIONS` (``rho_tp must be ...`` -> ``argument --rho-tp: must be ...``)."""
    msg = str(e)
    name, _, rest = msg.partition(" ")
    if name in _OPTIONS:
        msg = f"argument --{name.replace('_', '-')}: {rest}"
    return _bad_argument(msg)


_positive = _bounded(int, 1, None, "a positive integer")
_trials = _bounded(int, 1, MAX_TRIALS, "a positive integer")
_jobs = _bounded(int, 1, MAX_JOBS, "a positive integer (at most this machine's cores)")
_steps = _bounded(int, 1, MAX_STEPS, "a positive integer")
_episodes = _bounded(int, 1, MAX_EPISODES, "a positive integer")
_episode_steps = _bounded(int, 1, MAX_EPISODE_STEPS, "a positive integer")
_frames = _bounded(int, 1, MAX_FRAMES, "a positive integer")
_seed = _bounded(int, 0, SEED_MAX, "a non-negative integer")
_port = _bounded(int, 1, 65535, "an integer port")
_sps = _bounded(float, 0.2, 60.0, "a number of steps per second")


def _domain(text: str) -> str:
    """An argparse type: a built-in domain, or ``package.module:name`` of a user's DomainPreset."""
    if text in DOMAINS:
        return text
    if ":" not in text:
        raise argparse.ArgumentTypeError(f"invalid choice: {text!r} (choose from {', '.join(DOMAINS)}, "
                                         "or package.module:name of a DomainPreset: docs/custom_domains.md)")
    from ..domains.presets import resolve_preset

    try:
        resolve_preset(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None
    return text


_EXAMPLES = {
    "run": """examples:
  ktdfb run pendulum ktd-fb --trials 10 --steps 2000 --json
  ktdfb run acrobot ktd-fb-unknown --rho-tp 0.8 --rho-tn 0.7 --store runs.sqlite
  ktdfb run ktdfb.domains.examples.cartpole:preset ktd-fb --trials 4 --save-agents agents/""",
    "reproduce": """examples:
  ktdfb reproduce all --quick --out results/quick
  ktdfb reproduce all --out results/full --store results/full/store.sqlite
  ktdfb reproduce table2 --domains octopus --trials 5 --out results/octopus --address tcp://scheduler:8786""",
    "live": """examples:
  ktdfb live pendulum
  ktdfb live acrobot --agent ktd-fb --rho-tp 0.9 --rho-tn 0.9 --steps-per-second 10
  ktdfb live ktdfb.domains.examples.cartpole:preset --max-steps 2000""",
    "report": """examples:
  ktdfb report --store results/full/store.sqlite --out results/partial
  ktdfb report --store machine1.sqlite machine2.sqlite trials.csv --out results/merged
  ktdfb report --store docs/results/records/*.csv --results --out results/committed   (the results page's files)""",
    "export": """examples:
  ktdfb export --store runs.sqlite --out trials.csv
  ktdfb export --store runs.sqlite --out trials.parquet""",
    "replay": """examples:
  ktdfb replay SESSION_ID --store ktdfb-live.sqlite""",
    "watch": """examples:
  ktdfb watch SESSION_ID --store ktdfb-live.sqlite --gif session.gif
  ktdfb watch agents/pendulum_ktd-fb_rho1.0-1.0_seed0_2000.npz --gif pendulum.gif --steps 500""",
    "evaluate": """examples:
  ktdfb evaluate SESSION_ID --store ktdfb-live.sqlite --episodes 20
  ktdfb evaluate agents/pendulum_ktd-fb_rho1.0-1.0_seed0_2000.npz --episodes 50 --json""",
    "compile": """examples:
  ktdfb compile                                  # every built-in domain and agent
  ktdfb compile --domains pendulum acrobot --agents ktd-fb bql-ps
  NUMBA_CACHE_DIR=/opt/ktdfb-cache ktdfb compile   # a cache that runs with the same NUMBA_CACHE_DIR load""",
}


def _parser():
    from .._version import __version__

    p = _Parser(prog="ktdfb", description="Bayesian RL from rewards and a trainer's feedback (KTD+FB).",
                epilog="Run 'ktdfb COMMAND --help' for a command's options and examples.")
    p.add_argument("--version", action="version", version=f"ktdfb {__version__}")
    sub = p.add_subparsers(dest="cmd", required=True, parser_class=_Parser, metavar="COMMAND")

    def command(name, help, parents=(), more=""):
        return sub.add_parser(name, parents=list(parents), help=help, description=help + more,
                              epilog=_EXAMPLES[name], formatter_class=argparse.RawDescriptionHelpFormatter)

    _sweep_commands(command)
    _live_command(command)
    _store_commands(command)
    _agent_commands(command)
    _compile_command(command)
    return p


def _compile_command(command):
    """``compile``: fill numba's cache before the first run."""
    c = command("compile", "compile the kernels of built-in domains and agents into numba's cache",
                more=" now, once per machine, instead of in the first run of each (e.g. while building a "
                     "container image or a cluster's workers); a kernel already cached is loaded, not compiled")
    c.add_argument("--domains", nargs="+", choices=DOMAINS, default=list(DOMAINS), metavar="DOMAIN",
                   help=f"{', '.join(DOMAINS)} (default: all)")
    c.add_argument("--agents", nargs="+", choices=AGENT_NAMES, default=list(AGENT_NAMES), metavar="AGENT",
                   help=f"{', '.join(AGENT_NAMES)} (default: all)")


def _sweep_commands(command):
    """``run`` and ``reproduce``: sweeps of trials, with the options they share."""
    common = _Parser(add_help=False)
    common.add_argument("--jobs", type=_jobs, default=None, help="local worker processes (default: all cores)")
    common.add_argument("--store", type=pathlib.Path, default=None, help="SQLite store of finished trials (resumable)")
    common.add_argument("--address", type=_address, default=None,
                        help="Dask scheduler tcp://HOST:PORT (needs ktdfb[cluster])")
    common.add_argument("--spill", type=pathlib.Path, default=None, metavar="DIR",
                        help="a folder (best on another file system) for the finished trials that the store "
                             "cannot take, e.g. on a full disk (default: beside the store)")
    common.add_argument("--quiet", action="store_true", help="no progress bar or progress lines")
    _budget_options(common)
    common.add_argument("--save-agents", type=pathlib.Path, default=None, metavar="DIR",
                        help="write each trial's final agent to DIR (for ktdfb watch / evaluate)")
    r = command("run", "run trials of one agent on one domain", [common])
    r.add_argument("domain", type=_domain, metavar="DOMAIN",
                   help=f"{', '.join(DOMAINS)}, or package.module:name of a DomainPreset")
    r.add_argument("agent", choices=AGENT_NAMES, metavar="AGENT", help=", ".join(AGENT_NAMES))
    r.add_argument("--steps", type=_integer, default=2000, help="steps per trial (default 2000)")
    r.add_argument("--trials", type=_trials, default=100, help="trials (seeds seed..seed+trials-1; default 100)")
    r.add_argument("--rho-tp", type=_number, default=1.0, help="trainer true-positive rate in [0, 1] (default 1)")
    r.add_argument("--rho-tn", type=_number, default=1.0, help="trainer true-negative rate in [0, 1] (default 1)")
    r.add_argument("--seed", type=_integer, default=0, help="first trial seed (default 0)")
    r.add_argument("--variant", default="", metavar="NAME",
                   help="a deviation variant of the domain's settings (ktdfb.experiments.variants; an unknown "
                        "name lists the domain's; default: the default settings)")
    r.add_argument("--json", action="store_true", help="print one JSON object as the last line")
    q = command("reproduce", "Table 2, Figure 2, Figure 3 with the paper's beside", [common])
    q.add_argument("what", choices=("table2", "figure2", "figure3", "all", "paper-scale", "fewer-labels"),
                   metavar="WHAT", help="table2, figure2, figure3 or all; paper-scale (the octopus at 2 RK4 "
                   "sub-steps, the paper's design: hours per trial set); fewer-labels (the label budgets of "
                   "docs/reproduction.md on --domains)")
    q.add_argument("--out", type=pathlib.Path, required=True, help="directory for table2.md, PNGs and CSVs")
    q.add_argument("--domains", nargs="+", choices=DOMAINS, default=list(CLASSIC_DOMAINS),
                   help="default: the three classic domains; add octopus for the fourth row (hours per trial set)")
    q.add_argument("--trials", type=_trials, default=None,
                   help="trials per setting (default: the paper's 100, octopus 40; --quick: 4)")
    q.add_argument("--quick", action="store_true", help="few trials and rhos: minutes, not hours")


def _live_command(command):
    """``live``: a person labels in the browser."""
    lv = command("live", "a person gives the feedback in the browser (needs ktdfb[live])",
                 more=". End a session with Ctrl-C (or SIGTERM) in this terminal, or with --max-steps N: either "
                      "way it is saved in --store, the page says why it ended, and the commands that watch, "
                      "evaluate and replay it are printed (on the page too)")
    lv.add_argument("domain", type=_domain, metavar="DOMAIN",
                    help=f"{', '.join(DOMAINS)}, or package.module:name of a DomainPreset")
    lv.add_argument("--agent", choices=AGENT_NAMES, default="ktd-fb-unknown",
                    help="the learner (default ktd-fb-unknown: it infers how reliable you are)")
    lv.add_argument("--host", default="127.0.0.1", help="bind address (default 127.0.0.1, this machine only)")
    lv.add_argument("--allow-remote", action="store_true",
                    help="allow a --host that other machines reach (the page is unencrypted HTTP)")
    lv.add_argument("--port", type=_port, default=8000, help="TCP port of the page (default 8000)")
    lv.add_argument("--store", type=pathlib.Path, default=pathlib.Path("ktdfb-live.sqlite"),
                    help="SQLite store for the session log and the trained agent (default ktdfb-live.sqlite)")
    lv.add_argument("--steps-per-second", type=_sps, default=5.0, help="initial speed in [0.2, 60] (default 5)")
    lv.add_argument("--window", type=_integer, default=10,
                    help="steps a label may come late and still reach its step's update (default 10)")
    lv.add_argument("--seed", type=_integer, default=0, help="session seed: environment, agent (default 0)")
    lv.add_argument("--rho-tp", type=_number, default=1.0,
                    help="true-positive rate the known-accuracy agent (--agent ktd-fb) assumes (default 1)")
    lv.add_argument("--rho-tn", type=_number, default=1.0,
                    help="true-negative rate the known-accuracy agent assumes (default 1)")
    lv.add_argument("--max-steps", type=_steps, default=None, help="end the session after N steps")
    _budget_options(lv)


def _store_commands(command):
    """``report``, ``export``, ``replay``: what a store holds."""
    rs = command("report", "Table 2 and Figures 2-3 from whatever trials a store holds "
                           "(a sweep still running, or one stopped part-way)")
    rs.add_argument("--store", type=pathlib.Path, nargs="+", required=True,
                    help="SQLite store(s) of finished trials, or their CSV exports (several: e.g. one "
                         "per machine; a trial stored in two counts once)")
    rs.add_argument("--out", type=pathlib.Path, required=True, help="directory for table2.md, PNGs and CSVs")
    rs.add_argument("--results", action="store_true",
                    help="write the files of the results page instead (docs/results: table2, figure2, figure3, "
                         "deviations, fewer labels), from every domain's records")
    rs.add_argument("--domains", nargs="+", choices=DOMAINS, default=None,
                    help="default: every domain with trials in the store")
    ex = command("export", "every trial of a store, every field, as CSV (or Parquet)")
    ex.add_argument("--store", type=pathlib.Path, required=True, help="SQLite store of finished trials")
    ex.add_argument("--out", type=pathlib.Path, required=True,
                    help="FILE.csv (readable again by ktdfb report --store) or FILE.parquet (needs pyarrow)")
    rp = command("replay", "re-run a logged live session and compare its final posterior")
    rp.add_argument("session", help="the session id (ktdfb live prints it)")
    rp.add_argument("--store", type=pathlib.Path, required=True, help="the live store that logged it")
    rp.add_argument("--save-agent", type=pathlib.Path, default=None, metavar="PATH",
                    help="write the replayed agent, covariances and all, to PATH (.npz) when it matches the "
                         "logged one bit for bit (a session whose posterior was too large to store keeps "
                         "its means only)")
    _domain_option(rp)


def _budget_options(p):
    p.add_argument("--label-budget", type=_number, default=1.0, metavar="B",
                   help="the share of steps the trainer is asked about, in (0, 1] (default 1: every step, the "
                        "paper's); for the agents that learn from feedback")
    p.add_argument("--query", default=DEFAULT_QUERY, metavar="RULE",
                   help=f"which steps to ask about under a budget: {', '.join(QUERY_RULES)} (default "
                        f"{DEFAULT_QUERY}: the label's expected information; docs/agents.md)")


def _domain_option(p):
    p.add_argument("--domain", type=_domain, default=None, metavar="MODULE:NAME",
                   help="a user's own domain that the session or file was made on: a domain named by a "
                        "file or store is never imported, so it must be named here (the file must name "
                        "the same); built-in domains need no --domain")


def _agent_commands(command):
    """``watch`` and ``evaluate``: a trained agent."""
    for name, what in (("watch", "write a GIF of a trained agent acting greedily (needs Pillow)"),
                       ("evaluate", "a trained agent's greedy performance over seeded episodes")):
        w = command(name, what)
        w.add_argument("source", metavar="AGENT",
                       help="a live session id (with --store) or an .npz written by --save-agents")
        w.add_argument("--store", type=pathlib.Path, default=None, help="the live store holding the session")
        w.add_argument("--seed", type=_seed, default=0, help="seed of the episodes' start states (default 0)")
        _domain_option(w)
        if name == "watch":
            w.add_argument("--gif", type=pathlib.Path, required=True, help="the GIF file to write")
            w.add_argument("--steps", type=_frames, default=300, help="frames: greedy steps (default 300)")
        else:
            w.add_argument("--episodes", type=_episodes, default=20, help="greedy episodes (default 20)")
            w.add_argument("--max-steps", type=_episode_steps, default=1000,
                           help="an episode's cut-off in steps (default 1000)")
            w.add_argument("--json", action="store_true", help="print one JSON object as the last line")


def _open_store(path, *, readonly=False):
    from ..experiments.store import Store, StoreError

    if path is None:
        return None
    try:
        return Store(path, readonly=readonly)
    except StoreError as e:
        raise SystemExit(f"ktdfb: error: {e}") from None


def _check_writable_dir(path: pathlib.Path):
    if path.exists() and not path.is_dir():
        raise _bad_argument(f"--out {path} exists and is not a directory")
    parent = path if path.exists() else path.parent
    if not os.access(parent if str(parent) else ".", os.W_OK):
        raise _bad_argument(f"--out {path} is not writable")


def _refuse_overlap(outputs: dict, inputs: dict) -> None:
    """A bad argument (exit 2) where an output would overwrite an input (:mod:`ktdfb.frontends._paths`)."""
    clash = overlap(outputs, inputs)
    if clash:
        raise _bad_argument(clash)


def _report_outputs(out) -> list:
    return [pathlib.Path(out) / name for name in REPORT_FILES]


def _check_store_path(path):
    """Validate --store before any work (the store's own check, without opening it)."""
    from ..experiments.store import StoreError, check_store_path

    if path is None:
        return
    try:
        check_store_path(path)
    except StoreError as e:
        raise _bad_argument(f"{e}") from None


def _split_address(text: str):
    """A scheduler address as a URL (HOST:PORT means tcp://HOST:PORT)."""
    import urllib.parse

    return urllib.parse.urlsplit(text if "://" in text else "tcp://" + text)


def _address(text: str) -> str:
    """An argparse type: a Dask scheduler address, [tcp|tls|ws|wss]://HOST:PORT or HOST:PORT."""
    url = _split_address(text)
    try:
        port = url.port
    except ValueError:
        port = None
    if url.scheme not in _DASK_SCHEMES or not url.hostname or port is None or url.path not in ("", "/"):
        raise argparse.ArgumentTypeError(f"must be a scheduler address such as tcp://HOST:8786, got {text!r}")
    return text


_DASK_SCHEMES = ("tcp", "tls", "ws", "wss")


def _connect(address: str):
    """A Dask client of the scheduler at ``address``, or a one-line error (exit 1) quickly
    when nothing answers there."""
    import socket

    try:
        from dask.distributed import Client
    except ImportError:
        raise SystemExit("ktdfb: error: --address needs the cluster extra: pip install 'ktdfb[cluster]'") from None
    url = _split_address(address)
    try:
        socket.create_connection((url.hostname, url.port), timeout=10).close()
    except OSError as e:
        raise SystemExit(f"ktdfb: error: --address {address}: no scheduler answers there "
                         f"({e.strerror or type(e).__name__})") from None
    # the client is made on a thread with a deadline of its own: a service that is not a
    # scheduler may answer with bytes that Dask reads as a huge frame (MemoryError), or
    # never answer, past the client's own timeout
    import threading

    made: dict = {}

    def make():
        try:
            made["client"] = Client(address, timeout=f"{CONNECT_TIMEOUT_S}s")
        except BaseException as e:   # anything a foreign service provokes: reported below
            made["error"] = e

    th = threading.Thread(target=make, name="ktdfb-connect", daemon=True)
    th.start()
    th.join(CONNECT_TIMEOUT_S + 5)
    if "client" in made:
        return made["client"]
    why = (f"{type(made['error']).__name__}: {made['error']}"[:200] if "error" in made
           else f"no answer within {CONNECT_TIMEOUT_S + 5} s")
    raise SystemExit(f"ktdfb: error: --address {address}: not a Dask scheduler, or it did not answer ({why})")


CONNECT_TIMEOUT_S = 20
"""seconds a scheduler has to answer ``--address``"""


def _sweep(cfgs, args) -> dict:
    """Run the configs (skipping stored ones): their domains resolved and the cluster reached
    before the store is opened (a bad argument creates no file), the store closed after.
    An interrupt (Ctrl-C, SIGTERM) stops the workers and says what is kept; trials the
    store refused are reported with the file that holds them (exit 1)."""
    from ..experiments.backends import run_sweep
    from ..experiments.store import StoreError

    try:
        cfgs = [c.validate() for c in cfgs]
    except ValueError as e:
        raise _bad_argument(f"{e}") from None
    if args.save_agents is not None and args.save_agents.exists() and not args.save_agents.is_dir():
        raise _bad_argument(f"--save-agents {args.save_agents} exists and is not a directory")
    if args.spill is not None and (args.store is None or not args.spill.is_dir()
                                   or not os.access(args.spill, os.W_OK)):
        raise _bad_argument(f"--spill {args.spill}: " + ("needs --store" if args.store is None
                                                         else "not a writable folder"))
    client = _connect(args.address) if args.address else None
    _say_if_compiling(args.quiet, {(c.domain, c.agent) for c in cfgs})
    store = _open_store(args.store)
    try:
        return run_sweep(cfgs, store=store, jobs=args.jobs, address=client, quiet=args.quiet,
                         save_agents=args.save_agents, spill=args.spill)
    except StoreError as e:   # UnsavedTrials too: the trials it names are in its side file
        raise SystemExit(f"ktdfb: error: {e}") from None
    except ValueError as e:   # a trial that cannot run (a user's trainer_policy that returns no action)
        raise SystemExit(f"ktdfb: error: a trial failed: {e}") from None
    except KeyboardInterrupt:
        kept = (f"the finished trials are in {args.store}: run the same command again to resume"
                if store is not None else "no --store was given, so nothing is kept")
        print(f"\nktdfb: interrupted; {kept}", file=sys.stderr, flush=True)
        raise SystemExit(130) from None
    finally:
        if store is not None:
            store.close()
        if client is not None:
            client.close()


def cmd_run(args) -> int:
    from ..experiments.runner import TrialConfig
    from ..runs.session import SessionConfig

    if args.seed + args.trials - 1 > SEED_MAX:
        raise _bad_argument(f"--seed {args.seed} with --trials {args.trials}: the last seed would "
                         f"pass 2**63 - 1")
    _check_store_path(args.store)
    try:       # each configuration checks itself as it is made
        cfgs = [TrialConfig(SessionConfig(args.domain, args.agent, args.rho_tp, args.rho_tn, args.seed + i,
                                          label_budget=args.label_budget, query=args.query),
                            args.steps, args.variant)
                for i in range(args.trials)]
    except ValueError as e:
        raise _config_error(e) from None
    t0 = time.time()
    res = _sweep(cfgs, args)
    overflowed = [c.seed for c in cfgs if res[c.key].get("overflow")]
    per = [res[c.key]["finished"] for c in cfgs if not res[c.key].get("overflow")]
    labels = [res[c.key].get("labels") for c in cfgs if not res[c.key].get("overflow")]
    labels_mean = sum(labels) / len(labels) if labels and None not in labels else None
    m = sum(per) / len(per) if per else float("nan")
    se = (math.sqrt(sum((x - m) ** 2 for x in per) / (len(per) - 1) / len(per)) if len(per) > 1 else float("nan"))
    from ..domains.presets import resolve_preset

    counts = resolve_preset(args.domain).counts      # what the domain counts, from its preset
    better = "fewer is better" if counts == "failures" else "more is better"
    variant = f" variant {args.variant!r}" if args.variant else ""
    if args.label_budget < 1.0:
        variant += (f" label budget {args.label_budget:g} ({args.query})"
                    + (f", {labels_mean:.1f} labels per trial" if labels_mean is not None else ""))
    spread = f"{m:.2f} +- {se:.2f} (s.e., {len(per)} trials)" if len(per) > 1 else f"{m:.2f} (1 trial)"
    goal = resolve_preset(args.domain).goal
    if goal and not args.json:
        print(f"{args.domain}: {goal}")
    print(f"{args.domain} {args.agent}{variant} rho=({args.rho_tp}, {args.rho_tn}): finished episodes ({counts}, "
          f"{better}) in {args.steps} steps: {spread}"
          + (f"; the posterior overflowed in {len(overflowed)} trial(s), left out (seeds "
             f"{', '.join(map(str, overflowed))})" if overflowed else ""))
    if args.json:   # strict JSON: one trial has no s.e., written null (NaN is not JSON)
        print(json.dumps({"domain": args.domain, "agent": args.agent, "steps": args.steps, "trials": args.trials,
                          "rho_tp": args.rho_tp, "rho_tn": args.rho_tn, "seed": args.seed,
                          "finished_mean": None if math.isnan(m) else m, "counts": counts, "variant": args.variant,
                          "label_budget": args.label_budget, "query": args.query if args.label_budget < 1 else "",
                          "labels_mean": labels_mean,
                          "finished_se": None if math.isnan(se) else se, "per_trial": per, "overflowed": overflowed,
                          "wall_s": round(time.time() - t0, 3)}, allow_nan=False))
    return 0


def cmd_reproduce(args) -> int:
    from ..experiments.report import write_report

    _check_writable_dir(args.out)
    _check_store_path(args.store)
    _refuse_overlap({"--out": _report_outputs(args.out)}, {"--store": args.store})
    if args.what in ("paper-scale", "fewer-labels"):
        return _reproduce_family(args)
    try:       # the plan's configurations check the label budget and rule
        cfgs, hz, trials, rhos = reproduce_plan(args.what, args.domains, args.trials, args.quick,
                                                label_budget=args.label_budget, query=args.query)
    except ValueError as e:
        raise _config_error(e) from None
    records, wall = _run_plan(cfgs, args)
    per = ", ".join(f"{d} {trials[d]}" for d in args.domains)
    head = (f"# Table 2 (reproduced)\n\n`ktdfb reproduce {args.what}"
            f"{f' --trials {args.trials}' if args.trials else ''}{' --quick' if args.quick else ''}"
            f" --domains {' '.join(args.domains)}`: {len(cfgs)} trials ({per} per setting), "
            f"{wall:.0f} s on this machine (the trials' own run times sum to "
            f"{sum(r['wall_s'] for r in records):.0f} s; a trial read back from the store costs nothing).\n\n")
    want_f2 = args.what in ("figure2", "all")
    want_f3 = args.what in ("figure3", "all")
    want_t2 = args.what in ("table2", "all")
    md, written, skipped = write_report(records, args.domains, args.out, head=head, table=want_t2,
                                        figure2_steps={d: hz[d]["figure2"] for d in args.domains} if want_f2 else None,
                                        figure3=(records, rhos) if want_f3 else None)
    if want_t2:
        print(md)
    if skipped:
        print(f"ktdfb: figures skipped: {skipped}", file=sys.stderr)
    print(f"wrote {', '.join(written)} to {args.out} ({wall:.0f} s)")
    return 0


def _run_plan(cfgs, args) -> tuple[list, float]:
    """A plan's trials through the sweep: (the records whose posterior did not overflow,
    the seconds it took); the overflowed ones are named in a note and left out."""
    t0 = time.time()
    done = list(_sweep(cfgs, args).values())     # all of the plan's settings (its label budget too)
    records, overflowed = [r for r in done if not r.get("overflow")], [r for r in done if r.get("overflow")]
    if overflowed:
        print(f"ktdfb: note: the posterior overflowed in {len(overflowed)} trial(s); they are left out",
              file=sys.stderr)
    return records, time.time() - t0


def _reproduce_family(args) -> int:
    """``reproduce paper-scale`` / ``fewer-labels``: the family's trials
    (:func:`ktdfb.experiments.plan.paper_scale_plan`, :func:`~ktdfb.experiments.plan.fewer_labels_plan`)
    into the store, and its tables into ``--out``: table2.md (and paper_scale.md) at the
    paper's scale, fewer_labels.md and .csv for the label budgets."""
    from ..experiments import fewer_labels, paper_scale
    from ..experiments.cells import AGENTS as ORDER
    from ..experiments.cells import LABELS, PAPER_SCALE, table2_cells
    from ..experiments.plan import PAPER_SCALE_VARIANT, fewer_labels_plan, paper_scale_plan
    from ..experiments.tables import table2_markdown

    if args.label_budget != 1.0:
        raise _bad_argument(f"--label-budget is part of the {args.what} family's design; leave it out")
    if args.what == "paper-scale":
        if args.domains != list(CLASSIC_DOMAINS) and args.domains != ["octopus"]:
            raise _bad_argument("paper-scale is the octopus: leave --domains out (or give octopus)")
        cfgs = paper_scale_plan(args.trials or (4 if args.quick else None))
    else:
        cfgs = fewer_labels_plan(args.domains, args.trials or (4 if args.quick else None))
    records, wall = _run_plan(cfgs, args)
    args.out.mkdir(parents=True, exist_ok=True)
    if args.what == "paper-scale":
        md, table_csv = table2_markdown(table2_cells(records, (PAPER_SCALE,)), (PAPER_SCALE,))
        outputs = {"table2.md": f"# Table 2 at the paper's scale (the octopus at 2 RK4 sub-steps)\n\n{md}",
                   "table2.csv": table_csv,
                   "paper_scale.md": paper_scale.markdown(paper_scale.agent_rows(records, ORDER, PAPER_SCALE_VARIANT),
                                                             LABELS)}
    else:
        cells = fewer_labels.cells(records)
        outputs = {"fewer_labels.md": fewer_labels.markdown(cells), "fewer_labels.csv": fewer_labels.csv_text(cells)}
    for name, text in outputs.items():
        with written_whole(args.out / name) as tmp:
            tmp.write_text(text, encoding="utf-8")
    print(next(iter(outputs.values())))
    print(f"wrote {', '.join(outputs)} to {args.out} ({len(cfgs)} trials, {wall:.0f} s)")
    return 0


def cmd_live(args) -> int:
    try:
        import uvicorn  # noqa: F401  (checked before anything is bound or written)

        from .live.server import LiveRunner, bind, is_loopback, latency_line, serve
    except ImportError as e:
        raise SystemExit(f"ktdfb: error: the live trainer needs the 'live' extra: pip install 'ktdfb[live]' "
                         f"({e})") from None
    from ..runs.session import SessionConfig

    _check_store_path(args.store)
    try:
        cfg = SessionConfig(args.domain, args.agent, args.rho_tp, args.rho_tn, args.seed, args.window,
                            label_budget=args.label_budget, query=args.query).validate()
    except ValueError as e:
        raise _config_error(e) from None
    try:
        loopback = is_loopback(args.host)
    except OSError as e:
        raise _bad_argument(str(e)) from None
    if not loopback:
        if not args.allow_remote:
            raise _bad_argument(f"--host {args.host} is reachable from other machines: the page is "
                             "plain HTTP and its session token travels in the URL; pass --allow-remote to serve "
                             "there anyway")
        print(f"ktdfb live: warning: serving on {args.host}, reachable from other machines: the page is not "
              "encrypted, and anyone who sees its URL (which holds the session token) can label",
              file=sys.stderr, flush=True)
    try:   # bound before the session exists: a port in use leaves no session in the store
        sock = bind(args.host, args.port)
    except OSError as e:   # not an address of this machine: a bad argument; in use, refused: a failed run
        if e.errno in (None, errno.EADDRNOTAVAIL):
            raise _bad_argument(e.strerror or str(e)) from None
        raise SystemExit(f"ktdfb: error: {e.strerror}") from None
    _say_if_compiling(pairs=((args.domain, args.agent),))
    store = _open_store(args.store)
    try:
        runner = LiveRunner(cfg, steps_per_second=args.steps_per_second, store=store, max_steps=args.max_steps)
        try:
            serve(runner, args.host, args.port, sock=sock)
        except KeyboardInterrupt:   # a signal before the server ran (or a second Ctrl-C)
            runner.stop_reason = runner.stop_reason or "Ctrl-C"
            runner.finish()
        finally:
            sock.close()
        print(f"session {runner.session_id} ended ({runner.stop_reason or 'the session stopped'}) after "
              f"{runner.session.t} steps: {runner.session.finished} finished episodes ({runner.session.preset.counts}); "
              f"{latency_line(runner)}; saved in {args.store}. Look at it with:\n  "
              + "\n  ".join(runner.commands() or []))
    finally:
        store.close()
    return 0


def cmd_report(args) -> int:
    """The reproduce outputs from the stored trials only (of one store or several):
    nothing is run, every cell says how many trials it has, a seed counts once per
    (agent, rho) (its longest stored trial; a shorter run of the same seed is its
    truncation; of equal length, the newest code's), and a trial counts only where it is
    at least as long as the horizon (Table 2: 2000 steps, Figure 3: 2000, Figure 2: 5000
    or the longest stored)."""
    from ..experiments.analysis import default_settings
    from ..experiments.report import report_stored
    from ..experiments.store import StoreError, read_records

    for path in args.store:
        if not path.is_file():
            raise _bad_argument(f"--store {path}: no such file")
    _check_writable_dir(args.out)
    inputs = {"--store": args.store}
    _refuse_overlap({"--out": _report_outputs(args.out)}, inputs)
    try:
        differing: list = []
        records = read_records(args.store, differing)
    except StoreError as e:
        raise SystemExit(f"ktdfb: error: {e}") from None
    stores = " ".join(str(p) for p in args.store)
    if args.results:
        return _report_results(args, records, differing)
    records, aside = default_settings(records)
    if aside:   # Table 2 and the figures are of the default settings: variants go to the results page
        print(f"ktdfb: note: {len(aside)} stored trial(s) of a deviation variant or whose posterior overflowed "
              "are left out", file=sys.stderr)
    domains = args.domains or [d for d in DOMAINS if any(r["config"]["domain"] == d for r in records)]
    records = [r for r in records if r["config"]["domain"] in domains]
    if not records:
        raise SystemExit(f"ktdfb: error: --store {stores} holds no trials of {', '.join(domains) or 'any domain'}")
    try:
        md, written, skipped, f2, note = report_stored(records, domains, args.out, differing,
                                                       command=f"ktdfb report --store {stores} --out {args.out}")
    except ValueError as e:
        raise SystemExit(f"ktdfb: error: --store {stores}: {e}") from None
    if note:
        print(f"ktdfb: note:{note}", file=sys.stderr)
    print(md)
    if skipped:
        print(f"ktdfb: figures skipped: {skipped}", file=sys.stderr)
    print(f"wrote {', '.join(written)} to {args.out} (Figure 2 horizon: "
          + ", ".join(f"{d} {f2[d]}" for d in domains) + ")")
    return 0


def _report_results(args, records, differing) -> int:
    """``ktdfb report --results``: the files of the results page from the records
    (:mod:`ktdfb.experiments.results`)."""
    from ..experiments.analysis import longest_trials
    from ..experiments.results import write_results

    if args.domains:
        raise _bad_argument("--domains cannot be combined with --results: the results hold every domain")
    try:
        records = longest_trials(records, differing)
    except ValueError as e:
        raise SystemExit(f"ktdfb: error: {e}") from None
    written, skipped, _ = write_results(records, args.out)
    if skipped:
        print(f"ktdfb: figures skipped: {skipped}", file=sys.stderr)
    print(f"wrote {', '.join(written)} ({len(records)} trials from records)")
    return 0


def cmd_export(args) -> int:
    """Write every trial of a store to CSV or Parquet (by --out's suffix); the store is only read."""
    from ..experiments.store import StoreError

    if not args.store.is_file():
        raise _bad_argument(f"--store {args.store}: no such file")
    suffix = args.out.suffix.lower()
    if suffix not in (".csv", ".parquet"):
        raise _bad_argument(f"--out {args.out}: must end in .csv or .parquet")
    if args.out.exists() and not args.out.is_file():
        raise _bad_argument(f"--out {args.out} exists and is not a file")
    parent = args.out.parent if str(args.out.parent) else pathlib.Path(".")
    if not parent.is_dir() or not os.access(parent, os.W_OK):
        raise _bad_argument(f"--out {args.out} is not writable (no directory {parent} to write in)")
    _refuse_overlap({"--out": args.out}, {"--store": args.store})
    store = _open_store(args.store, readonly=True)
    # written under a fresh name beside it and renamed into place: an export that fails
    # leaves no half file, and no file of that name is touched before
    try:
        with written_whole(args.out) as tmp:
            n = store.export_csv(tmp) if suffix == ".csv" else store.export_parquet(tmp)
    except (ImportError, StoreError) as e:
        raise SystemExit(f"ktdfb: error: {e}") from None
    except OSError as e:
        raise SystemExit(f"ktdfb: error: --out {args.out}: {e.strerror}") from None
    finally:
        store.close()
    print(f"wrote {n} trials to {args.out}")
    return 0


def cmd_replay(args) -> int:
    """Re-run a logged session and compare its final posterior; a session that did not
    finish (its process was killed) is replayed up to its last logged step, and says so."""
    import numpy as np

    from ..experiments.store import StoreError
    from ..runs.session import replay_session

    if not args.store.is_file():
        raise _bad_argument(f"no store at {args.store}")
    if args.save_agent is not None:
        _refuse_overlap({"--save-agent": args.save_agent}, {"--store": args.store})
        if args.save_agent.is_dir() or not args.save_agent.parent.is_dir():
            raise _bad_argument(f"--save-agent {args.save_agent} must be a file in a folder that exists")
    store = _open_store(args.store, readonly=True)
    try:
        try:
            rec = store.session(args.session)
        except StoreError as e:
            raise SystemExit(f"ktdfb: error: {e}") from None
    finally:
        store.close()
    unfinished = (rec["final"] is None and rec.get("final_digest") is None) or rec["steps"] is None
    last = max(rec["labels"], default=0)
    try:
        sess = replay_session(rec, domain=args.domain, steps=last if unfinished else None)
    except ValueError as e:
        raise SystemExit(f"ktdfb: error: session {args.session}: {e}") from None
    if unfinished:
        print(f"session {args.session} did not finish (no final posterior was logged: its process was "
              f"stopped): replayed its {sess.t} steps up to its last logged label, with {len(rec['labels'])} "
              f"labels, {sess.finished} finished episodes; nothing to compare it with")
        if args.save_agent is not None:
            print(f"ktdfb: not writing --save-agent {args.save_agent}: an unfinished session has no logged "
                  "agent to check the replay against", file=sys.stderr)
        return 0
    if rec.get("final_digest") is not None:      # the stored agent's posterior, by its digest
        same = sess.agent.posterior_digest() == rec["final_digest"]
    else:                                       # a store of before 0.10: the posterior's arrays
        mine = sess.posterior_arrays()
        same = set(mine) == set(rec["final"]) and all(np.array_equal(mine[k], rec["final"][k]) for k in mine)
    print(f"session {args.session}: replayed {sess.t} steps with {len(rec['labels'])} labels, "
          f"{sess.finished} finished episodes (logged {rec['finished']}); final posterior "
          f"{'identical bit for bit' if same else 'DIFFERS'}")
    if args.save_agent is not None:
        if not same:
            print(f"ktdfb: not writing --save-agent {args.save_agent}: the replayed agent is not the logged one",
                  file=sys.stderr)
        else:
            with written_whole(args.save_agent) as tmp:
                with open(tmp, "wb") as fh:
                    sess.agent.save(fh, domain=sess.config.domain)
            print(f"wrote the agent to {args.save_agent}")
    return 0 if same else 1


def _say_if_compiling(quiet=False, pairs=()):
    """Say so, and about how long it takes, before numba compiles the kernels (once; then
    they load from its cache)."""
    from ..runs.warmup import first_run_estimate, kernels_cached

    if not quiet and not kernels_cached():
        est = first_run_estimate(pairs)
        print(f"ktdfb: compiling kernels (first run only on this machine, then loaded from numba's cache): "
              f"about {est} s on 2 cores (one worker compiles while the others wait)", file=sys.stderr, flush=True)


def _trained(args):
    """(agent, domain) of watch / evaluate's AGENT argument."""
    from ..runs.evaluation import load_trained
    from ..experiments.store import StoreError

    if args.store is not None and not args.store.is_file():
        raise _bad_argument(f"--store {args.store}: no such file")
    store = _open_store(args.store, readonly=True) if args.store is not None else None
    try:
        return load_trained(args.source, store=store, seed=args.seed, domain=args.domain, greedy_only=True)
    except (ValueError, StoreError) as e:
        raise _bad_argument(str(e)) from None
    finally:
        if store is not None:
            store.close()


def cmd_watch(args) -> int:
    from ..runs.evaluation import watch

    if args.gif.suffix.lower() != ".gif":
        raise _bad_argument(f"--gif {args.gif}: must end in .gif")
    parent = args.gif.parent if str(args.gif.parent) else pathlib.Path(".")
    if not parent.is_dir():
        raise _bad_argument(f"--gif {args.gif}: no directory {parent} to write in")
    source = pathlib.Path(args.source) if args.store is None else None
    _refuse_overlap({"--gif": args.gif}, {"--store": args.store, "AGENT": source})
    agent, domain = _trained(args)
    try:
        with written_whole(args.gif) as tmp:
            n = watch(agent, domain, tmp, steps=args.steps, seed=args.seed)
    except ImportError as e:
        raise SystemExit(f"ktdfb: error: {e}") from None
    except OSError as e:
        raise SystemExit(f"ktdfb: error: --gif {args.gif}: {e.strerror}") from None
    print(f"wrote {n} frames of {domain} ({agent.name}, greedy) to {args.gif}")
    return 0


def cmd_evaluate(args) -> int:
    from ..runs.evaluation import evaluate

    agent, domain = _trained(args)
    ev = evaluate(agent, domain, episodes=args.episodes, seed=args.seed, max_steps=args.max_steps)
    print(ev.summary())
    if args.json:
        se = ev.se_length
        print(json.dumps({"domain": domain, "agent": agent.name, "episodes": ev.episodes, "seed": args.seed,
                          "max_steps": args.max_steps, "lengths": list(ev.lengths), "finished": list(ev.finished),
                          "mean_length": ev.mean_length, "se_length": None if math.isnan(se) else se},
                         allow_nan=False))
    return 0


def _sigterm_as_interrupt():
    """SIGTERM unwinds like Ctrl-C (the workers stopped, the store closed), where this is
    the main thread of the process; returns what puts the previous handler back."""
    import signal
    import threading

    def handler(signum, frame):
        raise KeyboardInterrupt(f"signal {signum}")

    if threading.current_thread() is not threading.main_thread():
        return lambda: None
    before = signal.signal(signal.SIGTERM, handler)
    return lambda: signal.signal(signal.SIGTERM, before)


def cmd_compile(args) -> int:
    """Each (domain, agent)'s kernels compiled (or loaded) in turn, as a sweep's worker does
    before its first trial (:func:`ktdfb.runs.warmup.compile_once`), one line per pair."""
    import time

    from ..runs.warmup import FIRST_RUN_S, compile_once

    pairs = [(d, a) for d in dict.fromkeys(args.domains) for a in dict.fromkeys(args.agents)]
    where = os.environ.get("NUMBA_CACHE_DIR") or "__pycache__ beside the package's modules"
    print(f"ktdfb compile: compiling or loading the kernels of {len(pairs)} (domain, agent) pairs into numba's "
          f"cache ({where}); on an empty cache a pair takes up to about the time given, later pairs less "
          "(they share kernels)", flush=True)
    t_all = time.perf_counter()
    for i, (domain, agent) in enumerate(pairs, 1):
        print(f"[{i}/{len(pairs)}] {domain} {agent} (up to about {FIRST_RUN_S[domain][agent]} s) ...", end=" ",
              flush=True)
        t0 = time.perf_counter()
        compile_once(domain, agent)
        print(f"{time.perf_counter() - t0:.1f} s", flush=True)
    print(f"ktdfb compile: done in {time.perf_counter() - t_all:.0f} s", flush=True)
    return 0


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    restore = _sigterm_as_interrupt()
    try:
        return _dispatch(args)
    except KeyboardInterrupt:
        # Ctrl-C or SIGTERM in any command that does not say more itself (a sweep says
        # what its store keeps): one line, and the exit status of an interrupted command
        print(f"\nktdfb {args.cmd}: interrupted", file=sys.stderr, flush=True)
        raise SystemExit(130) from None
    finally:
        restore()


def _dispatch(args) -> int:
    if args.cmd == "run":
        return cmd_run(args)
    if args.cmd == "live":
        return cmd_live(args)
    if args.cmd == "replay":
        return cmd_replay(args)
    if args.cmd == "report":
        return cmd_report(args)
    if args.cmd == "export":
        return cmd_export(args)
    if args.cmd == "watch":
        return cmd_watch(args)
    if args.cmd == "evaluate":
        return cmd_evaluate(args)
    if args.cmd == "compile":
        return cmd_compile(args)
    return cmd_reproduce(args)


if __name__ == "__main__":
    sys.exit(main())
