"""Implicit network stepping: the UFL Hessian, Newton's method through PETSc, stability and order."""

import numpy as np
import pytest
from mpi4py import MPI

from fem_poroib import meshes
from fem_poroib.errors import ParameterError
from fem_poroib.forces import HyperelasticForce, SpringForce, neo_hookean
from fem_poroib.stepping import SDIRK2, NetworkNewton, Simulation, elastic_spectral_radius, spectral_radius, stable_dt
from fem_poroib.structures import Network
from fem_poroib.system import PoroelasticSystem

from test_integrators import _errors, build


def _assembled_stiffness_times(force, v):
    """K v with K the assembled UFL Hessian, for an owned (n, d) direction v."""
    from fem_poroib import compat

    A = compat.create_matrix(force.stiffness_form())
    compat.assemble_matrix_into(A, force.stiffness_form())
    x, y = A.createVecRight(), A.createVecLeft()
    x.array[:] = v.ravel()
    A.mult(x, y)
    return y.array.reshape(v.shape)


@pytest.mark.parametrize("model", ["neo-hookean", "spring"])
def test_hessian_matches_finite_differences_of_the_force(model):
    """K v = −(F(q + εv) − F(q − εv))/2ε for the energy's second UFL derivative, at a strained state."""
    net = Network(meshes.disk(MPI.COMM_WORLD, h=1.0 / 16))
    rng = np.random.default_rng(1)
    net.set_displacement(lambda s: 0.05 * (s - 0.5) + 0.01 * np.sin(7 * s[:, ::-1]))
    force = HyperelasticForce(net, neo_hookean(1.0, 3.0)) if model == "neo-hookean" else SpringForce(net, 1.0)
    v = rng.standard_normal(net.q_owned.shape)
    Kv = _assembled_stiffness_times(force, v)
    q0 = net.q_owned.copy()
    eps = 1e-6
    net.q_owned[:] = q0 + eps * v
    net.update_ghosts()
    Fp = force.compute().copy()
    net.q_owned[:] = q0 - eps * v
    net.update_ghosts()
    Fm = force.compute().copy()
    net.q_owned[:] = q0
    net.update_ghosts()
    fd = -(Fp - Fm) / (2 * eps)
    assert np.abs(Kv - fd).max() <= 1e-6 * np.abs(Kv).max()


def test_newton_solves_the_drag_equation():
    """ξ w (q − q_Z)/(aΔt) = F̃(q) to the tolerance, and the factorisation is kept across solves."""
    net = Network(meshes.disk(MPI.COMM_WORLD, h=1.0 / 16))
    net.set_displacement(lambda s: 0.02 * (s - 0.5))
    force = HyperelasticForce(net, neo_hookean(1.0, 1.0))
    newton = NetworkNewton(net, force, drag=1.0)
    target = net.q_owned.copy()
    for a_dt in (0.05, 0.05):
        newton.solve(target, a_dt)
        r = net.dA[:, None] * (net.q_owned - target) / a_dt - force.compute()
        assert np.abs(r).max() <= 1e-8 * np.abs(force.compute()).max()
    assert newton.stats["factorizations"] == 1 and newton.stats["solves"] == 2
    assert newton.timers["factorise"] > 0 and newton.timers["substitute"] > 0 and newton.timers["assemble"] > 0


def test_a_zero_pivot_of_petscs_lu_switches_to_mumps():
    """On one rank the factorisation is PETSc's own LU, which does not pivot; a zero pivot (here the first
    diagonal entry zeroed, in the natural ordering) switches the solver to MUMPS, which pivots, and the
    system is solved."""
    from petsc4py import PETSc

    if not PETSc.Sys.hasExternalPackage("mumps"):
        pytest.skip("needs PETSc with MUMPS")
    net = Network(meshes.disk(MPI.COMM_WORLD, h=1.0 / 8))
    newton = NetworkNewton(net, HyperelasticForce(net, neo_hookean(1.0, 1.0)), drag=1.0)
    assert newton.ksp.getPC().getFactorSolverType() == "petsc"
    newton.ksp.getPC().setFactorOrdering("natural")  # so that the zeroed entry is the first pivot, whatever
    newton._refactor(1.0)                             # ordering PETSc's version would choose
    newton._A.setValue(0, 0, 0.0)
    newton._A.assemble()
    newton.ksp.setOperators(newton._A)
    newton._r.array[:] = 1.0
    newton._linear_solve("with a zero pivot")
    assert newton.ksp.getPC().getFactorSolverType() == "mumps" and newton.stats["pivoting_switches"] == 1
    product = newton._dq.duplicate()
    newton._A.mult(newton._dq, product)
    assert np.abs(product.array - 1.0).max() < 1e-9


@pytest.mark.parametrize("path", ["compiled", "dolfinx"])
def test_the_newton_matrix_has_the_nodes_block_size(path):
    """The Hessian's matrix groups each node's d unknowns (block size d) on both force paths, as dolfinx
    makes it (the compiled path's matrix had lost it)."""
    for dim, mesh in ((2, meshes.disk(MPI.COMM_WORLD, h=1.0 / 16)), (3, meshes.ball(MPI.COMM_WORLD, h=0.15))):
        net = Network(mesh)
        force = HyperelasticForce(net, neo_hookean(1.0, 1.0), force_path=path)
        newton = NetworkNewton(net, force, drag=1.0)
        assert newton._A.getBlockSize() == dim, (path, dim)


def test_implicit_needs_an_energy_network():
    from fem_poroib.forces import CurveTension
    from fem_poroib.structures import Curve
    from fem_poroib.system import Body, ImmersedSystem

    curve = Curve.circle((0.5, 0.5), 0.2, 64)
    system = ImmersedSystem([Body(curve, drag=1.0)], [CurveTension(curve, 1.0, 1.0)])
    with pytest.raises(ParameterError, match="integrator: backward-euler needs a network with an energy force"):
        Simulation(system, integrator="backward-euler", dt=1e-3)


@pytest.mark.parametrize("name", ["backward-euler", "sdirk2"])
def test_stable_at_100x_the_explicit_limit(name):
    """In the fluid, at 100x forward Euler's limit, the disk relaxes monotonically and stays accurate."""
    system = build(fluid=True)
    dt_e = stable_dt(system)
    q0 = system.network.q_owned.copy()
    sim = Simulation(system, integrator=name, dt=100 * dt_e)
    sizes = []
    for _ in range(10):
        sim.advance(1)
        sizes.append(np.abs(system.network.q_owned).max())
    assert sizes[-1] < 0.5 * np.abs(q0).max() and all(b < a for a, b in zip(sizes, sizes[1:]))


def test_backward_euler_is_first_order():
    e1, e2 = _errors("backward-euler", (4.0, 2.0))
    assert 1.8 < e1 / e2 < 2.2, (e1, e2)


@pytest.mark.parametrize("coupling", ["lagged", "iterated"])
def test_sdirk2_is_second_order_in_the_fluid(coupling):
    e1, e2 = _errors(lambda system: SDIRK2(system, coupling=coupling), (8.0, 4.0), fluid=True)
    assert 3.5 < e1 / e2 < 4.6, (e1, e2)


@pytest.mark.parametrize("model", ["neo-hookean", "spring"])
def test_hessian_eigenvalue_predicts_the_network_limit(model):
    """Without a fluid the network operator (ξW)⁻¹K is the whole linearisation: its largest eigenvalue
    (UFL Hessian, lumped mass) equals the power-iteration estimate on the velocities."""
    net = Network(meshes.disk(MPI.COMM_WORLD, h=1.0 / 32))
    net.set_displacement(lambda s: 1e-4 * (s - 0.5))
    force = HyperelasticForce(net, neo_hookean(0.05, 0.05)) if model == "neo-hookean" else SpringForce(net, 0.05)
    system = PoroelasticSystem(net, [force], xi=2.0)
    lam = elastic_spectral_radius(net, force, 2.0)
    assert abs(lam / spectral_radius(system) - 1) < 0.01


def test_implicit_in_parallel_matches_serial(tmp_path):
    """SDIRK2 (Newton with MUMPS) under mpirun -n 2 gives the serial displacement to 1e-10."""
    from helpers import launch

    root = __import__("pathlib").Path(__file__).resolve().parent.parent
    saves = {}
    for n in (1, 2):
        saves[n] = tmp_path / f"r{n}.npz"
        r = launch([root / "demos" / "radial_relaxation.py", "--N", "32", "--integrator", "sdirk2", "--dt", "0.01",
                    "--t-end", "0.05", "--save", saves[n]], nproc=n)
        assert r.returncode == 0, r.stderr
    a, b = np.load(saves[1]), np.load(saves[2])
    assert a["q"].shape == b["q"].shape and np.abs(a["q"] - b["q"]).max() <= 1e-10 * np.abs(a["q"]).max()


def test_every_hard_case_runs_implicitly_or_stops_with_the_documented_error():
    """Each case of benchmarks/stability.py (on a coarser grid) at 40x its explicit limit with SDIRK2."""
    import sys

    from fem_poroib.errors import InstabilityError
    sys.path.insert(0, str(__import__("pathlib").Path(__file__).resolve().parent.parent / "benchmarks"))
    import stability

    for case in stability.CASES:
        case = dict(case, N=min(case["N"], 32))
        system, force, q0, noise, _ = stability.build(case, MPI.COMM_WORLD)
        stability.reset(system, q0, noise)
        dt = 40 * 2.0 / elastic_spectral_radius(system.network, force, case["xi"])
        sim = Simulation(system, integrator=SDIRK2(system), dt=dt)
        try:
            sim.advance(5)
        except InstabilityError as exc:  # allowed, with the documented message
            assert "unstable at step" in str(exc) and "last good state" in str(exc), case["name"]
            continue
        assert np.all(np.isfinite(system.network.q_owned)) and system.state_check() is None, case["name"]


def test_implicit_refuses_an_automatic_step():
    with pytest.raises(ParameterError, match="dt: auto is a safety factor of the explicit limit; the implicit sdirk2"):
        Simulation(build(fluid=False), integrator="sdirk2")
