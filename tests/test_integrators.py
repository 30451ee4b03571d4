"""Integrators: the registry, the default time step, and what an unstable run does."""

import numpy as np
import pytest
from mpi4py import MPI

from fem_poroib import meshes
from fem_poroib.errors import InstabilityError, ParameterError
from fem_poroib.forces import HyperelasticForce, neo_hookean
from fem_poroib.integrators import INTEGRATORS, Simulation, get_integrator, nice_dt
from fem_poroib.io import network_state, save_npz_atomic
from fem_poroib.structures import Network
from fem_poroib.system import FluidCoupling, PoroelasticSystem


def test_nice_dt():
    assert nice_dt(3.9e-4) == 2.5e-4
    assert nice_dt(4.27e-5) == 4e-5
    assert nice_dt(1e-4) == 1e-4
    assert nice_dt(1.99e-5) == 1.25e-5
    assert nice_dt(9.99) == 8.0
    for x in np.geomspace(1e-7, 1e2, 200):
        dt = nice_dt(x)
        assert x / 1.6 - 1e-20 <= dt <= x
        decade = 10.0 ** (np.floor(np.log10(dt)) + 3)  # 1000 x its decade is a whole number of steps
        assert abs(decade / dt - round(decade / dt)) < 1e-9
    with pytest.raises(ParameterError, match="dt"):
        nice_dt(0.0)


def test_registry():
    assert "explicit-euler" in INTEGRATORS
    for cls in INTEGRATORS.values():
        assert cls.citation
    with pytest.raises(ParameterError, match="integrator"):
        get_integrator("rk99")


def build(fluid=True, N=32):
    net = Network(meshes.disk(MPI.COMM_WORLD, h=1.0 / N))
    net.set_displacement(lambda s: 1e-4 * (s - 0.5))
    force = HyperelasticForce(net, neo_hookean(0.05, 0.05))
    coupling = FluidCoupling.build(N, mu=1.0, comm=net.comm) if fluid else None
    return PoroelasticSystem(net, [force], xi=1.0, fluid=coupling)


@pytest.mark.parametrize("fluid", [True, False], ids=["fluid", "no-fluid"])
def test_stability_estimate_is_sharp(fluid):
    """The run is stable just below the estimated limit and blows up just above it."""
    system = build(fluid)
    q0 = system.network.q_local.copy()
    dt_stable = Simulation(system, dt=1.0).estimate_stable_dt()
    growth = {}
    for factor in (0.9, 1.15):
        system.network.q_local[:] = q0
        sim = Simulation(system, dt=factor * dt_stable)
        # perturb with rough noise so the fastest mode is excited
        rng = np.random.default_rng(0)
        system.network.q_owned[:] += 1e-7 * rng.standard_normal(system.network.q_owned.shape)
        system.network.update_ghosts()
        try:
            sim.advance(300)
            growth[factor] = np.abs(system.network.q_owned).max()
        except InstabilityError:
            growth[factor] = np.inf
    system.network.q_local[:] = q0
    assert growth[0.9] < 1e-4  # decays (initial max is 3e-5 + noise)
    assert growth[1.15] > 1e-3  # grows


def test_unstable_run_stops_with_message(tmp_path):
    system = build(fluid=True)
    net = system.network
    path = tmp_path / "last_good.npz"

    def writer(p, extra):
        state = network_state(net, **extra)
        if state is not None:
            save_npz_atomic(p, **state)

    sim = Simulation(system, dt=1e-2, failure_path=path, writer=writer)
    with pytest.raises(InstabilityError) as info:
        sim.advance(10_000)
    msg = str(info.value)
    assert "unstable at step" in msg and "estimated largest stable dt" in msg and str(path) in msg
    if net.comm.rank == 0:
        saved = np.load(path)
        assert np.all(np.isfinite(saved["q"]))
        assert int(saved["steps"]) == sim.step_count
    assert np.all(np.isfinite(net.q_owned))  # the last good state was restored
