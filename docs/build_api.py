"""Build the API reference (HTML) from the docstrings with pdoc; pdoc's warnings are errors.

Run:  .venv/bin/python docs/build_api.py [OUT]      (default build/api; make api-docs)
"""

from __future__ import annotations

import pathlib
import sys
import warnings

MODULES = ["ktdfb",
           "ktdfb.maths", "ktdfb.maths.tmvn", "ktdfb.maths.ktd", "ktdfb.maths.feedback", "ktdfb.maths.posterior",
           "ktdfb.agents", "ktdfb.agents.config", "ktdfb.agents.exploration", "ktdfb.agents.features",
           "ktdfb.agents.queries",
           "ktdfb.domains", "ktdfb.domains.envs", "ktdfb.domains.presets", "ktdfb.domains.trainers",
           "ktdfb.domains.references", "ktdfb.domains.examples.cartpole",
           "ktdfb.runs", "ktdfb.runs.session", "ktdfb.runs.evaluation",
           "ktdfb.experiments", "ktdfb.experiments.runner", "ktdfb.experiments.store", "ktdfb.experiments.backends",
           "ktdfb.experiments.analysis",
           "ktdfb.frontends", "ktdfb.frontends.cli", "ktdfb.frontends.live", "ktdfb.frontends.live.server",
           "ktdfb.frontends.live.harness"]


def build(out: pathlib.Path) -> list[pathlib.Path]:
    """Write the reference to ``out``; returns the pages written.  Any warning that pdoc
    itself raises (a name in ``__all__`` that does not resolve, a broken link) is an error."""
    try:
        import pdoc
    except ImportError:
        raise SystemExit("the API reference needs the docs extra: pip install 'ktdfb[docs]'") from None
    with warnings.catch_warnings():
        warnings.filterwarnings("error", module=r"pdoc(\.|$)")
        pdoc.pdoc(*MODULES, output_directory=out)
    return sorted(out.rglob("*.html"))


if __name__ == "__main__":
    out = pathlib.Path(sys.argv[1] if len(sys.argv) > 1 else "build/api")
    pages = build(out)
    print(f"wrote {len(pages)} pages to {out} (start at {out / 'index.html'})")
