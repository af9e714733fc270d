"""The Python examples in docs/*.md run as written."""

import pathlib
import re

import pytest

DOCS = pathlib.Path(__file__).resolve().parents[1] / "docs"
# every python block of the docs and of the README, as written
BLOCKS = [(p.name, i, code) for p in sorted(DOCS.glob("*.md")) + [DOCS.parent / "README.md"]
          for i, code in enumerate(re.findall(r"```python\n(.*?)```", p.read_text(), re.S))]


@pytest.mark.parametrize("name,i,code", BLOCKS, ids=[f"{n}-{i}" for n, i, _ in BLOCKS])
def test_doc_example_runs(name, i, code):
    exec(compile(code, f"{name}[{i}]", "exec"), {})


def test_the_api_landing_page_names_every_public_module():
    import importlib.util

    import ktdfb

    spec = importlib.util.spec_from_file_location("build_api", DOCS / "build_api.py")
    build_api = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(build_api)
    missing = [m for m in build_api.MODULES[1:] if f":mod:`{m}`" not in ktdfb.__doc__]
    assert not missing, f"ktdfb's docstring (the API reference's landing page) does not name {missing}"
