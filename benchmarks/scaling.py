"""Whole immersed-boundary steps on a replicated and on a distributed grid (slabs, pencils): scaling, phases, memory.

The problem is the 3-D radial test (a neo-Hookean ball of radius 0.3, expanded 1e-4, relaxing
by drag through the periodic Stokes fluid of the unit cube), stepped with forward Euler at a fixed
Δt (a quarter of the explicit limit).  One *case* is one ``mpirun`` of this script with a grid
size, a network mesh size, a grid layout and a rank count; it reports, per step, the median over ``--steps`` timed steps (after
``--warmup`` untimed ones) of the wall time and of each phase (force, spread, Stokes, interpolate,
update, and the part of spread + interpolate spent moving points and ghost planes between
ranks), each the largest over the ranks (the slowest rank sets the pace); and the peak resident
memory of every rank (its high-water mark) and the same mark before the fluid was built
(interpreter, dolfinx, mesh and network), so that their difference is what the grid costs (the
high-water mark is reset there, ``/proc/self/clear_refs``, so that the mesh's construction, which
may need more memory than the run, does not hide the grid's cost).

Without ``--case`` the script is the driver: it runs the cases of a study with ``mpirun``,
compares them and writes a table, JSON and a PNG:

* ``--study strong``: one N (``--N``), ranks ``--ranks`` (default 1 2), both layouts.
* ``--study weak``: N³/ranks held fixed: N = N₁·k^(1/3) rounded to an even integer on k ranks
  (128 → 162 on 2 ranks: 2.03× the points), the network's mesh size scaled with the grid.

The memory of a 256³ case is the strong study at N = 256 with a few steps (the network's mesh
coarser than the grid, 1/64, so that the grid dominates): each rank's grid memory against its
share (its slab; the ghost planes are 3 of them).

    .venv/bin/python benchmarks/scaling.py --study strong --N 128
    .venv/bin/python benchmarks/scaling.py --study weak --N 128
    .venv/bin/python benchmarks/scaling.py --study strong --N 256 --mesh-h 0.015625 --steps 3 --warmup 1
    .venv/bin/python benchmarks/scaling.py --study strong --N 256 --ranks 1 2 4 8 --mpirun "mpirun --oversubscribe"

(the last line is the command for more ranks, on a machine that has them).  ``--quick`` runs a
16³ strong study in a few seconds (the tests run it).
"""

import argparse
import json
import os
import resource
import shlex
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from mpi4py import MPI  # noqa: E402

from fem_poroib import radial  # noqa: E402
from fem_poroib.cli import ArgumentParser, run_main  # noqa: E402
from fem_poroib.errors import check  # noqa: E402
from fem_poroib.fluid import DISTRIBUTED, GRID_LAYOUTS, FluidCoupling  # noqa: E402
from fem_poroib.forces import FORCE_PATHS, elastic_force  # noqa: E402
from fem_poroib.io import save_figure_atomic, save_json_atomic  # noqa: E402
from fem_poroib.reference import RadialProblem  # noqa: E402
from fem_poroib.system import PoroelasticSystem  # noqa: E402

PHASES = ("force", "spread", "stokes", "interpolate", "update", "exchange")


def peak_mb():
    """The process's resident high-water mark (MB): since the last :func:`reset_peak`, where Linux allows it."""
    try:
        with open("/proc/self/status") as fh:
            return int(fh.read().split("VmHWM:")[1].split()[0]) / 1024.0
    except (OSError, IndexError, ValueError):
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def reset_peak():
    """Start a new high-water mark at the current resident size (Linux >= 4.0: ``clear_refs`` 5); False if not."""
    try:
        with open("/proc/self/clear_refs", "w") as fh:
            fh.write("5")
        return True
    except OSError:
        return False


def run_case(args):
    """One case, in this MPI job: the timings and memory of every rank, gathered on rank 0."""
    comm = MPI.COMM_WORLD
    N = args.N
    problem = RadialProblem(dim=3)  # the ball of fem_poroib.radial, its mesh edge --mesh-h (default 1/N)
    net = radial.network(problem, args.mesh_h or 1.0 / N, comm)
    force = elastic_force("neo-hookean", net, mu_E=problem.mu_E, lambda_E=problem.lambda_E)
    force.force_path = args.force_path
    comm.barrier()
    total_peak = peak_mb()  # the mesh's construction may have been the largest so far
    reset = reset_peak()    # so the grid's cost is measured from here, not hidden below that peak
    before_grid = peak_mb()
    fluid = FluidCoupling.build(N, mu=radial.MU_FLUID, dim=3, comm=comm, layout=args.grid)
    system = PoroelasticSystem(net, [force], xi=problem.xi, fluid=fluid)
    exchange = fluid.transfer.timers if fluid.layout in DISTRIBUTED else None  # the block transfer's routing time
    per_step = {p: [] for p in PHASES + ("step",)}
    for i in range(args.warmup + args.steps):
        before = dict(system.timers, exchange=exchange["exchange"] if exchange else 0.0)
        comm.barrier()
        t0 = time.perf_counter()
        system.apply(args.dt, system.velocities())
        wall = time.perf_counter() - t0
        if i < args.warmup:
            continue
        after = dict(system.timers, exchange=exchange["exchange"] if exchange else 0.0)
        per_step["step"].append(wall)
        for p in PHASES:
            per_step[p].append(after[p] - before[p])
    problem = system.state_check()
    q_max = comm.allreduce(float(np.abs(net.q_owned).max()) if net.n_owned else 0.0, op=MPI.MAX)
    medians = {p: comm.allreduce(statistics.median(v), op=MPI.MAX) for p, v in per_step.items()}
    slab = fluid.local_slice
    share = 3 * np.prod([s.stop - s.start for s in slab]) * 8 / 2**20  # one vector field on this rank's part
    ghost = 0.0  # the ghost planes of the padded block, beyond the block itself
    if fluid.layout in DISTRIBUTED:
        padded = np.prod(fluid.transfer.padded_shape[1:])
        ghost = 3 * (padded - np.prod([s.stop - s.start for s in slab])) * 8 / 2**20
    rows = comm.gather({"rank": comm.rank, "peak_mb": max(peak_mb(), total_peak), "peak_since_grid_mb": peak_mb(),
                        "before_grid_mb": before_grid, "peak_was_reset": reset,
                        "x_planes": slab[0].stop - slab[0].start, "block": [s.stop - s.start for s in slab],
                        "vector_field_mb": share, "ghost_mb": ghost}, root=0)
    if comm.rank != 0:
        return None
    return {"N": N, "grid": args.grid, "force_path": args.force_path, "ranks": comm.size, "nodes": net.n_global,
            "mesh_h": args.mesh_h or 1.0 / N,
            "steps": args.steps, "dt": args.dt, "median_s": medians, "per_rank": rows, "state": problem or "ok",
            "max_displacement": q_max}


def launch_case(args, N, mesh_h, grid, ranks):
    cmd = shlex.split(args.mpirun) + ["-n", str(ranks), sys.executable, str(Path(__file__).resolve()), "--case",
                                      "--N", str(N), "--grid", grid, "--steps", str(args.steps),
                                      "--warmup", str(args.warmup), "--force-path", args.force_path]
    if args.dt is not None:
        cmd += ["--dt", repr(args.dt)]
    if mesh_h:
        cmd += ["--mesh-h", repr(mesh_h)]
    # os.environ, not the process's C environment: MPI (imported here) adds its own variables to the latter,
    # and an mpirun that inherits them fails without a word
    r = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, env=dict(os.environ))
    if r.returncode != 0 or '{"N":' not in r.stdout:
        raise SystemExit(f"scaling: the case N = {N}, {grid}, {ranks} rank(s) failed ({shlex.join(cmd)}):\n"
                         f"{(r.stderr.strip() or r.stdout.strip())[-2000:]}")
    start = r.stdout.rindex('{"N":')  # mpirun may put terminal escapes around the line
    return json.JSONDecoder().raw_decode(r.stdout[start:])[0]


def even(x):
    return max(16, 2 * round(x / 2))


def cases_of(args):
    if args.study == "strong":
        return [(args.N, args.mesh_h, g, k) for k in args.ranks for g in args.grids]
    if args.study == "weak":
        h1 = args.mesh_h or 1.0 / args.N
        out = []
        for k in args.ranks:
            N = even(args.N * k ** (1 / 3))
            out += [(N, h1 * args.N / N, g, k) for g in args.grids]
        return out
    raise ValueError(args.study)


def table(rows, study):
    base = {}
    lines = [f"{'N':>4} {'grid':>11} {'ranks':>5} {'nodes':>7} {'step ms':>9} {'speed-up':>8} "
             + " ".join(f"{p:>11}" for p in PHASES) + f" {'grid MB/rank':>12} {'share MB':>9}"]
    for r in rows:
        m = r["median_s"]
        key = r["grid"]
        if r["ranks"] == min(x["ranks"] for x in rows if x["grid"] == key):
            base[key] = (m["step"], r["ranks"])
        t1, k1 = base[key]
        ratio = t1 / m["step"]  # strong: speed-up; weak: efficiency (1 = perfect)
        grid_mb = max(p["peak_since_grid_mb"] - p["before_grid_mb"] for p in r["per_rank"])
        share = max(p["vector_field_mb"] for p in r["per_rank"])
        lines.append(f"{r['N']:>4} {r['grid']:>11} {r['ranks']:>5} {r['nodes']:>7} {1e3 * m['step']:9.2f} "
                     f"{ratio:8.2f} " + " ".join(f"{1e3 * m[p]:11.2f}" for p in PHASES)
                     + f" {grid_mb:12.0f} {share:9.0f}")
    head = "speed-up = t(first rank count)/t" if study != "weak" else "weak efficiency = t(first rank count)/t"
    return "\n".join(lines) + f"\n({head}; phases in ms per step, the largest over the ranks; grid MB = peak RSS after the " \
                              "fluid was built − RSS before, the largest over the ranks; share = one vector field " \
                              "on the rank's part of the grid)"


def plot(rows, path, study):
    import matplotlib  # only the driver draws

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(10, 3.8))
    for g in sorted({r["grid"] for r in rows}):
        sel = [r for r in rows if r["grid"] == g]
        ax[0].plot([r["ranks"] for r in sel], [1e3 * r["median_s"]["step"] for r in sel], "o-", label=g)
        ax[1].plot([r["ranks"] for r in sel], [max(p["peak_mb"] for p in r["per_rank"]) for r in sel], "o-", label=g)
    ax[0].set(xlabel="ranks", ylabel="ms per step (median)", title=f"{study} scaling")
    ax[1].set(xlabel="ranks", ylabel="peak RSS per rank (MB)", title="memory")
    for a in ax:
        a.legend()
    fig.tight_layout()
    save_figure_atomic(fig, path)


def main(argv=None):
    parser = ArgumentParser(prog="scaling.py", description=__doc__.splitlines()[0])
    parser.add_argument("--study", choices=("strong", "weak"), default="strong")
    parser.add_argument("--N", type=int, default=128, help="grid points per direction (weak: on the first rank count)")
    parser.add_argument("--mesh-h", dest="mesh_h", type=float, default=None,
                        help="network edge length (default 1/N)")
    parser.add_argument("--ranks", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--grids", nargs="+", choices=GRID_LAYOUTS, default=["replicated", "distributed"],
                        help="the layouts compared (pencils: x–y pencils; on 1 or 2 ranks they are the slabs)")
    parser.add_argument("--grid", choices=GRID_LAYOUTS, default="distributed", help=argparse.SUPPRESS)
    parser.add_argument("--steps", type=int, default=10, help="timed steps per case")
    parser.add_argument("--force-path", dest="force_path", choices=FORCE_PATHS, default="compiled",
                        help="the elastic force's path (compiled: ∂W/∂A per cell; dolfinx: the form's assembly)")
    parser.add_argument("--warmup", type=int, default=2, help="untimed steps first (compilation, FFT plans)")
    parser.add_argument("--dt", type=float, default=None,
                        help="time step (default 2.5e-4 (16 h)², h the network's edge: a quarter of the explicit "
                             "limit, which falls as h²)")
    parser.add_argument("--mpirun", default="mpirun", help="the MPI launcher and its options")
    parser.add_argument("--case", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--quick", action="store_true", help="a 16³ strong study (seconds)")
    parser.add_argument("--out", default="out/scaling", help="folder for the table, JSON and PNG")
    args = parser.parse_args(argv)
    check(args.N % 2 == 0 and 16 <= args.N <= 1024, "N", "must be even and in [16, 1024]", args.N)
    check(args.mesh_h is None or 0 < args.mesh_h < 0.3, "mesh-h", "must be in (0, 0.3)", args.mesh_h)
    check(all(1 <= k <= 1024 for k in args.ranks), "ranks", "must be in 1..1024", args.ranks)
    check(1 <= args.steps <= 10000 and 0 <= args.warmup <= 100, "steps", "steps in 1..10000, warmup in 0..100",
          (args.steps, args.warmup))
    check(args.dt is None or 0 < args.dt <= 0.01, "dt", "must be in (0, 0.01] (forward Euler on the radial ball)",
          args.dt)
    if args.case:
        if args.dt is None:
            args.dt = 2.5e-4 * (16 * (args.mesh_h or 1.0 / args.N)) ** 2
        row = run_case(args)
        if row is not None:
            print(json.dumps(row), flush=True)
        return 0
    if args.quick:
        args.N, args.steps, args.warmup, args.study = 16, 3, 1, "strong"
    rows = []
    for N, h, g, k in cases_of(args):
        rows.append(launch_case(args, N, h, g, k))
        print(f"  N = {N}, {g}, {k} rank(s): {1e3 * rows[-1]['median_s']['step']:.2f} ms/step", flush=True)
    bad = [r for r in rows if r["state"] != "ok"]
    if bad:
        raise SystemExit(f"scaling: a case went bad: {bad[0]['state']}")
    text = table(rows, args.study)
    print(text)
    out = Path(args.out)
    stem = f"scaling_{args.study}_N{args.N}"
    save_json_atomic(out / f"{stem}.json", {"study": args.study, "rows": rows, "table": text})
    plot(rows, out / f"{stem}.png", args.study)
    print(f"wrote {out}/{stem}.json and .png")
    return 0


if __name__ == "__main__":
    run_main(main)
