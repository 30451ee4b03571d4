"""Cost of the IB transfer operators and of the spectral Stokes solve on 2-D periodic grids.

For each N the Lagrangian points are M = round(0.283 * 1.15 * N^2) positions uniform in the
disk of radius 0.3 centred at (0.5, 0.5) of the unit box (about the size of a triangulated
network with edge ~ h).  Reported, as medians of --repeats timed calls after warm-up:

  set_points, spread, interpolate   ns per Lagrangian point
  stokes                            StokesFFT.solve(f) (velocity only), microseconds
  stokes_p                          StokesFFT.solve(f, pressure=True), microseconds
  fft_pair                          irfftn(rfftn(f, axes), axes) of the d components, microseconds
  ratio                             stokes / fft_pair (both timed interleaved in the same repeats)

Usage:  python3 benchmarks/transfer_stokes_cost.py [--N 64 128 256] [--repeats 30]
            [--kernel peskin4] [--workers W] [--seed S] [--json FILE]
"""

import argparse
import json
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from fem_poroib.errors import ParameterError  # noqa: E402
from fem_poroib.fluid import PeriodicGrid, StokesFFT  # noqa: E402
from fem_poroib.kernels import KERNELS  # noqa: E402
from fem_poroib.transfer import Transfer  # noqa: E402

import scipy.fft as sfft  # noqa: E402


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        sys.stderr.write(f"{self.prog}: error: {message}\n")
        sys.exit(2)


def _fail(msg):
    sys.stderr.write(f"transfer_stokes_cost.py: error: {msg}\n")
    sys.exit(2)


def disk_points(N, rng):
    M = int(round(0.283 * 1.15 * N * N))
    r = 0.3 * np.sqrt(rng.random(M))
    t = 2.0 * np.pi * rng.random(M)
    return np.column_stack([0.5 + r * np.cos(t), 0.5 + r * np.sin(t)])


def _t(fn):
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def bench(N, repeats, kernel, workers, rng, warmup=3):
    g = PeriodicGrid(N, 2, 1.0)
    X = disk_points(N, rng)
    M = X.shape[0]
    T = Transfer(g, kernel)
    S = StokesFFT(g, 1.0, workers=workers)
    F = rng.standard_normal((M, 2))
    fgrid = np.empty(g.vector_shape)
    U = np.empty((M, 2))
    T.set_points(X)
    T.spread(F, out=fgrid)
    u = S.solve(fgrid)
    axes = (1, 2)

    def fft_pair():
        return sfft.irfftn(sfft.rfftn(fgrid, axes=axes, workers=workers), s=g.shape, axes=axes,
                           workers=workers)

    jobs = {
        "set_points": lambda: T.set_points(X),
        "spread": lambda: T.spread(F, out=fgrid),
        "interpolate": lambda: T.interpolate(u, out=U),
        "stokes": lambda: S.solve(fgrid),
        "fft_pair": fft_pair,
        "stokes_p": lambda: S.solve(fgrid, pressure=True),
    }
    for fn in jobs.values():
        for _ in range(warmup):
            fn()
    times = {k: [] for k in jobs}
    for _ in range(repeats):                 # interleaved: every quantity sees the same machine state
        for k, fn in jobs.items():
            times[k].append(_t(fn))
    med = {k: float(np.median(v)) for k, v in times.items()}
    out = {"N": N, "M": M, "kernel": kernel, "repeats": repeats}
    for k in ("set_points", "spread", "interpolate"):
        out[k + "_ns_per_point"] = med[k] / M * 1e9
    for k in ("stokes", "stokes_p", "fft_pair"):
        out[k + "_us"] = med[k] * 1e6
    out["stokes_over_fft"] = med["stokes"] / med["fft_pair"]
    out["stokes_p_over_fft"] = med["stokes_p"] / med["fft_pair"]
    return out


def main(argv=None):
    p = _Parser(prog="transfer_stokes_cost.py", description=__doc__.split("\n")[0])
    p.add_argument("--N", type=int, nargs="+", default=[64, 128, 256], help="grid sizes (even, >= 8)")
    p.add_argument("--repeats", type=int, default=30, help="timed repeats per quantity (>= 20)")
    p.add_argument("--kernel", default="peskin4", help="one of " + ", ".join(KERNELS))
    p.add_argument("--workers", type=int, default=None, help="scipy.fft workers (default: scipy's)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", metavar="FILE", default=None, help="also write the results as JSON")
    a = p.parse_args(argv)
    if a.repeats < 20:
        _fail(f"--repeats: must be >= 20 (got {a.repeats})")
    if a.kernel not in KERNELS:
        _fail(f"--kernel: must be one of {', '.join(KERNELS)} (got {a.kernel!r})")
    if a.workers is not None and a.workers == 0:
        _fail("--workers: must be a non-zero integer (got 0)")
    try:
        for N in a.N:
            PeriodicGrid(N, 2)
    except ParameterError as e:
        _fail(f"--N: {e}")
    if a.json is not None:
        d = os.path.dirname(os.path.abspath(a.json))
        if not os.path.isdir(d) or not os.access(d, os.W_OK):
            _fail(f"--json: directory {d} does not exist or is not writable")

    rng = np.random.default_rng(a.seed)
    rows = []
    print(f"{'N':>5} {'M':>7} {'set_pts':>8} {'spread':>8} {'interp':>8}   "
          f"{'stokes':>9} {'stokes_p':>9} {'fft_pair':>9} {'ratio':>6} {'ratio_p':>7}")
    print(f"{'':>5} {'':>7} {'ns/pt':>8} {'ns/pt':>8} {'ns/pt':>8}   "
          f"{'us':>9} {'us':>9} {'us':>9} {'':>6} {'':>7}")
    for N in a.N:
        r = bench(N, a.repeats, a.kernel, a.workers, rng)
        rows.append(r)
        print(f"{N:>5} {r['M']:>7} {r['set_points_ns_per_point']:>8.1f} {r['spread_ns_per_point']:>8.1f} "
              f"{r['interpolate_ns_per_point']:>8.1f}   {r['stokes_us']:>9.1f} {r['stokes_p_us']:>9.1f} "
              f"{r['fft_pair_us']:>9.1f} {r['stokes_over_fft']:>6.3f} {r['stokes_p_over_fft']:>7.3f}",
              flush=True)
    if a.json is not None:
        meta = {"numpy": np.__version__, "scipy": __import__("scipy").__version__,
                "numba": __import__("numba").__version__, "workers": a.workers, "seed": a.seed}
        with open(a.json, "w") as fh:
            json.dump({"meta": meta, "results": rows}, fh, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
