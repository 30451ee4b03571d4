"""The cheapest way to each accuracy on the radial relaxation: every integrator, step and grid, and the front.

Problem: `fem_poroib.radial` to t = 0.1 (paper Sec. 3: R = 0.3, neo-Hookean μ_E = λ_E = 0.05, ξ = 1,
fluid μ = 1, 4-point kernel, mesh edge 1/N), in 2-D (N = 32 ... 256) and 3-D (N = 16 ... 48).  Each
point is one configuration (N, integrator, a fixed Δt or a tolerance), run once after an untimed warm-up
of the same N and integrator, and measured by

* ``L2_total``: the normalised L2 displacement error at t = 0.1 against the exact Bessel series;
* ``L2_time``: against a run at the same N converged in time: SDIRK2 at the fixed Δt = 2.5·10⁻⁴ in 2-D,
  5·10⁻⁴ in 3-D (second order, not chosen by any controller); its own time error, estimated against twice
  its step by Richardson (a third of their difference), is reported as ``reference_time_error``;
* ``L2_space``: that reference's own error against the series, the floor no step reaches at this N;
* ``wall_s``: the stepping loop's seconds on one core (mesh, compilation and warm-up outside it).

The **front** is the set of points that no other point beats in both total error and wall time.  The
table gives, for each target total error, the cheapest point found and the runner-up from another
configuration family (another integrator or N); a point meets a target only if its total error and both
its parts are within it, so that a total made small by its time error cancelling its spatial error
(flagged ``cancels``, drawn with a cross) is never recommended.  The figure: total error against wall time, a colour
per N, a marker per integrator, the front drawn; and per N, the time error against wall time with the
spatial floor as a line.

    .venv/bin/python benchmarks/pareto.py --json out/pareto/pareto.json --png out/pareto/pareto.png
    .venv/bin/python benchmarks/pareto.py --dim 2 --grids 32 64 --json out/pareto/pareto_2d.json
    .venv/bin/python benchmarks/pareto.py --quick --json out/pareto/quick.json
"""

import json
import math
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from fem_poroib import radial  # noqa: E402
from fem_poroib.cli import ArgumentParser, printer, quiet_logging, run_main  # noqa: E402
from fem_poroib.errors import check  # noqa: E402
from fem_poroib.io import save_figure_atomic, save_json_atomic  # noqa: E402
from fem_poroib.reference import RadialExact, RadialProblem, normalized_errors  # noqa: E402

T_END = 0.1
GRIDS = {2: (32, 64, 128, 256), 3: (16, 24, 32, 48)}
# integrator: its step choices; "auto/k" is the explicit default step divided by k, "rtol=x" a tolerance
PLAN = {
    "explicit-euler": ("auto", "auto/2", "rtol=1e-3", "rtol=1e-4"),
    "heun": ("auto", "rtol=1e-4", "rtol=1e-5"),
    "rkc2": (0.01, 0.005, 0.0025, "rtol=1e-3", "rtol=1e-4", "rtol=1e-5"),
    "rkc2-split": ("rtol=1e-3", "rtol=1e-4", "rtol=1e-5"),
    "sdirk2": (0.02, 0.01, 0.005, 0.0025, "rtol=1e-3", "rtol=1e-4", "rtol=1e-5"),
}
# error-controlled SDIRK2 refactorises at each new step size: in 3-D its points took 60-94 s at N = 32, 40 times
# its fixed steps' to the same error, and are left out at N = 48 (where each would take over ten minutes)
LEFT_OUT = {(3, 48): {"sdirk2": ("rtol=1e-3", "rtol=1e-4", "rtol=1e-5")}}
QUICK = {"explicit-euler": ("auto", "rtol=1e-3"), "sdirk2": (0.01, "rtol=1e-3")}
QUICK_3D = {"explicit-euler": ("auto",), "sdirk2": (0.01,)}  # (3-D error control refactorises: seconds each)
QUICK_REFERENCE_DT = 1e-3  # the quick form's time reference (it checks the interface, not the front)
TARGETS = (1e-3, 1e-4, 1e-5)
REFERENCE_DT = {2: 2.5e-4, 3: 5e-4}  # SDIRK2's fixed step of the time reference (and twice it, for its own
# error); in 3-D the spatial errors are above 7e-4, and a 400-step reference at N = 48 would take ten minutes


def problem_of(dim):
    return RadialProblem() if dim == 2 else RadialProblem(dim=3)


def explicit_dt(N, dim):
    return radial.setup(N=N, problem=problem_of(dim))[0].dt


def spec_step(spec, auto):
    """(dt, rtol) of a plan entry."""
    spec = str(spec)
    if spec.startswith("rtol="):
        return None, float(spec[5:])
    if spec == "auto":
        return auto, None
    if spec.startswith("auto/"):
        return auto / float(spec[5:]), None
    return float(spec), None


def run(N, dim, integrator, dt=None, rtol=None):
    """(simulation, problem) of one configuration, stepped to T_END."""
    sim, problem = radial.setup(N=N, problem=problem_of(dim), integrator=integrator, dt=dt, rtol=rtol, t_end=T_END)
    sim.advance_to(T_END)
    return sim, problem


def reference(N, dim, dt):
    """The time-converged run at N: (its displacement, its error against the series = the spatial error, its
    own time error estimated by Richardson against twice its step ``dt``)."""
    sim, problem = run(N, dim, "sdirk2", dt=dt)
    q = sim.system.network.q_owned.copy()
    l2, _ = radial.errors(sim, problem, RadialExact(problem), sim.t)
    coarse, _ = run(N, dim, "sdirk2", dt=2 * dt)
    net = coarse.system.network
    own = normalized_errors(net.q_owned, q, net.dA, problem.q_max, comm=net.comm)["L2"] / 3.0
    return q, l2, own


def point(N, dim, integrator, spec, auto, q_ref, l2_space, own):
    dt, rtol = spec_step(spec, auto)
    run(16 if dim == 3 else 32, dim, integrator, dt=dt if dt is None else min(dt, 0.01), rtol=rtol)  # warm-up
    sim, problem = run(N, dim, integrator, dt=dt, rtol=rtol)
    net = sim.system.network
    l2_time = normalized_errors(net.q_owned, q_ref, net.dA, problem.q_max, comm=net.comm)["L2"]
    l2, _ = radial.errors(sim, problem, RadialExact(problem), sim.t)
    return {"problem": "radial", "dim": dim, "N": N, "integrator": integrator, "rtol": rtol,
            "dt": None if rtol else sim.dt, "L2_total": l2, "L2_time": l2_time, "L2_space": l2_space,
            "reference_time_error": own, "wall_s": sim.wall, "steps": sim.step_count,
            "cancels": cancels(l2, l2_time, l2_space)}


def cancels(total, time, space):
    """Whether the total error is below half its larger part: the time error cancelling the spatial one
    (or the reverse), a point that would look better than its parts on a finer look at it."""
    return total < 0.5 * max(time, space)


def meets(r, target):
    """A point meets a target when its total error and both its parts are within it: a total that is
    small only because its parts cancel does not count."""
    return max(r["L2_total"], r["L2_time"], r["L2_space"]) <= target


def front(rows):
    """The points no other point beats in both total error and wall time, by increasing wall time (the
    caller leaves out the points whose parts cancel)."""
    out = []
    for r in sorted(rows, key=lambda r: (r["wall_s"], r["L2_total"])):
        if not out or r["L2_total"] < out[-1]["L2_total"]:
            out.append(r)
    return out


def label(r):
    how = f"rtol {r['rtol']:g}" if r["rtol"] else f"dt {r['dt']:.3g}"
    return f"{r['dim']}-D N = {r['N']}, {r['integrator']}, {how}"


def cheapest(rows, target):
    """(the cheapest point within ``target``, the cheapest of another integrator or N), either None."""
    ok = sorted((r for r in rows if meets(r, target)), key=lambda r: r["wall_s"])
    if not ok:
        return None, None
    best = ok[0]
    other = next((r for r in ok[1:] if (r["integrator"], r["N"]) != (best["integrator"], best["N"])), None)
    return best, other


def plot(rows, fronts, path):
    import matplotlib  # only where a figure is asked for

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    dims = sorted({r["dim"] for r in rows})
    markers = dict(zip(PLAN, "os^Dv"))
    fig, axes = plt.subplots(1 + len(dims), 4, figsize=(15, 3.6 * (1 + len(dims))), squeeze=False)
    for k, dim in enumerate(dims):
        ax = axes[0, k]
        sel = [r for r in rows if r["dim"] == dim]
        grids = sorted({r["N"] for r in sel})
        colours = {N: plt.cm.viridis(i / max(len(grids) - 1, 1)) for i, N in enumerate(grids)}
        for r in sel:
            ax.loglog(r["wall_s"], r["L2_total"], markers.get(r["integrator"], "x"), color=colours[r["N"]],
                      mfc="none" if r["rtol"] else colours[r["N"]])
            if r["cancels"]:
                ax.loglog(r["wall_s"], r["L2_total"], "kx", ms=9)
        f = fronts[dim]
        ax.loglog([r["wall_s"] for r in f], [r["L2_total"] for r in f], "k-", lw=1, drawstyle="steps-post",
                  label="front")
        for N in grids:
            ax.plot([], [], "s", color=colours[N], label=f"N = {N}")
        for name, m in markers.items():
            ax.plot([], [], m, color="gray", label=name)
        ax.plot([], [], "o", color="gray", mfc="none", label="open: error-controlled")
        ax.plot([], [], "kx", label="parts cancel")
        ax.set(xlabel="wall s (one core)", ylabel="total L2 error", title=f"{dim}-D radial relaxation")
        handles, labels = ax.get_legend_handles_labels()  # each panel's key on a free panel of the row
        key = axes[0, len(dims) + k] if len(dims) + k < 4 else ax
        key.legend(handles, labels, fontsize=7, ncol=2, loc="center", title=f"{dim}-D")
        for i, N in enumerate(grids[:4]):
            bx = axes[1 + k, i]
            cell = [r for r in sel if r["N"] == N]
            for r in cell:
                bx.loglog(r["wall_s"], max(r["L2_time"], 1e-12), markers.get(r["integrator"], "x"),
                          color=colours[N], mfc="none" if r["rtol"] else colours[N])
            bx.axhline(cell[0]["L2_space"], color="k", ls="--", lw=1, label="spatial error")
            bx.set(xlabel="wall s", ylabel="time error (L2)", title=f"{dim}-D, N = {N}")
            bx.legend(fontsize=6)
        for i in range(len(grids[:4]), 4):
            axes[1 + k, i].axis("off")
    for k in range(len(dims), 4):
        axes[0, k].axis("off")  # (the key stays visible on a panel without axes)
    fig.tight_layout()
    save_figure_atomic(fig, path)


def main(argv=None):
    quiet_logging()
    parser = ArgumentParser(prog="pareto.py", description=__doc__.splitlines()[0])
    parser.add_argument("--dim", type=int, choices=(2, 3), nargs="+", default=[2, 3])
    parser.add_argument("--grids", type=int, nargs="+", default=None, help="grid sizes (default: 32-256 in 2-D, "
                        "16-48 in 3-D)")
    parser.add_argument("--only", nargs="+", choices=sorted(PLAN), default=None, help="integrators")
    parser.add_argument("--json", default=None)
    parser.add_argument("--png", default=None)
    parser.add_argument("--quick", action="store_true", help="2-D N = 32 and 3-D N = 16, two integrators, a coarser "
                        "time reference (seconds)")
    parser.add_argument("--plot", default=None, metavar="JSON", help="draw --png from this report instead of running")
    args = parser.parse_args(argv)
    say = printer()
    if args.plot:
        check(args.png, "png", "--plot needs --png", None)
        report = json.loads(Path(args.plot).read_text())
        plot(report["rows"], {int(d): f for d, f in report["front"].items()}, args.png)
        say(f"wrote {args.png}")
        return 0
    plan = {k: v for k, v in (QUICK if args.quick else PLAN).items() if args.only is None or k in args.only}
    check(plan, "only", "must name at least one integrator of the plan", args.only)
    rows, fronts, table = [], {}, {}
    for dim in args.dim:
        grids = (32,) if args.quick and dim == 2 else (16,) if args.quick else tuple(args.grids or GRIDS[dim])
        for N in grids:
            check(N % 2 == 0 and 16 <= N <= (radial.MAX_N if dim == 2 else radial.MAX_N_3D), "grids",
                  "must be even and within the radial problem's range", N)
            auto = explicit_dt(N, dim)
            ref_dt = QUICK_REFERENCE_DT if args.quick else REFERENCE_DT[dim]
            q_ref, l2_space, own = reference(N, dim, ref_dt)
            say(f"{dim}-D N = {N}: spatial error {l2_space:.3e} (SDIRK2 at dt {ref_dt:g}, its own time error "
                f"{own:.1e})")
            here = {k: v for k, v in QUICK_3D.items() if k in plan} if args.quick and dim == 3 else plan
            left_out = LEFT_OUT.get((dim, N), {})
            for integrator, specs in here.items():
                for spec in specs:
                    if spec in left_out.get(integrator, ()):
                        continue
                    r = point(N, dim, integrator, spec, auto, q_ref, l2_space, own)
                    rows.append(r)
                    say(f"  {label(r)}: total {r['L2_total']:.3e}, time {r['L2_time']:.3e}, {r['steps']} steps, "
                        f"{r['wall_s']:.3f} s" + (" (its parts cancel)" if r["cancels"] else ""))
            if args.json:  # what is measured so far, in case a long study is stopped
                save_json_atomic(args.json, {"t_end": T_END, "rows": rows, "complete": False})
        sel = [r for r in rows if r["dim"] == dim]
        fronts[dim] = front([r for r in sel if not r["cancels"]])
        table[dim] = {}
        for target in TARGETS:
            best, other = cheapest(sel, target)
            table[dim][f"{target:g}"] = {"best": best, "runner_up": other}
            say(f"{dim}-D, total error <= {target:g}: " + (f"{label(best)} in {best['wall_s']:.3f} s" if best else
                "not reached") + (f"; runner-up {label(other)} in {other['wall_s']:.3f} s" if other else ""))
        reached = min(max(r["L2_total"], r["L2_time"], r["L2_space"]) for r in sel)
        say(f"{dim}-D: the smallest error reached with no cancellation {reached:.3e}; the front has "
            f"{len(fronts[dim])} points")
    if args.json:
        save_json_atomic(args.json, {"t_end": T_END, "rows": rows, "front": {str(d): f for d, f in fronts.items()},
                                     "targets": {str(d): t for d, t in table.items()}, "complete": True})
        say(f"wrote {args.json}")
    if args.png:
        plot(rows, fronts, args.png)
        say(f"wrote {args.png}")
    return 0


if __name__ == "__main__":
    run_main(main)
