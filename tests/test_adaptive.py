"""Error-controlled time stepping: the estimates, the controller, rejection, restarts and bad tolerances."""

import math
from pathlib import Path

import numpy as np
import pytest
from helpers import launch, launch_each
from mpi4py import MPI

from fem_poroib import radial
from fem_poroib.errors import InstabilityError, ParameterError
from fem_poroib.forces.curves import CurveTension
from fem_poroib.reference import RadialExact
from fem_poroib.stepping import Simulation
from fem_poroib.stepping.adaptive import PIController
from fem_poroib.structures import Curve
from fem_poroib.system import Body, ImmersedSystem

ROOT = Path(__file__).resolve().parent.parent
DEMOS = ROOT / "demos"
M, R0, GAMMA, K, ZETA = 64, 1.0, 0.5, 2.0, 1.0


def relaxing_circle():
    """A circle of M points under tension γ + k(λ − 1), dragged with ζ, no fluid: every point moves
    radially with dr/dt = −b (r − r*), a linear problem solved exactly (see :func:`exact_radius`)."""
    curve = Curve.circle((0.0, 0.0), R0, M, MPI.COMM_SELF, name="ring")
    system = ImmersedSystem([Body(curve, drag=ZETA)], [CurveTension(curve, GAMMA, K)], comm=MPI.COMM_SELF)
    return system, curve


def exact_radius(t):
    # the discrete force on each point: (T τ₊ − T τ₋)/ds₀ = −2 T sin(π/M)/ds₀, T = γ + k (r/r₀ − 1)
    ds0 = 2 * R0 * math.sin(math.pi / M)
    c = 2 * math.sin(math.pi / M) / (ZETA * ds0)
    b, r_star = c * K / R0, R0 * (1 - GAMMA / K)
    return r_star + (R0 - r_star) * math.exp(-b * t), b


def radius(curve):
    return float(np.mean(np.linalg.norm(curve.X, axis=1)))


@pytest.mark.parametrize("name", ["explicit-euler", "heun", "rkc2"])
def test_estimate_is_the_local_error_of_the_solution_it_corrects(name):
    """One step of each scheme on the linear problem: Euler's and Heun's estimate is Euler's local
    error (b h)²/2 (r₀ − r*) to leading order; rkc2's is of third order: halving h divides it by 8
    (at a fixed stage count: the error constant depends on it)."""
    estimates, stages = [], []
    for h in (5e-4, 2.5e-4):
        system, curve = relaxing_circle()
        sim = Simulation(system, name, dt=h, rtol=1e-3, t_end=1.0)
        errors, _ = sim.integrator.attempt(h)
        estimates.append(float(np.mean(np.linalg.norm(errors[0], axis=1))))
        stages.append(sim.integrator.stages)
    _, b = exact_radius(0.0)
    r_star = R0 * (1 - GAMMA / K)
    if name == "rkc2":
        assert stages[0] == stages[1] and abs(estimates[0] / estimates[1] / 8 - 1) < 1e-3
    else:
        euler = 0.5 * (b * 2.5e-4) ** 2 * (R0 - r_star)
        assert abs(estimates[1] / euler - 1) < 0.01
        assert abs(estimates[0] / estimates[1] / 4 - 1) < 0.01


def test_controller_on_a_known_error_constant():
    """err = C Δt^k: from any start the PI controller settles, without chattering, at the Δt where
    err = safety^(1/(α − β)) (its fixed point: 0.35), and a rejection retries lower and does not
    grow on the next step."""
    k, C = 3, 1e6
    pi = PIController(k)
    dt, history = 1e-6, []
    for _ in range(60):
        err = C * dt ** k
        if err > 1:
            dt = pi.reject(dt, err)
            continue
        history.append(dt)
        dt = pi.accept(dt, err)
    target = (pi.safety ** (1 / (pi.alpha - pi.beta)) / C) ** (1 / k)
    assert abs(history[-1] / target - 1) < 0.02
    ratios = np.array(history[1:]) / np.array(history[:-1])
    assert np.all(ratios <= pi.grow + 1e-12) and np.all(ratios[-20:] > 0.98) and np.all(ratios[-20:] < 1.02)
    pi2 = PIController(k)
    smaller = pi2.reject(1.0, 8.0)
    assert smaller < 0.9 and pi2.accept(smaller, 0.01) == smaller  # no growth right after a rejection


@pytest.mark.parametrize("name, tolerances", [("explicit-euler", (1e-2, 1e-3, 1e-4)), ("heun", (1e-5, 1e-6, 1e-7)),
                                              ("rkc2", (1e-3, 1e-4, 1e-5))])
def test_global_error_follows_the_tolerance(name, tolerances):
    """The linear problem to t = 0.5: each tenfold cut in rtol cuts the error by 3-30 (at tolerances
    whose steps lie below the explicit schemes' stability limit, 2.2e-3 here: above it the limit,
    not the tolerance, sets Δt), and the error stays below the tolerance times the motion."""
    errs = []
    for rtol in tolerances:
        system, curve = relaxing_circle()
        sim = Simulation(system, name, rtol=rtol, atol=1e-3 * rtol, t_end=0.5)
        sim.advance_to(0.5)
        assert sim.t == 0.5
        errs.append(abs(radius(curve) - exact_radius(0.5)[0]))
    ratios = [errs[0] / errs[1], errs[1] / errs[2]]
    assert all(3 < r < 30 for r in ratios), (errs, ratios)
    motion = R0 - exact_radius(0.5)[0]
    assert all(e < 3 * rtol * motion for e, rtol in zip(errs, tolerances)), (errs, motion)


@pytest.mark.parametrize("name", ["rkc2", "rkc2-split"])
def test_rejection_restores_the_state_bit_for_bit(name):
    """A rejected attempt on the crawling cell (network, membrane, links, adhesion points) leaves
    every array of the state, the adhesion points included, exactly as before."""
    from fem_poroib.scene import build, load_scene

    built = build(load_scene(DEMOS / "crawl_elastic.toml"))
    system = built.system
    sim = Simulation(system, name, rtol=1e-3, t_end=1.0, **{k: v for k, v in built.scene.time.stepping().items()
                                                              if k not in ("integrator", "rtol", "atol",
                                                                           "initial_layer")})
    sim.advance(3)
    stepper = sim.control.adaptive
    before = [a.copy() for a in system.state_arrays()]
    assert len(before) > len(system.bodies)  # the exact parts (adhesion points) are in the state
    stepper.save()
    system.clock.t = sim.t
    sim.integrator.attempt(stepper.dt, stepper.start)
    assert any(not np.array_equal(a, b) for a, b in zip(system.state_arrays(), before))
    assert stepper.reject(stepper.dt, 4.0, None)
    assert all(np.array_equal(a, b) for a, b in zip(system.state_arrays(), before))
    assert stepper.rejected_accuracy == 1


def test_radial_problem_with_a_tolerance_reaches_its_end_exactly():
    sim, problem = radial.setup(N=32, integrator="rkc2", rtol=1e-4, t_end=0.05)
    sim.advance_to(0.05)
    stats = sim.control.adaptive.stats()
    assert sim.t == 0.05 and stats["accepted"] == sim.step_count and stats["dt_max"] > 2 * stats["dt_min"]
    l2, _ = radial.errors(sim, problem, RadialExact(problem), sim.t)
    assert l2 < 2e-3


def test_bad_tolerances_are_refused():
    system, _ = relaxing_circle()
    for rtol, atol, key in ((0.0, None, "rtol"), (-1e-3, None, "rtol"), (math.nan, None, "rtol"), (2.0, None, "rtol"),
                            (1e-3, 0.0, "atol"), (1e-3, math.nan, "atol")):
        with pytest.raises(ParameterError, match=f"^{key}:"):
            Simulation(system, "rkc2", rtol=rtol, atol=atol, t_end=1.0)
    with pytest.raises(ParameterError, match="^rtol: integrator backward-euler has no error estimate"):
        radial.setup(N=16, integrator="backward-euler", dt=1e-3, rtol=1e-3, t_end=1.0)
    with pytest.raises(ParameterError, match="^atol: an absolute tolerance needs rtol"):
        Simulation(system, "rkc2", dt=1e-3, atol=1e-3, t_end=1.0)


def test_bad_tolerances_on_the_command_line_are_one_line():
    bad = [(["--rtol", "0"], "time.rtol"), (["--rtol", "nan"], "time.rtol"), (["--rtol", "1e-3", "--atol", "-1"], "time.atol"),
           (["--rtol", "1e-3", "--atol", "1e6"], "atol"), (["--atol", "1e-3"], "time.atol")]
    cases = [["run", DEMOS / "bleb_viscous_per_point.toml", "--t-end", "0.001", "--progress", "0", "--checkpoint",
              "/tmp/never.npz", *args] for args, _ in bad]
    for (args, key), r in zip(bad, launch_each("fem-poroib", cases)):
        lines = r.stderr.strip().splitlines()
        assert r.returncode == 2 and len(lines) == 1 and key in lines[0] and "Traceback" not in r.stderr, (args, r.stderr)


def test_a_tolerance_that_cannot_be_met_stops_with_exit_3(tmp_path):
    """rtol 1e-15 is below the rounding of the positions: no Δt meets it, and the run says so."""
    r = launch(["-m", "fem_poroib.cli", "run", DEMOS / "bleb_viscous_per_point.toml", "--t-end", "0.01",
                "--progress", "0", "--checkpoint", tmp_path / "c.npz", "--rtol", "1e-15", "--atol", "1e-25"],
               timeout=300)
    assert r.returncode == 3 and "Traceback" not in r.stderr, r.stderr
    assert "cannot be met" in r.stderr and "dt fell to" in r.stderr and "the largest force:" in r.stderr


@pytest.mark.parametrize("nproc, scene, name", [(1, "bleb_viscous_per_point.toml", "rkc2"),
                                               (1, "crawl_elastic.toml", "rkc2"),
                                               (2, "bleb_poroelastic_per_point.toml", "rkc2"),
                                               (2, "bleb_poroelastic_per_point.toml", "rkc2-split")])
def test_adaptive_restart_continues_bit_for_bit(tmp_path, nproc, scene, name):
    """Checkpointed mid-run and continued by a new Simulation: the end state, the time, Δt and the
    controller's counts are the uninterrupted run's, bit for bit (tests/adaptive_restart_check.py;
    rkc2-split's steps there are bounded by its forcing, the membrane moving with the fluid)."""
    r = launch([ROOT / "tests" / "adaptive_restart_check.py", DEMOS / scene, tmp_path, name], nproc, timeout=300)
    assert r.returncode == 0 and "identical" in r.stdout, r.stdout + r.stderr


@pytest.mark.parametrize("nproc", [1, 2])
def test_a_restart_repeats_the_run_that_wrote_its_checkpoint(tmp_path, nproc):
    """What docs/performance.md claims of error-controlled restarts: bit for bit the run that wrote the
    checkpoint; a run that wrote none there (a signal's stop, a straight run) the same until the next
    estimate of ρ, then within the tolerance (explicit Euler on the radial disk, N = 32, rtol 1e-3, to
    t = 1: 1.6e-10 of the displacement; tests/warm_start_check.py)."""
    r = launch([ROOT / "tests" / "warm_start_check.py", tmp_path], nproc, timeout=300)
    assert r.returncode == 0 and "until step 24: identical" in r.stdout, r.stdout + r.stderr
    assert "the run that wrote the checkpoint identical" in r.stdout, r.stdout


def test_failure_message_names_the_tolerance():
    system, _ = relaxing_circle()
    sim = Simulation(system, "explicit-euler", rtol=1e-15, atol=1e-25, t_end=1.0)
    with pytest.raises(InstabilityError, match=r"tolerance \(rtol 1e-15, atol 1e-25\) cannot be met"):
        sim.advance(5)


def test_the_controller_resolves_the_initial_layer(tmp_path):
    """The poroelastic bleb's first half second: rkc2 with a tolerance and no initial layer agrees with
    the hand-set layer (rkc2 at 1e-3 after 0.02 s of Euler substeps) within 1% of the front-rear peak."""
    import json

    runs = {"layered": ["--integrator", "rkc2", "--dt", "1e-3", "--set", "time.initial_layer=0.02",
                        "--set", "time.adapt_every=1.0"],
            "adaptive": ["--integrator", "rkc2", "--rtol", "1e-2"]}
    from concurrent.futures import ThreadPoolExecutor

    def one(name):  # the two runs side by side (their wall times are not compared)
        return launch([DEMOS / "bleb.py", "--model", "poroelastic", "--t-end", "0.5", "--sample", "0.01", "--out",
                       tmp_path / name, "--json", tmp_path / f"{name}.json", "--progress", "0", *runs[name]],
                      timeout=300)

    with ThreadPoolExecutor(2) as pool:
        done = dict(zip(runs, pool.map(one, runs)))
    curves = {}
    for name in runs:
        r = done[name]
        assert r.returncode == 0, r.stderr
        summary = json.loads((tmp_path / f"{name}.json").read_text())
        curves[name] = np.array(summary["history"]["pressure_drop"])
        if name == "adaptive":
            assert summary["adaptive"]["accepted"] == summary["steps"] and summary["adaptive"]["rtol"] == 1e-2
    peak = np.abs(curves["layered"]).max()
    assert np.abs(curves["adaptive"] - curves["layered"]).max() < 0.01 * peak


def test_sdirk2_estimate_is_second_order_and_filtered_by_the_stage_matrix():
    """SDIRK2's estimate (the embedded first-order solution's difference) falls like Δt² on the
    disk in the fluid, and its network part is the raw difference seen through the stage matrix:
    (ξw/(γΔt) + d²E/dq²) ẽ = ξw/(γΔt) e, checked by multiplying back with the Hessian assembled at
    the end of the step (to 1e-3: the kept factorisation is of the Hessian at the state where the
    step's Newton iteration last factorised, a little earlier)."""
    from fem_poroib import compat

    estimates = []
    for h in (3.125e-4, 1.5625e-4):
        sim, _ = radial.setup(N=16, integrator="sdirk2", dt=h, rtol=1e-3, t_end=1.0)
        errors, _ = sim.integrator.attempt(h)
        estimates.append(float(np.sqrt(np.mean(errors[0] ** 2))))
    assert abs(estimates[0] / estimates[1] / 4 - 1) < 0.05, estimates

    sim, _ = radial.setup(N=16, integrator="sdirk2", dt=0.1, rtol=1e-3, t_end=1.0)
    integ = sim.integrator
    raw = {}
    filtered = integ.newton.filtered
    integ.newton.filtered = lambda e, a_dt: raw.setdefault("e", e.copy()) is not None and filtered(e, a_dt)
    errors, _ = integ.attempt(0.1)
    newton, a_dt = integ.newton, integ.gamma * 0.1
    H = compat.create_matrix(integ.energy.stiffness_form())
    compat.assemble_matrix_into(H, integ.energy.stiffness_form())
    H.assemble()
    x, y = H.createVecRight(), H.createVecLeft()
    x.array[:] = errors[integ.body].reshape(-1)
    H.mult(x, y)
    back = (newton._drag_w * errors[integ.body].reshape(-1) / a_dt + y.array) * a_dt / newton._drag_w
    e = raw["e"].reshape(-1)
    assert np.linalg.norm(back - e) < 1e-3 * np.linalg.norm(e)
    assert np.linalg.norm(errors[integ.body]) < 0.9 * np.linalg.norm(e)  # the stiff part is damped


def test_sdirk2_global_error_follows_the_tolerance():
    """The disk in the fluid (N = 16) to t = 0.05 against Heun at a tenth of the explicit step: each
    tenfold cut in rtol cuts sdirk2's error by 3-30."""
    from fem_poroib.reference import normalized_errors

    auto = radial.setup(N=16)[0].dt
    ref, problem = radial.setup(N=16, integrator="heun", dt=auto / 10)
    ref.advance_to(0.05)
    q_ref = ref.system.network.q_owned.copy()
    errs = []
    for rtol in (1e-3, 1e-4, 1e-5):
        sim, _ = radial.setup(N=16, integrator="sdirk2", rtol=rtol, t_end=0.05)
        sim.advance_to(0.05)
        net = sim.system.network
        errs.append(normalized_errors(net.q_owned, q_ref, net.dA, problem.q_max, comm=net.comm)["L2"])
    ratios = [errs[0] / errs[1], errs[1] / errs[2]]
    assert all(3 < r < 30 for r in ratios), (errs, ratios)


def test_a_newton_failure_is_a_rejection_and_the_run_goes_on():
    """An implicit stage whose Newton iteration fails (made to, once) rejects the attempt, puts the
    state back and retries at a quarter of the step; counted apart from the other rejections."""
    from fem_poroib.stepping.implicit import NewtonFailure

    sim, _ = radial.setup(N=16, integrator="sdirk2", rtol=1e-3, t_end=0.01)
    sim.advance(2)
    newton = sim.integrator.newton
    solve, calls = newton.solve, []

    def failing_once(*args):
        calls.append(1)
        if len(calls) == 2:
            raise NewtonFailure("made to fail")
        return solve(*args)

    newton.solve = failing_once
    stepper = sim.control.adaptive
    dt = stepper.dt
    sim.advance(1)
    s = stepper.stats()
    assert s["rejected_convergence"] == 1 and s["rejected"] == 1 and s["accepted"] == 3
    assert stepper.smallest_tried == dt and sim.step_count == 3


def test_a_failed_check_in_an_adaptive_run_names_the_time_of_the_kept_state():
    """After steps of varying length, a failed check puts back the last checked state and reports
    its time (not one computed from the last step's length)."""
    system, curve = relaxing_circle()
    sim = Simulation(system, "rkc2", rtol=1e-4, atol=1e-7, t_end=0.5)
    sim.advance(3)  # checked at its last step
    kept_t = sim.t
    sim.guard.check = lambda step, t: "made to fail"
    with pytest.raises(InstabilityError, match=rf"last good state \(step 3, t = {kept_t:.6g}\)"):
        sim.advance(4)
    stepper = sim.control.adaptive
    assert stepper.dt_max > 1.5 * stepper.dt_min  # the steps did vary
    assert sim.t == kept_t and sim.step_count == 3
