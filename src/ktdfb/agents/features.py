"""Action-blocked Gaussian RBF features (Sec. 2.1, Table 1).

phi(s, a) = e_a (x) psi(s): the state features psi(s) (n_features,) fill the block of
action a, so d = n_actions * n_features and Q(s, a) = psi(s)' w_a.  psi is a grid of
Gaussian radial basis functions over the state normalised to [0, 1] by its bounds;
angle coordinates are periodic (distances wrapped, so theta = +-pi is one point).

``features(s)`` returns Phi_s (n_actions, d) for all actions at once, the form every
agent uses.

Two state feature maps: :class:`ActionBlockedRBF`, a full grid (the classic domains),
and :class:`ActionBlockedAdditiveRBF`, a few one-dimensional RBFs per input (no grid
is possible in 83 dimensions: the octopus arm), so Q(s, a) is a sum of 1-D functions.
"""

from __future__ import annotations

import itertools

import numpy as np

__all__ = ["ActionBlockedRBF", "ActionBlockedAdditiveRBF"]


class ActionBlockedRBF:
    """Gaussian RBF grid per action.

    Parameters
    ----------
    low, high : (n,) bounds of the state variables used for normalisation
    n_centres : int or (n,) centres per dimension (a full grid: prod(n_centres) features)
    n_actions : number of discrete actions M
    periodic : (n,) bools; periodic dimensions wrap (their centres do not repeat the end)
    width : RBF standard deviation in units of the centre spacing (default 1.0)
    bias : add a constant feature per action

    Attributes
    ----------
    n_actions, n_features (per action), dim = n_actions * n_features
    """

    def __init__(self, low, high, n_centres, n_actions, *, periodic=None, width=1.0, bias=False):
        low, high = _check_bounds(low, high)
        n = low.size
        per_input = np.broadcast_to(np.asarray(n_centres, dtype=int), (n,))
        if (per_input < 1).any():
            raise ValueError(f"n_centres must be >= 1, got {n_centres}")
        if not (isinstance(n_actions, (int, np.integer)) and n_actions >= 1):
            raise ValueError(f"n_actions must be an int >= 1, got {n_actions!r}")
        per = np.zeros(n, bool) if periodic is None else np.asarray(periodic, dtype=bool)
        if per.shape != (n,):
            raise ValueError(f"periodic must have shape ({n},), got {per.shape}")
        if not width > 0:
            raise ValueError(f"width must be > 0, got {width}")
        self.low, self.high, self.periodic = low, high, per
        axes = []
        spacing = np.empty(n)
        for j in range(n):
            if per[j]:
                axes.append(np.arange(per_input[j]) / per_input[j])
                spacing[j] = 1.0 / per_input[j]
            else:
                axes.append(np.linspace(0.0, 1.0, per_input[j]) if per_input[j] > 1 else np.array([0.5]))
                spacing[j] = 1.0 / max(per_input[j] - 1, 1)
        self.centres = np.array(list(itertools.product(*axes)))          # (n_rbf, n)
        self.sigma = width * spacing                                       # (n,)
        self.bias = bool(bias)
        self.n_actions = int(n_actions)
        self.n_features = self.centres.shape[0] + int(self.bias)
        self.dim = self.n_actions * self.n_features

    def state_features(self, state) -> np.ndarray:
        """psi(s), shape (n_features,)."""
        x = (np.asarray(state, dtype=float) - self.low) / (self.high - self.low)
        if x.shape != self.low.shape:
            raise ValueError(f"state must have shape {self.low.shape}, got {np.shape(state)}")
        diff = x[None, :] - self.centres
        diff[:, self.periodic] -= np.round(diff[:, self.periodic])  # wrapped distance
        psi = np.exp(-0.5 * ((diff / self.sigma) ** 2).sum(axis=1))
        return np.concatenate([psi, [1.0]]) if self.bias else psi

    def __call__(self, state) -> np.ndarray:
        """Phi_s, shape (n_actions, dim): row a is phi(s, a) = e_a (x) psi(s)."""
        return _blocks(self.state_features(state), self.n_actions)


def _blocks(psi, n_actions):
    """Phi_s (n_actions, n_actions * n) with psi in the block of each action."""
    nf = psi.size
    Phi = np.zeros((n_actions, n_actions * nf))
    for a in range(n_actions):
        Phi[a, a * nf:(a + 1) * nf] = psi
    return Phi


def _check_bounds(low, high):
    low = np.asarray(low, dtype=float)
    high = np.asarray(high, dtype=float)
    if low.ndim != 1 or low.shape != high.shape or low.size == 0:
        raise ValueError(f"low and high must be 1-D of the same length, got {low.shape}, {high.shape}")
    if not (np.isfinite(low).all() and np.isfinite(high).all() and (high > low).all()):
        raise ValueError("low and high must be finite with high > low")
    return low, high


class ActionBlockedAdditiveRBF:
    """``n_centres`` one-dimensional Gaussian RBFs per input, stacked, per action.

    psi(s) = concat_j [exp(-(x_j - c_jl)^2 / (2 sigma_j^2))]_l over inputs x = inputs(s)
    normalised to [0, 1] by (low, high); n_features = n_inputs * n_centres.  With
    ``normalize=True`` psi is divided by its sum, so a prior N(m, I) on the weights is
    a prior mean of exactly m on every Q(s, a) (the octopus preset's N(-20, I) is
    then "-20 = -1 / (1 - gamma)", the return of never touching).

    Parameters
    ----------
    low, high : (n,) bounds of the inputs
    n_centres : centres per input (evenly spaced; periodic inputs do not repeat the end)
    n_actions : M
    inputs : optional callable state -> (n,) inputs (default: the state itself); must
        be a module-level function for the spawned worker processes
    periodic : (n,) bools, width : RBF sd in units of the centre spacing, normalize : see above
    """

    def __init__(self, low, high, n_centres, n_actions, *, inputs=None, periodic=None, width=1.0,
                 normalize=True):
        low, high = _check_bounds(low, high)
        n = low.size
        if not (isinstance(n_centres, (int, np.integer)) and n_centres >= 1):
            raise ValueError(f"n_centres must be an int >= 1, got {n_centres!r}")
        if not (isinstance(n_actions, (int, np.integer)) and n_actions >= 1):
            raise ValueError(f"n_actions must be an int >= 1, got {n_actions!r}")
        if inputs is not None and not callable(inputs):
            raise ValueError("inputs must be callable: state -> (n,) inputs")
        per = np.zeros(n, bool) if periodic is None else np.asarray(periodic, dtype=bool)
        if per.shape != (n,):
            raise ValueError(f"periodic must have shape ({n},), got {per.shape}")
        if not width > 0:
            raise ValueError(f"width must be > 0, got {width}")
        nc = int(n_centres)
        grid = np.linspace(0.0, 1.0, nc) if nc > 1 else np.array([0.5])
        self.centres = np.where(per[:, None], np.arange(nc) / nc, grid)            # (n, nc)
        self.sigma = width * np.where(per, 1.0 / nc, 1.0 / max(nc - 1, 1))          # (n,)
        self.low, self.high, self.periodic = low, high, per
        self.inputs, self.normalize = inputs, bool(normalize)
        self.n_actions = int(n_actions)
        self.n_features = n * nc
        self.dim = self.n_actions * self.n_features

    def state_features(self, state) -> np.ndarray:
        """psi(s), shape (n_features,)."""
        x = np.asarray(self.inputs(state) if self.inputs is not None else state, dtype=float)
        if x.shape != self.low.shape:
            raise ValueError(f"inputs must have shape {self.low.shape}, got {x.shape}")
        z = (x - self.low) / (self.high - self.low)
        diff = z[:, None] - self.centres
        diff[self.periodic] -= np.round(diff[self.periodic])
        psi = np.exp(-0.5 * (diff / self.sigma[:, None]) ** 2).ravel()
        return psi / psi.sum() if self.normalize else psi

    def __call__(self, state) -> np.ndarray:
        """Phi_s, shape (n_actions, dim): row a is phi(s, a) = e_a (x) psi(s)."""
        return _blocks(self.state_features(state), self.n_actions)
