"""The guard of a run: check the state, keep the last good one, restore it on failure.

Every ``check_every`` steps (and before anything is written or handed back: at the end of every
``advance``, before every checkpoint) the system's state is checked (collective) for NaN/Inf,
inverted elements, points lost off the grid, and points that moved faster than one grid spacing
per step since the last good state (``speed_limit``: the immersed boundary method's own limit,
u Δt < h, far above any usable step; an unstable run crosses it long before its numbers
overflow).  A good state is kept; on failure the kept state is restored and :func:`blame` names
the force term that grew most between it and the bad state.
"""

import math

import numba
import numpy as np
from mpi4py import MPI

from ..errors import check, is_integer

__all__ = ["Guard", "force_sizes", "blame"]


class Guard:
    """The last checked good state of a system, and the check that replaces it."""

    def __init__(self, system, check_every=1):
        check(is_integer(check_every) and check_every >= 1, "check-every",
              "must be a whole number of steps >= 1", check_every)
        problem = system.state_check()
        check(problem is None, "initial state", "structures must start finite, with no inverted element", problem)
        self.system = system
        self.every = int(check_every)
        self.kept = system.copy_state()
        self._spare = system.copy_state()  # the candidate: written (and its speed counted) in one pass per check
        # flat views, made once: the state arrays are updated in place, never replaced
        self._flat = [a.reshape(-1) for a in system.state_arrays()]
        self._kept_flat = [a.reshape(-1) for a in self.kept]
        self._spare_flat = [a.reshape(-1) for a in self._spare]
        self.kept_step, self.kept_t = 0, 0.0  # the step and the time of the last good state
        self.parallel = system.comm.size > 1
        self.n_bodies = len(system.bodies)  # the first arrays of the state are the bodies' positions
        # the fluid's grid spacing, else the finest structure's point spacing
        self.speed_limit = system.fluid.grid.h if system.fluid is not None else \
            min(b.structure.spacing for b in system.bodies)

    def due(self, step):
        return step - self.kept_step >= self.every

    def check(self, step, t):
        """Check the state at ``step`` (time ``t``; collective): None and keep it, or what is wrong."""
        problem = self.system.state_check() or self._copy_and_check_speed(step)  # the speed only of a finite state
        if problem is None:
            self.kept, self._spare = self._spare, self.kept
            self._kept_flat, self._spare_flat = self._spare_flat, self._kept_flat
            self.kept_step, self.kept_t = step, t
        return problem

    def _copy_and_check_speed(self, step):
        """Copy the state into the spare buffers and count, in the same pass, the points that moved more
        than ``speed_limit`` per step since the kept state; what is wrong if any did (collective)."""
        steps = step - self.kept_step
        limit = self.speed_limit * steps if steps > 0 else np.inf
        beyond = 0
        nb = self.n_bodies
        for c, k, s in zip(self._flat[:nb], self._kept_flat[:nb], self._spare_flat[:nb]):
            beyond += _copy_counting(c, k, s, limit)
        for c, s in zip(self._flat[nb:], self._spare_flat[nb:]):  # exact parts (adhesion points): no speed limit
            s[:] = c
        comm = self.system.comm
        if self.parallel:
            beyond = comm.allreduce(beyond, op=MPI.SUM)
        if not beyond:
            return None
        pairs = zip(self.system.state_arrays()[:self.n_bodies], self.kept)
        local = max((float(np.max(np.abs(c - k))) for c, k in pairs if c.size), default=0.0)
        moved = comm.allreduce(local, op=MPI.MAX) if self.parallel else local
        return (f"a structure's points moved {moved / steps:.3g} per step, more than the grid spacing "
                f"{self.speed_limit:.3g} (blowing up)")

    def keep(self, step, t):
        """Take the current state as the last good one, at ``step`` (time ``t``)."""
        for saved, current in zip(self._kept_flat, self._flat):
            saved[:] = current
        self.kept_step, self.kept_t = step, t

    def restore(self):
        """Put the last good state back (collective); returns :func:`blame`'s phrase for the bad one."""
        bad = force_sizes(self.system)
        self.system.set_state(self.kept)
        self.system.sync()
        return blame(bad, force_sizes(self.system))


def blame(bad, good):
    """'; the force that grew most: ...' from the force sizes at the bad and the last good state."""
    growth = {}
    for label, size in bad.items():
        before = good.get(label, 0.0)
        growth[label] = math.inf if not math.isfinite(size) else size / before if before > 0 else \
            (math.inf if size > 0 else 0.0)
    if not growth or max(growth.values()) <= 1.0:
        return ""
    label = max(growth, key=lambda k: (growth[k], bad[k]))
    size = bad[label]
    how = "NaN/Inf" if not math.isfinite(size) else f"largest nodal force {size:.3g}, {growth[label]:.3g} times " \
        "its value at the last good state"
    return f"; the force that grew most: {label} ({how})"


def force_sizes(system):
    """{label: largest nodal force} of every force term at the current state (collective; NaN
    counts as infinite): what :func:`blame` compares to name the force that blew up."""
    names = {id(b.structure): b.name for b in system.bodies}
    sizes = {}
    for k, term in enumerate(system.forces):
        try:
            with np.errstate(all="ignore"):
                result = term.compute()
                arrays = result.values() if isinstance(result, dict) else [result]
                local = max((float(np.max(np.abs(a))) if a.size else 0.0 for a in arrays), default=0.0)
        except (FloatingPointError, ValueError, ZeroDivisionError):
            local = math.inf
        local = math.inf if local != local else local
        target = term.acts_on
        label = f"{type(term).__name__}" + (f" on {names.get(id(target), '?')}" if target is not None else "")
        if label in sizes:
            label += f" #{k}"
        sizes[label] = system.comm.allreduce(local, op=MPI.MAX) if system.comm.size > 1 else local
    return sizes


@numba.njit(cache=True, fastmath=True)
def _copy_counting(current, kept, spare, limit):
    """spare ← current, and how many |current − kept| > limit, over flat arrays in one vectorised pass
    (a count vectorises where a running maximum does not).  fastmath: the count is meaningless if an
    entry is NaN; the guard counts only after ``state_check`` found none."""
    n = 0
    for i in range(current.shape[0]):
        x = current[i]
        spare[i] = x
        n += abs(x - kept[i]) > limit
    return n
