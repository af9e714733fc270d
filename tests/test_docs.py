"""The Python examples in docs/*.md run as written."""

import pathlib
import re

import pytest

DOCS = pathlib.Path(__file__).resolve().parents[1] / "docs"
# every python block of the docs, except API summaries (blocks that name functions
# without arguments to call them with: marked by a "# API summary" first line)
BLOCKS = [(p.name, i, code) for p in sorted(DOCS.glob("*.md"))
          for i, code in enumerate(re.findall(r"```python\n(.*?)```", p.read_text(), re.S))
          if not code.startswith("# API summary")]


@pytest.mark.parametrize("name,i,code", BLOCKS, ids=[f"{n}-{i}" for n, i, _ in BLOCKS])
def test_doc_example_runs(name, i, code):
    exec(compile(code, f"{name}[{i}]", "exec"), {})


def _pool():
    import importlib.util

    spec = importlib.util.spec_from_file_location("pool", DOCS / "results" / "pool.py")
    pool = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(pool)
    return pool


def test_pool_counts_each_seed_once_against_an_earlier_summary():
    """pool.combine against the trials themselves: disjoint seeds pool with the earlier cell; all of its
    seeds run again replace it (reproduced or not); a partial overlap leaves those records out."""
    from ktdfb.experiments.analysis import mean_se, pooled

    pool = _pool()
    earlier = {0: 3.0, 1: 5.0, 2: 10.0}
    before = (*mean_se(list(earlier.values())), 3)
    whole = {**earlier, 3: 7.0, 4: 1.0}
    parts, again, aside = pool.combine({3: 7.0, 4: 1.0}, range(3), before)
    assert (again, aside) == (None, [])
    assert pooled(parts) == pytest.approx((*mean_se(list(whole.values())), 5))
    parts, again, aside = pool.combine(whole, range(3), before)
    assert (again, aside) == ("reproduced", [])
    assert pooled(parts) == pytest.approx((*mean_se(list(whole.values())), 5))
    parts, again, aside = pool.combine({**whole, 1: 6.0}, range(3), before)
    assert again == "replaced" and pooled(parts)[0] == pytest.approx(27 / 5)
    parts, again, aside = pool.combine({1: 99.0, 3: 7.0, 4: 1.0}, range(3), before)
    assert (again, aside) == (None, [1])
    assert pooled(parts) == pytest.approx((*mean_se(list(whole.values())), 5))
    frm = pool.origins_of("session5/x.csv", range(3), 3, again, aside, "cell", ["session9"], {1: "session9", 3: "session9", 4: "session9"})
    assert frm == ["session5 0-2: 3", "session9 3-4: 2", "session9 1 left out (counted in session5's cell)"]


def test_pooled_results_tables_are_what_their_script_computes():
    """Each docs/results/sessionN/table2_pooled.md (and pooled Figure 2 CSV) is pool.py's output from the
    committed records."""
    pool = _pool()
    out = pool.outputs()
    assert DOCS / "results" / "session6" / "table2_pooled.md" in out
    assert DOCS / "results" / "session7" / "acrobot_figure2_pooled.csv" in out
    for target, text in out.items():
        assert target.read_text() == text, target
