"""The numba decorators every compiled kernel of the package uses (one place, one set of flags).

``jit``: compiled, cached beside the source, no fast-math (the last bits are part of the
results), numpy's error model (a division by zero gives inf or nan, as numpy's does).
"""

from __future__ import annotations

import types

import numba as nb

__all__ = ["jit", "jit_copy", "jit_inline"]

jit = nb.njit(cache=True, fastmath=False, error_model="numpy")

# a kernel inlined into each caller in numba's IR (a helper with one or two callers): no
# module of its own for numba to optimise with its callees linked in
jit_inline = nb.njit(cache=True, fastmath=False, error_model="numpy", inline="always")


def jit_copy(py_func, name, **globals_override):
    """A second compiled copy of ``py_func`` under another name.

    Numba cannot cache a function that re-enters itself through a first-class
    function argument (the trivariate integrand calls the bivariate integrator), and
    recursion breaks its cache outright; a distinct copy, with its helpers replaced by
    ``globals_override``, keeps every kernel cacheable without duplicating source.
    """
    g = dict(py_func.__globals__)
    g.update(globals_override)
    f = types.FunctionType(py_func.__code__, g, name, py_func.__defaults__, py_func.__closure__)
    f.__qualname__ = name
    f.__doc__ = py_func.__doc__
    return jit(f)
