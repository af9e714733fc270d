"""Runner, store, backends and CLI: determinism, resumption, the Dask path, errors."""

import dataclasses
import json
import pathlib
import shutil
import signal
import sqlite3
import subprocess
import sys
import time

import numpy as np
import pytest

from ktdfb.frontends.cli import main
from ktdfb.experiments import Store, TrialConfig, run_trial
from ktdfb.experiments.analysis import curve, curve_stats, finished_at
from ktdfb.experiments.backends import run_sweep

SMALL = dict(steps=60)


@pytest.mark.parametrize("domain", ["pendulum", "mountain-car", "acrobot"])
@pytest.mark.parametrize("agent", ["ktd", "ktd-fb", "ktd-fb-unknown", "bql-ps"])
def test_smoke_each_domain_and_agent(domain, agent):
    rec = run_trial(TrialConfig.of(domain, agent, 0.9, 0.8, seed=1, steps=40))
    assert rec["finished"] == len(rec["episode_ends"]) and all(1 <= e <= 40 for e in rec["episode_ends"])


def test_trials_are_deterministic_and_seed_dependent():
    a = run_trial(TrialConfig.of("pendulum", "ktd-fb", seed=3, steps=300))
    b = run_trial(TrialConfig.of("pendulum", "ktd-fb", seed=3, steps=300))
    c = run_trial(TrialConfig.of("pendulum", "ktd-fb", seed=4, steps=300))
    assert a["episode_ends"] == b["episode_ends"] and a["key"] == b["key"]
    assert a["episode_ends"] != c["episode_ends"]
    # each record says the platform whose bits it has: this machine's, and not in the key
    from ktdfb.experiments.runner import numerics_platform

    assert a["platform"] == b["platform"] == numerics_platform() and "numpy " in a["platform"]
    assert a["platform"] not in a["key"]


def test_store_roundtrip_and_export(tmp_path):
    rec = run_trial(TrialConfig.of("pendulum", "ktd", seed=0, steps=200))
    # the trial's own CPU time: positive, and no more than its time on the clock
    assert 0 < rec["cpu_s"] <= rec["wall_s"] + 1e-3
    with Store(tmp_path / "s.sqlite") as st:
        st.put(rec)
        got = st.get(rec["key"])
        assert got["episode_ends"] == rec["episode_ends"] and got["config"] == rec["config"]
        assert got["cpu_s"] == rec["cpu_s"] and got["wall_s"] == rec["wall_s"]
        assert st.export_csv(tmp_path / "t.csv") == 1
    assert (tmp_path / "t.csv").read_text().splitlines()[0].startswith("domain,agent")


def test_store_keeps_forced_restarts_and_opens_an_older_store(tmp_path):
    import sqlite3

    def keyed(rec, **config):   # a record whose key names its configuration, as the store checks
        c = {**rec["config"], **config}
        key = {k: v for k, v in c.items() if k != "variant" or v} | {"code": "0.1.0+x"}
        return {**rec, "config": c, "key": json.dumps(key, sort_keys=True)}

    rec = keyed({"config": {"domain": "octopus", "agent": "ktd", "rho_tp": 1.0, "rho_tn": 1.0, "seed": 0,
                            "steps": 3000}, "finished": 1, "episode_ends": [40], "restarts": [1540, 3000],
                 "wall_s": 1.0, "counts": "successes", "version": "0.1.0"})
    k = rec["key"]
    with Store(tmp_path / "s.sqlite") as st:
        st.put(rec)
        assert st.get(k)["restarts"] == [1540, 3000]
    # a store from before the restarts column: opened, migrated, its rows read with []
    old = tmp_path / "old.sqlite"
    con = sqlite3.connect(old)
    con.execute("CREATE TABLE trials (key TEXT PRIMARY KEY, domain TEXT NOT NULL, agent TEXT NOT NULL, "
                "rho_tp REAL NOT NULL, rho_tn REAL NOT NULL, seed INTEGER NOT NULL, steps INTEGER NOT NULL, "
                "finished INTEGER NOT NULL, episode_ends TEXT NOT NULL, wall_s REAL NOT NULL, "
                "counts TEXT NOT NULL, version TEXT NOT NULL)")
    a = keyed({**rec, "config": {**rec["config"], "domain": "pendulum", "steps": 10}})["key"]
    con.execute("INSERT INTO trials VALUES (?, 'pendulum', 'ktd', 1, 1, 0, 10, 2, '[3, 9]', 0.1, 'failures', "
                "'0.1.0')", (a,))
    con.commit()
    con.close()
    with Store(old) as st:
        got = st.get(a)
        assert got["episode_ends"] == [3, 9] and got["restarts"] == [] and got["platform"] == ""
        st.put({**rec, "platform": "p"})
        assert st.get(k)["restarts"] == [1540, 3000] and st.get(k)["platform"] == "p"
    # a store from before the platform column (code 0.4.0): migrated too
    con = sqlite3.connect(old)
    con.execute("ALTER TABLE trials DROP COLUMN platform")
    con.commit()
    con.close()
    with Store(old) as st:
        assert st.get(a)["platform"] == "" and st.get(k)["restarts"] == [1540, 3000]
        k2 = keyed(rec, seed=2)
        st.put({**k2, "platform": "q"})
        assert st.get(k2["key"])["platform"] == "q"
    # a store from before the variant and overflow columns (code 0.6.0): its trials are the
    # default settings' and ran to their end
    con = sqlite3.connect(old)
    con.execute("ALTER TABLE trials DROP COLUMN variant")
    con.execute("ALTER TABLE trials DROP COLUMN overflow")
    con.execute("ALTER TABLE trials DROP COLUMN cpu_s")        # and before cpu_s (0.8.2): not measured
    con.commit()
    con.close()
    with Store(old, readonly=True) as st:      # read as it is (export, report): nothing migrated
        got = st.get(a)
        assert got["config"]["variant"] == "" and got["overflow"] == 0 and got["restarts"] == []
        assert got["cpu_s"] is None
    with Store(old) as st:
        got = st.get(a)
        assert got["config"]["variant"] == "" and got["overflow"] == 0 and got["episode_ends"] == [3, 9]
        k3 = keyed(rec, variant="control step of 5 RK4 sub-steps (2009 release: 25)")["key"]
        st.put({**keyed(rec, variant="control step of 5 RK4 sub-steps (2009 release: 25)"), "overflow": 2000,
                "cpu_s": 0.75})
        assert st.get(k3)["config"]["variant"].startswith("control step") and st.get(k3)["overflow"] == 2000
        assert st.get(k3)["cpu_s"] == 0.75 and st.get(a)["cpu_s"] is None


def test_variant_and_overflow_survive_the_store_and_its_export(tmp_path):
    from ktdfb.experiments.store import read_csv_export

    recs = [run_trial(TrialConfig.of("pendulum", "ktd", seed=0, steps=100, variant=v)) for v in ("", "UCB c = 8")]
    recs.append({**recs[1], "key": recs[1]["key"].replace('"seed": 0', '"seed": 5'),
                 "config": {**recs[1]["config"], "seed": 5}, "overflow": 100,
                 "finished": 0, "episode_ends": []})
    with Store(tmp_path / "s.sqlite") as st:
        for r in recs:
            st.put(r)
        got = {r["key"]: r for r in st.records()}
        assert st.export_csv(tmp_path / "s.csv") == 3
    assert [got[r["key"]] for r in recs] == recs
    assert sorted(read_csv_export(tmp_path / "s.csv"), key=lambda r: r["key"]) == sorted(recs, key=lambda r: r["key"])
    # an export row whose overflow comes before an episode it says ended is refused
    import csv

    with open(tmp_path / "s.csv", newline="") as f:
        reader = csv.DictReader(f)
        fields, rows = reader.fieldnames, list(reader)
    assert recs[1]["episode_ends"], "the check needs a trial that ended an episode"
    for row in rows:
        if row["variant"] and row["seed"] == "0":
            row["overflow"] = str(recs[1]["episode_ends"][0])
    bad = tmp_path / "bad.csv"
    with open(bad, "w", newline="") as f:
        w = csv.DictWriter(f, fields)
        w.writeheader()
        w.writerows(rows)
    with pytest.raises(Exception, match="overflow must be 0 or a step"):
        read_csv_export(bad)


def test_analysis_helpers():
    rec = {"episode_ends": [3, 7, 7, 10], "config": {}}
    assert finished_at(rec, 7) == 3 and finished_at(rec, 2) == 0
    assert curve(rec, 10).tolist() == [0, 0, 1, 1, 1, 1, 3, 3, 3, 4]
    # the streamed moments against the stacked curves' (numpy's two-pass mean and std)
    rng = np.random.default_rng(0)
    recs = [{"episode_ends": sorted(rng.choice(np.arange(1, 300), rng.integers(0, 60), replace=False).tolist())}
            for _ in range(7)]
    stacked = np.array([curve(r, 250) for r in recs])
    m, se = curve_stats(recs, 250)
    assert np.allclose(m, stacked.mean(axis=0), rtol=0, atol=1e-12)
    assert np.allclose(se, stacked.std(axis=0, ddof=1) / np.sqrt(7), rtol=1e-12, atol=1e-12)
    m1, se1 = curve_stats(recs[:1], 250)
    assert np.array_equal(m1, stacked[0]) and not se1.any()


def test_local_parallel_equals_serial(tmp_path):
    cfgs = [TrialConfig.of("pendulum", a, seed=s, **SMALL) for a in ("ktd", "ktd-fb") for s in range(2)]
    serial = run_sweep(cfgs, jobs=1, quiet=True)
    par = run_sweep(cfgs, jobs=2, quiet=True)
    assert {k: v["episode_ends"] for k, v in serial.items()} == {k: v["episode_ends"] for k, v in par.items()}


def test_killed_and_resumed_sweep_equals_uninterrupted(tmp_path):
    store = tmp_path / "sweep.sqlite"
    args = ["run", "pendulum", "ktd-fb", "--trials", "6", "--steps", "400", "--jobs", "1", "--quiet",
            "--store", str(store), "--json"]
    proc = subprocess.Popen([sys.executable, "-m", "ktdfb.frontends.cli", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.DEVNULL)
    # kill it (SIGKILL) once some but not all trials are stored
    deadline = time.time() + 300
    n = 0
    while time.time() < deadline:
        time.sleep(0.2)
        if store.exists():
            try:
                n = sqlite3.connect(store).execute("SELECT COUNT(*) FROM trials").fetchone()[0]
            except sqlite3.OperationalError:
                n = 0
            if n >= 2:
                break
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    partial = sqlite3.connect(store).execute("SELECT COUNT(*) FROM trials").fetchone()[0]
    assert 1 <= partial < 6
    out = subprocess.run([sys.executable, "-m", "ktdfb.frontends.cli", *args], capture_output=True, text=True, check=True)
    resumed = json.loads(out.stdout.strip().splitlines()[-1])
    fresh = subprocess.run([sys.executable, "-m", "ktdfb.frontends.cli", *args[:-3], "--json"], capture_output=True,
                           text=True, check=True)
    assert resumed["per_trial"] == json.loads(fresh.stdout.strip().splitlines()[-1])["per_trial"]
    with Store(store) as st:
        assert len(st.keys()) == 6


def test_dask_path_equals_local():
    distributed = pytest.importorskip("distributed")
    cfgs = [TrialConfig.of("mountain-car", "ktd-fb", seed=s, **SMALL) for s in range(3)]
    local = run_sweep(cfgs, jobs=1, quiet=True)
    with distributed.Client(processes=False, n_workers=1, threads_per_worker=2, dashboard_address=None) as client:
        remote = run_sweep(cfgs, address=client, quiet=True)
    assert {k: v["episode_ends"] for k, v in local.items()} == {k: v["episode_ends"] for k, v in remote.items()}


@pytest.mark.parametrize("argv,match", [
    (["run", "cartpole", "ktd"], "invalid choice"),
    (["run", "pendulum", "dqn"], "invalid choice"),
    (["run", "pendulum", "ktd", "--rho-tp", "1.5"], "argument --rho-tp: must be a number in [0, 1], got 1.5"),
    (["run", "pendulum", "ktd", "--steps", "0"], "argument --steps: must be a positive integer, got 0"),
    (["run", "pendulum", "ktd", "--seed", "-1"], "argument --seed: must be an integer in [0, 2**63 - 1]"),
    (["run", "pendulum", "ktd-fb", "--label-budget", "0"], "argument --label-budget: must be a number in (0, 1]"),
    (["run", "pendulum", "ktd-fb", "--label-budget", "0.5", "--query", "psychic"],
     "argument --query: must be one of active, uncertainty, early, random, got 'psychic'"),
    (["run", "pendulum", "ktd", "--label-budget", "0.5"], "agent 'ktd' takes no labels"),
    (["reproduce", "table2", "--quick", "--label-budget", "1.5", "--out", "/tmp/never"],
     "argument --label-budget: must be a number"),
    (["run", "pendulum", "ktd", "--store", "/nonexistent/dir/s.sqlite"], "not writable"),
])
def test_cli_bad_arguments(argv, match, capsys):
    with pytest.raises(SystemExit) as e:
        main(argv)
    code = e.value.code
    err = capsys.readouterr().err if isinstance(code, int) else str(code)
    assert code != 0 and match in err and len(err.strip().splitlines()) == 1


def test_bad_arguments_never_touch_an_existing_store(tmp_path):
    store = tmp_path / "keep.sqlite"
    main(["run", "pendulum", "ktd", "--trials", "1", "--steps", "50", "--jobs", "1", "--quiet", "--store", str(store)])
    before = store.read_bytes()
    with pytest.raises(SystemExit):
        main(["run", "pendulum", "ktd", "--rho-tn", "-1", "--store", str(store)])
    assert store.read_bytes() == before


def test_reproduce_quick_writes_table_and_figures(tmp_path):
    pytest.importorskip("matplotlib")
    out = tmp_path / "out"
    assert main(["reproduce", "all", "--quick", "--trials", "2", "--domains", "pendulum", "--jobs", "2",
                 "--quiet", "--out", str(out)]) == 0
    md = (out / "table2.md").read_text()
    assert "| pendulum | ktd-fb |" in md and "4.09" in md and "Welch" in md
    for f in ("table2.csv", "figure2.png", "figure2.csv", "figure3.png", "figure3.csv"):
        assert (out / f).stat().st_size > 0


def test_reproduce_plan_uses_each_domains_horizons_and_trials():
    from ktdfb.experiments.plan import FIG3_RHOS, reproduce_plan

    cfgs, hz, trials, rhos = reproduce_plan("all", ["pendulum", "octopus"])
    assert trials == {"pendulum": 100, "octopus": 40} and rhos == FIG3_RHOS
    by = {}
    for c in cfgs:
        by.setdefault((c.domain, c.agent, c.session.rho_tp), set()).add(c.steps)
    # Table 2 and Figure 2 share one run per seed at Figure 2's horizon
    assert by[("pendulum", "ktd", 1.0)] == {5000} and by[("octopus", "bql-ps", 1.0)] == {12000}
    # Figure 3: pendulum at 2000 steps reuses the 5000-step rho = 1 runs; octopus at 12000
    assert by[("pendulum", "ktd-fb", 0.3)] == {2000} and by[("octopus", "ktd-fb", 0.3)] == {12000}
    assert by[("pendulum", "ktd-fb", 1.0)] == {5000} and by[("octopus", "ktd-fb", 1.0)] == {12000}
    assert len(cfgs) == 4 * 100 + 10 * 100 + 4 * 40 + 10 * 40
    t2, hz2, _, _ = reproduce_plan("table2", ["octopus"], n_trials=3)
    assert {c.steps for c in t2} == {4000} and len(t2) == 4 * 3 and hz2["octopus"]["table2"] == 4000


def test_octopus_deviation_variants_change_their_guess_only():
    import numpy as np

    from ktdfb.domains.envs.octopus import OctopusArmEnv, octopus_heuristic, octopus_inputs
    from ktdfb.experiments.variants import find_variant, octopus_inputs_constant

    obs, _ = OctopusArmEnv().reset(seed=0)
    obs = obs + 0.3 * np.random.default_rng(0).normal(size=obs.shape)   # bent, away from the target
    x, y = octopus_inputs(obs), octopus_inputs_constant(obs)
    assert y[-1] == 0.0 != x[-1] and np.array_equal(x[:-1], y[:-1])
    for th in (3.0, 10.0):
        ref = find_variant("octopus", f"reference: heuristic, bend threshold {th:g}").trainer_policy()
        assert ref.keywords == {"threshold": th} and ref.func is octopus_heuristic
    assert find_variant("octopus", "").trainer_policy() is octopus_heuristic
    assert find_variant("octopus", "default (no process noise)") is find_variant("octopus", "")


def test_deviation_variants_are_valid_and_change_only_their_setting():
    from ktdfb.experiments.variants import VARIANTS
    from ktdfb.runs.session import Session, SessionConfig

    names = [(v.domain, v.name) for v in VARIANTS]
    assert len(set(names)) == len(names) and all(v.name for v in VARIANTS)
    assert sorted(v.domain for v in VARIANTS if v.default) == sorted({v.domain for v in VARIANTS})
    for v in VARIANTS:
        preset = v.preset()
        sess = Session(SessionConfig(v.domain, "ktd"), preset=preset, agent_overrides=v.agent_changes)
        # every agent setting is the preset's but those the variant changes
        want = {**dataclasses.asdict(preset.agent), **v.agent_changes}
        assert dataclasses.asdict(sess.agent.config) == want, v.name
        assert sess.env.unwrapped.spec is not None
        if v.reference is not None and "train" in v.reference and v.reference["train"]["steps"] > 5000:
            continue   # trains a reference for longer: the 5000-step one stands for it
        agent = v.agents[0] if v.agents else "ktd-fb"
        steps = 3 if agent == "ktd-fb-unknown" else 30   # the octopus' 36 posteriors: ~2 s a step at first
        rec = run_trial(TrialConfig.of(v.domain, agent, seed=0, steps=steps, variant=v.key_name))
        assert rec["finished"] >= 0 and rec["overflow"] == 0


def test_a_variant_trial_is_the_session_its_variant_describes_and_names_it_in_its_key():
    """Independent construction: the variant's preset and agent settings and its trainer,
    stepped by hand, give the runner's record; the default settings' key is the one stored
    trials have always had (no variant field)."""
    from ktdfb.experiments.variants import find_variant
    from ktdfb.runs.session import Session, SessionConfig
    from ktdfb.domains.trainers import SimulatedTrainer

    v = find_variant("acrobot", "reference: the first (103.4 steps)")
    rec = run_trial(TrialConfig.of("acrobot", "ktd-fb", seed=2, steps=600, variant=v.name))
    sess = Session(SessionConfig("acrobot", "ktd-fb", seed=2), preset=v.preset(), agent_overrides=v.agent_changes)
    trainer = SimulatedTrainer(v.trainer_policy(), 1.0, 1.0, seed=sess.trainer_seed)
    for _ in range(600):
        sess.step(trainer)
    assert rec["episode_ends"] == sess.episode_ends and rec["config"]["variant"] == v.name
    default = run_trial(TrialConfig.of("acrobot", "ktd-fb", seed=2, steps=600))
    assert json.loads(rec["key"])["variant"] == v.name and "variant" not in json.loads(default["key"])
    assert default["config"]["variant"] == "" and default["episode_ends"] != rec["episode_ends"]
    with pytest.raises(ValueError, match="variant must be one of .*book Euler integrator"):
        TrialConfig.of("acrobot", "ktd", variant="no such setting").validate()
    with pytest.raises(ValueError, match="window 0"):
        TrialConfig(SessionConfig("acrobot", "ktd", window=2)).validate()


def test_a_trial_whose_posterior_overflows_is_recorded_up_to_the_failing_step(monkeypatch):
    from ktdfb.runs.session import Session

    step = Session.step
    calls = {"n": 0}

    def failing(self, trainer=None):
        calls["n"] += 1
        if calls["n"] == 150:
            raise FloatingPointError("the posterior overflowed")
        return step(self, trainer)

    full = run_trial(TrialConfig.of("pendulum", "ktd", seed=0, steps=300))
    monkeypatch.setattr(Session, "step", failing)
    rec = run_trial(TrialConfig.of("pendulum", "ktd", seed=0, steps=300))
    assert rec["overflow"] == 150 and full["overflow"] == 0
    assert rec["episode_ends"] == [e for e in full["episode_ends"] if e < 150]


def test_store_key_changes_with_the_shipped_references(tmp_path, monkeypatch):
    from ktdfb._version import __version__
    from ktdfb.experiments import runner

    cfg = TrialConfig.of("pendulum", "ktd", seed=1, steps=10)
    assert json.loads(cfg.key)["code"].startswith(__version__ + "+")
    (tmp_path / "reference_x.npz").write_bytes(b"one")
    monkeypatch.setattr(runner, "_data_dir", lambda: tmp_path)
    runner.code_fingerprint.cache_clear()
    k1 = cfg.key
    (tmp_path / "reference_x.npz").write_bytes(b"two")
    runner.code_fingerprint.cache_clear()
    assert cfg.key != k1
    runner.code_fingerprint.cache_clear()


def test_report_reads_a_part_finished_store_and_counts_each_cell(tmp_path, capsys):
    pytest.importorskip("matplotlib")
    store = tmp_path / "part.sqlite"
    cfgs = ([TrialConfig.of("pendulum", a, 1.0, 1.0, s, 2000) for a in ("ktd", "ktd-fb") for s in range(2)]
            + [TrialConfig.of("pendulum", "ktd-fb", r, r, 0, 2000) for r in (0.0, 0.5)]
            + [TrialConfig.of("pendulum", "ktd", 1.0, 1.0, 9, 300)]      # too short for Table 2: left out
            + [TrialConfig.of("pendulum", "ktd-fb", 1.0, 1.0, 0, 2300)])  # seed 0 again, longer: counts once
    with Store(store) as st:
        recs = run_sweep(cfgs, store=st, jobs=1, quiet=True)
    before = store.read_bytes()
    out = tmp_path / "rep"
    assert main(["report", "--store", str(store), "--out", str(out)]) == 0
    assert store.read_bytes() == before                      # read only
    md = (out / "table2.md").read_text()
    # a longer run of a seed is that seed's trial continued: the same episodes up to 2000
    assert finished_at(recs[cfgs[-1].key], 2000) == finished_at(recs[cfgs[2].key], 2000)
    want = sum(finished_at(recs[c.key], 2000) for c in cfgs[2:4]) / 2
    assert f"| pendulum | ktd-fb | {want:.2f} +- " in md and "| pendulum | ktd | " in md
    assert md.count("| 2 | 4.09") == 1                                  # ktd-fb: 2 seeds, not 3
    assert "| pendulum | ktd | " in md and "| 2 | 104.70" in md        # 2 trials, not the short one
    assert "| pendulum | bql-ps | not run | 0 |" in md
    kept = sum(recs[c.key]["wall_s"] for c in cfgs if c is not cfgs[2])   # cfgs[2]: superseded by the 2300 steps
    assert f"own run times sum to {kept:.0f} s" in md
    rows = (out / "figure3.csv").read_text().splitlines()
    assert rows[0] == "domain,rho,mean,se,trials" and len(rows) == 4  # rho 0, 0.5, 1
    assert (out / "figure2.png").stat().st_size > 0
    with pytest.raises(SystemExit, match="no such file"):
        main(["report", "--store", str(tmp_path / "none.sqlite"), "--out", str(out)])
    with pytest.raises(SystemExit, match="holds no trials of acrobot"):
        main(["report", "--store", str(store), "--out", str(out), "--domains", "acrobot"])


def test_report_reads_several_stores_counting_each_trial_once(tmp_path):
    pytest.importorskip("matplotlib")
    cfgs = [TrialConfig.of("pendulum", "ktd", 1.0, 1.0, s, 2000) for s in range(3)]
    a, b = tmp_path / "a.sqlite", tmp_path / "b.sqlite"
    with Store(a) as st:
        recs = run_sweep(cfgs[:2], store=st, jobs=1, quiet=True)
    with Store(b) as st:
        recs |= run_sweep(cfgs[1:], store=st, jobs=1, quiet=True)      # seed 1 in both stores
    counts = [recs[c.key]["finished"] for c in cfgs]
    out = tmp_path / "rep"
    assert main(["report", "--store", str(a), str(b), "--out", str(out)]) == 0
    md = (out / "table2.md").read_text()
    assert f"| pendulum | ktd | {sum(counts) / 3:.2f} +- " in md and "| 3 | 104.70" in md
    # seed 2 also stored by older code with another count: the newest code's trial counts
    old = tmp_path / "old.sqlite"
    shutil.copy(b, old)
    with sqlite3.connect(old) as conn:
        conn.execute("""UPDATE trials SET key = replace(key, '"code": "', '"code": "old-'), version = '0.0.1',
                        finished = 1, episode_ends = '[5]' WHERE seed = 2""")
    assert main(["report", "--store", str(old), str(a), str(b), "--out", str(out)]) == 0
    assert f"| pendulum | ktd | {sum(counts) / 3:.2f} +- " in (out / "table2.md").read_text()
    # the same key with another record: not the same computation, so no table
    bad = tmp_path / "bad.sqlite"
    shutil.copy(b, bad)
    with sqlite3.connect(bad) as conn:
        conn.execute("UPDATE trials SET finished = 1, episode_ends = '[7]' WHERE seed = 1")
    with pytest.raises(SystemExit, match="hold different records for the same trial .*seed 1"):
        main(["report", "--store", str(a), str(bad), "--out", str(tmp_path / "rep2")])
    assert not (tmp_path / "rep2").exists()
    # ... unless it ran on another platform: then the first store's record is kept, and said
    with sqlite3.connect(bad) as conn:
        conn.execute("UPDATE trials SET platform = 'another machine' WHERE seed = 1")
    assert main(["report", "--store", str(a), str(bad), "--out", str(tmp_path / "rep2")]) == 0
    assert "1 stored trial(s) differ" in (tmp_path / "rep2" / "table2.md").read_text()
    assert main(["report", "--store", str(a), str(b), "--out", str(tmp_path / "rep3")]) == 0
    assert "differ" not in (tmp_path / "rep3" / "table2.md").read_text()
    with pytest.raises(SystemExit, match="none.sqlite: no such file"):
        main(["report", "--store", str(a), str(tmp_path / "none.sqlite"), "--out", str(out)])


def test_a_shorter_trial_must_be_the_longer_one_cut_at_its_length(tmp_path, capsys):
    """A seed stored at 300 and at 900 steps counts once, and only if the 300-step trial is
    the 900-step one's first 300 steps (the same code, on the same platform); report refuses
    a store where not.  Runs on two platforms may differ: the longest is kept, and said."""
    from ktdfb.experiments.analysis import longest_trials

    short, long = (run_trial(TrialConfig.of("pendulum", "ktd", 1.0, 1.0, 0, n)) for n in (300, 900))
    assert short["episode_ends"] and short["episode_ends"] == [e for e in long["episode_ends"] if e <= 300]
    assert longest_trials([short, long]) == [long] == longest_trials([long, short])
    bad = {**short, "episode_ends": short["episode_ends"][:-1]}
    with pytest.raises(ValueError, match=r"pendulum ktd rho=\(1.0, 1.0\) seed 0: its 300-step trial's episode_ends"
                                         r".* on the same platform"):
        longest_trials([long, bad])
    # the same mismatch between two platforms, or records that do not say theirs: kept, reported
    for there in ({**bad, "platform": bad["platform"] + " elsewhere"}, {**bad, "platform": ""}):
        differing = []
        assert longest_trials([there, long], differing) == [long] and differing == [(there, long)]
    assert longest_trials([short, long], differing := []) == [long] and differing == []
    # the same key twice (two exports of one trial): must be one record on one platform
    assert longest_trials([short, dict(short)]) == [short]
    with pytest.raises(ValueError, match="its 300-step trial's episode_ends are not those of its 300-step"):
        longest_trials([short, bad])
    assert longest_trials([short, there], differing := []) == [short] and differing == [(there, short)]
    # another code's shorter trial (another fingerprint in its key) is not compared
    other = {**bad, "key": bad["key"].replace('"code": "', '"code": "old-')}
    assert longest_trials([other, long]) == [long]
    store = tmp_path / "s.sqlite"
    with Store(store) as st:
        st.put(long)
        st.put({**bad, "finished": len(bad["episode_ends"])})
    with pytest.raises(SystemExit, match="s.sqlite: pendulum ktd .* not the same computation"):
        main(["report", "--store", str(store), "--out", str(tmp_path / "rep")])
    assert not (tmp_path / "rep").exists()
    with Store(store) as st:
        st.put({**bad, "finished": len(bad["episode_ends"]), "platform": "another machine"})
    capsys.readouterr()
    assert main(["report", "--store", str(store), "--out", str(tmp_path / "rep")]) == 0
    note = "1 stored trial(s) differ from another run of the same seed and code on another platform"
    assert note in capsys.readouterr().err and note in (tmp_path / "rep" / "table2.md").read_text()


def test_welch_has_no_test_for_a_single_trial():
    import math

    from scipy import stats

    from ktdfb.experiments.analysis import welch

    assert math.isnan(welch([1.0, 2.0, 3.0], [5.0]))           # one trial: no variance, no test
    a, b = [1.0, 2.5, 3.0, 4.2], [2.0, 5.0, 6.5]
    assert welch(a, b) == stats.ttest_ind(a, b, equal_var=False).pvalue
    assert welch([2.0, 2.0], [3.0, 3.0]) == 0.0 and welch([2.0, 2.0], [2.0, 2.0]) == 1.0


def test_export_gives_back_every_record_and_report_reads_it(tmp_path, capsys):
    pytest.importorskip("matplotlib")
    from ktdfb.experiments.store import StoreError, read_csv_export

    cfgs = [TrialConfig.of("pendulum", "ktd", 1.0, 1.0, s, 2000) for s in range(2)]
    cfgs += [TrialConfig.of("pendulum", "ktd-fb", r, r, 0, 2000) for r in (0.3, 1.0)]
    store, csv_path = tmp_path / "s.sqlite", tmp_path / "s.csv"
    with Store(store) as st:
        run_sweep(cfgs, store=st, jobs=1, quiet=True)
        want = st.records()
    before = store.read_bytes()
    assert main(["export", "--store", str(store), "--out", str(csv_path)]) == 0
    assert store.read_bytes() == before and "wrote 4 trials" in capsys.readouterr().out
    assert read_csv_export(csv_path) == want                      # every field, floats exactly
    a, b, both = tmp_path / "a", tmp_path / "b", tmp_path / "both"
    assert main(["report", "--store", str(store), "--out", str(a)]) == 0
    assert main(["report", "--store", str(csv_path), "--out", str(b)]) == 0
    assert main(["report", "--store", str(store), str(csv_path), "--out", str(both)]) == 0
    body = [(d / "table2.md").read_text().split("\n\n", 2)[2] for d in (a, b, both)]   # after the header
    assert body[0] == body[1] == body[2] and "| 2 | 104.70" in body[0]
    for name in ("table2.csv", "figure2.csv", "figure3.csv"):
        assert (a / name).read_text() == (b / name).read_text() == (both / name).read_text()
    # an edited record under a stored key: not the same computation as the store's
    import csv

    with open(csv_path, newline="") as f:
        rows = list(csv.reader(f))
    ends = rows[0].index("episode_ends")
    edited = [rows[0], rows[1][:ends] + [json.dumps([e + 1 for e in json.loads(rows[1][ends])])] + rows[1][ends + 1:]]
    bad = tmp_path / "bad.csv"
    with open(bad, "w", newline="") as f:
        csv.writer(f).writerows(edited)
    with pytest.raises(SystemExit, match="bad.csv and .*s.sqlite hold different records for the same trial"):
        main(["report", "--store", str(store), str(bad), "--out", str(tmp_path / "rep")])
    edited[1][6] = str(int(edited[1][6]) + 1)                     # finished no longer counts the ends
    with open(bad, "w", newline="") as f:
        csv.writer(f).writerows(edited)
    with pytest.raises(StoreError, match="bad.csv line 2: finished = "):
        read_csv_export(bad)
    # errors name the argument or the file, and write nothing
    for argv, msg in [(["--store", str(tmp_path / "none.sqlite"), "--out", str(tmp_path / "x.csv")], "no such file"),
                      (["--store", str(store), "--out", str(tmp_path / "x.txt")], "must end in .csv or .parquet"),
                      (["--store", str(store), "--out", str(tmp_path / "nodir" / "x.csv")], "not writable")]:
        with pytest.raises(SystemExit, match=msg):
            main(["export", *argv])
    assert not (tmp_path / "x.csv").exists() and not (tmp_path / "x.txt").exists()
    # an export from before the platform column (0.4.0): read, with platform ''
    with open(csv_path, newline="") as f:
        rows = list(csv.reader(f))
    col = rows[0].index("platform")
    no_platform = tmp_path / "no_platform.csv"
    with open(no_platform, "w", newline="") as f:
        csv.writer(f).writerows([r[:col] + r[col + 1:] for r in rows])
    assert read_csv_export(no_platform) == [{**r, "platform": ""} for r in want] and want[0]["platform"]
    # and from before cpu_s (0.8.2): read with cpu_s None (not measured)
    col = rows[0].index("cpu_s")
    no_cpu = tmp_path / "no_cpu.csv"
    with open(no_cpu, "w", newline="") as f:
        csv.writer(f).writerows([r[:col] + r[col + 1:] for r in rows])
    assert read_csv_export(no_cpu) == [{**r, "cpu_s": None} for r in want] and want[0]["cpu_s"] > 0
    old = tmp_path / "old.csv"
    old.write_text("domain,agent,rho_tp,rho_tn,seed,steps,finished,wall_s,counts,version,episode_ends\n")
    with pytest.raises(SystemExit, match="old.csv is not a trial export of this version .*restarts, key"):
        main(["report", "--store", str(old), "--out", str(tmp_path / "rep")])
    assert not (tmp_path / "rep").exists()


def test_run_json_is_strict_json_with_one_trial(capsys):
    def no_constants(name):   # NaN / Infinity: Python's json accepts them, JSON does not
        raise AssertionError(f"{name} in --json output")

    assert main(["run", "pendulum", "ktd", "--steps", "30", "--trials", "1", "--jobs", "1", "--quiet", "--json"]) == 0
    got = json.loads(capsys.readouterr().out.strip().splitlines()[-1], parse_constant=no_constants)
    assert got["finished_se"] is None and got["trials"] == 1 and len(got["per_trial"]) == 1


def test_welch_from_summaries_equals_welch_on_the_trials():
    import numpy as np

    from ktdfb.experiments.analysis import mean_se, welch, welch_from_stats

    rng = np.random.default_rng(0)
    x = rng.poisson(18.0, size=100).astype(float)
    y = rng.poisson(20.0, size=60).astype(float)
    assert welch_from_stats((*mean_se(x), 100), (*mean_se(y), 60)) == pytest.approx(welch(x, y), rel=1e-10)


def test_export_parquet_holds_every_field_or_says_what_to_install(tmp_path, monkeypatch):
    cfgs = [TrialConfig.of("pendulum", "ktd", 1.0, 1.0, s, 200) for s in range(2)]
    store = tmp_path / "s.sqlite"
    with Store(store) as st:
        run_sweep(cfgs, store=st, jobs=1, quiet=True)
        want = st.records()
    out = tmp_path / "t.parquet"
    monkeypatch.setitem(sys.modules, "pyarrow", None)         # as if not installed
    with pytest.raises(SystemExit, match="pip install pyarrow"):
        main(["export", "--store", str(store), "--out", str(out)])
    assert not out.exists() and not (tmp_path / "t.parquet.part").exists()
    monkeypatch.undo()
    pq = pytest.importorskip("pyarrow.parquet")
    assert main(["export", "--store", str(store), "--out", str(out)]) == 0
    got = pq.read_table(out).to_pylist()
    assert [(g["key"], g["seed"], g["episode_ends"], g["restarts"], g["wall_s"], g["cpu_s"], g["platform"])
            for g in got] == [(r["key"], r["config"]["seed"], r["episode_ends"], r["restarts"], r["wall_s"],
                               r["cpu_s"], r["platform"]) for r in want]


def test_the_deviation_runs_go_through_the_sweep_and_its_store(tmp_path, capsys):
    from ktdfb.experiments import deviations

    store = tmp_path / "dev.sqlite"
    argv = ["--store", str(store), "--trials", "2", "--jobs", "1", "--agents", "ktd", "--match", "pendulum UCB c = 8",
            "--quiet"]
    assert deviations.main(argv) == 0
    out = capsys.readouterr().out
    with Store(store) as st:
        recs = st.records()
    assert sorted(r["config"]["seed"] for r in recs) == [0, 1]
    assert {r["config"]["variant"] for r in recs} == {"UCB c = 8"} and {r["config"]["steps"] for r in recs} == {2000}
    m = sum(r["finished"] for r in recs) / 2
    assert f"| pendulum | UCB c = 8 | 2000 | - | {m:.2f} +- " in out
    before = store.read_bytes()
    assert deviations.main(argv) == 0                      # resumed: nothing left to run
    assert store.read_bytes() == before and capsys.readouterr().out == out
    with pytest.raises(SystemExit):
        deviations.main(["--store", str(store), "--match", "no such variant"])
    with pytest.raises(SystemExit) as e:
        deviations.main(["--store", str(tmp_path / "no" / "dir.sqlite"), "--match", "pendulum UCB c = 8"])
    assert e.value.code == 2 and "does not exist" in capsys.readouterr().err and not (tmp_path / "no").exists()


def test_a_reference_variant_runs_only_the_agents_that_read_labels():
    from ktdfb.experiments.deviations import variant_trials
    from ktdfb.experiments.variants import find_variant

    ref = find_variant("octopus", "reference: heuristic, bend threshold 10")
    env = find_variant("octopus", "control step of 2 RK4 sub-steps (2009 release: 25)")
    agents = ("ktd-fb", "ktd", "bql-ps", "ktd-fb-unknown")
    got = {(c.variant, c.agent) for c in variant_trials([ref, env], agents, trials=2)}
    assert got == {(ref.key_name, a) for a in agents if a != "ktd"} | {(env.key_name, a) for a in agents}


def test_a_variant_of_one_agents_setting_runs_only_that_agent():
    from ktdfb.experiments.deviations import variant_trials
    from ktdfb.experiments.variants import VARIANTS

    lazy = next(v for v in VARIANTS if "grid_prune" in v.agent_changes)
    assert lazy.agents == ("ktd-fb-unknown",) and lazy.agent_changes["grid_prune"] > 0
    agents = ("ktd-fb", "ktd", "bql-ps", "ktd-fb-unknown")
    assert {c.agent for c in variant_trials([lazy], agents, trials=2)} == {"ktd-fb-unknown"}
    TrialConfig.of("octopus", "ktd-fb-unknown", steps=10, variant=lazy.name).validate()
    for agent in ("ktd-fb", "ktd", "bql-ps"):
        with pytest.raises(ValueError, match=f"agent '{agent}' would run its default trial"):
            TrialConfig.of("octopus", agent, steps=10, variant=lazy.name).validate()


def test_run_takes_a_variant_and_refuses_an_unknown_one(capsys):
    assert main(["run", "pendulum", "ktd", "--variant", "UCB c = 8", "--steps", "60", "--trials", "2", "--jobs", "1",
                 "--quiet", "--json"]) == 0
    got = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    want = [run_trial(TrialConfig.of("pendulum", "ktd", seed=s, steps=60, variant="UCB c = 8"))["finished"]
            for s in range(2)]
    assert got["variant"] == "UCB c = 8" and got["per_trial"] == want and got["overflowed"] == []
    with pytest.raises(SystemExit) as e:
        main(["run", "pendulum", "ktd", "--variant", "UCB c = 9", "--steps", "60", "--trials", "1", "--quiet"])
    assert e.value.code == 2 and "argument --variant: must be one of" in capsys.readouterr().err


def test_a_sweep_starts_its_trials_round_by_round_so_a_cut_short_one_is_balanced():
    """Counted by hand: each round takes every cell's next seed (its stored trials count
    as rounds done), the costlier cell first within a round."""
    from ktdfb.experiments.backends import _order

    cheap = [TrialConfig.of("pendulum", "ktd", seed=s, steps=100) for s in range(3)]
    dear = [TrialConfig.of("pendulum", "ktd-fb-unknown", seed=s, steps=100) for s in range(3)]
    configs = cheap + dear
    order = _order(configs, configs, {})
    assert [(c.agent, c.seed) for c in order] == [(a, s) for s in range(3) for a in ("ktd-fb-unknown", "ktd")]
    # two KTD trials stored: the unknown-accuracy cell catches up before KTD's last seed
    done = {c.key: {} for c in cheap[:2]}
    todo = [c for c in configs if c.key not in done]
    order = _order(todo, configs, done)
    assert [(c.agent, c.seed) for c in order] == [("ktd-fb-unknown", 0), ("ktd-fb-unknown", 1),
                                                 ("ktd-fb-unknown", 2), ("ktd", 2)]


def test_the_cost_model_orders_the_classic_cells_as_their_recorded_cpu_times_do():
    """The oracle is measured time: the committed records' median ``cpu_s`` per default
    cell of the classic domains (rho 1, no variant, every label).  Wherever two cells'
    medians differ by more than a factor of 2, the costlier one costs more in the model
    too, so a sweep starts its longest trials first (with one factor per agent, BQL+PS
    at 2000 and 5000 steps fell below the unknown-accuracy agent).  The octopus' records
    are no such oracle: they span kernel versions (its 4000-step unknown-accuracy trials
    at 2 sub-steps took a median 424 s of CPU, its 12000-step ones 340 s)."""
    import statistics
    from collections import defaultdict

    from ktdfb.experiments.backends import _cost
    from ktdfb.experiments.store import read_csv_export

    cpu = defaultdict(list)
    for path in sorted((pathlib.Path(__file__).resolve().parents[1] / "docs" / "results" / "records").glob("*.csv")):
        for r in read_csv_export(path):
            c = r["config"]
            if (r.get("cpu_s") is not None and c["domain"] != "octopus" and c["rho_tp"] == c["rho_tn"] == 1.0
                    and not c["variant"] and c["label_budget"] == 1.0):
                cpu[(c["domain"], c["agent"], c["steps"])].append(r["cpu_s"])
    cells = {k: (statistics.median(v), _cost(TrialConfig.of(k[0], k[1], steps=k[2]))) for k, v in cpu.items()}
    assert len(cells) >= 10 and {a for _, a, _ in cells} == {"ktd", "ktd-fb", "ktd-fb-unknown", "bql-ps"}
    wrong = [(a, b) for a, (ta, ca) in cells.items() for b, (tb, cb) in cells.items() if ta > 2 * tb and ca <= cb]
    assert not wrong

_TRIAL_STATES = """
import hashlib, numpy as np
from threadpoolctl import threadpool_limits
from ktdfb.experiments.runner import TrialConfig
from ktdfb.domains.references import reference_policy
from ktdfb.runs.session import Session
from ktdfb.domains.trainers import SimulatedTrainer
with threadpool_limits(limits=1, user_api="blas"):
    for dom, steps in (("pendulum", 300), ("mountain-car", 300), ("acrobot", 300), ("octopus", 30)):
        for agent in ("ktd-fb", "ktd-fb-unknown", "bql-ps", "ktd"):
            sess = Session(TrialConfig.of(dom, agent, 0.8, 0.8, 0, steps).session)
            trainer = SimulatedTrainer(reference_policy(dom), 0.8, 0.8, seed=sess.trainer_seed)
            for _ in range(steps):
                sess.step(trainer if sess.agent.uses_feedback else None)
            h = hashlib.sha1()
            for _, v in sorted(sess.agent._arrays().items()):
                h.update(np.ascontiguousarray(np.asarray(v)).tobytes())
            print(dom, agent, h.hexdigest())
"""


@pytest.mark.slow
def test_trials_end_in_the_same_state_compiled_or_loaded_from_the_cache(tmp_path):
    """Every agent on every domain, a short trial under a fallible trainer: the agent's
    whole state, bit for bit, in a process that compiles every kernel (an empty numba
    cache) and in one that loads them (about ten minutes: a full compilation)."""
    import os
    import pathlib

    import ktdfb

    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache"),
           "PYTHONPATH": str(pathlib.Path(ktdfb.__file__).resolve().parents[1])}
    fresh, cached = [subprocess.run([sys.executable, "-c", _TRIAL_STATES], env=env, capture_output=True, text=True,
                                    check=True, timeout=3000).stdout for _ in range(2)]
    assert len(fresh.splitlines()) == 16 and fresh == cached


def test_the_family_plans_are_the_designs_of_the_committed_records():
    """``reproduce fewer-labels`` plans exactly the cells of the committed label-budget
    records (their domains, agents, accuracies, budgets, rules, seeds and lengths), and
    ``reproduce paper-scale`` the paper's design at the 2-sub-step variant."""
    import csv

    from ktdfb.experiments.plan import FAMILIES, PAPER_SCALE_VARIANT, fewer_labels_plan, paper_scale_plan

    records = pathlib.Path(__file__).resolve().parents[1] / "docs" / "results" / "records"
    stored = set()
    for path in records.glob("*_fewer_labels.csv"):
        for r in csv.DictReader(open(path, newline="", encoding="utf-8")):
            if float(r["label_budget"]) < 1.0 or r["agent"] == "ktd-fb":
                stored.add((r["domain"], r["agent"], float(r["rho_tp"]), float(r["rho_tn"]), int(r["seed"]),
                            int(r["steps"]), float(r["label_budget"]), r["query"]))
    planned = {(c.domain, c.agent, c.session.rho_tp, c.session.rho_tn, c.seed, c.steps, c.fields()["label_budget"],
                c.fields()["query"]) for c in fewer_labels_plan(("pendulum", "mountain-car", "acrobot", "octopus"))}
    assert planned == stored
    plan = paper_scale_plan()
    assert {c.variant for c in plan} == {PAPER_SCALE_VARIANT}
    by = {}
    for c in plan:
        by.setdefault((c.agent, c.session.rho_tp, c.steps), []).append(c.seed)
    assert {k: sorted(v) for k, v in by.items()} == {
        **{(a, 1.0, 12000): list(range(40)) for a in ("ktd-fb", "ktd-fb-unknown", "ktd", "bql-ps")},
        **{("ktd-fb", r, 12000): list(range(40)) for r in (0.5, 0.6, 0.7, 0.8, 0.9)},
        ("ktd-fb", 0.0, 4000): list(range(10))}
    from ktdfb.frontends.cli import _parser

    parser = _parser()
    for _, command, _ in FAMILIES:       # every family's command is one the CLI takes
        words = command.split()
        if words[0] == "ktdfb":
            parser.parse_args(words[1:])


def test_reproduce_fewer_labels_runs_its_cells_and_writes_their_table(tmp_path):
    out = tmp_path / "out"
    assert main(["reproduce", "fewer-labels", "--domains", "mountain-car", "--trials", "1", "--jobs", "1",
                 "--quiet", "--out", str(out), "--store", str(tmp_path / "s.sqlite")]) == 0
    text = (out / "fewer_labels.md").read_text()
    assert "| mountain-car | KTD+FB | 1, 1 | 0.02 |" in text and "KTD+FB (unknown rho)" in text
    import csv

    rows = list(csv.DictReader(open(out / "fewer_labels.csv", newline="", encoding="utf-8")))
    assert len(rows) == 2 * (5 * 2 + 1) + 3 * 2   # KTD+FB: per rho 5 budgets x 2 rules and B = 1; unknown: 3 x 2


def test_reproduce_paper_scale_runs_its_plan_and_writes_its_tables(tmp_path, monkeypatch):
    """The command's path from plan to files, on a plan cut to two short KTD trials (the real
    plan is checked against the paper's design above)."""
    from ktdfb.experiments import plan

    short = [TrialConfig.of("octopus", "ktd", 1.0, 1.0, s, 30, variant=plan.PAPER_SCALE_VARIANT) for s in (0, 1)]
    monkeypatch.setattr(plan, "paper_scale_plan", lambda n_trials=None: short)
    out = tmp_path / "out"
    assert main(["reproduce", "paper-scale", "--jobs", "1", "--quiet", "--out", str(out),
                 "--store", str(tmp_path / "s.sqlite")]) == 0
    assert {p.name for p in out.iterdir()} == {"table2.md", "table2.csv", "paper_scale.md"}
    assert "octopus (2 sub-steps)" in (out / "table2.md").read_text()
    with Store(tmp_path / "s.sqlite") as store:
        assert {r["config"]["variant"] for r in store.records()} == {plan.PAPER_SCALE_VARIANT}


def test_reproduce_family_arguments_are_checked(tmp_path, capsys):
    for argv, text in ((["paper-scale", "--domains", "pendulum"], "paper-scale is the octopus"),
                       (["fewer-labels", "--label-budget", "0.1"], "part of the fewer-labels family's design")):
        with pytest.raises(SystemExit) as e:
            main(["reproduce", *argv, "--out", str(tmp_path / "o"), "--store", str(tmp_path / "s.sqlite")])
        assert e.value.code == 2 and text in capsys.readouterr().err
    assert not (tmp_path / "o").exists() and not (tmp_path / "s.sqlite").exists()


def test_a_sweeps_eta_is_measured_from_its_first_steps_not_from_the_compilation(monkeypatch):
    # the first run compiles for a minute before any step: an ETA from the start would
    # read hours; measured from the first progress it reads the trials' own rate
    import io

    from ktdfb.experiments import backends

    clock = [1000.0]
    monkeypatch.setattr(backends.time, "time", lambda: clock[0])

    todo = [TrialConfig.of("pendulum", "ktd", seed=s, steps=100) for s in range(2)]
    out = io.StringIO()
    progress = backends.Progress(todo, file=out)
    clock[0] += 60.0                 # compiling: no step
    progress.advance(todo[0].key, 10)
    clock[0] += 10.0                 # 90 more steps in 10 s: 9 steps/s, 100 steps left
    progress.trial_done(todo[0])
    assert out.getvalue().strip().splitlines()[-1].endswith(
        "trials 1/2 finished, steps 100/200 (50%), elapsed 70 s, eta 11 s")


def test_the_time_left_weighs_each_trials_steps_by_the_cost_model(monkeypatch):
    """Counted by hand: a BQL+PS trial that refits after every label costs in proportion to
    its steps squared, so its first half is a quarter of its work; a KTD trial's steps
    cost alike.  A rate per step would say 10 s left for the BQL+PS trial at its half."""
    import io

    from ktdfb.experiments import backends

    clock = [1000.0]
    monkeypatch.setattr(backends.time, "time", lambda: clock[0])
    bql = TrialConfig.of("pendulum", "bql-ps", steps=100)
    out = io.StringIO()
    progress = backends.Progress([bql], file=out)
    progress.advance(bql.key, 1)
    clock[0] += 10.0                 # steps 1-50: (50^2 - 1) / 100^2 of the work in 10 s
    progress.advance(bql.key, 50)
    progress._line()
    left = 10.0 / (50 ** 2 - 1) * (100 ** 2 - 50 ** 2)
    assert out.getvalue().strip().endswith(f"eta {left:.0f} s") and f"{left:.0f}" == "30"
    # two trials of different agents: each one's steps weigh by its agent
    ktd, fb = TrialConfig.of("pendulum", "ktd", steps=100), TrialConfig.of("pendulum", "ktd-fb", steps=100)
    out = io.StringIO()
    progress = backends.Progress([fb, ktd], file=out)
    progress.advance(fb.key, 1)
    clock[0] += 10.0                 # KTD+FB's 99 more steps: 99 x 1.5 units in 10 s, 100 units left
    progress.trial_done(fb)
    assert out.getvalue().strip().endswith(f"eta {10.0 / (99 * 1.5) * 100:.0f} s")
