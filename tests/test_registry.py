"""Every registered integrator, by the same tests: its declared order, and a restart that continues exactly.

The problem is linear: the radial disk of the paper's Sec. 3 with the linear material (eq. 21),
whose energy is quadratic, relaxing through the fluid it drags.  A scheme added to the registry
is tested here without a line of this file changing.
"""

import math

import numpy as np
import pytest
from mpi4py import MPI

from fem_poroib import meshes
from fem_poroib.errors import ParameterError
from fem_poroib.fluid import FluidCoupling
from fem_poroib.forces import HyperelasticForce, linear_elastic
from fem_poroib.stepping import INTEGRATORS, Integrator, Simulation, register, stable_dt
from fem_poroib.structures import Network
from fem_poroib.system import PoroelasticSystem

T_FACTOR = 40  # the run length in units of forward Euler's limit


def linear_problem(N=32):
    net = Network(meshes.disk(MPI.COMM_WORLD, h=1.0 / N))
    net.set_displacement(lambda s: 1e-4 * (s - 0.5))
    force = HyperelasticForce(net, linear_elastic(0.05, 0.05))
    return PoroelasticSystem(net, [force], xi=1.0, fluid=FluidCoupling.build(N, mu=1.0, comm=net.comm))


@pytest.fixture(scope="module")
def problem():
    system = linear_problem()
    return system, system.network.q_local.copy(), stable_dt(system)


def run(problem, name, dt):
    system, q0, dt_e = problem
    system.network.q_local[:] = q0
    sim = Simulation(system, integrator=name, dt=dt)
    sim.advance_to(T_FACTOR * dt_e)
    assert abs(sim.t - T_FACTOR * dt_e) < 1e-9 * sim.t
    return system.network.q_owned.copy()


def test_every_scheme_declares_what_it_is():
    assert list(INTEGRATORS) == ["explicit-euler", "heun", "rkc2", "rkc2-split", "backward-euler", "sdirk2"]
    for name, cls in INTEGRATORS.items():
        assert issubclass(cls, Integrator) and cls.name == name and cls.citation
        assert isinstance(cls.order, int) and cls.order >= 1 and isinstance(cls.implicit, bool)


def test_register_refuses_an_undeclared_scheme():
    class NoOrder(Integrator):
        name, citation = "no-order", "nobody"

        def step(self, dt):
            pass

        def stability_limit(self, rho):
            return 2.0 / rho

    with pytest.raises(TypeError, match="order"):
        register(NoOrder)
    NoOrder.order = 1
    NoOrder.name = "heun"
    with pytest.raises(TypeError, match="taken"):
        register(NoOrder)
    assert INTEGRATORS["heun"].__name__ == "Heun"
    with pytest.raises(ParameterError, match="integrator"):
        Simulation(linear_problem(16), integrator="no-order", dt=1e-3)


@pytest.mark.parametrize("name", list(INTEGRATORS))
def test_measured_order_is_the_declared_order(problem, name):
    """Errors at Δt and Δt/2 (against Heun at Δt/64) fall by 2^order, within a quarter of an order."""
    dt_e = problem[2]
    reference = run(problem, "heun", dt_e / 64)
    scale = np.abs(reference).max()
    e1, e2 = (np.abs(run(problem, name, f * dt_e) - reference).max() / scale for f in (0.5, 0.25))
    order = INTEGRATORS[name].order
    assert abs(math.log2(e1 / e2) - order) < 0.25, (name, e1, e2, math.log2(e1 / e2))


@pytest.mark.parametrize("name", list(INTEGRATORS))
def test_restart_mid_run_continues_as_if_never_stopped(problem, name, tmp_path):
    """A checkpoint written mid-run and restored into a new Simulation ends where the straight run ends.

    Bit for bit for the explicit schemes (their state is the positions, the clock and rkc2's
    stages, all in the checkpoint).  The implicit ones agree to Newton's tolerance: Newton keeps its
    LU factorisation across steps while it still converges fast, and a restarted run factorises
    afresh at its first step, so its iterates differ below the tolerance (rtol 1e-10)."""
    system, q0, dt_e = problem
    dt = 0.5 * dt_e if not INTEGRATORS[name].implicit else 4 * dt_e
    options = dict(integrator=name, dt=dt, adapt_every=5 * dt)  # rkc2 re-chooses its stages as it runs
    system.network.q_local[:] = q0
    straight = Simulation(system, **options)
    straight.advance(7)
    straight.checkpoint(tmp_path / "mid.npz")
    straight.advance(9)
    expected, t_end = system.network.q_owned.copy(), straight.t
    system.network.q_local[:] = 0.0
    again = Simulation(system, **options)
    again.restore(tmp_path / "mid.npz")
    assert again.step_count == 7
    again.advance(9)
    assert again.t == t_end
    if INTEGRATORS[name].implicit:
        assert np.abs(system.network.q_owned - expected).max() <= 1e-8 * np.abs(expected).max()
    else:
        assert np.array_equal(system.network.q_owned, expected)
