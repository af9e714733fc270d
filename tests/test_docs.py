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


def test_pooled_results_tables_are_what_their_script_computes():
    """Each docs/results/sessionN/table2_pooled.md (and pooled Figure 2 CSV) is pool.py's output from the
    committed records."""
    import importlib.util

    path = DOCS / "results" / "pool.py"
    spec = importlib.util.spec_from_file_location("pool", path)
    pool = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(pool)
    out = pool.outputs()
    assert DOCS / "results" / "session6" / "table2_pooled.md" in out
    assert DOCS / "results" / "session7" / "acrobot_figure2_pooled.csv" in out
    for target, text in out.items():
        assert target.read_text() == text, target
