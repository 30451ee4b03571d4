"""The rotational mode of the 25%-expanded disk (demos/torque_modes.py, paper App. B): the energy's
curvature along a rigid turn from the UFL Hessian against its closed form and a second difference
of the energy, and short runs of a seeded turn, free and held, against the rates it predicts."""

from pathlib import Path

import numpy as np
import pytest
from mpi4py import MPI

from fem_poroib import radial
from fem_poroib.cli import load_script
from fem_poroib.forces import HyperelasticForce, get_material
from fem_poroib.reference import RadialProblem

DEMO = load_script(Path(__file__).resolve().parent.parent / "demos" / "torque_modes.py")
PROBLEM = RadialProblem(a=DEMO.EXPANSION)
serial = pytest.mark.skipif(MPI.COMM_WORLD.size > 1, reason="serial checks")


@pytest.fixture(scope="module")
def expanded():
    """The disk expanded by 25% (h = 1/16) and each model's force on it."""
    net = radial.network(PROBLEM, 1.0 / 16)
    return net, {m: HyperelasticForce(net, get_material(m, mu_E=PROBLEM.mu_E, lambda_E=PROBLEM.lambda_E))
                 for m in DEMO.MODELS}


def second_difference(f, step):
    return (f(-step) - 2 * f(0.0) + f(step)) / step**2


def test_second_variation_is_the_energy_curvature_along_a_line(expanded):
    """EnergyForce.second_variation(v) against a second difference of E[q + t v], for a non-rigid v."""
    net, forces = expanded
    rng = np.random.default_rng(3)
    v = rng.standard_normal((net.n_owned, 2)) * 1e-2
    q0 = net.q_local.copy()
    for force in forces.values():
        def E(t):
            net.q_owned[:] = q0[: net.n_owned] + t * v
            net.update_ghosts()
            return force.energy()

        fd = second_difference(E, 1e-4)
        net.q_local[:] = q0
        exact = force.second_variation(v)
        assert exact > 0 and abs(exact - fd) <= 1e-5 * exact


def test_energy_along_a_rigid_turn(expanded):
    """Linear: d²E/dφ² = −2(2μ_E + 2λ_E)α(α − 1)|Ω| (the Hessian part vᵀHv is zero: all of it is the
    gradient along the arc's inward bend); neo-Hookean: zero, vᵀHv balancing ∇E·X'.  Both against
    the energy sampled at φ = ±10⁻³."""
    net, forces = expanded
    lin = DEMO.arc_curvature(forces["linear"], net)
    alpha = 1 + DEMO.EXPANSION
    closed = -2 * (2 * PROBLEM.mu_E + 2 * PROBLEM.lambda_E) * alpha * (alpha - 1) * net.reference_volume
    sampled = second_difference(lambda phi: DEMO.energy_along_arc(forces["linear"], net, [phi])[0], 1e-3)
    assert abs(lin["vHv"]) <= 1e-12 * lin["gradE_X"]
    assert abs(lin["d2E_dphi2"] / closed - 1) < 1e-12
    assert closed < 0 and abs(sampled / closed - 1) < 1e-4
    nh = DEMO.arc_curvature(forces["neo-hookean"], net)
    sampled = second_difference(lambda phi: DEMO.energy_along_arc(forces["neo-hookean"], net, [phi])[0], 1e-3)
    assert nh["vHv"] > 0.5 * lin["gradE_X"] and abs(nh["d2E_dphi2"]) <= 1e-12 * nh["vHv"]
    assert abs(sampled) < 1e-7 * abs(closed)
    # eq. (2) with the drag alone: σ = 4(2μ_E + 2λ_E)(α − 1)/(α ξ R²) for the continuous disk
    sigma = -lin["d2E_dphi2"] / (PROBLEM.xi * lin["I"])
    continuous = 4 * (2 * PROBLEM.mu_E + 2 * PROBLEM.lambda_E) * (alpha - 1) / (alpha * PROBLEM.xi * PROBLEM.R**2)
    assert abs(sigma / continuous - 1) < 0.03


def test_free_relaxation_through_the_drag_keeps_the_linear_turn():
    """Drag alone, free: the linear force has no component along e_z × (s − c), so the turn of the
    displacement ε is kept to rounding while the angle φ ≈ ε/α grows as the disk shrinks, as eq. (2)
    predicts; the neo-Hookean disk keeps φ (frame invariance) and ε falls with α."""
    lin = DEMO.run_one("linear", 16, 0.1, 1e-2, held=False, fluid=False, every=5, comm=MPI.COMM_WORLD)
    assert abs(lin["growth_eps"] - 1) < 1e-9
    assert lin["growth_phi"] > 1.1 and abs(lin["growth_phi"] / lin["growth_predicted"] - 1) < 3e-3
    assert lin["relaxation_rate"] > 5
    nh = DEMO.run_one("neo-hookean", 16, 0.1, 1e-2, held=False, fluid=False, every=5, comm=MPI.COMM_WORLD)
    assert abs(nh["growth_phi"] - 1) < 1e-3 and nh["growth_eps"] < 0.95  # 1e-4: the mesh's own q_θ


@serial
def test_held_linear_turn_grows_at_the_fastest_held_mode():
    """Held (every node back on its circle after each step), drag alone: the linear turn grows at the
    largest eigenvalue of the held Hessian, above the rigid-turn Rayleigh quotient; neo-Hookean: not at all."""
    sim, _ = DEMO.setup("linear", 16, 0.0, fluid=False)
    net, force = sim.system.network, sim.system.forces[0]
    fastest = DEMO.held_rate(force, net, PROBLEM.xi)
    rigid = -DEMO.arc_curvature(force, net)["d2E_dphi2"] / (PROBLEM.xi * DEMO.arc_curvature(force, net)["I"])
    assert fastest > 1.05 * rigid > 1.5
    lin = DEMO.run_one("linear", 16, 0.6, 1e-3, held=True, fluid=False, every=5, comm=MPI.COMM_WORLD)
    assert abs(lin["rate_measured"] / fastest - 1) < 0.02
    nh = DEMO.run_one("neo-hookean", 16, 0.6, 1e-3, held=True, fluid=False, every=5, comm=MPI.COMM_WORLD)
    assert abs(nh["rate_measured"]) < 1e-3 and abs(nh["growth_phi"] - 1) < 1e-3
