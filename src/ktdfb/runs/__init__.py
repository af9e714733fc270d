"""The runs layer: one agent on one domain, step by step.

* :mod:`~ktdfb.runs.session`: a trial or a live session, its labels and its log;
* :mod:`~ktdfb.runs.evaluation`: a trained agent's greedy episodes and GIFs;
* :mod:`~ktdfb.runs.warmup`: compiling the kernels once before a sweep.
"""

__all__: list[str] = []   # the layer's modules are imported by name
