"""Helpers shared by the tests: a central-difference force check and a demo launcher."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent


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


def launch(args, nproc=1, timeout=600, oversubscribe=False):
    """Run ``python ARGS`` from the repository root (under ``mpirun -n nproc`` if nproc > 1; more ranks
    than cores only with ``oversubscribe``)."""
    cmd = [sys.executable, *map(str, args)]
    if nproc > 1:
        cmd = ["mpirun", "-n", str(nproc), *(["--oversubscribe"] if oversubscribe else []), *cmd]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, cwd=ROOT,
                          env=dict(os.environ, PYTHONPATH=str(ROOT)))
