"""How a bleb's expansion time scales with the cytoplasm's stiffness and permeability, in 2-D and in 3-D.

The poroelastic blebbing cell started by detaching the membrane from the cortex in a cap (2-D: the
paper's scene, `demos/bleb_poroelastic_per_point.toml`; 3-D: `demos/bleb3d_poroelastic_detachment.toml`)
is run with its network's modulus μ_E = λ_E scaled over a decade (the stiffness) and with its drag ξ
scaled over a decade (the permeability κ = μ/ξ), one at a time about the scene's values.  The
expansion time is when the bleb's height has grown by 90% of its growth over the run (2-D: the tip
above the neck, `demos/bleb.py`; 3-D: the height above the cortex's sphere, `demos/bleb3d.py`).  A
power law t ∝ x^p is fitted to each series by least squares in log–log, with the exponent's standard
error and R²; the 2021 paper (Strychalski, Front. Phys. 9:775465) reports smaller exponents in 3-D than
in 2-D.

    .venv/bin/python benchmarks/bleb_scaling.py [--quick] [--json out/bleb_scaling.json] [--png out/bleb_scaling.png]

Every run is the demo's setup and its measures in this process, one after the other (under mpirun, on
its ranks: rank 0 fits and writes).
"""

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
FACTORS = (0.3, 1.0, 3.0)   # the parameter over the scene's value: a decade from the first to the last
QUICK_FACTORS = (0.5, 2.0)
T_END = {2: 10.0, 3: 10.0}  # s: the bleb has stopped growing by then (docs/applications.md)
QUICK_T_END = {2: 0.05, 3: 0.05}
EXPANSION = 0.9
SAMPLES = 100               # measures over a run


def expansion_time(t, height):
    """When ``height`` first reaches its start plus EXPANSION of its growth over the run, interpolated."""
    t, h = np.asarray(t), np.asarray(height)
    target = h[0] + EXPANSION * (h[-1] - h[0])
    k = int(np.argmax(h >= target)) if h[-1] > h[0] else 0
    if k == 0:
        return float(t[0])
    return float(t[k - 1] + (target - h[k - 1]) / (h[k] - h[k - 1]) * (t[k] - t[k - 1]))


def fit_power_law(x, y):
    """(exponent, its standard error, R²) of log y = a + p log x by least squares."""
    lx, ly = np.log(np.asarray(x, float)), np.log(np.asarray(y, float))
    A = np.vstack([np.ones_like(lx), lx]).T
    coef, *_ = np.linalg.lstsq(A, ly, rcond=None)
    resid = ly - A @ coef
    n = len(lx)
    r2 = 1 - float(resid @ resid) / float(((ly - ly.mean()) ** 2).sum()) if n > 1 and np.ptp(ly) > 0 else float("nan")
    se = math.sqrt(float(resid @ resid) / (n - 2) / float(((lx - lx.mean()) ** 2).sum())) if n > 2 else float("nan")
    return float(coef[1]), se, r2


def run(dim, sets, quick):
    """One run of the 2-D or 3-D poroelastic detachment bleb with ``sets``, in this process (its ranks);
    (sample times, heights, wall s), the demo's own measures at 100 samples."""
    from fem_poroib.cli import load_script

    t_end = (QUICK_T_END if quick else T_END)[dim]
    start = time.perf_counter()
    if dim == 2:
        built, sim, recorder = load_script(ROOT / "demos" / "bleb.py").setup("poroelastic", "per-point", sets,
                                                                           t_end=t_end)
    else:
        built, sim, recorder = load_script(ROOT / "demos" / "bleb3d.py").setup("poroelastic", "detachment", quick,
                                                                             sets, t_end=t_end)
    recorder.sample(0.0)
    for i in range(1, SAMPLES + 1):
        sim.advance_to(i * t_end / SAMPLES)
        recorder.sample(sim.t)
    wall = time.perf_counter() - start
    if built.system.comm.rank != 0:
        return None, None, wall
    history = recorder.summary()["history"]
    return history["t"], history["tip_um" if dim == 2 else "height_um"], wall


def scene_values(dim):
    """The scene's μ_E and ξ of the network."""
    import tomllib

    path = ROOT / "demos" / ("bleb_poroelastic_per_point.toml" if dim == 2 else "bleb3d_poroelastic_detachment.toml")
    net = tomllib.loads(path.read_text())["networks"]["cytoskeleton"]
    return float(net["mu_E"]), float(net["drag"])


def study(dims, quick, say):
    rows = []
    factors = QUICK_FACTORS if quick else FACTORS
    for dim in dims:
        mu_E, xi = scene_values(dim)
        for parameter in ("stiffness", "permeability"):
            values, times, walls = [], [], []
            for f in factors:
                if parameter == "stiffness":
                    value = mu_E * f
                    sets = [f"networks.cytoskeleton.mu_E={value!r}", f"networks.cytoskeleton.lambda_E={value!r}"]
                else:
                    value = 1.0 / (xi * f)  # κ = μ/ξ with μ = 1
                    sets = [f"networks.cytoskeleton.drag={xi * f!r}"]
                t, h, wall = run(dim, sets, quick)
                if t is None:  # not rank 0
                    continue
                values.append(value)
                times.append(expansion_time(t, h))
                walls.append(wall)
                say(f"{dim}-D {parameter} {value:.4g}: expansion time {times[-1]:.4g} s (growth {h[-1] - h[0]:.3g} µm; "
                    f"{wall:.0f} s)")
            if not values:
                continue
            p, se, r2 = fit_power_law(values, times)
            rows.append({"dim": dim, "parameter": parameter, "values": values, "expansion_times": times,
                         "exponent": p, "exponent_se": se, "r2": r2, "wall_s": walls,
                         "unit": "pN/µm² (μ_E = λ_E)" if parameter == "stiffness" else "µm² (κ = μ/ξ)"})
            say(f"{dim}-D {parameter}: exponent {p:.3f} ± {se:.3f} (R² {r2:.4f})")
    return rows


def plot(rows, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4.2))
    for ax, parameter in zip(axes, ("stiffness", "permeability")):
        for row in rows:
            if row["parameter"] != parameter:
                continue
            x, y = np.array(row["values"]), np.array(row["expansion_times"])
            ax.loglog(x, y, "o-", label=f"{row['dim']}-D: exponent {row['exponent']:.2f} ± {row['exponent_se']:.2f}")
        ax.set(xlabel="network modulus μ_E = λ_E (pN/µm²)" if parameter == "stiffness" else "permeability κ = μ/ξ (µm²)",
               ylabel="expansion time (s)", title=f"against the cytoplasm's {parameter}")
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None):
    parser = argparse.ArgumentParser(prog="bleb_scaling.py", description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="two values per parameter, 0.05 s runs, the coarse 3-D cell")
    parser.add_argument("--dims", type=int, nargs="+", choices=(2, 3), default=[2, 3])
    parser.add_argument("--json", default=None, help="write the rows to this JSON file")
    parser.add_argument("--png", default=None, help="draw the figure into this file")
    args = parser.parse_args(argv)
    from mpi4py import MPI

    from fem_poroib.cli import quiet_logging

    quiet_logging()
    rank0 = MPI.COMM_WORLD.rank == 0
    rows = study(args.dims, args.quick, lambda line: print(line, flush=True) if rank0 else None)
    if not rank0:
        return 0
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(args.json).with_suffix(".tmp")
        tmp.write_text(json.dumps({"rows": rows, "quick": args.quick, "factors": QUICK_FACTORS if args.quick else FACTORS},
                                  indent=1))
        tmp.replace(args.json)
        print(f"wrote {args.json}")
    if args.png:
        plot(rows, args.png)
        print(f"wrote {args.png}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
