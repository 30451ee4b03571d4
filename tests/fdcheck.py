"""Central-difference check of nodal forces against an energy, shared by the force tests."""

import numpy as np


def max_force_error(energy, positions, forces, nodes, eps=1e-6):
    """max over the given nodes and components of |−(E(x + ε) − E(x − ε))/2ε − F|, relative to max |F|.

    ``positions`` is the array the energy reads (perturbed in place and restored), ``forces`` the
    nodal forces claimed to be −∂E/∂positions.
    """
    worst = 0.0
    for k in nodes:
        for c in range(positions.shape[1]):
            positions[k, c] += eps
            Ep = energy()
            positions[k, c] -= 2 * eps
            Em = energy()
            positions[k, c] += eps
            worst = max(worst, abs(-(Ep - Em) / (2 * eps) - forces[k, c]))
    return worst / np.abs(forces).max()
