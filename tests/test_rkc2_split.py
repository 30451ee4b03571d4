"""rkc2-split: rkc2's stages on the bodies' own drag, the fluid's velocity a forcing linear in time."""

import math
from pathlib import Path

import numpy as np
import pytest
from mpi4py import MPI

from fem_poroib import radial
from fem_poroib.errors import ParameterError
from fem_poroib.scene import build, load_scene
from fem_poroib.stepping import Simulation
from fem_poroib.stepping.schemes import PartitionedChebyshev, RungeKuttaChebyshev
from fem_poroib.structures import Curve
from fem_poroib.system import Body, ImmersedSystem

DEMOS = Path(__file__).resolve().parent.parent / "demos"


def test_estimate_is_the_local_error_for_a_forcing_quadratic_in_time():
    """No forces, a uniform background flow u = (a t², 0): the model's linear forcing misses the
    flow's curvature, and the estimate is that error exactly (rkc2's own part vanishes: a
    second-order scheme integrates a linear forcing exactly), at any stage count."""
    a, t0, dt = 3.0, 0.3, 0.1
    for stages in (2, 5, 9):
        curve = Curve.circle((0.5, 0.5), 0.2, 16, MPI.COMM_SELF, name="ring")
        flow = lambda X, t: np.column_stack([np.full(len(X), a * t * t), np.zeros(len(X))])  # noqa: E731
        system = ImmersedSystem([Body(curve, drag=1.0)], [], comm=MPI.COMM_SELF, background=flow)
        before = curve.X.copy()
        system.clock.t = t0
        errors, _ = PartitionedChebyshev(system, stages=stages).attempt(dt)
        moved = curve.X[:, 0] - before[:, 0]
        exact = a * ((t0 + dt) ** 3 - t0 ** 3) / 3.0
        assert np.abs(curve.X[:, 1] - before[:, 1]).max() < 1e-13  # rounding of the stage recurrence
        assert np.allclose(errors[0][:, 0], abs(exact - moved), rtol=1e-9, atol=1e-16), (errors[0][0], exact - moved)
        assert abs(exact - moved[0]) > 1e-5  # the forcing's error is there to be estimated


def smooth_disk_state():
    """The disk in a fluid of low viscosity (so that the fluid's part matters), after its initial layer."""
    sim, _ = radial.setup(N=32, integrator="heun", mu=0.01)
    sim.advance_to(0.02)
    return sim.system, sim.system.copy_state()


def test_one_step_differs_from_rkc2_by_a_third_order_local_error():
    """From a smooth state, one step of each at the same stage count: the forcing's O(Δt²) error over
    the step makes rkc2-split differ from rkc2 like Δt³ (halving Δt divides it by 8); the estimate
    is O(Δt³) too, and is the larger of the two."""
    system, saved = smooth_disk_state()
    for stages in (5, 8):
        diffs, estimates = [], []
        for dt in (0.004, 0.002, 0.001):
            ends = []
            for cls in (RungeKuttaChebyshev, PartitionedChebyshev):
                system.set_state(saved)
                system.sync()
                system.clock.t = 0.02
                cls(system, stages=stages).step(dt)
                ends.append(system.bodies[0].structure.owned_state.copy())
            diffs.append(float(np.linalg.norm(ends[1] - ends[0])))
            system.set_state(saved)
            system.sync()
            system.clock.t = 0.02
            errors, _ = PartitionedChebyshev(system, stages=stages).attempt(dt)
            estimates.append(float(np.linalg.norm(errors[0])))
        for d in (diffs, estimates):
            ratios = [d[0] / d[1], d[1] / d[2]]
            assert all(6.5 < r < 9 for r in ratios), (stages, d, ratios)
        assert all(d < e for d, e in zip(diffs, estimates))


def test_adaptive_run_agrees_with_rkc2_and_its_error_follows_the_tolerance():
    """The disk in the fluid (N = 16, μ = 0.05) to t = 0.05, against Heun at a fortieth of the
    explicit step (at a tenth its own error, 5e-7, is that of rtol 1e-5): each tenfold cut in rtol
    cuts the error by 3-30, and at each tolerance the run is rkc2's to within a tenth of rkc2's
    own error."""
    from fem_poroib.reference import normalized_errors

    auto = radial.setup(N=16, mu=0.05)[0].dt
    ref, problem = radial.setup(N=16, integrator="heun", dt=auto / 40, mu=0.05)
    ref.advance_to(0.05)
    q_ref = ref.system.network.q_owned.copy()
    errs = {}
    for name in ("rkc2", "rkc2-split"):
        for rtol in (1e-3, 1e-4, 1e-5):
            sim, _ = radial.setup(N=16, integrator=name, rtol=rtol, t_end=0.05, mu=0.05)
            sim.advance_to(0.05)
            assert sim.t == 0.05
            net = sim.system.network
            errs[name, rtol] = normalized_errors(net.q_owned, q_ref, net.dA, problem.q_max, comm=net.comm)["L2"]
    split = [errs["rkc2-split", r] for r in (1e-3, 1e-4, 1e-5)]
    assert all(3 < a / b < 30 for a, b in zip(split[:-1], split[1:])), split
    for rtol in (1e-3, 1e-4, 1e-5):
        assert abs(errs["rkc2-split", rtol] - errs["rkc2", rtol]) < 0.1 * errs["rkc2", rtol], errs


def test_a_stiff_fluid_part_bounds_the_step():
    """The blebbing cell's membrane moves with the fluid: the forcing is stiff (its spectral radius
    hundreds), and every error-controlled step stays below the bound 1/ρ_g it sets; a fixed Δt
    above the bound is refused with a one-line error naming dt."""
    built = build(load_scene(DEMOS / "bleb_poroelastic_per_point.toml"))
    sim = Simulation(built.system, "rkc2-split", rtol=1e-1, t_end=0.05)
    sim.advance(8)
    bound = sim.integrator.step_limit()
    assert sim.integrator.forcing_rho > 100 and math.isfinite(bound)
    assert sim.control.adaptive.stats()["dt_max"] <= bound * (1 + 1e-12)
    built = build(load_scene(DEMOS / "bleb_poroelastic_per_point.toml"))
    with pytest.raises(ParameterError, match=r"^dt: rkc2-split takes a part of the system explicitly that limits "
                                             r"dt to [0-9.e-]+ here"):
        Simulation(built.system, "rkc2-split", dt=10 * bound, t_end=0.05)


def test_without_a_fluid_it_is_rkc2():
    """With no fluid (and no background flow) the forcing is zero and the step is rkc2's, bit for bit."""
    from fem_poroib.forces.curves import CurveTension

    ends = []
    for cls in (RungeKuttaChebyshev, PartitionedChebyshev):
        curve = Curve.circle((0.0, 0.0), 1.0, 32, MPI.COMM_SELF, name="ring")
        system = ImmersedSystem([Body(curve, drag=1.0)], [CurveTension(curve, 0.5, 2.0)], comm=MPI.COMM_SELF)
        integ = cls(system, stages=6)
        for _ in range(5):
            integ.step(0.01)
        ends.append(curve.X.copy())
    assert np.array_equal(ends[0], ends[1])
