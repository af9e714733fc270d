"""The committed results (docs/results, docs/reproduction.md) are what ``make results``
writes from the committed records, and its pooling counts each seed once."""

import csv
import io
import json
import math
import pathlib
import shutil
import subprocess

import numpy as np
import pytest

from ktdfb.frontends.cli import main
from ktdfb.experiments import cells, tables, verdicts
from ktdfb.experiments.analysis import _truncation_mismatch, longest_trials, mean_se, welch
from ktdfb.experiments.store import read_csv_export

ROOT = pathlib.Path(__file__).resolve().parents[1]
RESULTS = ROOT / "docs" / "results"
PAGE = ROOT / "docs" / "reproduction.md"


def _trial(domain, agent, seed, ends, *, steps=2000, variant="", overflow=0):
    return {"config": {"domain": domain, "agent": agent, "rho_tp": 1.0, "rho_tn": 1.0, "seed": seed, "steps": steps,
                       "variant": variant}, "episode_ends": ends, "finished": len(ends), "overflow": overflow}


def test_deviation_rows_come_from_the_variants_trials_and_the_default_row_from_the_default_trials():
    """Counted by hand: a variant's row is its records, a trial that overflowed before the
    horizon is left out and said, and the default row holds the default trials of the
    agents the domain's variants ran."""
    name = "start at rest"
    recs = [_trial("acrobot", "ktd", 5, [10, 20, 30], variant=name),
            _trial("acrobot", "ktd", 6, [10], variant=name),
            _trial("acrobot", "ktd", 7, [10, 20], variant=name, overflow=1500),      # left out
            _trial("acrobot", "ktd", 8, [10, 20], variant=name, overflow=2500),      # valid to 2000
            _trial("acrobot", "ktd", 0, [1, 2, 3, 4]), _trial("acrobot", "ktd", 1, [1, 2]),
            _trial("acrobot", "bql-ps", 0, [1])]     # no variant of BQL+PS ran: not in the default row
    rows = {(d, v): by for d, v, t, by in cells.deviations(recs)}
    cell, note = rows["acrobot", name]["ktd"]
    assert cell.stats == pytest.approx((*mean_se([3, 1, 2]), 3))
    assert note == "1 of 4 overflowed" and cell.sources == ["records 5-6 8"]
    default = rows["acrobot", "default (RK4, Gymnasium start)"]
    assert set(default) == {"ktd"} and default["ktd"][0].stats == pytest.approx((*mean_se([4, 2]), 2))
    assert default["ktd"][1] == ""
    assert ("pendulum", "UCB c = 8") not in rows     # nothing ran


def test_deviation_p_values_are_welch_against_the_paper_and_the_rows_ktd_fb():
    """The CSV's p columns against scipy's Welch test on the trials themselves, and on the
    paper's Table 2 cell written out here by hand (5.55 +- 0.43 over 40 trials)."""
    from scipy import stats

    name = "control step of 2 RK4 sub-steps (2009 release: 25)"
    fb = {0: [5, 9, 12], 1: [7, 8], 2: [3, 5, 6, 8, 11], 3: [4]}
    bq = {0: [1, 2, 3, 4, 5, 6], 1: [2, 4, 6, 8], 2: [3]}
    recs = [_trial("octopus", "ktd-fb", s, e, steps=4000, variant=name) for s, e in fb.items()]
    recs += [_trial("octopus", "bql-ps", s, e, steps=4000, variant=name) for s, e in bq.items()]
    devs = [row for row in cells.deviations(recs) if row[1] == name]
    md, text = tables.deviations_markdown(devs)
    rows = {r["agent"]: r for r in csv.DictReader(io.StringIO(text))}
    a, b = [len(e) for e in fb.values()], [len(e) for e in bq.values()]
    assert float(rows["bql-ps"]["p_vs_ktd_fb"]) == pytest.approx(stats.ttest_ind(a, b, equal_var=False).pvalue, rel=1e-12)
    paper = stats.ttest_ind_from_stats(sum(a) / 4, stats.tstd(a), 4, 5.55, 0.43 * math.sqrt(40), 40, equal_var=False)
    assert float(rows["ktd-fb"]["p_vs_paper"]) == pytest.approx(paper.pvalue, rel=1e-12)
    assert math.isnan(float(rows["ktd-fb"]["p_vs_ktd_fb"])) and math.isnan(float(rows["bql-ps"]["p_vs_paper"]))
    line = next(x for x in md.splitlines() if name in x)
    assert f"| {paper.pvalue:.2g}; -; - | -; -; {float(rows['bql-ps']['p_vs_ktd_fb']):.2g} |" in line


def test_seed_ranges_are_written_as_runs():
    assert cells.seeds_text([]) == "" and cells.seeds_text([3]) == "3"
    assert cells.seeds_text([5, 0, 1, 2]) == "0-2 5"
    assert cells.seeds_text([*range(30), *range(70, 100)]) == "0-29 70-99"


def _cell(values):
    return cells.Cell(*mean_se(values), len(values))


def test_a_claim_fails_in_the_domain_where_it_fails():
    table = {(d, a): cells.Cell(math.nan, math.nan, 0) for d in cells.DOMAINS for a in cells.AGENTS}
    fb, bql = [20.0, 21.0, 22.0, 20.5], [18.0, 18.5, 17.0, 18.2]
    table["acrobot", "ktd-fb"], table["acrobot", "bql-ps"] = _cell(fb), _cell(bql)
    verdict, evidence = verdicts._beats(table, "bql-ps")
    assert verdict == "held where measured" and f"p = {welch(fb, bql):.2g}" in evidence
    table["pendulum", "ktd-fb"], table["pendulum", "bql-ps"] = _cell([5.0, 6.0, 5.5]), _cell([4.0, 4.5, 4.2])
    verdict, evidence = verdicts._beats(table, "bql-ps")    # the pendulum counts failures: more is worse
    assert verdict == "not held" and "(not held)" in evidence
    same = cells.Cell(1.0, 0.5, 10)
    assert verdicts._exact(lambda d: ((same, "a"), (cells.Cell(1.0, 0.5, 10), "b")))[0] == "held exactly"
    assert verdicts._exact(lambda d: ((same, "a"), (cells.Cell(1.0, 0.51, 10), "b")))[0] == "not held"


def _build_results():
    """docs/build_results.py, the docs build's step that ``make results`` runs."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("build_results", ROOT / "docs" / "build_results.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_an_unknown_page_block_is_an_error():
    fill_page = _build_results().fill_page
    assert fill_page("x\n<!-- begin a.md -->\nold\n<!-- end a.md -->\n", {"a.md": "new\n"}) == \
        "x\n<!-- begin a.md -->\nnew\n<!-- end a.md -->\n"
    with pytest.raises(KeyError):
        fill_page("<!-- begin b.md -->\n<!-- end b.md -->", {"a.md": ""})


def test_the_committed_results_are_what_make_results_writes(tmp_path):
    """Regenerate docs/results and the page's blocks into a temporary folder and compare: the
    text files byte for byte; the figures are redrawn (their bytes depend on the matplotlib
    version, so only their presence is compared)."""
    page = tmp_path / "reproduction.md"
    shutil.copy(PAGE, page)
    assert _build_results().main(["--out", str(tmp_path / "results"), "--page", str(page)]) == 0
    assert page.read_text() == PAGE.read_text(), "docs/reproduction.md is stale: run make results"
    committed = {p.name for p in RESULTS.iterdir() if p.is_file()}
    written = {p.name for p in (tmp_path / "results").iterdir()}
    assert written == committed, "docs/results holds files make results does not write, or lacks some"
    for name in sorted(written):
        if not name.endswith(".png"):
            assert (tmp_path / "results" / name).read_text() == (RESULTS / name).read_text(), name


def test_the_records_hold_each_trial_once_and_agree_on_one_platform():
    """Every committed record parses, and longest_trials finds no two runs of one seed and code
    that disagree on one platform (it raises if it does)."""
    recs = [r for p in sorted((RESULTS / "records").glob("*.csv")) for r in read_csv_export(p)]
    keys = [(r["key"], r.get("platform", "")) for r in recs]
    assert len(keys) == len(set(keys))
    assert longest_trials(recs)


def test_report_results_writes_the_results_files_and_checks_its_arguments(tmp_path, capsys):
    records = sorted((RESULTS / "records").glob("acrobot_ktd*.csv"))
    with pytest.raises(SystemExit):
        main(["report", "--store", *map(str, records), "--out", str(tmp_path / "o"), "--results", "--domains", "acrobot"])
    assert "--domains cannot be combined with --results" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()
    assert main(["report", "--store", *map(str, records), "--out", str(tmp_path / "o"), "--results"]) == 0
    table = (tmp_path / "o" / "table2.md").read_text()
    assert "| acrobot | ktd-fb | 20.32 +- 0.17 | 100 |" in table and "| pendulum | ktd-fb | not run | 0 |" in table


# ------------------------------------------------------------ the tree speaks of itself only

_PERIOD = r"\b(sess" + r"ion|sitt" + r"ing|work peri" + r"od)s? ?#?[0-9]{1,3}\b"
_MACHINE = r"(/wo" + r"rk/|/ho" + r"me/[a-z]|/Us" + r"ers/[A-Za-z]|/ro" + r"ot/|[A-Z]:\\\\Us" + r"ers)"
# the id of one particular live session (``ktdfb live``'s YYYYMMDD-HHMMSS-hex6): the docs show SESSION_ID
_SESSION_ID = r"\b[0-9]{8}-[0-9]{6}-[0-9a-f]{6}" + r"\b"


def _tracked():
    if shutil.which("git") is None or not (ROOT / ".git").exists():
        pytest.skip("not a git checkout: the tracked files are unknown")
    out = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True).stdout
    return [ROOT / p for p in out.decode().split("\0") if p]


def test_no_tracked_file_names_a_work_period_a_machine_path_or_a_recorded_session():
    import re

    period, machine, session = re.compile(_PERIOD, re.I), re.compile(_MACHINE), re.compile(_SESSION_ID)
    found = []
    for path in _tracked():
        try:
            text = path.read_text(encoding="utf-8")
        except (UnicodeDecodeError, FileNotFoundError, IsADirectoryError):
            continue
        for n, line in enumerate(text.splitlines(), 1):
            if period.search(line) or machine.search(line) or session.search(line):
                found.append(f"{path.relative_to(ROOT)}:{n}: {line.strip()[:100]}")
    assert not found, "\n".join(found)


def test_no_module_imports_another_modules_private_names():
    """Private modules (``_posterior``, ``tmvn._qmc``...) may be imported, but not the
    private names of any module: each module's internals stay its own."""
    import ast

    found = []
    for path in sorted((ROOT / "src" / "ktdfb").rglob("*.py")):
        tree = ast.parse(path.read_text(encoding="utf-8"))
        modules = set()      # names bound to an imported ktdfb module
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and (node.level > 0 or (node.module or "").startswith("ktdfb")):
                for alias in node.names:
                    name = alias.name
                    if name.startswith("_") and not name.startswith("__"):
                        # a private *module* imported by name is fine: its public names are its interface
                        mod = path.parent.joinpath(*[".."] * (node.level - 1), *(node.module or "").split("."), name)
                        if not (mod.with_suffix(".py").resolve().exists() or (mod / "__init__.py").resolve().exists()):
                            found.append(f"{path.relative_to(ROOT)}:{node.lineno}: imports {name}")
                            continue
                    modules.add(alias.asname or name)
        for node in ast.walk(tree):
            if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id in modules
                    and node.attr.startswith("_") and not node.attr.startswith("__")):
                found.append(f"{path.relative_to(ROOT)}:{node.lineno}: uses {node.value.id}.{node.attr}")
    assert not found, "\n".join(found)


@pytest.mark.parametrize("domain,agent,steps", [("pendulum", "ktd-fb", 2000), ("acrobot", "ktd-fb", 2000)])
def test_committed_cells_rerun_here_agree_with_their_records(domain, agent, steps):
    """On any platform: 10 seeds of a committed cell rerun here finish as many episodes as
    their records, within noise (Welch p > 0.001); where the records' platform is this one,
    each rerun is its record, bit for bit (the check above). Other platforms' last bits
    may send a trial down another path, never the cell's mean far from its records'."""
    from ktdfb.experiments.analysis import welch
    from ktdfb.experiments.runner import TrialConfig, numerics_platform, run_trial

    recs = {}
    for p in sorted((RESULTS / "records").glob(f"{domain}_{agent}*.csv")):
        for r in read_csv_export(p):
            c = r["config"]
            if (c["steps"], c["rho_tp"], c["rho_tn"], c.get("variant", ""), c.get("label_budget", 1.0)) == (
                    steps, 1.0, 1.0, "", 1.0) and c["seed"] < 10:
                recs[c["seed"]] = r
    assert len(recs) == 10, sorted(recs)
    here = numerics_platform()
    again = {s: run_trial(TrialConfig.of(domain, agent, seed=s, steps=steps)) for s in sorted(recs)}
    for s, r in recs.items():
        if r.get("platform") == here:
            assert again[s]["episode_ends"] == r["episode_ends"], s
    p = welch([again[s]["finished"] for s in recs], [recs[s]["finished"] for s in recs])
    assert p > 1e-3 or all(again[s]["finished"] == recs[s]["finished"] for s in recs), p


@pytest.mark.parametrize("per_cell", [1, pytest.param(3, marks=pytest.mark.slow)])
def test_committed_records_of_this_platform_rerun_bit_for_bit(per_cell):
    """A sample of the committed records (``per_cell`` per domain and agent: the one
    quickest to check in the default run, the 3 lowest seeds under -m slow) that name
    this machine's platform, rerun here: a trial is a pure function of its configuration
    and code, so its first 200 steps (or up to its first episode end, where that comes
    later: a check that sees no episode end checks nothing) must end the same episodes at
    the same steps (the truncation property the store relies on).  The records folder
    holds only records the current code reproduces (a version that changes results
    removes the ones it invalidates: CHANGELOG.md), whatever version wrote them.
    Records of other platforms cannot be checked here.  A trial under a label budget is
    rerun whole (its questions are spread over its length), one per domain and agent in
    the default run.  The octopus' unknown-accuracy agent (36 posteriors of d = 2656 before
    its grid thins: minutes for 200 steps), and under a budget the octopus and the
    unknown-accuracy agent (minutes per trial), are rerun under -m slow only."""
    import dataclasses

    from ktdfb.experiments.runner import TrialConfig, numerics_platform, run_trial

    here = numerics_platform()
    recs = [r for p in sorted((RESULTS / "records").glob("*.csv")) for r in read_csv_export(p)]
    mine = [r for r in recs if r.get("platform") == here and r["episode_ends"]]
    if not mine:
        pytest.skip("no committed record names this machine's platform")

    def asks(r):
        return r["config"].get("label_budget", 1.0) < 1.0

    def checked_steps(r):
        # under a label budget the questions are spread over the whole trial: rerun it all
        return r["config"]["steps"] if asks(r) else max(200, r["episode_ends"][0])

    # quickest: the fewest steps to check, the lowest seed among equals
    order = (lambda r: (checked_steps(r), r["config"]["seed"])) if per_cell == 1 else (lambda r: r["config"]["seed"])
    sample = {}
    for r in sorted(mine, key=order):
        c = r["config"]
        if per_cell == 1 and ((c["domain"], c["agent"]) == ("octopus", "ktd-fb-unknown") or (
                asks(r) and (c["domain"] == "octopus" or c["agent"] == "ktd-fb-unknown"))):
            continue
        group = sample.setdefault((c["domain"], c["agent"], asks(r)), [])
        if len(group) < per_cell:
            group.append(r)
    for group in sample.values():
        for r in group:
            n = checked_steps(r)
            cfg = TrialConfig.from_record(r["config"])
            # the key a record was stored under is the one its configuration gives (code aside)
            assert ({k: v for k, v in json.loads(cfg.key).items() if k != "code"}
                    == {k: v for k, v in json.loads(r["key"]).items() if k != "code"}), r["key"]
            again = run_trial(dataclasses.replace(cfg, steps=min(n, cfg.steps)))
            assert again["episode_ends"] == [e for e in r["episode_ends"] if e <= n], r["key"]


def test_no_function_is_longer_than_80_lines():
    """The style guide's bound: a function that grows past it is split into named pieces."""
    import ast

    long = []
    for path in sorted((ROOT / "src" / "ktdfb").rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and node.end_lineno - node.lineno >= 80:
                long.append(f"{path.relative_to(ROOT)}:{node.lineno} {node.name}: {node.end_lineno - node.lineno + 1} lines")
    assert not long, "\n".join(long)


def test_the_accuracy_claim_waits_for_both_ends_of_its_range():
    """'Learning improves from rho 0.5 to 1' is not judged on a panel that lacks rho = 0.5
    (a partial Figure 3 panel of 0.9 and 1 would otherwise be read as 0.5 against 1)."""
    cell = cells.Cell
    partial = {("octopus", 0.9): cell(244.75, 3.28, 4), ("octopus", 1.0): cell(242.9, 3.5, 10)}
    verdict, evidence = verdicts._improves(partial)
    assert "octopus: not yet measured" in evidence and verdict != "not held"
    full = {**partial, ("octopus", 0.5): cell(20.0, 2.0, 10)}
    verdict, evidence = verdicts._improves(full)
    assert "octopus 20.00 -> 244.75 -> 242.90" in evidence
    one = {**partial, ("octopus", 0.5): cell(62.0, math.nan, 1)}   # no Welch test on one trial
    verdict, evidence = verdicts._improves(one)
    assert "octopus: not yet measured (1 trial(s) at rho 0.5, 10 at 1)" in evidence and verdict != "not held"


def test_rho_half_is_set_beside_ktd_at_figure_3s_horizon_on_the_same_seeds():
    """Figure 3's octopus point is at 12000 steps and Table 2's KTD cell at 4000: the claim
    'rho = 0.5 reduces KTD+FB to KTD' compares KTD's records at 12000 steps over the seeds
    of the rho = 0.5 point (a label that carries no information leaves KTD's posterior)."""
    recs = longest_trials([r for p in sorted((RESULTS / "records").glob("*.csv")) for r in read_csv_export(p)])
    table = cells.table2_cells(recs)
    points = cells.figure3_points(recs)
    if ("octopus", 0.5) not in points:
        pytest.skip("no octopus record at rho = 0.5")
    ktd3 = cells.figure3_ktd(recs, table, points)
    assert ktd3["octopus"].trials == points["octopus", 0.5].trials
    assert ktd3["pendulum"] is table["pendulum", "ktd"]          # Table 2's horizon is Figure 3's there
    verdict, evidence = dict((c, (v, e)) for c, v, e in verdicts.claims(table, points, ktd3, {}))[
        "rho = 0.5 reduces KTD+FB to KTD (Fig. 3)"]
    octopus = [e for e in evidence.split("; ") if e.startswith("octopus")][0]
    assert " = KTD " in octopus, octopus


def _octopus_record(rho, seed, steps, ends):
    return {"config": {"domain": "octopus", "agent": "ktd-fb", "rho_tp": rho, "rho_tn": rho, "seed": seed,
                       "steps": steps, "variant": ""}, "episode_ends": ends}


def test_the_adversarial_claim_sets_each_rho_0_trial_beside_the_same_seed_at_rho_1():
    """rho = 0 against rho = 1 on the octopus: over the rho = 0 trials' seeds only (a
    rho = 1 cell with more seeds is not a disagreement), at Figure 3's horizon where the
    rho = 0 trials reach it, else at Table 2's, the evidence then naming the step."""
    one = [_octopus_record(1.0, s, 12000, [1000 * (s + 1), 5000, 11000]) for s in range(3)]
    short = [_octopus_record(0.0, s, 4000, [1000 * (s + 1)]) for s in range(2)]
    pairs = cells.figure3_adversarial(one + short, {})
    (zero, zl), (full, fl) = pairs["octopus"]
    assert (zl, fl) == ("rho 0 at step 4000", "rho 1 at step 4000")
    assert zero.trials == full.trials == 2 and zero.mean == full.mean == 1.0
    verdict, evidence = verdicts._exact(pairs.get)
    assert "octopus rho 0 at step 4000 1.00 = rho 1 at step 4000 1.00 (2 trials)" in evidence, evidence
    # once rho = 0 reaches Figure 3's horizon, its 12000-step trials are compared there
    long = [_octopus_record(0.0, s, 12000, [1000 * (s + 1), 5000, 11000]) for s in range(2)]
    (zero, zl), (full, fl) = cells.figure3_adversarial(one + short + long, {})["octopus"]
    assert (zl, fl, zero.trials, zero.mean) == ("rho 0", "rho 1", 2, 3.0)
    # and a trial that differs is a disagreement
    odd = [_octopus_record(0.0, 0, 12000, [1000, 5000])]
    verdict, evidence = verdicts._exact(cells.figure3_adversarial(one + odd, {}).get)
    assert verdict == "not held" and "octopus rho 0 2.00 != rho 1 3.00 (1 trials)" in evidence, evidence


def test_the_cost_block_projects_the_octopus_reproduction_from_recorded_cpu_times():
    """The projection is the reproduce plan's trials (40 per agent at rho = 1, and KTD+FB's
    40 at each of Figure 3's other ten accuracies) times each agent's median CPU time; a
    trial without cpu_s (recorded before 0.8.2) counts on the clock only."""
    def rec(agent, seed, wall, cpu):
        return {"config": {"domain": "octopus", "agent": agent, "rho_tp": 1.0, "rho_tn": 1.0, "seed": seed,
                           "steps": 12000, "variant": ""}, "wall_s": wall, "cpu_s": cpu, "version": "x"}

    recs = [rec("ktd-fb", 0, 900.0, 300.0), rec("ktd-fb", 1, 700.0, 360.0), rec("ktd-fb", 2, 800.0, 420.0),
            rec("ktd", 0, 500.0, None), rec("ktd", 1, 450.0, 180.0), rec("bql-ps", 0, 1000.0, 720.0)]
    text = tables.cost_markdown(recs)
    assert "| octopus | KTD+FB | 12000 | 3 | 800 | 360 (3) | 0.67 |" in text
    assert "| octopus | KTD | 12000 | 2 | 475 | 180 (1) | 0.26 |" in text   # the mean of the middle two
    projection = text.strip().splitlines()[-1]
    # KTD+FB 440 x 360 s = 44 h; KTD 40 x 180 s = 2 h; BQL+PS 40 x 720 s = 8 h
    assert "KTD+FB 44.0 h (440 trials of 12000 steps)" in projection
    assert "KTD 2.0 h (40 trials" in projection and "BQL+PS 8.0 h (40 trials" in projection
    assert "54.0 CPU hours in all, without KTD+FB (unknown rho)" in projection
    assert "no CPU hours measured yet" in tables.cost_markdown([rec("ktd", 0, 500.0, None)])
    # a trial of well under a second shows its time, not 0
    assert "| octopus | KTD | 12000 | 1 | 0.26 | 0.21 (1) | 0.00 |" in tables.cost_markdown([rec("ktd", 0, 0.26, 0.21)])


def test_the_octopus_adversarial_check_on_the_page_holds_in_the_records():
    """reproduction.md: KTD+FB at rho = 0 (4000 steps, 10 seeds) ends the same episodes at
    the same steps, with the same forced restarts, as the rho = 1 trial of its seed over
    that trial's first 4000 steps (a flipped label with flipped accuracy is the same
    likelihood)."""
    recs = longest_trials(read_csv_export(RESULTS / "records" / "octopus_ktd-fb.csv"))
    def at(r, rho):
        c = r["config"]
        return not c["variant"] and c["rho_tp"] == c["rho_tn"] == rho
    adversarial = {r["config"]["seed"]: r for r in recs if at(r, 0.0)}
    ones = {r["config"]["seed"]: r for r in recs if at(r, 1.0)}
    assert len(adversarial) == 10 and "in every one of the 10 seeds" in PAGE.read_text()
    for seed, r in adversarial.items():
        assert ones[seed]["config"]["steps"] >= r["config"]["steps"]
        assert _truncation_mismatch(r, ones[seed]) is None, seed


def test_report_puts_a_legend_in_every_figure2_panel_and_names_each_differing_seed_once(tmp_path, monkeypatch):
    pytest.importorskip("matplotlib")
    import matplotlib.axes

    from ktdfb.experiments.report import report_stored
    from ktdfb.experiments.runner import TrialConfig, run_trial

    legends = []
    real = matplotlib.axes.Axes.legend
    monkeypatch.setattr(matplotlib.axes.Axes, "legend", lambda self, *a, **k: legends.append(self) or real(self, *a, **k))
    recs = [run_trial(TrialConfig.of(d, "ktd", seed=s, steps=60)) for d in ("pendulum", "mountain-car") for s in (0, 1)]
    other = {**recs[0], "platform": "another machine", "finished": recs[0]["finished"] + 1,
             "episode_ends": recs[0]["episode_ends"] + [60] if 60 not in recs[0]["episode_ends"] else [1]}
    differing = [(other, recs[0]), (other, recs[0])]     # one trial met twice (two stores)
    _, written, skipped, _, note = report_stored(recs, ["pendulum", "mountain-car"], tmp_path, differing,
                                                 command="test")
    assert skipped is None and len(legends) == 2 and len(set(map(id, legends))) == 2
    assert note.count("ktd seed 0") == 1


def test_mean_se_is_the_same_to_the_last_bit_in_any_order():
    """Two cells of the same counts, gathered in different seed orders, compare equal
    exactly (the rounding of a sum depends on its order)."""
    rng = np.random.default_rng(0)
    x = rng.integers(0, 20, 100).astype(float)
    ref = mean_se(x)
    for _ in range(20):
        assert mean_se(rng.permutation(x)) == ref


def test_titles_and_table_notes_take_the_count_from_the_domains_preset(monkeypatch):
    # a domain that counts failures, registered as built in: its titles and Table 2's
    # note say so, with no list of domains that count failures anywhere but its preset
    import dataclasses

    from ktdfb.domains import presets
    from ktdfb.experiments import cells
    from ktdfb.experiments.plots import title
    from ktdfb.experiments.tables import counts_note

    falls = dataclasses.replace(presets.PRESETS["acrobot"], counts="failures")
    monkeypatch.setitem(presets.PRESETS, "acrobot", falls)
    assert cells.counts_of("acrobot") == "failures"
    assert title("acrobot") == "Acrobot (failures)" and title("pendulum") == "Inverted pendulum (failures)"
    assert title("octopus (2 sub-steps)") == "Octopus arm, paper's scale (successes)"
    assert counts_note(["pendulum", "acrobot", "mountain-car"]) == \
        "pendulum, acrobot failures (fewer is better), mountain-car successes (more is better)"
    # a record's domain that is not built in is named, never imported
    assert title("mypkg.mod:preset") == "mypkg.mod:preset" and cells.counts_of("mypkg.mod:preset") is None


def test_the_paper_scale_findings_say_which_claims_hold_and_how_bql_ps_stands():
    """The octopus at the paper's scale, in words: hand-counted windows of three trials per
    agent, level with each other at step 4000 and far apart at step 12000."""
    from ktdfb.experiments import paper_scale

    v, ps = cells.PAPER_SCALE_VARIANT, cells.PAPER_SCALE
    fb = [[600, 1200, 1800, 4500, 5500, 6500, 7500, 8500, 9500, 11000],
          [700, 1400, 4100, 5000, 6000, 7000, 8000, 9000, 10500, 12000],
          [650, 3000, 4200, 5000, 6000, 7000, 8000, 9000, 10000, 11000, 11900]]
    bq = [[620, 1240, 1860], [700, 1400], [650, 3000]]
    records = [_trial("octopus", a, s, ends, steps=12000, variant=v)
               for a, trials in (("ktd-fb", fb), ("bql-ps", bq)) for s, ends in enumerate(trials)]
    rows = paper_scale.agent_rows(records, cells.AGENTS, v)
    assert [r["agent"] for r in rows] == ["ktd-fb", "bql-ps"]
    # KTD+FB's first window: 3, 2 and 1 successes; lengths 600 600 600, 700 700, 650: median 625
    assert rows[0]["first"] == (650, 600, 700) and rows[0]["windows"][0] == (2.0, 625)
    # its last (10000-12000]: 1, 2, 2 successes of 1500; 1500 1500; 1000 900 steps
    assert rows[0]["windows"][-1] == (5 / 3, 1500)
    assert rows[1]["windows"][-1] == (0.0, None)
    claims = [("first claim", "held", "held", ""), ("second claim", "held", "not held", "")]
    text = paper_scale.findings(cells.table2_cells(records, (ps,)), cells.figure2_curves(records), claims, rows,
                                cells.LABELS)
    assert "with 3 trials per agent), 1 of the paper's 2 claims hold: \"first claim\". Not held: \"second claim\"." in text
    # step 4000: 3, 2, 2 each; step 12000: 10, 10, 11 against 3, 2, 2
    assert "(step 4000) BQL+PS is level with KTD+FB: 2.33 +- 0.33 against 2.33 +- 0.33 (p = 1)" in text
    assert ("KTD+FB first touches the target at a median step of 650, finishes 2.00 episodes in the first 2000 "
            "steps and 1.67 in the last, median episode 625 -> 1500 steps, and 8.00 after step 4000") in text
    assert "BQL+PS first touches the target at a median step of 650, finishes 2.00 episodes in the first 2000 " \
           "steps and 0.00 in the last, and 0.00 after step 4000." in text
    p = welch([3, 2, 2], [10, 10, 11])
    assert p < verdicts.ALPHA and f"(step 12000) BQL+PS is behind KTD+FB: 2.33 +- 0.33 against 10.33 +- 0.33 " \
                                  f"(p = {p:.2g})." in text
    assert paper_scale._standing(cells.Cell(9.0, 0.1, 10), cells.Cell(5.0, 0.1, 10))[0] == "ahead of"
    assert paper_scale.findings({}, {}, claims, rows, cells.LABELS) == ""


def test_the_pages_words_on_the_octopus_at_2_sub_steps_hold_in_the_records():
    """reproduction.md (its paper-scale intro and deviation row 7): at 2 sub-steps KTD+FB's
    Table 2 count is the paper's (Welch p > 0.05), KTD's and the unknown-accuracy agent's
    are within a factor of 5 of the paper's but differ (p < 0.01), KTD+FB beats KTD and
    BQL+PS is level with KTD+FB (p > 0.05)."""
    from ktdfb.experiments.analysis import PAPER_TABLE2, welch_from_stats

    text = PAGE.read_text()
    assert "KTD+FB's count is the paper's" in text and "within a factor of 5" in text
    assert "2 sub-steps bring KTD+FB to the paper's count" in text
    recs = [r for p in sorted((RESULTS / "records").glob("octopus_*.csv")) for r in read_csv_export(p)]
    table = cells.table2_cells(longest_trials(recs), (cells.PAPER_SCALE,))
    n = cells.setting_horizons(cells.PAPER_SCALE)["trials"]

    def vs_paper(agent):
        mean, se = PAPER_TABLE2["octopus"][agent]
        return welch_from_stats(table[cells.PAPER_SCALE, agent].stats, (mean, se, n)), \
            table[cells.PAPER_SCALE, agent].mean / mean

    assert vs_paper("ktd-fb")[0] > 0.05
    for agent in ("ktd", "ktd-fb-unknown"):
        p, ratio = vs_paper(agent)
        assert p < 0.01 and 1 / 5 < ratio < 5, (agent, p, ratio)
    fb = table[cells.PAPER_SCALE, "ktd-fb"]
    assert fb.mean > table[cells.PAPER_SCALE, "ktd"].mean
    assert welch_from_stats(fb.stats, table[cells.PAPER_SCALE, "ktd"].stats) < 0.05
    assert welch_from_stats(fb.stats, table[cells.PAPER_SCALE, "bql-ps"].stats) > 0.05
