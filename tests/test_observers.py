"""Observers of a run (Simulation.observe): called every n steps or every Δt of simulated time, on checked
states, with the same results as a script's own loop of advance_to."""

import numpy as np
import pytest

from fem_poroib.errors import ParameterError
from fem_poroib.radial import setup as radial_setup  # (not "setup": pytest would call it)


def loop_of_advance_to(times, **options):
    sim, _ = radial_setup(N=32, **options)
    seen = []
    for t in times:
        sim.advance_to(t)
        seen.append((sim.t, float(np.abs(sim.system.network.q_owned).max())))
    return sim, seen


@pytest.mark.parametrize("options", [dict(dt=4e-4), dict(integrator="rkc2", rtol=1e-3, t_end=0.05, dense_output=False)],
                         ids=["fixed", "error-controlled, no dense output"])
def test_an_observer_by_time_is_a_loop_of_advance_to(options):
    """Every 0.01 to t = 0.05 (the first call at t = 0): the times, the values seen and the final state are
    those of advance_to(0.01 k) one by one, bit for bit (a step ends at each observation time)."""
    sim, _ = radial_setup(N=32, **options)
    seen = []
    sim.observe(lambda s: seen.append((s.t, float(np.abs(s.system.network.q_owned).max()))), every=0.01)
    sim.advance_to(0.05)
    loop, expected = loop_of_advance_to([0.0, 0.01, 0.02, 0.03, 0.04, 0.05], **options)
    assert [t for t, _ in seen] == pytest.approx([0.0, 0.01, 0.02, 0.03, 0.04, 0.05], abs=1e-12)
    assert seen == expected
    assert np.array_equal(sim.system.network.q_owned, loop.system.network.q_owned)
    assert sim.step_count == loop.step_count


@pytest.mark.parametrize("integrator, rtol", [("rkc2", 1e-3), ("heun", 1e-4), ("explicit-euler", 1e-3),
                                               ("sdirk2", 1e-3)])
def test_with_dense_output_sampling_changes_no_step(integrator, rtol):
    """Error-controlled, an observer every 0.001 (far more often than the steps): the run takes the steps of a
    run without observers and ends in its state bit for bit; what the observer sees between steps (the cubic
    Hermite interpolant) is the exact series to the run's own accuracy, and within the tolerance of the
    values a run that ends a step at each time sees."""
    from fem_poroib.radial import errors
    from fem_poroib.reference import RadialExact

    T = 0.05
    plain, problem = radial_setup(N=32, integrator=integrator, rtol=rtol, t_end=T)
    plain.advance_to(T)
    reference = RadialExact(problem)
    runs = {}
    for dense in (True, False):
        sim, _ = radial_setup(N=32, integrator=integrator, rtol=rtol, t_end=T, dense_output=dense)
        seen = []
        sim.observe(lambda s: seen.append((s.t, errors(s, problem, reference, s.t)[0],
                                           s.system.network.q_owned.copy())), every=0.001)
        sim.advance_to(T)
        runs[dense] = sim, seen
    sim, seen = runs[True]
    stopping, seen_stopping = runs[False]
    assert sim.step_count == plain.step_count < stopping.step_count
    assert np.array_equal(sim.system.network.q_owned, plain.system.network.q_owned)
    assert [t for t, _, _ in seen] == pytest.approx(np.arange(51) * 0.001, abs=1e-12)
    assert sim.dense.served == 49  # t = 0 and t = T are the run's own states
    scale = np.abs(plain.system.network.q_owned).max()
    for (t, err, q), (_, err_stop, q_stop) in zip(seen, seen_stopping):
        assert err <= 1.2 * err_stop + 2 * rtol, (t, err, err_stop)  # L2 against the exact series, / q_max
        assert np.abs(q - q_stop).max() <= 3 * rtol * scale, t


def test_an_observer_between_steps_cannot_checkpoint(tmp_path):
    """The state an observer is shown between two steps is not the run's: a checkpoint of it is refused in one
    line (a restart from it would continue from a state no step reached)."""
    from fem_poroib.errors import ParameterError

    sim, _ = radial_setup(N=32, integrator="rkc2", rtol=1e-3, t_end=0.02)
    refused = []

    def keep(s):
        try:
            s.checkpoint(tmp_path / "c.npz")
        except ParameterError as exc:
            refused.append(str(exc))

    sim.observe(keep, every=0.001)
    sim.advance_to(0.02)
    assert refused and all(r.startswith("checkpoint: an observer shown a state between two steps") for r in refused)
    assert len(refused) == sim.dense.served


def test_dense_output_is_cubic_hermite():
    """The interpolant reproduces a cubic exactly (values and slopes at both ends)."""
    from fem_poroib.stepping.dense import hermite

    def f(t):
        return np.array([1.0 - 2.0 * t + 0.5 * t**2 + 3.0 * t**3])

    def df(t):
        return np.array([-2.0 + t + 9.0 * t**2])

    t0, h = 0.3, 0.7
    for theta in (0.0, 0.25, 0.6, 1.0):
        got = hermite(theta, h, f(t0), df(t0), f(t0 + h), df(t0 + h))
        assert got == pytest.approx(f(t0 + theta * h), rel=1e-13)


def test_an_observer_by_time_is_called_once_per_time_across_calls():
    sim, _ = radial_setup(N=32, dt=4e-4)
    times = []
    sim.observe(lambda s: times.append(round(s.t, 9)), every=0.004)
    for t in (0.002, 0.004, 0.004, 0.01):
        sim.advance_to(t)
    assert times == [0.0, 0.004, 0.008]


def test_an_observer_by_steps_sees_checked_states_only():
    """check_every = 10, an observer every 7 steps: it is called at steps 7, 14, 21 and each state it sees
    was checked (the guard's last good state is that step's)."""
    sim, _ = radial_setup(N=32, dt=4e-4, check_every=10)
    calls = []
    sim.observe(lambda s: calls.append((s.step_count, s.guard.kept_step)), steps=7)
    sim.advance(25)
    assert calls == [(7, 7), (14, 14), (21, 21)]


def test_observers_continue_after_a_restart(tmp_path):
    sim, _ = radial_setup(N=32, dt=4e-4, checkpoint_path=tmp_path / "c.npz")
    sim.advance_to(0.006)
    sim.checkpoint(tmp_path / "c.npz")
    again, _ = radial_setup(N=32, dt=4e-4)
    again.restore(tmp_path / "c.npz")
    times = []
    again.observe(lambda s: times.append(round(s.t, 9)), every=0.004)
    again.advance_to(0.016)
    assert times == [0.008, 0.012, 0.016]


@pytest.mark.parametrize("kwargs, name", [(dict(), "observer"), (dict(every=0.1, steps=2), "observer"),
                                          (dict(every=-1.0), "every"), (dict(steps=0), "steps"),
                                          (dict(every=float("nan")), "every")])
def test_bad_observers_are_refused(kwargs, name):
    sim, _ = radial_setup(N=32, dt=4e-4)
    with pytest.raises(ParameterError, match=f"^{name}: "):
        sim.observe(lambda s: None, **kwargs)
    with pytest.raises(ParameterError, match="^observer: must be callable"):
        sim.observe("not a function", every=0.1)
