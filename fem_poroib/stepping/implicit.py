"""Implicit time stepping of a network's elastic force: Newton's method on the UFL Hessian, via PETSc.

The stiffness of the explicit scheme (paper, Conclusions) is the network's elasticity acting
through its own drag: dX/dt ∋ F̃_E(X)/(ξ w), with rates up to ≈ (2μ_E + λ_E)/(ξ h²).  The
integrators here split every body's velocity as

    V(Y) = f_I(Y) + f_X(Y),    f_I = F̃_E(Y)/(ξ w) on the network,  f_X = the rest

(f_X: the fluid velocity S*u of all the forces, the network's other forces through its drag,
and every other body's velocity).  f_I is taken implicitly: each implicit stage solves the
network drag equation

    ξ w (X − Z)/(aΔt) = F̃_E(X)                                             (1)

for a known explicit target Z and stage coefficient a, by Newton's method whose Jacobian
ξ w/(aΔt) I + d²E/dX² is assembled from the second UFL derivative of the energy (the same
energy whose first derivative gives the force; per cell from the compiled ∂²W/∂A² of a
hyperelastic material, else by dolfinx, ``EnergyForce.assemble_stiffness``) and solved by a PETSc KSP (default: a
direct LU factorisation, MUMPS where PETSc has it, so it runs in parallel; any KSP/PC through the
options prefix ``fem_poroib_newton_``).  The factorisation is kept across Newton iterations and
steps while each iteration still cuts the residual by at least ``refactor_ratio``: for the small
strains of the validation problems one factorisation serves a whole run.

``coupling`` says what is done with f_X, the fluid:

* ``"lagged"`` (default): f_X is explicit, with the explicit half of an IMEX pair (the fluid
  velocity of a stage is that of the forces at the previous stage);
* ``"iterated"``: each stage is fully implicit in f_I + f_X; f_X is iterated to convergence by
  fixed-point (Picard) iteration around the Newton solve (one fluid solve per iteration).

Integrators (registered with :func:`fem_poroib.stepping.schemes.register`):

* ``backward-euler``: Yⁿ⁺¹ = Yⁿ + Δt (f_X(Yⁿ) + f_I(Yⁿ⁺¹)) (lagged), or backward Euler (iterated);
  first order.
* ``sdirk2``: the L-stable two-stage SDIRK of Alexander (γ = 1 − 1/√2) for f_I, paired with the
  explicit tableau of Ascher, Ruuth & Spiteri's IMEX (2,2,2) for f_X (lagged), or SDIRK2 for the
  whole velocity (iterated); second order.  Both stages share one Jacobian (coefficient γ).

Exact parts (adhesion points) are brought to every stage's time and advanced over the step, as
for the explicit schemes.
"""

import math
import time

import numpy as np
from mpi4py import MPI
from petsc4py import PETSc

from ..errors import InstabilityError, ParameterError, check, is_real
from ..forces.energy import EnergyForce
from .schemes import Integrator, register

__all__ = ["NewtonFailure", "NetworkNewton", "ImplicitIntegrator", "BackwardEuler", "SDIRK2", "COUPLINGS"]

COUPLINGS = ("lagged", "iterated")
OPTIONS_PREFIX = "fem_poroib_newton_"
SLOW_NEWTON = 10  # Newton iterations of one solve above which an error-controlled run holds Δt (with a kept
# factorisation contracting by 0.1 or better, about what 10⁻¹⁰ takes from an O(1) start)


class NewtonFailure(InstabilityError):
    """Newton's method or the fluid iteration of an implicit stage did not converge."""


def _default_solver_options(prefix, comm):
    """A direct solve: on one rank PETSc's own LU (its back-substitutions 2.6 times faster than MUMPS's
    on the radial disk at N = 256, 6.7 against 17-20 ms: benchmarks/implicit_cost.py), on several
    MUMPS, which factorises in parallel; the user's PETSc options come first."""
    opts = PETSc.Options()
    defaults = {"ksp_type": "preonly", "pc_type": "lu"}
    if comm.size == 1:
        defaults["pc_factor_mat_solver_type"] = "petsc"
    elif PETSc.Sys.hasExternalPackage("mumps"):
        defaults["pc_factor_mat_solver_type"] = "mumps"
    for key, value in defaults.items():
        if not opts.hasName(prefix + key):
            opts[prefix + key] = value


class NetworkNewton:
    """Solve ξ w (q − q_Z)/(aΔt) = F̃_E(q) for a network's displacement q (eq. 1 of the module).

    ``force`` is an :class:`~fem_poroib.forces.EnergyForce` (a hyperelastic material or the spring
    network): its ``compute()`` gives F̃_E, its ``create_stiffness_matrix()`` and
    ``assemble_stiffness()`` the Hessian (its pattern made once, its values re-assembled in place).  Convergence: the
    residual's norm below ``rtol`` times the norm of the drag term ξ w q/(aΔt) plus that of the
    force, both at the iterate (so the test is relative to the size of what balances); or, once
    the residual stops falling, below ``floor_rtol`` times that: F̃ is a small difference of stresses
    of order μ_E, so its rounding sets an absolute floor that a decaying displacement reaches.
    """

    def __init__(self, network, force, drag, rtol=1e-10, max_iterations=30, refactor_ratio=0.1, floor_rtol=1e-6):
        check(is_real(rtol) and 0 < rtol < 1, "newton.rtol", "must be in (0, 1)", rtol)
        check(isinstance(max_iterations, int) and max_iterations >= 1, "newton.max_iterations",
              "must be a whole number >= 1", max_iterations)
        self.network, self.force = network, force
        self.rtol, self.max_iterations, self.refactor_ratio = float(rtol), max_iterations, float(refactor_ratio)
        self.floor_rtol = float(floor_rtol)
        self.comm = network.comm
        d = network.dim
        self._drag_w = np.repeat(drag * np.asarray(network.dA, dtype=float), d)  # ξ w per owned dof
        self._A = force.create_stiffness_matrix()
        self._diag = self._A.createVecLeft()
        self._r, self._dq = self._A.createVecLeft(), self._A.createVecRight()
        _default_solver_options(OPTIONS_PREFIX, self.comm)
        self.ksp = PETSc.KSP().create(self.comm)
        self.ksp.setOptionsPrefix(OPTIONS_PREFIX)
        self.ksp.setOperators(self._A)
        self.ksp.setFromOptions()
        self._shift = None  # ξ/(aΔt) the current factorisation was built with
        self._stale = True
        self.stats = {"solves": 0, "iterations": 0, "factorizations": 0, "residuals": 0, "pivoting_switches": 0}
        # seconds in the linear solver: the first solve after a refactorisation (it factorises), the others
        # (back-substitutions with the kept factors); and assembling the Hessian
        self.timers = {"factorise": 0.0, "substitute": 0.0, "assemble": 0.0}
        self._factor_pending = False
        self.last_iterations = 0  # Newton iterations of the last solve
        self.seconds = 0.0

    def _norm(self, a):
        return math.sqrt(self.comm.allreduce(float(np.dot(a, a)), op=MPI.SUM))

    def _refactor(self, shift):
        tick = time.perf_counter()
        self.force.assemble_stiffness(self._A)
        self._diag.array[:] = shift * self._drag_w
        self._A.setDiagonal(self._diag, addv=PETSc.InsertMode.ADD_VALUES)
        self._A.assemble()
        self.ksp.setOperators(self._A)
        self._shift, self._stale = shift, False
        self.stats["factorizations"] += 1
        self.timers["assemble"] += time.perf_counter() - tick
        self._factor_pending = True

    def _linear_solve(self, what):
        """dq ← (the kept matrix)⁻¹ r; a PETSc error (a zero pivot: the Jacobian of a nearly inverted
        state) or an unconverged KSP is a :class:`NewtonFailure` naming the solve (``what``)."""
        tick = time.perf_counter()
        failed = None
        try:
            self.ksp.solve(self._r, self._dq)
        except PETSc.Error as exc:
            failed = f"failed (PETSc error {exc.ierr})"
        finally:
            self.timers["factorise" if self._factor_pending else "substitute"] += time.perf_counter() - tick
            self._factor_pending = False
        if failed is None and self.ksp.getConvergedReason() < 0:
            failed = f"did not converge (KSP reason {self.ksp.getConvergedReason()})"
        if failed is not None:
            if self._pivoting_instead():
                return self._linear_solve(what)
            raise NewtonFailure(f"the linear solve {what} {failed}")

    def _pivoting_instead(self):
        """PETSc's own LU does not pivot: on a zero pivot (a Jacobian far from definite) switch to MUMPS,
        which does, for the rest of the run (collective: the error is raised on every rank together);
        False if the solver is not PETSc's LU or MUMPS is not there."""
        pc = self.ksp.getPC()
        if pc.getType() != "lu" or pc.getFactorSolverType() != "petsc" or not PETSc.Sys.hasExternalPackage("mumps"):
            return False
        pc.reset()
        pc.setType("lu")
        pc.setFactorSolverType("mumps")
        self.ksp.setOperators(self._A)
        self.stats["pivoting_switches"] += 1
        self._factor_pending = True
        return True

    def filtered(self, error, a_dt):
        """(ξw/(aΔt) + d²E/dq²)⁻¹ ξw/(aΔt) e for an error estimate e of the owned nodes, (n_owned, d)
        (collective): the estimate seen through the stage's own linearisation, (I − aΔt J)⁻¹ e, which
        leaves the slow modes as they are and damps the stiff ones the L-stable stages damp
        (Hairer & Wanner II, Sec. IV.8, after Shampine).  Uses the kept factorisation if it was
        built with this aΔt, else factorises at the current state."""
        tick = time.perf_counter()
        shift = 1.0 / a_dt
        if self._stale or shift != self._shift:
            self.network.update_ghosts()
            self._refactor(shift)
        e = np.asarray(error, dtype=float)
        self._r.array[:] = self._drag_w * shift * e.reshape(-1)
        self._linear_solve("filtering the error estimate")
        self.seconds += time.perf_counter() - tick
        return self._dq.array.reshape(e.shape).copy()

    def solve(self, qZ, a_dt):
        """Overwrite the network's owned displacement (the initial guess) with the solution of (1)."""
        tick = time.perf_counter()
        net = self.network
        q = net.q_owned.reshape(-1)
        target = np.asarray(qZ, dtype=float).reshape(-1)
        shift = 1.0 / a_dt
        if shift != self._shift:
            self._stale = True
        self.stats["solves"] += 1
        self.last_iterations = 0
        previous = None
        for it in range(self.max_iterations + 1):
            net.update_ghosts()
            F = self.force.compute().reshape(-1)
            self.stats["residuals"] += 1
            drag = self._drag_w * (q - target) * shift
            r = drag - F
            rnorm = self._norm(r)
            scale = self._norm(self._drag_w * q * shift) + self._norm(F)
            if not math.isfinite(rnorm):
                raise NewtonFailure(f"Newton's method for the network's elastic force produced NaN/Inf at iteration {it}")
            if rnorm <= self.rtol * scale:
                break
            if previous is not None and rnorm > 0.5 * previous and rnorm <= self.floor_rtol * scale:
                break  # stalled at the rounding floor of F̃ (a small difference of O(μ_E) stresses)
            if it == self.max_iterations:
                raise NewtonFailure(f"Newton's method for the network's elastic force did not converge in "
                                    f"{self.max_iterations} iterations (residual {rnorm:.3g}, scale {scale:.3g})")
            if previous is not None and rnorm > self.refactor_ratio * previous:
                self._stale = True  # the kept factorisation no longer contracts fast enough
            if self._stale:
                self._refactor(shift)
            self._r.array[:] = r
            self._linear_solve("of Newton's method")
            q -= self._dq.array
            self.stats["iterations"] += 1
            self.last_iterations += 1
            previous = rnorm
        net.update_ghosts()
        self.seconds += time.perf_counter() - tick


class ImplicitIntegrator(Integrator):
    """Common set-up of the implicit integrators: the network body, its energy force and Newton solver."""

    implicit = True

    def __init__(self, system, coupling="lagged", rtol=1e-10, picard_rtol=1e-10, max_picard=50):
        check(coupling in COUPLINGS, "coupling", f"must be one of {', '.join(COUPLINGS)}", coupling)
        check(is_real(picard_rtol) and 0 < picard_rtol < 1, "picard_rtol", "must be in (0, 1)", picard_rtol)
        super().__init__(system)
        self.coupling = coupling
        self.picard_rtol, self.max_picard = float(picard_rtol), int(max_picard)
        self.body = None
        for i, b in enumerate(system.bodies):
            energies = [t for t in system.forces if isinstance(t, EnergyForce) and t.acts_on is b.structure]
            if energies and b.drag is not None:
                if len(energies) > 1:
                    raise ParameterError("integrator", f"{self.name} takes one energy force per network "
                                         f"({b.name} has {len(energies)})")
                self.body, self.energy = i, energies[0]
                break
        if self.body is None:
            raise ParameterError("integrator", f"{self.name} needs a network with an energy force (a hyperelastic "
                                 "material or the spring model) and a drag")
        b = system.bodies[self.body]
        self.drag = float(b.drag)
        self.inv_drag_w = system.mobility(self.body)
        self.newton = NetworkNewton(b.structure, self.energy, self.drag, rtol=rtol)
        self.picard_iterations = 0
        self.step_iterations = 0  # the most Newton iterations of one solve in the last step

    def stability_limit(self, rho):
        """No explicit limit from the network's elasticity; the explicit half keeps the fluid's (not estimated here)."""
        return math.inf

    def converging_slowly(self):
        """True if a Newton solve of the last step took more than ``SLOW_NEWTON`` iterations: the
        error controller then does not let Δt grow (the Newton iteration count as a second signal)."""
        return self.step_iterations > SLOW_NEWTON

    # --- pieces of a step -------------------------------------------------------------
    def _split(self):
        """(f_X, f_I) at the current state, as new arrays per body (one evaluation of the system)."""
        V = [v.copy() for v in self.system.velocities()]
        fI = [np.zeros_like(v) for v in V]
        fI[self.body] = self.energy.latest * self.inv_drag_w  # the energy force of that evaluation
        V[self.body] -= fI[self.body]
        return V, fI

    def _implicit_stage(self, base, a_dt, fX):
        """Y = base + aΔt (f_X + f_I(Y)) with f_X given: explicit bodies directly, the network by Newton."""
        states = self.system.owned_states()
        for i, (x, b0, f) in enumerate(zip(states, base, fX)):
            if i != self.body:
                np.add(b0, a_dt * f, out=x)
        self.system.sync()
        target = base[self.body] + a_dt * fX[self.body]
        self.newton.solve(target, a_dt)
        self.step_iterations = max(self.step_iterations, self.newton.last_iterations)

    def _fully_implicit_stage(self, base, a_dt, fX, tau, t_start):
        """Y = base + aΔt (f_X(Y) + f_I(Y)) by Picard iteration on f_X; returns (f_X, f_I) at Y."""
        system = self.system
        change_ref = None
        for k in range(self.max_picard):
            previous = [x.copy() for x in system.owned_states()]
            self._implicit_stage(base, a_dt, fX)
            system.clock.t = t_start + tau
            system.stage(tau)
            fX, fI = self._split()
            self.picard_iterations += 1
            local = sum(float(np.sum((x - p) ** 2)) for x, p in zip(system.owned_states(), previous))
            moved = sum(float(np.sum((x - b0) ** 2)) for x, b0 in zip(system.owned_states(), base))
            change = math.sqrt(system.comm.allreduce(local, op=MPI.SUM))
            size = math.sqrt(system.comm.allreduce(moved, op=MPI.SUM))
            change_ref = max(size, change_ref or 0.0)
            if change <= self.picard_rtol * max(change_ref, 1e-300):
                return fX, fI
        raise NewtonFailure(f"the fluid iteration of an implicit stage did not converge in {self.max_picard} "
                            f"iterations (last change {change:.3g} against {change_ref:.3g}); use coupling=lagged "
                            "or a smaller dt")

    def stats(self):
        s = dict(self.newton.stats)
        s.update(picard_iterations=self.picard_iterations, newton_seconds=self.newton.seconds,
                 **{f"{k}_seconds": v for k, v in self.newton.timers.items()})
        return s


@register
class BackwardEuler(ImplicitIntegrator):
    """IMEX Euler (lagged fluid) or backward Euler (iterated): first order, L-stable in the network."""

    name = "backward-euler"
    citation = "Ascher, Ruuth & Wetton, SIAM J. Numer. Anal. 32 (1995) (IMEX Euler); backward Euler"
    order = 1

    def step(self, dt):
        system = self.system
        t_start = system.clock.t
        Y0 = [x.copy() for x in system.owned_states()]
        system.begin_step()
        fX, _ = self._split()
        if self.coupling == "lagged":
            self._implicit_stage(Y0, dt, fX)
        else:
            self._fully_implicit_stage(Y0, dt, fX, dt, t_start)
        system.clock.t = t_start
        system.finish_step(dt)


@register
class SDIRK2(ImplicitIntegrator):
    """Alexander's L-stable SDIRK2 for the network's elasticity, with the IMEX (2,2,2) explicit tableau
    of Ascher, Ruuth & Spiteri for the rest (lagged) or SDIRK2 for everything (iterated); second order."""

    name = "sdirk2"
    citation = ("Alexander, SIAM J. Numer. Anal. 14 (1977); Ascher, Ruuth & Spiteri, Appl. Numer. Math. 25 "
                "(1997), IMEX (2,2,2)")
    order = 2
    gamma = 1.0 - 1.0 / math.sqrt(2.0)

    error_order = 1  # the embedded first-order solution (below): its difference is O(Δt²)
    extrapolated = True  # the step keeps the second-order solution

    def step(self, dt):
        self._step(dt)

    def attempt(self, dt, start=None):
        """A step with the difference from an embedded first-order solution as its error estimate:

        lagged, Ŷ = Yⁿ + Δt (f_X(Yⁿ) + f_I(Y₂)) (explicit Euler in f_X, and the first stage's f_I):
            Yⁿ⁺¹ − Ŷ = Δt (1 − δ)(f_X(Y₂) − f_X(Yⁿ)) + γΔt (f_I(Y₃) − f_I(Y₂));
        iterated, Ŷ = Yⁿ + Δt f(Y₂):  Yⁿ⁺¹ − Ŷ = γΔt (f(Y₃) − f(Y₂)).

        On the network the estimate is filtered through the stages' linearisation, (I − γΔt J)⁻¹,
        as for any stiffly accurate SDIRK pair: raw, its stiff components tend to (1 − γ)/γ Yⁿ
        instead of 0 as Δt grows, which would hold Δt to the explicit limit."""
        return self._step(dt, estimate=True), None

    def _step(self, dt, estimate=False):
        system = self.system
        g = self.gamma
        t_start = system.clock.t
        Y0 = [x.copy() for x in system.owned_states()]
        self.step_iterations = 0
        system.begin_step()
        if self.coupling == "lagged":
            delta = 1.0 - 1.0 / (2.0 * g)
            fX1, _ = self._split()  # explicit stage at Yⁿ
            self._implicit_stage(Y0, g * dt, fX1)  # Y₂ = Yⁿ + γΔt (f_X(Yⁿ) + f_I(Y₂))
            system.clock.t = t_start + g * dt
            system.stage(g * dt)
            fX2, fI2 = self._split()
            base = [y0 + (1.0 - g) * dt * fi for y0, fi in zip(Y0, fI2)]
            fX = [(delta * a + (1.0 - delta) * b) / g for a, b in zip(fX1, fX2)]  # so that base + γΔt fX is right
            self._implicit_stage(base, g * dt, fX)  # Y₃ = Yⁿ + Δt(δ f̂₁ + (1−δ) f̂₂ + (1−γ) f_I(Y₂) + γ f_I(Y₃))
            if estimate:
                errors = [((1.0 - delta) * dt) * (b - a) for a, b in zip(fX1, fX2)]
                errors[self.body] += (g * dt) * (self.energy.latest * self.inv_drag_w - fI2[self.body])
        else:
            fX, _ = self._split()
            fX2, fI2 = self._fully_implicit_stage(Y0, g * dt, fX, g * dt, t_start)  # Y₂ = Yⁿ + γΔt f(Y₂)
            base = [y0 + (1.0 - g) * dt * (a + b) for y0, a, b in zip(Y0, fX2, fI2)]
            fX3, fI3 = self._fully_implicit_stage(base, g * dt, fX2, dt, t_start)  # Y₃ = Yⁿ + (1−γ)Δt f(Y₂) + γΔt f(Y₃)
            if estimate:
                errors = [(g * dt) * ((a3 + b3) - (a2 + b2)) for a2, b2, a3, b3 in zip(fX2, fI2, fX3, fI3)]
        if estimate:
            errors[self.body] = self.newton.filtered(errors[self.body], g * dt)
        system.clock.t = t_start
        system.finish_step(dt)
        return errors if estimate else None
