"""Adhesion to a substrate (paper Sec. 4.2, eqs. 64–67, 69): one adhesion point per network node.

Adhesion point i sits at X_a and is tied to network node i (at X_n) by a Hookean spring; the
force density on the network is (eq. 64)

    F_adh = k (X_a − X_n),

and the point itself is held by a substrate drag ζ, F_subs = −ζ dX_a/dt (eq. 66), balancing the
spring (eq. 67, F_subs = F_adh):

    dX_a/dt = (k/ζ) (X_n − X_a),    ζ(x, t) = (A/2) (cos(κ x − ω t) + 1) + ε     (eq. 69).

With Table 2's weak drags (ε = 1.6·10⁻⁵ pN s/µm³) this relaxation is fast (k/ζ up to 10⁵ s⁻¹):
an explicit step must be below 2ζ/k (the paper's Δt = 10⁻⁵ s).  But for a given network motion
the equation is linear in X_a, so it is integrated exactly over each step: with the network
moving at the constant velocity V = (X_n^{n+1} − X_n^n)/Δt over the step (the explicit step's
own motion), ζ frozen at (x, t^n + Δt/2) and r = k/ζ, the gap e = X_a − X_n obeys
de/dt = −r e − V, so

    e^{n+1} = e^n exp(−rΔt) − V (1 − exp(−rΔt))/r,      X_a^{n+1} = X_n^{n+1} + e^{n+1}.

For rΔt ≫ 1 this is the quasi-static gap −V/r: the spring then carries the substrate drag −ζV,
which is the physics; the time step is set by the network, the fluid and the contraction wave.
``update="explicit"`` gives the forward-Euler update instead (for comparison and tests).

The wave coordinate x is the reference (body) coordinate of the node (``frame="body"``: the
adhesion wave travels with the cell, like the contraction wave of eq. 68) or the adhesion
point's current x (``frame="lab"``).
"""

import math

import numba
import numpy as np
from mpi4py import MPI

from ..errors import ParameterError, check, is_real

__all__ = ["Adhesions"]


@numba.njit(cache=True)
def _exact_update(Xa, Xn0, Xn1, rate, dt):
    """Xa ← Xn1 + (Xa − Xn0) e^{−rΔt} − V (1 − e^{−rΔt})/r, V = (Xn1 − Xn0)/Δt (the module's formula)."""
    for i in range(Xa.shape[0]):
        r = rate[i]
        decay = math.exp(-r * dt)
        gain = -math.expm1(-r * dt) / r  # accurate for small rΔt
        for c in range(Xa.shape[1]):
            V = (Xn1[i, c] - Xn0[i, c]) / dt
            Xa[i, c] = Xn1[i, c] + (Xa[i, c] - Xn0[i, c]) * decay - V * gain


@numba.njit(cache=True)
def _exact_update_body(Xa, Xn0, Xn1, cos_kx, sin_kx, cos_wt, sin_wt, half_A, epsilon, k, dt):
    """:func:`_exact_update` with r = k/ζ, ζ = (A/2)(cos(κx − ωt) + 1) + ε from cos κx, sin κx."""
    for i in range(Xa.shape[0]):
        zeta = half_A * (cos_kx[i] * cos_wt + sin_kx[i] * sin_wt + 1.0) + epsilon
        grow = -math.expm1(-k * dt / zeta)  # 1 − e^{−rΔt}, r = k/ζ: one transcendental per point
        decay = 1.0 - grow
        gain = grow * zeta / k
        for c in range(Xa.shape[1]):
            V = (Xn1[i, c] - Xn0[i, c]) / dt
            Xa[i, c] = Xn1[i, c] + (Xa[i, c] - Xn0[i, c]) * decay - V * gain


FRAMES = ("body", "lab")
UPDATES = ("exact", "explicit")


class Adhesions:
    """Adhesion points under the owned nodes of a network, with their substrate drag wave."""

    def __init__(self, network, k, A, epsilon, wavelength, period, clock, frame="body", update="exact",
                 name="adhesions", axis=0):
        for key, value, zero_ok in (("k", k, False), ("A", A, True), ("epsilon", epsilon, False),
                                    ("wavelength", wavelength, False), ("period", period, False)):
            check(is_real(value) and (value >= 0 if zero_ok else value > 0), f"adhesion.{key}",
                  "must be finite and " + (">= 0" if zero_ok else "> 0"), value)
        check(frame in FRAMES, "adhesion.frame", f"must be one of {', '.join(FRAMES)}", frame)
        check(update in UPDATES, "adhesion.update", f"must be one of {', '.join(UPDATES)}", update)
        self.network = network
        self.acts_on = network
        self.name = name
        self.k, self.A, self.epsilon = float(k), float(A), float(epsilon)
        self.kappa = 2 * math.pi / float(wavelength)
        self.omega = 2 * math.pi / float(period)
        self.clock = clock
        self.frame, self.update, self.axis = frame, update, int(axis)
        self.X = np.array(network.X, dtype=np.float64)  # each point starts under its node
        self._Xn0 = np.empty_like(self.X)
        self._X0 = np.empty_like(self.X)  # the points at the step's start
        self._staged = False
        self._Xn = np.empty_like(self.X)
        self._kw = self.k * network.dA[:, None]
        x = network.s[:, self.axis]
        self._cos, self._sin = np.cos(self.kappa * x), np.sin(self.kappa * x)  # the body frame's wave, once

    # --- the physics ----------------------------------------------------------------------
    def zeta(self, t):
        """Substrate drag ζ(x, t) of every point (eq. 69)."""
        if self.frame == "body":  # cos(κx − ωt) = cos κx cos ωt + sin κx sin ωt
            wave = self._cos * math.cos(self.omega * t) + self._sin * math.sin(self.omega * t)
        else:
            wave = np.cos(self.kappa * self.X[:, self.axis] - self.omega * t)
        return 0.5 * self.A * (wave + 1.0) + self.epsilon

    def compute(self):
        """Nodal forces on the network, k dA (X_a − X_n) (eq. 64)."""
        self.network.positions_into(self._Xn)
        return self._kw * (self.X - self._Xn)

    def substrate_force_density(self):
        """F_subs = k (X_a − X_n) of eq. 67, per unit reference area: the substrate's force on the points."""
        self.network.positions_into(self._Xn)
        return self.k * (self.X - self._Xn)

    # --- the update over one step ------------------------------------------------------------
    def begin_step(self):
        self.network.positions_into(self._Xn0)
        self._X0[:] = self.X

    def stage(self, tau, t):
        """The points at time t + τ within a step, given the network's current (stage) positions.

        A multi-stage integrator evaluates forces at intermediate states; the points there are the
        exact update from the step's start over τ (the network moving linearly to its stage
        position), so the stiff spring never sees a gap the points would have closed.
        """
        self.X[:] = self._X0
        self._staged = True
        if tau > 0:
            self._advance(tau, t)

    def finish_step(self, dt, t):
        if self._staged:  # a stage moved the points: start again from the step's start
            self.X[:] = self._X0
            self._staged = False
        self._advance(dt, t)

    def _advance(self, dt, t):
        Xn = self.network.positions_into(self._Xn)
        if self.update == "explicit":
            rate = self.k / self.zeta(t)
            self.X += dt * rate[:, None] * (self._Xn0 - self.X)
            return
        if self.frame == "body":  # ζ at the step's midpoint computed in the loop
            phase = self.omega * (t + 0.5 * dt)
            _exact_update_body(self.X, self._Xn0, Xn, self._cos, self._sin, math.cos(phase), math.sin(phase),
                               0.5 * self.A, self.epsilon, self.k, dt)
        else:
            _exact_update(self.X, self._Xn0, Xn, self.k / self.zeta(t + 0.5 * dt), dt)

    def fingerprint(self):
        return {"k": self.k, "A": self.A, "epsilon": self.epsilon, "kappa": self.kappa, "omega": self.omega,
                "frame": self.frame, "update": self.update}

    def stable_dt(self):
        """Forward Euler's limit 2ζ/k over a whole period (what ``update="explicit"`` needs).

        Every point sees the wave's trough, ζ = ε, once a period, so the limit is 2ε/k.
        """
        return 2.0 * self.epsilon / self.k

    # --- state (checkpoints, failure restore) ------------------------------------------------
    distributed = True  # the points of this rank's owned nodes

    @property
    def local_state(self):
        return self.X

    owned_state = local_state

    def state_check(self):
        bad = int(not math.isfinite(float(self.X.sum())))  # a NaN or an Inf anywhere makes the sum NaN or Inf
        comm = self.network.comm
        if comm.size > 1:
            bad = comm.allreduce(bad, op=MPI.SUM)
        return "NaN/Inf in the adhesion points" if bad else None

    def gather_state(self):
        X, ids = self.network.gather(self.X), self.network.gather(self.network.global_ids)  # both collective
        return None if X is None else {"X": X, "ids": ids}

    def rank_state(self):
        """This rank's part of :meth:`gather_state` (the points of its owned nodes, by input id)."""
        ids = self.network.global_ids
        order = np.argsort(ids, kind="stable")
        return {"X": self.X[order], "ids": ids[order]}

    def owns_state(self, data):
        return self.network.owns_state(data)  # the same nodes, keyed by the same input ids

    def restore_state(self, data, name=None, whole=True):
        n = self.network.n_global if whole else self.X.shape[0]
        ids = data.get("ids")
        at = np.searchsorted(ids, self.network.global_ids) if ids is not None else None
        if ("X" not in data or ids is None or data["X"].shape != (n, self.X.shape[1])
                or not np.array_equal(ids[np.minimum(at, ids.size - 1)], self.network.global_ids)):
            raise ParameterError("restart", f"the checkpoint has no adhesion points {name or self.name!r} "
                                 "for this network")
        self.X[:] = data["X"][at]
