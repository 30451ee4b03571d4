"""Time integrators for the poroelastic system, in a registry, and the run loop.

An integrator advances the network displacement by one step of size Δt using only the
system's ``evaluate()`` (the network velocity dX/dt of eq. 17).  Each carries its stability
limit for a linear problem whose Jacobian has spectral radius ρ (used to pick a default Δt)
and a citation.  ``Simulation`` owns the clock, the stability checks and the failure report.
"""

import math
import time

import numpy as np

from .errors import InstabilityError, ParameterError, check

__all__ = ["Integrator", "FractionalStepEuler", "INTEGRATORS", "get_integrator", "nice_dt", "Simulation"]


class Integrator:
    name = None
    citation = None

    def __init__(self, system):
        self.system = system

    def stability_limit(self, rho):
        raise NotImplementedError

    def step(self, dt):
        raise NotImplementedError


class FractionalStepEuler(Integrator):
    """The paper's fractional step (Sec. 2.4): forces → spread → Stokes → interpolate →
    X^{n+1} = X^n + Δt (F/ξ + U), eq. (39); forward Euler, stable for Δt ρ < 2."""

    name = "explicit-euler"
    citation = "Strychalski, Copos, Lewis, Guy, J. Comput. Phys. 282 (2015), Sec. 2.4, eq. 39"

    def stability_limit(self, rho):
        return 2.0 / rho

    def step(self, dt):
        system = self.system
        net = system.network
        V = system.evaluate()
        t0 = time.perf_counter()
        net.q_owned += dt * V
        net.update_ghosts()
        system.timers["update"] += time.perf_counter() - t0


INTEGRATORS = {cls.name: cls for cls in (FractionalStepEuler,)}


def get_integrator(name):
    if name not in INTEGRATORS:
        raise ParameterError("integrator", f"must be one of {', '.join(INTEGRATORS)}", name)
    return INTEGRATORS[name]


def nice_dt(dt_max):
    """The largest value of the form {1, 1.25, 2, 2.5, 4, 5, 8}·10^k not above ``dt_max``.

    A thousand times its decade is a whole number of such steps (8·10^k · 125 = 10^(k+3)), so
    report times that are round numbers are whole numbers of steps; and rounding-level
    differences in the estimate (serial against parallel runs) change the choice only if the
    estimate sits within rounding of one of these values.  At most a factor 1.6 below ``dt_max``.
    """
    check(dt_max > 0 and math.isfinite(dt_max), "dt", "estimated stable time step must be finite and > 0", dt_max)
    k = math.floor(math.log10(dt_max))
    for m in (8.0, 5.0, 4.0, 2.5, 2.0, 1.25):
        if m * 10.0**k <= dt_max * (1 + 1e-12):
            return m * 10.0**k
    return 10.0**k  # 1·10^k <= dt_max by the choice of k


class Simulation:
    """Advance a system with an integrator, checking every step for NaN/Inf and inverted elements.

    On failure the state before the bad step is restored, written to ``failure_path`` (if given)
    and an :class:`InstabilityError` names the step, the time, the likely cause and the
    largest stable Δt estimated at the last good state.
    """

    def __init__(self, system, integrator="explicit-euler", dt=None, safety=0.5, failure_path=None, writer=None):
        self.system = system
        self.integrator = get_integrator(integrator)(system) if isinstance(integrator, str) else integrator
        self.step_count = 0
        self.t0 = 0.0
        self.failure_path = failure_path
        self.writer = writer  # callable(path, extra) that writes the gathered state (collective)
        self.wall = 0.0
        check(0 < safety <= 1, "safety", "fraction of the stable time step must be in (0, 1]", safety)
        jmin = system.network.min_jacobian()
        check(0.0 < jmin < math.inf, "initial state",
              "the network must start with finite positions and no inverted element (min det A > 0)", jmin)
        self.dt_stable = None
        if dt is None:
            self.dt_stable = self.estimate_stable_dt()
            check(0.0 < self.dt_stable < math.inf, "dt",
                  "could not estimate a stable time step (check the moduli, drag and viscosity, or give dt)",
                  self.dt_stable)
            dt = nice_dt(safety * self.dt_stable)
        check(dt > 0 and math.isfinite(dt), "dt", "time step must be finite and > 0", dt)
        self.dt = float(dt)
        self._q_prev = system.network.q_local.copy()
        self.warm_up()

    def warm_up(self):
        """Compile and touch every kernel of a step once, outside the timed loop; the state is unchanged."""
        self.system.evaluate()
        self.system.network.min_jacobian()
        self.system.reset_timers()

    @property
    def t(self):
        return self.t0 + self.step_count * self.dt

    def estimate_stable_dt(self):
        return self.integrator.stability_limit(self.system.spectral_radius())

    def advance(self, n_steps):
        """Take ``n_steps`` steps; the time spent is added to ``wall`` (the stepping loop alone)."""
        net = self.system.network
        prev = self._q_prev
        step = self.integrator.step
        t_start = time.perf_counter()
        for _ in range(int(n_steps)):
            prev[:] = net.q_local
            step(self.dt)
            self.step_count += 1
            jmin = net.min_jacobian()
            if not (0.0 < jmin < math.inf):
                self.wall += time.perf_counter() - t_start
                self._fail(jmin)
        self.wall += time.perf_counter() - t_start

    def advance_to(self, t_target):
        """Step to the step nearest ``t_target`` (``t`` says where the run is)."""
        n = round((t_target - self.t) / self.dt)
        check(n >= 0, "t", f"target time must not be before the current time {self.t}", t_target)
        self.advance(n)

    def _fail(self, jmin):
        net = self.system.network
        bad_step, bad_t = self.step_count, self.t
        net.q_local[:] = self._q_prev
        self.step_count -= 1
        if jmin != jmin:
            what = "NaN/Inf in the network positions"
        else:
            what = f"an element with J = det A = {jmin:.3g} <= 0 (inverted)"
        where = "not written (no output file given)"
        if self.failure_path is not None and self.writer is not None:
            self.writer(self.failure_path, {"t": self.t, "steps": self.step_count})
            where = str(self.failure_path)
        try:
            dt_est = f"{self.estimate_stable_dt():.3g}"
        except Exception:  # the last good state may itself be nearly singular
            dt_est = "unknown"
        raise InstabilityError(
            f"unstable at step {bad_step} (t = {bad_t:.6g}): {what}; likely cause: time step dt = {self.dt:.3g} "
            f"above the stability limit (estimated largest stable dt at the last good state: {dt_est}) "
            f"or a force too large for the mesh; last good state (step {self.step_count}, t = {self.t:.6g}): {where}"
        )
