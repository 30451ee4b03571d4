"""The run loop: advance a system with an integrator.

:class:`Simulation` is the loop and its clock; each other concern is an object of its own, built
and validated at construction: :class:`~.control.StepControl` (``control``: Δt, its adaptation, the
initial layer, the error controller, and the step plan: what one step is), :class:`~.guard.Guard`
(``guard``: the checks, the last good state), :class:`~.checkpointer.Checkpointer`
(``checkpoints``), :class:`~.observers.Observers`, :class:`~.progress.Progress`,
:class:`~.interrupts.Interrupts`.  One step: the controller's step; the state check when due (and
before anything is written, observed or handed back); a checkpoint, the observers and a stop on an
interrupt when due; a progress line.  A failed check restores the last good state, writes it to the
failure file and raises :class:`~fem_poroib.errors.InstabilityError` naming the step, the force that
grew most and the likely cause.  :meth:`Simulation.restore` continues from a checkpoint exactly.
"""

import contextlib
import math

from ..errors import InstabilityError, check, is_real
from .checkpointer import Checkpointer
from .control import MAX_STEPS, StepControl, ToleranceFailure
from .dense import DenseOutput
from .guard import Guard
from .implicit import NewtonFailure
from .interrupts import Interrupts
from .observers import Observers
from .progress import Progress, Stopwatch
from .schemes import make_integrator

__all__ = ["Simulation"]


class Simulation:
    """Advance ``system`` with ``integrator`` (a registered name, a class or an object) by steps of ``dt``.

    ``dt=None``: a round value below ``safety`` times the explicit stability limit; a given ``dt``
    above the limit is refused unless ``allow_unstable_dt``.  With ``rtol`` (and ``atol``, a length)
    Δt keeps the estimated local error within the tolerance; ``dt`` is then the first step tried.
    ``checkpoint_every`` (steps) or ``checkpoint_interval`` (simulated time) write ``checkpoint_path``
    (``.npz`` gathered on rank 0, or a ``.ckpt`` folder); ``failure_path`` gets a failed run's last
    good state.  With a tolerance and ``dense_output`` (the default) the observers by time are served
    from each step's interpolant (:mod:`~fem_poroib.stepping.dense`): sampling changes no step."""

    def __init__(self, system, integrator="explicit-euler", dt=None, *, safety=0.5, adapt_every=0.0,
                 initial_layer=0.0, check_every=1, failure_path=None, checkpoint_path=None, checkpoint_every=0,
                 checkpoint_interval=0.0, metadata=None, progress_every=0.0, t_end=None, rtol=None, atol=None,
                 allow_unstable_dt=False, dense_output=True):
        self.system = system
        self.checkpoints = Checkpointer(checkpoint_path, checkpoint_every, checkpoint_interval, failure_path, metadata)
        self.progress = Progress(progress_every, t_end, system.comm)
        self.guard = Guard(system, check_every)
        self.integrator = make_integrator(integrator, system)
        self.control = StepControl(system, self.integrator, dt, safety, adapt_every, initial_layer, rtol, atol,
                                   t_end=t_end, allow_unstable_dt=allow_unstable_dt)
        self.checkpoints.schedule(self.control.dt, by_time=self.control.adaptive is not None)
        self.interrupts, self.observers = Interrupts(system.comm), Observers()
        self.dense = DenseOutput(self) if dense_output and self.control.adaptive is not None else None
        self._dense_t = None  # the time of the interpolated state an observer is shown (None: the run's own)
        self.step_count = 0
        self.steps_run = 0  # steps taken by this object (not restored ones): what the timers cover
        # seconds in the stepping loop (observers, checkpoint writes and failure reports excluded)
        self.stopwatch = Stopwatch()
        system.velocities(), system.state_check(), system.reset_timers()  # warm up: compile every kernel once

    # --- the clock (the step controller's) --------------------------------------------------------
    t = property(lambda self: self.control.time(self.step_count) if self._dense_t is None else self._dense_t)
    dt = property(lambda self: self.control.dt)
    rho = property(lambda self: self.control.rho)
    dt_stable = property(lambda self: self.control.dt_stable)
    dt_changes = property(lambda self: self.control.changes)
    t_end = property(lambda self: self.progress.t_end)
    # True while an observer is shown a state between two steps (dense output), not one the run stepped to
    between_steps = property(lambda self: self._dense_t is not None)
    wall = property(lambda self: self.stopwatch.seconds)

    def stable_dt(self):  # the integrator's stability limit at the current state
        return self.control.stable_dt()

    def ms_per_step(self):  # milliseconds per step in each phase of the system's timers, over this object's steps
        return {k: 1e3 * v / max(self.steps_run, 1) for k, v in self.system.timers.items()}

    def observe(self, callback, every=None, steps=None):
        """Call ``callback(self)`` every ``steps`` steps, or at every multiple of ``every`` in simulated
        time (a step then ends there, as :meth:`advance_to` each such time would); returns the observer."""
        return self.observers.add(callback, every, steps)

    def interruptible(self):
        """Within this block SIGINT and SIGTERM stop the run at a step every rank agrees on, with a checkpoint."""
        return self.interrupts.catching()

    # --- stepping -----------------------------------------------------------------------------
    def advance(self, n_steps, _until_dt_changes=False):
        """Take ``n_steps`` steps (with ``_until_dt_changes``, stop early where the adapted Δt changes)."""
        n_steps = int(n_steps)
        check(n_steps <= MAX_STEPS, "steps", f"at most {MAX_STEPS:.0e} steps in one call", n_steps)
        with self._stepping():
            for i in range(n_steps):
                if not self._step(i == n_steps - 1, _until_dt_changes):
                    break

    def advance_to(self, t_target):
        """Step to ``t_target`` exactly, stopping at the times the observers by time are due: whole steps
        of Δt, then one shorter step for what is left (more than 10⁻⁹ Δt), after which the clock's
        origin moves there; with a tolerance, the controller's steps, the last one ending there."""
        check(is_real(t_target) and t_target >= self.t - 1e-9 * self.dt, "t",
              f"target time must not be before the current time {self.t}", t_target)
        self.control.check_steps(self.t, t_target, name="t")
        self.observers.call_time(self)
        while t_target - self.t > 1e-9 * self.dt:
            stop = t_target if self.dense is not None else min(self.observers.next_time(self.t), t_target)
            self._advance_exactly(stop)
            self.observers.call_time(self)

    def _advance_exactly(self, t_target):
        if self.control.adaptive:
            with self._stepping():
                while self.t < t_target:
                    self._step(False, False, t_stop=t_target)
                self._check_unchecked()
            return
        while (t_target - self.t) / self.dt > 1 - 1e-9:  # whole steps, then one shorter step for what is left
            self.advance(max(1, math.floor((t_target - self.t) / self.dt + 1e-9)), _until_dt_changes=True)
        if t_target - self.t > 1e-9 * self.dt:
            with self._stepping():
                self._step(True, False, dt=t_target - self.t)

    def _step(self, last, stop_if_dt_changes, dt=None, t_stop=None):
        """One step of the loop (the step controller's plan, then the checks, writes and calls due);
        False if it did not step because Δt changed."""
        t = self.control.time(self.step_count)
        self.system.clock.t = t
        try:
            if not self.control.take_step(self.step_count, t, dt, t_stop, self._check_unchecked, stop_if_dt_changes):
                return False  # advance_to recounts the steps left with the new dt
        except NewtonFailure as exc:  # raised on every rank together (its norms are global)
            self.step_count += 1
            self._fail(str(exc))
        except ToleranceFailure as exc:
            with self.stopwatch.paused():
                where = self.checkpoints.write_failure(self)
            raise InstabilityError(f"{exc}; last good state: {where}") from None
        self.step_count += 1
        self.steps_run += 1
        checkpoint_due = self.checkpoints.due(self.step_count, self.t)
        observed = self.observers.steps_due(self.step_count)
        dense = self.dense is not None and self.dense.due()
        signum = self.interrupts.agreed(self.step_count)
        if self.guard.due(self.step_count) or last or checkpoint_due or observed or dense or signum:
            self._check()  # nothing unchecked is ever written, observed or handed back
        if dense:
            self.dense.serve()
        if checkpoint_due:
            with self.stopwatch.paused():
                self.checkpoint(self.checkpoints.path)
        if observed:
            with self.stopwatch.paused():  # as the observers by time: the loop's wall is the stepping's own
                self.observers.call_steps(self)
        if signum:
            with self.stopwatch.paused():
                self.interrupts.stop(self, signum)
        self.progress.tick(self)
        return True

    def _check(self):
        problem = self.guard.check(self.step_count, self.t)
        if problem is not None:
            self._fail(problem)

    def _check_unchecked(self):  # (before an adaptation, at the end of a stretch of steps)
        if self.guard.kept_step != self.step_count:
            self._check()

    @contextlib.contextmanager
    def _stepping(self):
        """Time spent in this block is added to ``wall``; the clock is left at the run's time."""
        with self.stopwatch.running() as tick:
            self.progress.start(tick, self.step_count, self.t)
            try:
                yield
            finally:
                self.system.clock.t = self.t

    # --- checkpoints and failure --------------------------------------------------------------
    def checkpoint(self, path, **extra):
        """Write the whole state to ``path`` (collective): ``.npz`` gathered on rank 0, ``.ckpt`` per rank."""
        check(self._dense_t is None, "checkpoint", "an observer shown a state between two steps (dense output) "
              "cannot checkpoint it: the run's own state is at its step's end; observe by steps, or write the "
              "checkpoint after advance_to", self._dense_t)
        return self.checkpoints.write(self, path, **extra)

    def restore(self, path, force=False):
        """Continue from a checkpoint written by :meth:`checkpoint` (collective; any number of ranks); one of
        another configuration is refused unless ``force``.  What this run was given replaces the
        checkpoint's (:meth:`StepControl.restart`).  Returns what differs and what was replaced (lines)."""
        data = self.checkpoints.read(self, path, force)
        replaced = self.control.restart(data)
        self.step_count = int(data["steps"])
        self.checkpoints.schedule(self.control.dt, by_time=self.control.adaptive is not None, t=self.t)
        self.system.clock.t = self.t
        self.guard.keep(self.step_count, self.t)
        return [str(d) for d in data["differences"]] + replaced

    def _fail(self, what):
        with self.stopwatch.paused():
            bad_step, bad_t, checked = self.step_count, self.t, self.guard.kept_step  # the last checked step
            culprit = self.guard.restore()
            self.step_count = self.guard.kept_step
            self.control.fall_back(self.guard.kept_t, self.step_count)
            where = self.checkpoints.write_failure(self)
            cause = self.control.likely_cause()
        raise InstabilityError(
            f"unstable at step {bad_step} (t = {bad_t:.6g})"
            + (f" (found by the check every {self.guard.every} steps; step {checked} was the last "
               "checked good one)" if bad_step > checked + 1 else "")
            + f": {what}{culprit}; {cause}; last good state (step {self.step_count}, t = {self.t:.6g}): {where}")
