"""Integrators: the registry, the default time step, and what an unstable run does."""

import numpy as np
import pytest
from mpi4py import MPI

from fem_poroib import meshes
from fem_poroib.errors import InstabilityError, ParameterError
from fem_poroib.forces import HyperelasticForce, neo_hookean
from fem_poroib.integrators import INTEGRATORS, Simulation, get_integrator, nice_dt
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
    sim = Simulation(system, dt=1e-2, failure_path=path)
    with pytest.raises(InstabilityError) as info:
        sim.advance(10_000)
    msg = str(info.value)
    assert "unstable at step" in msg and "estimated largest stable dt" in msg and str(path) in msg
    if net.comm.rank == 0:
        saved = np.load(path)
        assert np.all(np.isfinite(saved["q"]))
        assert int(saved["steps"]) == sim.step_count
    assert np.all(np.isfinite(net.q_owned))  # the last good state was restored


def test_checkpoint_restart_is_identical(tmp_path):
    """40 steps straight, or 25 + checkpoint + restart in a new Simulation + 15: the same state, bit for bit."""
    system = build(fluid=True)
    net = system.network
    q0 = net.q_local.copy()
    sim = Simulation(system, dt=2e-4)
    sim.advance(40)
    straight = net.q_local.copy()
    net.q_local[:] = q0
    sim = Simulation(system, dt=2e-4, checkpoint_path=tmp_path / "c.npz", checkpoint_every=25)
    sim.advance(30)  # checkpoint at step 25, then 5 more steps that the restart forgets
    net.q_local[:] = q0
    again = Simulation(system, dt=1e-3)  # a different dt: the checkpoint's is used
    again.restore(tmp_path / "c.npz")
    assert again.step_count == 25 and again.dt == 2e-4
    again.advance(15)
    assert np.array_equal(net.q_local, straight)
    assert abs(again.t - 40 * 2e-4) < 1e-15


def test_restart_refuses_another_network(tmp_path):
    system = build(fluid=False)
    Simulation(system, dt=1e-4).checkpoint(tmp_path / "c.npz")
    other = build(fluid=False, N=16)
    with pytest.raises(ParameterError, match="restart: the checkpoint.s network is another network"):
        Simulation(other, dt=1e-4).restore(tmp_path / "c.npz")
    with pytest.raises(ParameterError, match="restart: not a readable checkpoint"):
        Simulation(other, dt=1e-4).restore(tmp_path / "missing.npz")
