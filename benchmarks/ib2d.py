"""IB2d at equal error: the peer code on the radial relaxation, against the same exact series.

Problem: `fem_poroib.radial` to t = 0.1 (paper Sec. 3: R = 0.3, μ_E = λ_E = 0.05, ξ = 1, fluid μ = 1,
q(r, 0) = 10⁻⁴ r) with the network of **central springs** of the paper's Sec. 2.2, the model IB2d has.
Both codes get the same network: the gmsh mesh of edge 1/N that `radial.setup(model="spring")` builds,
its nodes the points and its edges the springs, each of the stiffness of eq. (28) (App. A: the
lattice whose moduli are μ_E = λ_E), its rest length the reference edge length.

How the paper's model is written in IB2d's (github.com/nickabattista/IB2d, pyIB2d, unmodified):

* a spring of IB2d exerts K (L − RL) along itself, and IB2d spreads a point's force f times
  ds = Lx/(2 Nx); the paper's link exerts (k/d)(L − d).  So K = k / (d ds), RL = d;
* IB2d's poroelastic point moves with the fluid plus f / (μ α) (f the spring force before ds); the
  paper's node with S*u plus F/(ξ dA), F = f ds.  So α = ξ dA / (μ ds), per point;
* IB2d solves the incompressible Navier–Stokes equations (Peskin's two-step scheme, viscosity implicit
  in Fourier space); the paper's fluid is Stokes flow.  The Stokes limit is approached by a small density
  ρ (``--rho``): a Fourier mode of wavenumber k relaxes to its Stokes velocity in ρ/(μ k²), at the
  slowest mode 0.025 ρ seconds against the disk's 0.14 s; how close it is, is measured by the difference
  of the displacements from one ρ to the smallest, printed (the radial force is a gradient, which the
  pressure takes up in either fluid: the fluid hardly moves and ρ hardly matters here);
* IB2d's step is explicit in the network's drag term, a predictor–corrector whose half step uses the
  force of the step before: on that term it is stable to half forward Euler's limit, which is where
  fem_poroib's default explicit step sits.  IB2d is run at that step, at half of it (its time error)
  and at twice it (to see its limit).

Each IB2d run is a fresh process running IB2d's own driver on a case written in its input format, its
numba kernel compiled before the clock starts; ``wall_s`` is its stepping loop (from its first step's
start to the driver's end), on one core.  fem_poroib's runs are its stepping loops after a warm-up, on
one core, with the spring model: forward Euler at its step (the paper's scheme, IB2d's equal), SDIRK2
at fixed steps and the error-controlled schemes.  Printed: every point's L2 error against the exact
series (normalised by q_max, as Figs. 4-5) and wall time; the per-step cost of both; and for each IB2d
point, the cheapest fem_poroib run whose error is no larger, with the ratio of wall times at equal error
beside the ratio per step.

    .venv/bin/python benchmarks/ib2d.py --ib2d <IB2d checkout or git dir> --grids 32 64 128 --json out/ib2d/ib2d.json
    .venv/bin/python benchmarks/ib2d.py --ib2d <...> --grids 32 --rho 1 0.1 0.01
    .venv/bin/python benchmarks/ib2d.py --quick --json out/ib2d/quick.json   (no IB2d: the case only)

``--quick`` writes the N = 32 case and checks it against fem_poroib's network (the forces IB2d's spring
formula gives equal the spring model's, and IB2d's drag velocity equals F/(ξ dA)) without IB2d.
"""

import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from fem_poroib import radial  # noqa: E402
from fem_poroib.cli import ArgumentParser, printer, quiet_logging, run_main  # noqa: E402
from fem_poroib.errors import ParameterError, check  # noqa: E402
from fem_poroib.forces.springs import owned_links  # noqa: E402
from fem_poroib.io import save_json_atomic  # noqa: E402
from fem_poroib.reference import RadialExact, normalized_errors, radial_displacement_field  # noqa: E402

T_END = 0.1
STRUCT = "disk"
FEM_PLAN = (("explicit-euler", "auto"), ("sdirk2", 0.02), ("sdirk2", 0.01), ("sdirk2", 0.005),
            ("heun", "rtol=1e-4"), ("rkc2", "rtol=1e-4"))


# ------------------------------------------------------------------------------------------------
# The case: fem_poroib's spring network in IB2d's terms
# ------------------------------------------------------------------------------------------------
def spring_case(N):
    """The radial spring run at N (serial) and IB2d's description of its network:
    {"X0", "s", "dA", "springs" (i, j, K, RL), "alpha", "ds", "N", "mu", "xi"}."""
    sim, problem = radial.setup(N=N, model="spring", t_end=T_END)
    net = sim.system.network
    check(net.comm.size == 1, "ranks", "IB2d is serial: run this benchmark on one rank", net.comm.size)
    (force,) = sim.system.forces
    links = force.cell_links(net)
    ends, first, share = owned_links(net, links)
    i, j = ends[first].T
    d = links["d"][: len(net.cells)].ravel()[first]
    k = links["k"][: len(net.cells)].ravel()[first] * share  # share = 1 on one rank
    ds = 1.0 / (2 * N)  # IB2d's Lagrangian spacing Lx / (2 Nx)
    mu = radial.MU_FLUID
    case = {"N": N, "mu": mu, "xi": problem.xi, "ds": ds, "s": net.s.copy(), "X0": net.s + net.q_owned,
            "dA": net.dA.copy(), "springs": np.column_stack([i, j, k / (d * ds), d]),
            "alpha": problem.xi * net.dA / (mu * ds)}
    return sim, problem, case


def ib2d_spring_force(case, X):
    """IB2d's spring formula (its give_Me_Spring_Lagrangian_Force_Densities, linear springs) at the points X:
    the per-point f before IB2d multiplies by ds."""
    i, j = case["springs"][:, 0].astype(int), case["springs"][:, 1].astype(int)
    K, RL = case["springs"][:, 2], case["springs"][:, 3]
    v = X[j] - X[i]  # leader i, follower j
    L = np.linalg.norm(v, axis=1)
    sF = (K * (L - RL) / L)[:, None] * v
    f = np.zeros_like(X)
    np.add.at(f, i, sF)
    np.add.at(f, j, -sF)
    return f


def write_case(folder, case, rho, dt, steps):
    """The case in IB2d's input format: input2d, disk.vertex, disk.spring, disk.poroelastic."""
    folder.mkdir(parents=True, exist_ok=True)
    X, springs = case["X0"], case["springs"]
    with open(folder / f"{STRUCT}.vertex", "w") as f:
        f.write(f"{len(X)}\n" + "".join(f"{x:1.16e} {y:1.16e}\n" for x, y in X))
    with open(folder / f"{STRUCT}.spring", "w") as f:
        f.write(f"{len(springs)}\n" + "".join(f"{int(a):d} {int(b):d} {K:1.16e} {RL:1.16e}\n"
                                              for a, b, K, RL in springs))
    with open(folder / f"{STRUCT}.poroelastic", "w") as f:
        f.write(f"{len(X)}\n" + "".join(f"{n:d} {a:1.16e}\n" for n, a in enumerate(case["alpha"])))
    flags = {name: 0 for name in LAG_FLAGS}
    flags.update(springs=1, poroelastic=1)
    N = case["N"]
    lag = "\n".join(f"{name} = {value}" for name, value in flags.items())
    outputs = "\n".join(f"{name} = 0" for name in OUTPUT_FLAGS)
    # IB2d steps `while current_time < Tfinal`: (steps - 1/2) dt gives exactly `steps` steps, to steps * dt
    (folder / "input2d").write_text(
        f"Fluid_Parameters {{\nmu = {case['mu']!r}\nrho = {rho!r}\n}}\n\n"
        f"Temporal_Information {{\nTfinal = {(steps - 0.5) * dt!r}\ndt = {dt!r}\n}}\n\n"
        f"Grid_Parameters {{\nNx = {N}\nNy = {N}\nLx = 1.0\nLy = 1.0\nsupp = 4\n}}\n\n"
        f"Lag_Structure_Info {{\n{lag}\n}}\n\n"
        f"Output_Info {{\nprint_dump = 1000000000\n{outputs}\n}}\n\n"
        f"Lag_Name {{\nstring_name = \"{STRUCT}\"\n}}\n")


LAG_FLAGS = ("springs", "update_springs", "target_pts", "update_target", "beams", "update_beams", "nonInv_beams",
             "update_nonInv_beams", "FV_LT_muscle", "3_element_muscle", "arb_ext_force", "tracers", "mass_pts",
             "gravity", "x_gravity_vec_comp", "y_gravity_vec_comp", "porous_media", "poroelastic", "concentration",
             "electro_phys", "damped_springs", "update_damp_springs", "user_force_model")
OUTPUT_FLAGS = ("save_Vorticity", "save_Pressure", "save_uVec", "save_uMag", "save_uX", "save_uY", "save_fMag",
                "save_fX", "save_fY", "save_hier", "plot_Matlab", "plot_LagPts", "plot_Velocity", "plot_Vorticity",
                "plot_MagVelocity", "plot_Pressure")


def check_case(sim, case):
    """The largest relative differences between IB2d's reading of the case and fem_poroib's network at the
    initial state: (spread force f ds against the spring model's nodal force, drag velocity f/(μ α) against
    F/(ξ dA))."""
    F = sim.system.forces[0].compute().copy()
    f = ib2d_spring_force(case, case["X0"])
    scale = np.abs(F).max()
    force = float(np.abs(f * case["ds"] - F).max() / scale)
    v_ib2d = f / (case["mu"] * case["alpha"][:, None])
    v_fem = F / (case["xi"] * case["dA"][:, None])
    drag = float(np.abs(v_ib2d - v_fem).max() / np.abs(v_fem).max())
    return force, drag


# ------------------------------------------------------------------------------------------------
# IB2d's run, in a process of its own
# ------------------------------------------------------------------------------------------------
def ib2d_source(path, into):
    """The folder holding pyIB2d/IBM_Blackbox: ``path`` itself (a checkout) or exported from a git dir."""
    path = Path(path).expanduser().resolve()  # the worker runs in the case's folder
    if (path / "pyIB2d" / "IBM_Blackbox" / "IBM_Driver.py").is_file():
        return path / "pyIB2d" / "IBM_Blackbox"
    check(path.is_dir(), "ib2d", "must be an IB2d checkout or the git directory of an IB2d snapshot", str(path))
    archive = subprocess.run(["git", f"--git-dir={path}", "archive", "HEAD", "pyIB2d/IBM_Blackbox"],
                             capture_output=True)
    check(archive.returncode == 0 and archive.stdout, "ib2d",
          "must be an IB2d checkout or the git directory of an IB2d snapshot (git archive failed)", str(path))
    subprocess.run(["tar", "-x", "-C", str(into)], input=archive.stdout, check=True)
    blackbox = Path(into) / "pyIB2d" / "IBM_Blackbox"
    check((blackbox / "IBM_Driver.py").is_file(), "ib2d", "holds no pyIB2d/IBM_Blackbox/IBM_Driver.py", str(path))
    return blackbox


def run_ib2d(python, blackbox, folder, timeout):
    """(final points, loop seconds, steps, its interpreter's versions) of IB2d on the case in ``folder``, run
    by ``benchmarks/ib2d_worker.py`` in ``python`` on one thread."""
    out = folder / "result.npz"
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env.update(OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", NUMBA_NUM_THREADS="1", MPLBACKEND="Agg")
    r = subprocess.run([python, str(ROOT / "benchmarks" / "ib2d_worker.py"), str(folder), str(blackbox), str(out)],
                       env=env, capture_output=True, text=True, timeout=timeout)
    if r.returncode != 0:
        raise RuntimeError(f"IB2d failed in {folder}: {r.stderr.strip().splitlines()[-1:]}")
    with np.load(out) as z:
        versions = {k: str(z[k]) for k in ("python", "numpy", "numba")}
        return z["X"], float(z["wall"]), int(z["steps"]), versions


# ------------------------------------------------------------------------------------------------
# The two codes' points
# ------------------------------------------------------------------------------------------------
def error_of(q, case, problem):
    """The normalised L2 error of the displacement q at T_END against the exact series."""
    q_ref = radial_displacement_field(RadialExact(problem), case["s"], radial.center(2), T_END)
    return float(normalized_errors(q, q_ref, case["dA"], problem.q_max)["L2"])


def fem_point(N, integrator, spec, auto, repeats=3):
    """One fem_poroib configuration: warmed up at N = 32, then run ``repeats`` times (the median wall time)."""
    rtol = float(spec[5:]) if isinstance(spec, str) and spec.startswith("rtol=") else None
    dt = auto if spec == "auto" else None if rtol else float(spec)
    walls = []
    for run in range(1 + repeats):  # the first compiles and warms
        sim, problem = radial.setup(N=N if run else 32, model="spring", integrator=integrator, dt=dt, rtol=rtol,
                                    t_end=T_END)
        sim.advance_to(T_END)
        walls.append(sim.wall)
    wall = statistics.median(walls[1:])
    l2, _ = radial.errors(sim, problem, RadialExact(problem), sim.t)
    return {"code": "fem_poroib", "N": N, "integrator": integrator, "dt": None if rtol else sim.dt, "rtol": rtol,
            "steps": sim.step_count, "L2": float(l2), "wall_s": wall, "ms_per_step": 1e3 * wall / sim.step_count}


def ib2d_point(python, blackbox, work, case, problem, rho, dt, timeout):
    steps = max(1, int(round(T_END / dt)))
    dt = T_END / steps  # so that its last step ends at T_END
    folder = work / f"N{case['N']}_rho{rho:g}_dt{dt:.4g}"
    write_case(folder, case, rho, dt, steps)
    row = {"code": "IB2d", "N": case["N"], "rho": rho, "dt": dt, "steps": steps}
    try:
        X, wall, ran, versions = run_ib2d(python, blackbox, folder, timeout)
    except (RuntimeError, subprocess.TimeoutExpired) as e:
        return dict(row, L2=None, wall_s=None, failed=str(e).splitlines()[0]), None
    q = X - case["s"]
    stable = bool(np.all(np.isfinite(q)) and np.abs(q).max() < 10 * problem.q_max)
    return dict(row, steps=ran, L2=error_of(q, case, problem) if stable else None, wall_s=wall,
                ms_per_step=1e3 * wall / ran, stable=stable, interpreter=versions), q


def difference(q, p, case, problem):
    """The normalised L2 difference of two displacements of the network (the error norm's)."""
    return float(normalized_errors(q, p, case["dA"], problem.q_max)["L2"])


def equal_error(ib2d_rows, fem_rows):
    """For each IB2d point: the cheapest fem_poroib run whose error is at most its, and the two ratios."""
    out = []
    for r in ib2d_rows:
        if r.get("L2") is None:
            continue
        ok = sorted((f for f in fem_rows if f["L2"] <= r["L2"]), key=lambda f: f["wall_s"])
        same_N = [f for f in fem_rows if f["N"] == r["N"] and f["integrator"] == "explicit-euler"]
        per_step = r["ms_per_step"] / same_N[0]["ms_per_step"] if same_N else None
        out.append({"ib2d": r, "fem": ok[0] if ok else None, "wall_ratio": r["wall_s"] / ok[0]["wall_s"] if ok
                    else None, "per_step_ratio": per_step})
    return out


def main(argv=None):
    quiet_logging()
    parser = ArgumentParser(prog="ib2d.py", description=__doc__.splitlines()[0])
    parser.add_argument("--ib2d", default=os.environ.get("IB2D"), help="an IB2d checkout, or the git directory of "
                        "an IB2d snapshot (default: $IB2D)")
    parser.add_argument("--grids", type=int, nargs="+", default=[32, 64])
    parser.add_argument("--rho", type=float, nargs="+", default=[1.0, 0.1, 0.01], help="IB2d's fluid densities "
                        "(the Stokes limit is the smallest)")
    parser.add_argument("--dt-divisors", type=float, nargs="+", default=[0.5, 1, 2], dest="divisors",
                        help="IB2d's steps: fem_poroib's explicit step divided by these (at the smallest rho; "
                        "below 1 a longer step, to find IB2d's own bound)")
    parser.add_argument("--scan-up-to", type=int, default=64, dest="scan_up_to", help="the densities and the "
                        "other steps are run up to this N; above it only the smallest rho at the explicit step")
    parser.add_argument("--timeout", type=float, default=7200, help="seconds one IB2d run may take")
    parser.add_argument("--json", default=None)
    parser.add_argument("--quick", action="store_true", help="the N = 32 case written and checked, no IB2d")
    parser.add_argument("--python", default=sys.executable, help="the interpreter that runs IB2d (with numpy, numba "
                        "and matplotlib; default: this one)")
    args = parser.parse_args(argv)
    say = printer()
    for N in args.grids:
        check(N % 2 == 0 and 16 <= N <= 256, "grids", "must be even, in [16, 256]", N)
    check(all(r > 0 for r in args.rho), "rho", "must be > 0", args.rho)
    check(all(k > 0 for k in args.divisors), "dt-divisors", "must be > 0", args.divisors)
    check(args.scan_up_to >= 0, "scan-up-to", "must be a grid size >= 0", args.scan_up_to)
    check(args.timeout > 0, "timeout", "must be > 0 seconds", args.timeout)
    check(args.quick or (os.path.isfile(args.python) and os.access(args.python, os.X_OK)), "python",
          "must be an executable Python interpreter (with numpy, numba and matplotlib)", args.python)
    if not args.quick and not args.ib2d:
        raise ParameterError("ib2d", "name an IB2d checkout or git directory (--ib2d or $IB2D), or run --quick", None)
    report = {"t_end": T_END, "cases": [], "rows": []}
    with tempfile.TemporaryDirectory(prefix="fem_poroib_ib2d_") as tmp:
        work = Path(tmp)
        blackbox = None if args.quick else ib2d_source(args.ib2d, work)
        for N in (32,) if args.quick else args.grids:
            sim, problem, case = spring_case(N)
            auto = sim.dt
            force, drag = check_case(sim, case)
            write_case(work / f"N{N}_case", case, args.rho[-1], auto, int(round(T_END / auto)))
            files = sorted(p.name for p in (work / f"N{N}_case").iterdir())
            report["cases"].append({"N": N, "points": len(case["X0"]), "springs": len(case["springs"]),
                                    "explicit_dt": auto, "force_difference": force, "drag_difference": drag,
                                    "files": files})
            say(f"N = {N}: {len(case['X0'])} points, {len(case['springs'])} springs; IB2d's reading against "
                f"fem_poroib's: force {force:.1e}, drag velocity {drag:.1e} (relative)")
            if args.quick:
                continue
            rows = [fem_point(N, integrator, spec, auto) for integrator, spec in FEM_PLAN]
            for r in rows:
                say(f"  fem_poroib {r['integrator']}, " + (f"rtol {r['rtol']:g}" if r["rtol"] else f"dt {r['dt']:.3g}")
                    + f": L2 {r['L2']:.3e}, {r['steps']} steps, {r['wall_s']:.3f} s")
            stokes = min(args.rho)
            plan = [(rho, auto) for rho in sorted(args.rho, reverse=True)] + \
                [(stokes, auto / k) for k in args.divisors if k != 1]
            if N > args.scan_up_to:
                plan = [(stokes, auto)]
            q_of, row_of = {}, {}
            for rho, dt in plan:
                r, q_of[rho, dt] = ib2d_point(args.python, blackbox, work, case, problem, rho, dt, args.timeout)
                rows.append(r)
                row_of[rho, dt] = r
                say(f"  IB2d rho {rho:g}, dt {dt:.3g}: " + (f"L2 {r['L2']:.3e}, {r['steps']} steps, {r['wall_s']:.1f} s "
                    f"({r['ms_per_step']:.1f} ms a step)" if r.get("L2") is not None else
                    f"no result ({r.get('failed') or 'unstable'})"))
            for rho, dt in plan:  # how far from the Stokes limit (rho) or time convergence (dt): the difference
                # from the smallest rho at the explicit step
                r = row_of[rho, dt]
                if r.get("L2") is not None and (rho, dt) != (stokes, auto) and q_of.get((stokes, auto)) is not None:
                    r["difference_from_stokes_run"] = difference(q_of[rho, dt], q_of[stokes, auto], case, problem)
                    say(f"  IB2d rho {rho:g}, dt {dt:.3g} against rho {stokes:g}, dt {auto:.3g}: "
                        f"{r['difference_from_stokes_run']:.2e} (normalised L2 difference)")
            report["rows"] += rows
        fem_rows = [r for r in report["rows"] if r["code"] == "fem_poroib"]
        report["equal_error"] = equal_error([r for r in report["rows"] if r["code"] == "IB2d"], fem_rows)
        for e in report["equal_error"]:
            r, f = e["ib2d"], e["fem"]
            say(f"IB2d N = {r['N']}, rho {r['rho']:g}, dt {r['dt']:.3g}: L2 {r['L2']:.3e} in {r['wall_s']:.1f} s; "
                + (f"fem_poroib {f['integrator']} N = {f['N']} reaches {f['L2']:.3e} in {f['wall_s']:.3f} s: "
                   f"{e['wall_ratio']:.0f}x at equal error" if f else "fem_poroib's runs do not reach it")
                + (f", {e['per_step_ratio']:.0f}x per step" if e["per_step_ratio"] else ""))
    if args.json:
        save_json_atomic(args.json, report)
        say(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    run_main(main)
