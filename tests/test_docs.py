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
