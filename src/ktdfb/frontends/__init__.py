"""The front ends: the ``ktdfb`` command (:mod:`~ktdfb.frontends.cli`), the browser trainer
(:mod:`~ktdfb.frontends.live`) and ``make demo`` (:mod:`~ktdfb.frontends.demo`)."""

__all__: list[str] = []   # the layer's modules are imported by name
