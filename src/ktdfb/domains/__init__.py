"""The domains layer: environments, presets, reference policies, simulated trainers, examples.

* :mod:`~ktdfb.domains.envs`: the four tasks as Gymnasium environments;
* :mod:`~ktdfb.domains.presets`: each domain's features and agent settings
  (:class:`~ktdfb.domains.presets.DomainPreset`);
* :mod:`~ktdfb.domains.references`: the trainers' reference policies (shipped in ``data/``);
* :mod:`~ktdfb.domains.trainers`: the simulated trainer of accuracy (rho_tp, rho_tn);
* :mod:`~ktdfb.domains.examples`: a domain of one's own (CartPole).

The domains build on :mod:`ktdfb.agents` (a preset names its agent settings) and
:mod:`ktdfb.maths`.
"""

__all__: list[str] = []   # the layer's modules are imported by name
