"""Cost of one poroelastic time step, by phase, for the radial relaxation scene.

Problem: the paper's Sec. 3 disk (R = 0.3 in [0, 1]², neo-Hookean, μ_E = λ_E = 0.05, ξ = 1,
μ = 1, 4-point kernel), mesh edge ≈ h = 1/N, explicit fractional step (eq. 39).

Measured, for each N: milliseconds per whole step and per phase (force assembly, spread,
Stokes, interpolation, update incl. the stability check), nanoseconds per Lagrangian point
for spreading and interpolation, the Stokes solve against a bare forward + inverse real FFT
pair of the same grid (both velocity components, measured in the same run), and the
process's peak resident memory.  Each N runs in its own process (so the peak memory is that
of one size); the numbers are medians over ``--repeats`` blocks of ``--steps`` steps after a
warm-up that compiles every kernel.

Targets from the project's issue: ≤ 0.4 ms per step at N = 64; spread and interpolation
≤ 80 ns per point at N = 128; Stokes ≤ 1.5× the bare FFT pair; peak memory < 400 MB at N = 256.

    python3 benchmarks/step_cost.py [--N 64 128 256] [--json out.json]
"""

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from fem_poroib import radial  # noqa: E402
from fem_poroib.cli import ArgumentParser, quiet_logging, run_main  # noqa: E402
from fem_poroib.io import save_json_atomic  # noqa: E402
from transfer_stokes_cost import fft_pair  # noqa: E402  (benchmarks/, this script's folder)


def measure(N, steps, repeats, fft):
    """One grid size, in this process."""
    quiet_logging()
    sim, _ = radial.setup(N=N, dt=1e-6, fft=fft)  # a small fixed dt: the state barely moves while we time
    system = sim.system
    n_points = system.network.n_global
    sim.advance(20)  # warm-up: JIT, FFT plans, caches
    blocks = []
    for _ in range(repeats):
        system.reset_timers()
        wall = sim.wall
        sim.advance(steps)
        row = {k: v / steps * 1e3 for k, v in system.timers.items()}
        row["step"] = (sim.wall - wall) / steps * 1e3
        # the stability check and bookkeeping are part of the step, counted with the update
        row["update"] += row["step"] - sum(system.timers[k] for k in system.timers) / steps * 1e3
        blocks.append(row)
    med = {k: float(np.median([b[k] for b in blocks])) for k in blocks[0]}

    # The bare FFT pair of the same backend on the same grid, interleaved with Stokes solves.
    fluid = system.fluid
    f = fluid.transfer.spread(system.nodal_forces())
    pair = fft_pair(fluid.stokes, f, None)
    for _ in range(20):
        pair()
        fluid.stokes.solve(f)
    fft_t, stokes_t = [], []
    for _ in range(max(repeats * 20, 100)):
        t0 = time.perf_counter()
        pair()
        t1 = time.perf_counter()
        fluid.stokes.solve(f)
        t2 = time.perf_counter()
        fft_t.append(t1 - t0)
        stokes_t.append(t2 - t1)
    fft_ms = float(np.median(fft_t)) * 1e3
    stokes_alone_ms = float(np.median(stokes_t)) * 1e3
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    return {
        "N": N,
        "points": n_points,
        "ms_per_step": med,
        "spread_ns_per_point": med["spread"] * 1e6 / n_points,
        "interpolate_ns_per_point": med["interpolate"] * 1e6 / n_points,
        "stokes_ms": stokes_alone_ms,
        "fft_pair_ms": fft_ms,
        "stokes_over_fft": stokes_alone_ms / fft_ms,
        "fft_backend": fluid.stokes.backend,
        "peak_rss_mb": peak_mb,
        "steps": steps,
        "repeats": repeats,
    }


def positive_int(text):
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {text}")
    return value


def main(argv=None):
    parser = ArgumentParser(prog="step_cost.py", description=__doc__.splitlines()[0])
    parser.add_argument("--N", type=positive_int, nargs="+", default=[64, 128, 256])
    parser.add_argument("--steps", type=positive_int, default=200, help="steps per timed block")
    parser.add_argument("--repeats", type=positive_int, default=7, help="timed blocks (median reported)")
    parser.add_argument("--fft", choices=("auto", "fftw", "scipy"), default="auto", help="FFT library")
    parser.add_argument("--json", default=None, help="write the results to this JSON file")
    parser.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    for N in args.N:
        if N % 2 or N < 16:
            parser.error(f"argument --N: grid size must be an even integer >= 16, got {N}")
    if args.child:
        print(json.dumps(measure(args.N[0], args.steps, args.repeats, args.fft)))
        return 0
    results = []
    for N in args.N:
        cmd = [sys.executable, __file__, "--child", "--N", str(N), "--steps", str(args.steps),
               "--repeats", str(args.repeats), "--fft", args.fft]
        env = dict(os.environ, PYTHONPATH=str(ROOT))
        out = subprocess.run(cmd, capture_output=True, text=True, env=env, check=False)
        if out.returncode != 0:
            print(out.stderr, file=sys.stderr)
            return out.returncode
        results.append(json.loads(out.stdout.strip().splitlines()[-1]))
    header = (f"{'N':>5} {'points':>7} {'step ms':>8} {'force':>7} {'spread':>7} {'stokes':>7} {'interp':>7} "
              f"{'update':>7} {'spr ns/pt':>9} {'int ns/pt':>9} {'stokes/fft':>10} {'peak MB':>8}")
    print(header)
    backends = sorted({r["fft_backend"] for r in results})
    for r in results:
        m = r["ms_per_step"]
        print(f"{r['N']:5d} {r['points']:7d} {m['step']:8.3f} {m['force']:7.3f} {m['spread']:7.3f} "
              f"{m['stokes']:7.3f} {m['interpolate']:7.3f} {m['update']:7.3f} {r['spread_ns_per_point']:9.1f} "
              f"{r['interpolate_ns_per_point']:9.1f} {r['stokes_over_fft']:10.2f} {r['peak_rss_mb']:8.0f}")
    print(f"FFT backend: {', '.join(backends)}; ms are medians of {args.repeats} blocks of {args.steps} steps")
    if args.json:
        save_json_atomic(args.json, {"benchmark": "step_cost", "results": results})
    return 0


if __name__ == "__main__":
    run_main(main)
