"""The maths layer: pure functions and the compiled kernels they use.

* :mod:`~ktdfb.maths.ktd`: the KTD update (Alg. 1) and the process noise;
* :mod:`~ktdfb.maths.feedback`: the feedback update (Alg. 2) and the label weights;
* :mod:`~ktdfb.maths.tmvn`: moments and probabilities of truncated multivariate normals;
* :mod:`~ktdfb.maths.posterior`: a posterior stored as its mean and the lower triangle of
  its covariance, as the agents keep it;
* :mod:`~ktdfb.maths.feedback_kernels`: the compiled fused reward-and-feedback step;
* :mod:`~ktdfb.maths.linalg`: the compiled symmetric updates of one triangle;
* :mod:`~ktdfb.maths.compiled`: the numba decorators every compiled kernel uses.

Nothing here imports another layer of the package.
"""

__all__: list[str] = []   # the layer's modules are imported by name
