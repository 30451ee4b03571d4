"""Dense output: the state between two accepted steps, so that sampling never shortens a step.

An error-controlled run chooses each Δt for accuracy; an observer due every ``every`` of simulated
time would otherwise end a step at each of its times (:mod:`~fem_poroib.stepping.observers`), and a
run sampled often then takes many more, shorter steps than its controller proposes (the
poroelastic bleb's 0.01 s samples against a proposed 0.047 s).  With dense output the run steps as
its controller proposes and, after each accepted step from t₀ to t₁ = t₀ + h, every observer
due in (t₀, t₁) is called with the state at its time t = t₀ + θh given by the cubic Hermite
interpolant of the step's ends (Hairer, Nørsett & Wanner, *Solving ODEs I*, Sec. II.6):

    Y(θ) = (1 − 3θ² + 2θ³) Y₀ + (θ − 2θ² + θ³) h F₀ + (3θ² − 2θ³) Y₁ + (θ³ − θ²) h F₁,

F = dY/dt the velocities at each end.  It matches the states and their slopes at both ends, so its
own error is O(h⁴) and the dense solution keeps the order of every scheme here (at most 2).  The
ends' velocities are mostly known already: the controller keeps F₁ for the next step (rkc2,
explicit Euler) and F₀ from the step before; what is not known is computed, once per step that
has a sample.  The exact parts (the crawling cell's adhesion points) are not interpolated: they
are brought from the step's start to t by their own exact update, given the bodies' interpolated
motion, as a stage of a step brings them (``begin_step``, ``stage``).

During the call the observer sees the interpolated state and ``sim.t`` = t; afterwards the state at
t₁ is put back exactly, so the run's steps and its end state are those of the run without
observers, to the last bit.  An observer must only read the state (measure, write files), not
change it.  Fixed-step runs keep the old rule (a step ends at each sample time): they have no
slopes at the ends to spare, and at sample times that are multiples of Δt nothing changes.
"""

__all__ = ["DenseOutput", "hermite"]


def hermite(theta, h, y0, f0, y1, f1, out=None):
    """The cubic Hermite interpolant at θ ∈ [0, 1] of a step of length h from (y0, f0) to (y1, f1)."""
    t2 = theta * theta
    t3 = t2 * theta
    a0, b0 = 1.0 - 3.0 * t2 + 2.0 * t3, (theta - 2.0 * t2 + t3) * h
    a1, b1 = 3.0 * t2 - 2.0 * t3, (t3 - t2) * h
    value = a0 * y0 + b0 * f0 + a1 * y1 + b1 * f1
    if out is None:
        return value
    out[...] = value
    return out


class DenseOutput:
    """Serves a simulation's observers by time from the interpolant of each accepted step."""

    def __init__(self, sim):
        self.sim = sim
        self.served = 0  # observer times served from an interpolant
        self.evaluations = 0  # velocity evaluations made for the slopes (those the steps did not have)

    def due(self):
        """True if an observer by time is due strictly inside the step accepted last, (t₀, t₀ + Δt)."""
        t0, h, _, _ = self.sim.control.adaptive.last_step
        return self.sim.observers.next_time(t0) < t0 + h - 1e-9 * h

    def serve(self):
        """Call every observer due inside the step accepted last with the interpolated state; put the state
        at the step's end back."""
        sim = self.sim
        system, stepper = sim.system, sim.control.adaptive
        t0, h, f0, f1 = stepper.last_step
        t1 = t0 + h  # the run's time after the step (the controller moved its clock's origin there)
        clock = system.clock
        now = system.copy_state()
        y1 = [x.copy() for x in system.owned_states()]
        if f1 is None:
            clock.t = t1
            f1 = [v.copy() for v in system.velocities()]
            self.evaluations += 1
        y0 = [y.copy() for y in stepper.before]
        system.set_state(stepper.saved)  # the step's start, exact parts included
        system.sync()
        clock.t = t0
        if f0 is None:
            f0 = [v.copy() for v in system.velocities()]
            self.evaluations += 1
        system.begin_step()  # the exact parts follow the bodies from here, as in a stage
        try:
            while True:
                t = sim.observers.next_time(t0)
                if t >= t1 - 1e-9 * h:
                    break
                theta = (t - t0) / h
                for x, a, fa, b, fb in zip(system.owned_states(), y0, f0, y1, f1):
                    hermite(theta, h, a, fa, b, fb, out=x)
                system.sync()
                clock.t = t
                system.stage(t - t0)
                sim._dense_t = t
                with sim.stopwatch.paused():
                    for o in sim.observers.all:
                        if o.due_at(t):
                            o.callback(sim)
                self.served += 1
        finally:
            sim._dense_t = None
            system.set_state(now)
            system.sync()
            clock.t = t1
