"""The implicit path against the explicit one on the radial disk: where SDIRK2's time goes.

Problem: `fem_poroib.radial` at t = 0.1 (paper Sec. 3), N = 256 by default.  In one process, one after
the other: forward Euler at its default step (the paper's scheme) and SDIRK2 at a fixed Δt (0.0025: the
work-precision point that reaches forward Euler's error there), SDIRK2 on each force path (``compiled``:
its Hessian from the compiled per-cell loop into a matrix that shares the loop's value array;
``dolfinx``: the Hessian form's assembly).  Each run is timed ``--repeats`` times (medians; the first
run of each configuration, which compiles, is not timed).  Reported per SDIRK2 run: the wall time of the
stepping loop, the Newton iterations, the seconds in the Hessian's assembly, in the factorisation (the
first solve after it) and in the back-substitutions (and their mean), the matrix's block size, and the
L2 error against the exact series; and the ratio forward Euler / SDIRK2 at equal error.

What it watches: SDIRK2's 40 steps are 161 back-substitutions with one kept factorisation, so the
direct solver's speed sets the implicit path's cost.  A matrix that lost its block size (2 in 2-D) is
factorised with a worse ordering and solved more slowly; the block size is printed, and the table shows
the two paths side by side.

    .venv/bin/python benchmarks/implicit_cost.py [--N 256] [--dt 0.0025] [--repeats 3] [--json out/implicit_cost.json]
    .venv/bin/python benchmarks/implicit_cost.py --quick
"""

import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from fem_poroib import radial  # noqa: E402
from fem_poroib.cli import ArgumentParser, quiet_logging, run_main  # noqa: E402
from fem_poroib.errors import check  # noqa: E402
from fem_poroib.forces import HyperelasticForce, get_material  # noqa: E402
from fem_poroib.io import save_json_atomic  # noqa: E402
from fem_poroib.reference import RadialExact, RadialProblem  # noqa: E402
from fem_poroib.stepping import Simulation  # noqa: E402
from fem_poroib.system import PoroelasticSystem  # noqa: E402
from fem_poroib.fluid import FluidCoupling  # noqa: E402


def build(N, integrator, dt, path, t_end):
    """The radial run of ``radial.setup`` with the network's force on ``path``."""
    problem = RadialProblem()
    net = radial.network(problem, 1.0 / N)
    force = HyperelasticForce(net, get_material("neo-hookean", mu_E=problem.mu_E, lambda_E=problem.lambda_E),
                              force_path=path)
    fluid = FluidCoupling.build(N, mu=radial.MU_FLUID, dim=2)
    system = PoroelasticSystem(net, [force], xi=problem.xi, fluid=fluid)
    return Simulation(system, integrator=integrator, dt=dt, t_end=t_end), problem


def one(N, integrator, dt, path, t_end):
    sim, problem = build(N, integrator, dt, path, t_end)
    newton = getattr(sim.integrator, "newton", None)
    t0 = time.perf_counter()
    sim.advance_to(t_end)
    wall = time.perf_counter() - t0
    row = {"integrator": integrator, "path": path, "N": N, "dt": sim.dt, "steps": sim.step_count, "wall_s": wall,
           "L2": float(radial.errors(sim, problem, RadialExact(problem), t_end)[0])}
    if newton is not None:
        stats = sim.integrator.stats()
        row.update(newton_iterations=stats["iterations"], factorizations=stats["factorizations"],
                   assemble_s=stats["assemble_seconds"], factorise_s=stats["factorise_seconds"],
                   substitute_s=stats["substitute_seconds"],
                   substitute_ms=1e3 * stats["substitute_seconds"] / max(stats["iterations"] - stats["factorizations"], 1),
                   block_size=newton._A.getBlockSize(), matrix_nonzeros=int(newton._A.getInfo()["nz_used"]))
    return row


def main(argv=None):
    quiet_logging()
    parser = ArgumentParser(prog="implicit_cost.py", description=__doc__.splitlines()[0])
    parser.add_argument("--N", type=int, default=256)
    parser.add_argument("--dt", type=float, default=0.0025, help="SDIRK2's fixed step")
    parser.add_argument("--t-end", dest="t_end", type=float, default=0.1)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--json", default=None)
    parser.add_argument("--quick", action="store_true", help="N = 32 to t = 0.02, one repeat (seconds)")
    args = parser.parse_args(argv)
    if args.quick:
        args.N, args.t_end, args.repeats = 32, 0.02, 1
    check(args.N % 2 == 0 and 16 <= args.N <= 1024, "N", "must be even and in [16, 1024]", args.N)
    check(0 < args.dt <= args.t_end, "dt", "must be in (0, t-end]", args.dt)
    check(1 <= args.repeats <= 20, "repeats", "must be in 1..20", args.repeats)
    configs = [("explicit-euler", None, "compiled"), ("sdirk2", args.dt, "compiled"), ("sdirk2", args.dt, "dolfinx")]
    rows = {c: [] for c in configs}
    for c in configs:  # compile everything once, untimed
        one(32, c[0], c[1], c[2], 0.002)
    for _ in range(args.repeats):
        for c in configs:  # interleaved, so that a busy spell falls on all alike
            rows[c].append(one(args.N, c[0], c[1], c[2], args.t_end))
    out = []
    for c, runs in rows.items():
        row = dict(runs[0])
        for key in ("wall_s", "assemble_s", "factorise_s", "substitute_s", "substitute_ms"):
            if key in row:
                row[key] = statistics.median(r[key] for r in runs)
        row["walls_s"] = [r["wall_s"] for r in runs]
        out.append(row)
    euler = out[0]
    print(f"radial disk, N = {args.N}, t = {args.t_end:g}; medians of {args.repeats}")
    print(f"  forward Euler dt {euler['dt']:.3g}: {euler['steps']} steps, {euler['wall_s']:.2f} s, L2 {euler['L2']:.3e}")
    for r in out[1:]:
        r["euler_over_sdirk2"] = euler["wall_s"] / r["wall_s"]
        print(f"  sdirk2 dt {r['dt']:g} ({r['path']}): {r['steps']} steps, {r['wall_s']:.2f} s, L2 {r['L2']:.3e}; "
              f"{r['newton_iterations']} Newton iterations, {r['factorizations']} factorisation(s) "
              f"{r['factorise_s']:.3f} s, back-substitutions {r['substitute_s']:.2f} s ({r['substitute_ms']:.2f} "
              f"ms each), Hessian assembly {r['assemble_s']:.3f} s, block size {r['block_size']}; "
              f"forward Euler / sdirk2 = {r['euler_over_sdirk2']:.1f}")
    if args.json:
        save_json_atomic(args.json, {"N": args.N, "t_end": args.t_end, "repeats": args.repeats, "rows": out})
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    run_main(main)
