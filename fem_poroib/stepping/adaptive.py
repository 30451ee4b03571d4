"""Error-controlled time stepping: the error norm and the PI step-size controller.

With a tolerance, each step is an *attempt*: the integrator advances the state and returns an
estimate of the step's local error (:meth:`~fem_poroib.stepping.schemes.Integrator.attempt`);
:class:`ErrorNorm` weighs it, and :class:`PIController` accepts the step and proposes the next
Δt, or rejects it (the run loop then puts the state back exactly) and proposes a smaller one.

The norm is dimensionally sound: the error of every coordinate of every owned point is divided
by ``atol + rtol · max(|d⁰|, |d¹|)``, d the point's displacement from its reference position
before and after the step (a length, like ``atol``), and the root mean square is taken over
every point and every rank.  A step is accepted when the error measure is at most 1:

* for a scheme whose estimate is the local error of the solution it keeps (explicit Euler, rkc2;
  order q): the norm divided by rtol^(1/q).  Error-per-step control alone makes the error at
  the end fall like rtol^(q/(q+1)); asking each step for rtol^(1/q) more restores proportionality
  (each tenfold cut in rtol cuts the error about tenfold) and, unlike an error per unit step,
  does not depend on the run's length, which would ask a long run's stiff first steps for more
  than any Δt gives;
* for a scheme that keeps a higher-order solution than the one its estimate is of (Heun, with
  its embedded Euler step): the norm itself, whose local extrapolation gives the same
  proportionality (Söderlind, Numer. Algorithms 31 (2002) 281–310).

The controller is the PI controller of Gustafsson (1991) in the form of Hairer & Wanner
(Solving ODEs II, Sec. IV.2, and their DOPRI codes):

    Δt_new = Δt · min(grow, max(shrink, safety · err_n^(−0.7/k) · err_{n−1}^(0.4/k)))

with k = q + 1 the power of Δt in the error measure, growth limited to 1 right after a
rejection, and a rejected step retried at Δt · max(shrink, safety · err^(−1/k)).  Its fixed
point is an error measure of safety^(k/0.3) (0.49, 0.35 for k = 2, 3): the steps it settles on
are inside the tolerance.
"""

import math

import numpy as np
from mpi4py import MPI

from ..errors import check, is_real
from .stability import spectral_radius_and_vector

__all__ = ["ErrorNorm", "PIController", "AdaptiveStepper", "default_atol"]


def default_atol(system, rtol):
    """``rtol`` times a length of the problem: the largest initial displacement of any body, or, if
    every body starts at rest, 10⁻³ of the grid spacing (of the finest point spacing without a grid)."""
    comm = system.comm
    local = 0.0
    for b in system.bodies:
        st = b.structure
        if st.owned_state.size:
            local = max(local, float(np.max(np.abs(st.owned_state - st.reference_state))))
    largest = comm.allreduce(local, op=MPI.MAX) if comm.size > 1 else local
    if largest > 0:
        return rtol * largest
    h = system.fluid.grid.h if system.fluid is not None else min(b.structure.spacing for b in system.bodies)
    return rtol * 1e-3 * h


class ErrorNorm:
    """The weighted RMS norm of a step's error estimate over every point and rank (collective)."""

    def __init__(self, system, rtol, atol=None):
        check(is_real(rtol) and 0 < rtol < 1, "rtol", "relative tolerance must be a number in (0, 1)", rtol)
        self.system = system
        self.rtol = float(rtol)
        if atol is None:
            atol = default_atol(system, self.rtol)
        check(is_real(atol) and atol > 0, "atol", "absolute tolerance must be a length > 0", atol)
        box = system.fluid.grid.L if system.fluid is not None else math.inf
        check(atol < 0.1 * box, "atol", f"absolute tolerance must be a length well below the box ({box:g}): "
              "it is the error allowed in a position", atol)
        self.atol = float(atol)
        bodies = system.bodies
        self.references = [b.structure.reference_state for b in bodies]
        self.counted = [bool(b.structure.counts_in_norms) for b in bodies]
        local = sum(b.structure.owned_state.size for b, c in zip(bodies, self.counted) if c)
        self.size = system.comm.allreduce(local, op=MPI.SUM) if system.comm.size > 1 else local

    def __call__(self, errors, before):
        """The norm of ``errors`` (one array per body) for a step from the owned states ``before``
        to the current ones; NaN if anything is not finite (collective)."""
        total = 0.0
        for b, e, x0, ref, counted in zip(self.system.bodies, errors, before, self.references, self.counted):
            if not counted or not e.size:
                continue
            x1 = b.structure.owned_state
            with np.errstate(all="ignore"):
                scale = self.atol + self.rtol * np.maximum(np.abs(x0 - ref), np.abs(x1 - ref))
                total += float(np.sum((e / scale) ** 2))
        comm = self.system.comm
        if comm.size > 1:
            total = comm.allreduce(total, op=MPI.SUM)
        return math.sqrt(total / self.size) if math.isfinite(total) else math.nan


class PIController:
    """Step sizes from error norms: the PI controller (module docstring)."""

    def __init__(self, k, safety=0.9, grow=5.0, shrink=0.2):
        check(k >= 1, "k", "the error norm must grow at least like Δt", k)
        self.k = k
        self.safety, self.grow, self.shrink = float(safety), float(grow), float(shrink)
        self.alpha, self.beta = 0.7 / self.k, 0.4 / self.k
        self.previous = 1.0  # err_{n-1} of the last accepted step (1: none yet)
        self.just_rejected = False

    def accept(self, dt, err):
        """The next Δt after an accepted step of Δt with error norm ``err`` (≤ 1)."""
        err = max(err, 1e-10)
        factor = self.safety * err ** -self.alpha * self.previous ** self.beta
        factor = min(1.0 if self.just_rejected else self.grow, max(self.shrink, factor))
        self.previous, self.just_rejected = err, False
        return dt * factor

    def reject(self, dt, err):
        """The Δt to retry with after a step of Δt rejected with error norm ``err`` (> 1)."""
        self.just_rejected = True
        return dt * max(self.shrink, min(0.9, self.safety * err ** (-1.0 / self.k)))

    def state(self):
        return {"previous": self.previous, "just_rejected": int(self.just_rejected)}

    def set_state(self, data):
        self.previous = float(data["previous"])
        self.just_rejected = bool(int(data["just_rejected"]))


HOLD = 1.2  # an implicit scheme keeps Δt (and its factorisation) for proposals up to this ratio larger
RHO_EVERY = 25  # accepted steps between the warm-started re-estimates of ρ (as the RKC code does)
FLOOR = 1e-9  # a Δt below this fraction of the run's time (10⁹ steps) ends it: the tolerance cannot be met


class AdaptiveStepper:
    """Everything an error-controlled run keeps between its steps: the norm and the controller,
    the proposed Δt, the state before the attempt (restored exactly on a rejection), the velocities
    at the current state when the last step computed them, the spectral radius ρ with its
    eigenvector (explicit schemes: ρ caps Δt or sets rkc2's stages), and the counts.

    A rejection is *for accuracy* (the error norm above 1) or *for stability* (the state after the
    attempt is not usable: NaN, an inverted element, a point off the grid); the second retries at
    a quarter of the step and re-estimates ρ.
    """

    def __init__(self, system, integrator, rtol, atol=None, dt=None, time_scale=1.0):
        check(integrator.error_order is not None, "rtol",
              f"integrator {integrator.name} has no error estimate: give dt, or choose one of "
              f"{', '.join(_with_estimates())}", integrator.name)
        self.system, self.integrator = system, integrator
        self.norm = ErrorNorm(system, rtol, atol)
        # the error per step, asked rtol^(1/q) more of for a scheme whose estimate is its own local error,
        # so that the error at the end follows the tolerance (module docstring)
        q = integrator.error_order
        self.scaled = not integrator.extrapolated
        self.factor = self.norm.rtol ** (1.0 / q) if self.scaled else 1.0
        self.controller = PIController(q + 1)
        self.explicit = not integrator.implicit
        self.capped = self.explicit and not integrator.uses_spectral_radius  # Δt below the stability limit
        self.time_scale = float(time_scale)
        self.floor = FLOOR * self.time_scale
        self.start = None  # velocities at the current state, when the last step computed them
        self.last_step = None  # (t₀, Δt, F₀, F₁) of the step accepted last (F: velocities at its ends, or None)
        self._vector = None  # ρ's eigenvector: warm start of the next estimate
        self.rho = None
        self.since_rho = 0
        self.accepted = self.rejected_accuracy = self.rejected_stability = self.rejected_convergence = 0
        self.dt_min, self.dt_max = math.inf, 0.0
        self.smallest_tried = math.inf
        self._saved = system.copy_state()
        self._before = [b.structure.owned_state.copy() for b in system.bodies]
        if self.explicit:
            self.estimate_rho(full=True)
        self.first_dt = float(dt) if dt is not None else math.nan  # the caller's first step (a restart compares it)
        self.dt = float(dt) if dt is not None else self.initial_dt()
        if integrator.uses_spectral_radius:
            integrator.prepare(self.dt, self.rho)

    # --- ρ: the stability limit of an explicit scheme, rkc2's stages --------------------------
    def estimate_rho(self, full=False):
        linearised = self.integrator.stiff_velocities
        if full or self._vector is None:
            self.rho, self._vector = spectral_radius_and_vector(self.system, velocities=linearised)
        else:  # a few iterations from the last eigenvector (collective)
            self.rho, self._vector = spectral_radius_and_vector(self.system, start=self._vector, iterations=8,
                                                                min_iterations=3, rtol=1e-2, velocities=linearised)
        check(0.0 < self.rho < math.inf, "dt", "could not estimate the spectral radius of the system", self.rho)
        self.since_rho = 0

    def drop_warm_start(self):
        """Forget ρ's eigenvector (at a checkpoint: a restart, which cannot have it, then does the same)."""
        self._vector = None

    def limit(self):
        """The largest Δt the stability of an explicit scheme allows (0.9 of its limit; inf if none),
        and below the bound of a part the scheme takes explicitly (rkc2-split's forcing)."""
        capped = 0.9 * self.integrator.stability_limit(self.rho) if self.capped else math.inf
        return min(capped, self.integrator.step_limit())

    def initial_dt(self):
        """The first trial Δt (Hairer, Nørsett & Wanner I, Sec. II.4): from the sizes of the
        displacement and of the velocities in the norm, and of the velocities' change over a small
        Euler step (the state is put back afterwards)."""
        system = self.system
        V0 = [v.copy() for v in system.velocities()]
        before = [b.structure.owned_state.copy() for b in system.bodies]
        d0 = self.norm([x - r for x, r in zip(before, self.norm.references)], before)
        d1 = self.norm(V0, before)
        h0 = 1e-6 * self.time_scale if d0 < 1e-5 or d1 < 1e-5 else 0.01 * d0 / d1
        h0 = min(h0, self.limit())
        saved = system.copy_state()
        t = system.clock.t
        system.apply(h0, V0)
        system.clock.t = t + h0
        V1 = system.velocities()
        d2 = self.norm([v1 - v0 for v0, v1 in zip(V0, V1)], before) / h0
        system.clock.t = t
        system.set_state(saved)
        system.sync()
        big = max(d1, d2)
        q = self.integrator.error_order
        h1 = max(1e-6 * self.time_scale, 1e-3 * h0) if big <= 1e-15 else (0.01 / big) ** (1.0 / (q + 1))
        return min(100 * h0, h1, self.limit())

    # --- one step -----------------------------------------------------------------------------
    def trial(self, t, t_stop=None):
        """The Δt to attempt from ``t``: the proposal, below the stability limit, and not past
        ``t_stop`` (then the step ends exactly there); (Δt, clipped)."""
        if self.integrator.uses_spectral_radius:
            self.integrator.prepare(self.dt, self.rho)
        dt = min(self.dt, self.limit())
        if t_stop is not None and t + dt >= t_stop - 1e-12 * max(abs(t_stop), self.time_scale):
            dt = t_stop - t
            if self.integrator.uses_spectral_radius:
                self.integrator.prepare(dt, self.rho)
            return dt, True
        return dt, False

    @property
    def saved(self):
        """The whole state (bodies and exact parts) before the last attempt: after an accepted step, its start."""
        return self._saved

    @property
    def before(self):
        """The bodies' owned states before the last attempt."""
        return self._before

    def save(self):
        """Keep the state before an attempt (restored exactly if it is rejected)."""
        for kept, a in zip(self._saved, self.system.state_arrays()):
            kept[...] = a
        for kept, b in zip(self._before, self.system.bodies):
            kept[...] = b.structure.owned_state

    def judge(self, errors, failure=None):
        """(error measure, what is wrong with the state or None) after an attempt (collective);
        ``failure``: why the attempt could not finish (an implicit stage's solver did not converge)."""
        problem = self.system.state_check()  # also on a failed attempt: it clears what the attempt flagged
        if failure is not None:
            return math.nan, failure
        err = self.norm(errors, self._before) / self.factor if problem is None else math.nan
        if problem is None and not math.isfinite(err):
            problem = "NaN/Inf in the error estimate"
        return err, problem

    def accept(self, dt, err, end, clipped, t, start):
        """Take the step (from ``t``, begun with the velocities ``start`` if known): the next proposal (a
        step cut short at a stop keeps the proposal it had).

        An implicit scheme holds Δt where the proposal is only a little larger (it keeps its
        factorisation, as RADAU5 does for ratios in [1, 1.2]) and does not grow it after a step
        whose Newton iteration converged slowly."""
        proposal = self.controller.accept(dt, err)
        if self.integrator.implicit and (dt <= proposal <= HOLD * dt or self.integrator.converging_slowly()):
            proposal = min(proposal, dt)
        self.dt = max(proposal, self.dt) if clipped else proposal
        self.last_step = (t, dt, start, end)
        self.start = end
        self.accepted += 1
        self.dt_min, self.dt_max = min(self.dt_min, dt), max(self.dt_max, dt)
        self.since_rho += 1
        if self.explicit and self.since_rho >= RHO_EVERY:
            self.estimate_rho()

    def reject(self, dt, err, problem, solver_failed=False):
        """Put the state back and propose a smaller Δt; False if it would fall below the floor.
        ``problem``: what made the state unusable, or why the solver could not finish the attempt
        (``solver_failed``); None for a step rejected for accuracy."""
        self.system.set_state(self._saved)
        self.system.sync()
        self.smallest_tried = min(self.smallest_tried, dt)
        if problem is not None:
            if solver_failed:
                self.rejected_convergence += 1
            else:
                self.rejected_stability += 1
            self.controller.just_rejected = True
            self.dt = 0.25 * dt
            if self.explicit:
                self.estimate_rho(full=True)
        else:
            self.rejected_accuracy += 1
            self.dt = self.controller.reject(dt, err)
        return self.dt >= self.floor

    # --- records and checkpoints -----------------------------------------------------------
    @property
    def rejected(self):
        return self.rejected_accuracy + self.rejected_stability + self.rejected_convergence

    def stats(self):
        return {"accepted": self.accepted, "rejected": self.rejected, "rejected_accuracy": self.rejected_accuracy,
                "rejected_stability": self.rejected_stability, "rejected_convergence": self.rejected_convergence,
                "dt_min": self.dt_min if self.accepted else None, "dt_max": self.dt_max if self.accepted else None,
                "rtol": self.norm.rtol, "atol": self.norm.atol}

    def state(self):
        return {"adaptive_dt": self.dt, "adaptive_rho": self.rho if self.rho is not None else math.nan,
                "adaptive_since_rho": self.since_rho, "adaptive_accepted": self.accepted,
                "adaptive_rejected_accuracy": self.rejected_accuracy,
                "adaptive_rejected_stability": self.rejected_stability,
                "adaptive_rejected_convergence": self.rejected_convergence,
                "adaptive_dt_min": self.dt_min, "adaptive_dt_max": self.dt_max,
                "adaptive_rtol": self.norm.rtol, "adaptive_atol": self.norm.atol, "adaptive_first_dt": self.first_dt,
                **{"adaptive_" + k: v for k, v in self.controller.state().items()}}

    def set_state(self, data):
        if "adaptive_dt" not in data:
            return  # a checkpoint of a fixed-step run: the proposal starts afresh from its Δt
        self.dt = float(data["adaptive_dt"])
        rho = float(data["adaptive_rho"])
        self.rho = rho if math.isfinite(rho) else self.rho
        self.since_rho = int(data["adaptive_since_rho"])
        self.accepted = int(data["adaptive_accepted"])
        self.rejected_accuracy = int(data["adaptive_rejected_accuracy"])
        self.rejected_stability = int(data["adaptive_rejected_stability"])
        self.rejected_convergence = int(data.get("adaptive_rejected_convergence", 0))
        self.dt_min, self.dt_max = float(data["adaptive_dt_min"]), float(data["adaptive_dt_max"])
        self.controller.set_state({k: data["adaptive_" + k] for k in ("previous", "just_rejected")})
        self.start = None
        self._vector = None


def _with_estimates():
    from .schemes import INTEGRATORS

    return [name for name, cls in INTEGRATORS.items() if cls.error_order is not None]
