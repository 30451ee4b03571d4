"""The radial relaxation problem of the paper's Sec. 3, built as a run: the validation case.

A disk of radius R = 0.3 centred in the periodic box [0, 1]² (in 3-D a ball in the unit cube) is
expanded uniformly, q(r, 0) = a r with a = 10⁻⁴ (eq. 45), and relaxes back through the fluid it
drags; :mod:`fem_poroib.reference` holds its solution (eqs. 43–44).  This module builds the
network, its forces, the fluid and the :class:`~fem_poroib.stepping.Simulation`
(:func:`setup`), and measures a run against the reference (:func:`errors`).
``demos/radial_relaxation.py`` runs it from the command line; the convergence study, the torque
test and the benchmarks build their runs here too.
"""

import numpy as np
from mpi4py import MPI

from . import meshes
from .errors import check, is_real
from .fluid import FluidCoupling
from .fluid.kernels import DEFAULT_KERNEL
from .forces import elastic_force
from .reference import RadialProblem, normalized_errors, radial_displacement_field
from .stepping import Simulation, get_integrator
from .structures import Network
from .system import PoroelasticSystem

__all__ = ["CENTER", "CENTER_3D", "MAX_N", "MAX_N_3D", "MU_FLUID", "center", "network", "setup", "errors"]

CENTER = (0.5, 0.5)
CENTER_3D = (0.5, 0.5, 0.5)
MAX_N = 2048
MAX_N_3D = 128  # a 128³ grid and its ball of ~1.4·10⁶ tetrahedra: what one process holds
MU_FLUID = 1.0


def center(dim):
    """The centre of the disk (2-D) or the ball (3-D), as an array."""
    return np.asarray(CENTER if dim == 2 else CENTER_3D)


def network(problem, h, comm=MPI.COMM_WORLD, mesh=None, turn=0.0):
    """The disk or ball of ``problem`` meshed by gmsh with edge ``h`` (or read from the file ``mesh``),
    displaced by its initial state q(s, 0) = a (s − c), then turned rigidly about its centre by the
    angle ``turn`` (radians, 2-D only; 0 in the paper: a seeded rotation for App. B's torque test)."""
    check(is_real(turn) and (turn == 0 or problem.dim == 2), "turn", "must be a finite angle (2-D only)", turn)
    dim = problem.dim
    if mesh is not None:  # a mesh of the same disk or ball from elsewhere (any file meshio reads, or a .geo)
        msh = meshes.load(comm, mesh, gdim=dim)
    elif dim == 2:
        msh = meshes.disk(comm, R=problem.R, center=CENTER, h=h)
    else:
        msh = meshes.ball(comm, R=problem.R, center=CENTER_3D, h=h)
    net = Network(msh)
    c = center(dim)
    if mesh is not None:
        check_same_domain(net, problem, c, mesh)
    if turn == 0:
        net.set_displacement(lambda s: problem.a * (s - c))  # q(r, 0) = a r, radially
    else:
        cos, sin = np.cos(turn), np.sin(turn)
        turned = np.array([[cos, sin], [-sin, cos]])  # row vectors: x @ turned = R(turn) x
        net.set_displacement(lambda s: (1 + problem.a) * (s - c) @ turned - (s - c))
    return net


def check_same_domain(net, problem, c, mesh):
    """Refuse a mesh that is not the problem's disk or ball: its farthest node must lie within 2% of R
    from the centre, and its measure within 5% of πR² (4πR³/3) (collective).  The reference solution
    describes only that domain: against another one its errors would measure nothing."""
    R, dim = problem.R, problem.dim
    local = float(np.max(np.linalg.norm(net.s - c, axis=1))) if net.n_owned else 0.0
    r_max = net.comm.allreduce(local, op=MPI.MAX)
    exact = np.pi * R**2 if dim == 2 else 4.0 / 3.0 * np.pi * R**3
    check(abs(r_max / R - 1) <= 0.02 and abs(net.reference_volume / exact - 1) <= 0.05, "mesh",
          f"must mesh the problem's {'disk' if dim == 2 else 'ball'} of radius {R:g} centred at {tuple(c)} "
          f"(this mesh reaches {r_max:.4g} from the centre, measure {net.reference_volume:.4g} against {exact:.4g})",
          str(mesh))


def setup(N=64, model="neo-hookean", kernel=DEFAULT_KERNEL, dt=None, problem=None, mu=MU_FLUID, mesh=None,
          comm=MPI.COMM_WORLD, fft="auto", grid="auto", integrator="explicit-euler", coupling="lagged", turn=0.0,
          fluid=True, **run):
    """The run: (Simulation, problem) on an N-point grid with a mesh of edge 1/N.

    ``model`` is an elasticity model of :data:`fem_poroib.forces.ELASTICITY_MODELS`, ``coupling`` how an
    implicit ``integrator`` treats the fluid, ``turn`` a rigid turn of the initial disk (:func:`network`);
    ``fluid=False`` leaves the fluid out (the network moves through its drag alone, dX/dt = F/ξ; the
    grid then only sets the mesh edge 1/N); ``run`` holds the other
    :class:`~fem_poroib.stepping.Simulation` keywords (``t_end``, checkpoints, ``failure_path``, ...).
    """
    problem = problem or RadialProblem()
    dim = problem.dim
    top = MAX_N if dim == 2 else MAX_N_3D
    check(isinstance(N, int) and 16 <= N <= top and N % 2 == 0, "N",
          f"grid size must be an even integer in [16, {top}] in {dim}-D", N)
    net = network(problem, 1.0 / N, comm, mesh, turn)
    if fluid:  # before the force, whose first build compiles for seconds: a bad viscosity is refused at once
        fluid = FluidCoupling.build(N, mu=mu, L=1.0, dim=dim, kernel=kernel, comm=comm, fft=fft, layout=grid)
    force = elastic_force(model, net, mu_E=problem.mu_E, lambda_E=problem.lambda_E)
    system = PoroelasticSystem(net, [force], xi=problem.xi, fluid=fluid or None)
    stepper = get_integrator(integrator)
    if stepper.implicit:  # how the implicit ones treat the fluid
        stepper = stepper(system, coupling=coupling)
    meta = {"center": center(dim), "N": N, "model": model, "kernel": kernel}
    return Simulation(system, integrator=stepper, dt=dt, metadata=meta, **run), problem


def errors(sim, problem, reference, t):
    """(L2, L∞) of the displacement error against ``reference`` at time t, divided by q_max = a R.

    At each node the reference displacement is q(|s − c|, t) in the radial direction; the error is
    the vector difference, L∞ its largest length and L2 its area-weighted RMS (weights dA_k).
    """
    net = sim.system.network
    q_ref = radial_displacement_field(reference, net.s, center(net.dim), t)
    e = normalized_errors(net.q_owned, q_ref, net.dA, problem.q_max, comm=net.comm)
    return e["L2"], e["Linf"]
