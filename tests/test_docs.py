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


ROOT = DOCS.parent


def test_every_document_the_code_and_the_docs_cite_is_in_the_repository():
    """A ``NAME.md`` named in a docstring or comment of the package or the benchmarks is a
    file of the repository (from its root or in docs/), or one of the files and page blocks
    ``make results`` writes; and every Markdown link of the docs to a local file resolves."""
    from ktdfb.frontends._paths import REPORT_FILES
    from ktdfb.experiments.results import _PAGE_ONLY

    outputs = set(REPORT_FILES) | set(_PAGE_ONLY)
    missing = []
    for path in sorted([*(ROOT / "src").rglob("*.py"), *(ROOT / "benchmarks").glob("*.py")]):
        for name in set(re.findall(r"[\w./-]*\w\.md\b", path.read_text())) - outputs:
            if not ((ROOT / name).is_file() or (DOCS / name).is_file()):
                missing.append(f"{path.relative_to(ROOT)}: {name}")
    for page in [*sorted(DOCS.glob("*.md")), ROOT / "README.md"]:
        for target in re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", page.read_text()):
            if "://" not in target and not (page.parent / target).exists():
                missing.append(f"{page.relative_to(ROOT)}: link {target}")
    assert not missing, missing


def test_the_first_run_estimates_are_the_performance_pages_table():
    """What a first run says it will take (``runs.warmup.FIRST_RUN_S``) is the page's
    measured cold time of each built-in domain and agent, to within a second."""
    from ktdfb.runs.warmup import FIRST_RUN_S

    page = (DOCS / "performance.md").read_text()
    table = page[page.index("| agent | cold (s): pendulum, mountain car, acrobot, octopus |"):]
    rows = {}
    for line in table.splitlines()[2:]:
        if not line.startswith("|"):
            break
        agent, cold = [c.strip() for c in line.strip("|").split("|")][:2]
        rows[agent] = [float(x) for x in cold.split(",")]
    domains = ("pendulum", "mountain-car", "acrobot", "octopus")
    assert set(rows) == set(FIRST_RUN_S["pendulum"])
    off = {(d, a): (FIRST_RUN_S[d][a], rows[a][i]) for a in rows for i, d in enumerate(domains)
           if abs(FIRST_RUN_S[d][a] - rows[a][i]) >= 1}
    assert not off
