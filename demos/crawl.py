# # The crawling Physarum cell: poroelastic against elastic
#
# Strychalski, Copos, Lewis & Guy (2015), Sec. 4.2, Table 2.  A 300 × 100 µm capsule of
# cytoskeleton (a spring network) is contracted by a travelling wave (eq. 68) and held to the
# substrate by adhesion points whose drag follows the same wave (eqs. 64–67, 69).  In the
# poroelastic cell the network is permeated by cytosol enclosed by a membrane (the network's
# boundary, eqs. 51–52, linked to it); the elastic cell has no fluid and no membrane and moves
# through a stationary medium (k_mem = u = k_connect = 0).
#
# The scenes are data: `demos/crawl_poroelastic.toml` and `demos/crawl_elastic.toml`.  This
# script loads one, builds exactly what it lists, runs whole contraction periods and records
#
# * the cell's centre (the area-weighted mean of the network nodes) over time (Fig. 10) and the
#   migration speed, averaged over whole periods;
# * the longitudinal traction on the substrate, T(x, t) = ∫ −F_subs · x̂ dy (eqs. 70–71), in
#   bins of the body coordinate x, as a kymograph of |T| (Fig. 11), also divided by the
#   characteristic tension ε L² ω of crawling on nonspecific adhesion (L the cell length);
# * snapshots of the network, the membrane and the adhesion points.
#
#     .venv/bin/python demos/crawl.py --model poroelastic [--periods 2] [--json out/crawl.json] [--out out/crawl]
#
# Choices where Table 2 is silent or ambiguous (see the README for what they change):
# the period is 100 s (ω = 2π/100 s⁻¹) and the wavelength 1200 µm (κ = 2π/1200 µm⁻¹); the
# active strength A is a tension per link, 1.5·10³ pN (Table 2's 1.5·10⁴ pN per link crushes
# the elastic cell's network: elements invert at t = 1.7 s); k_adh = 1.5625 pN/µm³ (so that
# forward Euler on the adhesion points would need Δt < 2ε/k_adh = 2·10⁻⁵ s, the paper's 10⁻⁵ s
# with a safety factor 2); k_connect = 100 pN/µm² (the summary's max_membrane_gap_um says how far
# the membrane strays from the network).

# +
import math
import time
from pathlib import Path

import numpy as np
from mpi4py import MPI

from fem_poroib.cli import (ArgumentParser, add_output_arguments, add_scene_arguments, check_outputs,
                            paraview_output, phases, printer, quiet_logging, run_main, run_record, save_summary,
                            scene_changes, scene_simulation, step_summary, time_step, within)
from fem_poroib.errors import check
from fem_poroib.io import save_figure_atomic
from fem_poroib.scene import build, load_scene

HERE = Path(__file__).resolve().parent
SCENES = {"poroelastic": HERE / "crawl_poroelastic.toml", "elastic": HERE / "crawl_elastic.toml"}
CHECK_EVERY = 10  # steps between the checks for NaN and inverted elements (a failed check goes back to the last good one)
# -

# ## The scene
#
# The scene file lists everything the run contains; `build` makes it, and the run is its
# system stepped with the scene's integrator over whole contraction periods.  `setup` is what a
# test or a notebook calls:
#
#     built, sim, recorder = setup("elastic", periods=0.2)
#     sim.observe(lambda s: recorder.sample(s.t), every=1.0)  # between steps, from the step's interpolant
#     sim.advance_to(10.0)


# +
def setup(model="poroelastic", sets=(), integrator=None, periods=2.0, dt=None, comm=MPI.COMM_WORLD, rtol=None,
          atol=None, **run):
    """The scene ``model`` with the ``--set`` changes ``sets`` (and ``integrator``, ``rtol``, ``atol``),
    built, for ``periods`` contraction periods: (built scene, Simulation, Recorder).  ``dt``: a number,
    ``"auto"`` (half the estimated stable step) or None (the scene's; with a tolerance, the first step
    tried); ``run`` holds further :class:`~fem_poroib.stepping.Simulation` keywords (``progress_every``,
    ``failure_path``)."""
    scene = load_scene(SCENES[model], scene_changes(sets, integrator, rtol, atol, dt))
    check(math.isfinite(periods) and periods > 0, "periods", "must be finite and > 0", periods)
    t_end = periods * scene.adhesions[0].period
    dt = scene.time.dt if dt is None else time_step(dt, t_end, "run length")
    built = build(scene, comm)
    sim = scene_simulation(built, dt, check_every=CHECK_EVERY, t_end=t_end, **run)
    return built, sim, Recorder(built)


# -

# ## Measurements


# +
class Recorder:
    """Centre of the cell and the longitudinal traction kymograph over time."""

    def __init__(self, built):
        self.net = built.structures["cytoskeleton"]
        self.adhesion = built.structures["adhesion"]
        net, comm = self.net, self.net.comm
        self.comm = comm
        self.area = comm.allreduce(float(net.dA.sum()), op=MPI.SUM)
        x = net.s[:, 0]
        lo = comm.allreduce(float(x.min()) if x.size else math.inf, op=MPI.MIN)
        hi = comm.allreduce(float(x.max()) if x.size else -math.inf, op=MPI.MAX)
        self.length = hi - lo
        spec = next(n for n in built.scene.networks if n.name == "cytoskeleton")
        self.bins = max(1, round(self.length / spec.h))  # bins of about one mesh edge along the body
        self.width = self.length / self.bins
        self.edges = lo + self.width * np.arange(self.bins + 1)
        self.bin_of = np.minimum(((x - lo) / self.width).astype(int), self.bins - 1)
        self.centers = 0.5 * (self.edges[1:] + self.edges[:-1])
        ad = self.adhesion
        self.tension_scale = ad.epsilon * self.length**2 * ad.omega  # ε L² ω (Fig. 11)
        self.rows, self.traction = [], []
        self.links = built.links[0] if built.links else None  # membrane–network links, if any
        self.max_gap = 0.0
        self.min_jacobian = math.inf

    def membrane_gap(self):
        """Largest distance between a membrane point and its network node (collective)."""
        if self.links is None or not self.links.n_links:
            return 0.0
        return float(self.links.lengths().max())

    def centroid(self):
        X = self.net.X
        local = (self.net.dA[:, None] * X).sum(axis=0)
        return self.comm.allreduce(local, op=MPI.SUM) / self.area

    def longitudinal_traction(self):
        """T(x) = ∫ −F_subs·x̂ dy per bin of the body coordinate (pN/µm): eqs. 70–71 (collective)."""
        on_substrate = -self.adhesion.substrate_force_density()[:, 0] * self.net.dA
        local = np.bincount(self.bin_of, weights=on_substrate, minlength=self.bins)
        return self.comm.allreduce(local, op=MPI.SUM) / self.width

    def sample(self, t):
        c = self.centroid()
        self.rows.append((t, float(c[0]), float(c[1])))
        self.min_jacobian = min(self.min_jacobian, self.net.min_jacobian())
        self.max_gap = max(self.max_gap, self.membrane_gap())
        self.traction.append(self.longitudinal_traction())

    def summary(self, period, t0=0.0):
        t, x, y = (np.array(c) for c in zip(*self.rows))
        whole = int(math.floor((t[-1] - t0) / period + 1e-9))
        T = np.abs(np.array(self.traction))
        out = {"centroid": [list(r) for r in self.rows], "whole_periods": whole,
               "traction_bins_x_um": self.centers.tolist(), "tension_scale_pN_per_um": self.tension_scale}
        if whole >= 1:
            end = int(np.argmin(np.abs(t - (t0 + whole * period))))
            out["speed_um_per_s"] = float((x[end] - x[0]) / (t[end] - t[0]))
            out["speed_per_period_um_per_s"] = [
                float((x[int(np.argmin(np.abs(t - (t0 + (k + 1) * period))))]
                       - x[int(np.argmin(np.abs(t - (t0 + k * period))))]) / period) for k in range(whole)]
            window = slice(1, end + 1)  # after t0, over the whole periods
        else:  # shorter than a period: the mean velocity so far (not a migration speed)
            out["speed_um_per_s"] = float((x[-1] - x[0]) / max(t[-1] - t[0], 1e-300))
            out["speed_per_period_um_per_s"] = []
            window = slice(1, None)
        out["mean_abs_traction"] = float(T[window].mean()) if len(T) > 1 else 0.0
        out["mean_abs_traction_nondimensional"] = out["mean_abs_traction"] / self.tension_scale
        out["lateral_drift_um"] = float(y[-1] - y[0])
        out["min_jacobian"] = float(self.min_jacobian)  # the most compressed element over the samples
        out["max_membrane_gap_um"] = float(self.max_gap)
        return out


# -

# ## Figures (rank 0)


# +
def plot(built, recorder, summary, snapshots, out, model):
    import matplotlib  # here, not at the top: only rank 0 draws, and only at the end

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t, x, y = (np.array(c) for c in zip(*summary["centroid"]))
    fig, ax = plt.subplots(1, 3, figsize=(16, 4.5))
    ax[0].plot(t, x - x[0], label="x (along the cell)")
    ax[0].plot(t, y - y[0], label="y (across)")
    travelled = float(np.hypot(x[-1] - x[0], y[-1] - y[0]))
    ax[0].set(xlabel="t (s)", ylabel="centre displacement (µm)",
              title=f"{model} cell: centre (cf. Fig. 10)\n{travelled:.2f} µm in {t[-1] - t[0]:g} s; speed "
                    f"{summary['speed_um_per_s']:.3g} µm/s")
    ax[0].legend()
    T = np.abs(np.array(recorder.traction)) / recorder.tension_scale
    im = ax[1].imshow(T.T, origin="lower", aspect="auto", cmap="viridis",
                      extent=(t[0], t[-1], recorder.edges[0], recorder.edges[-1]))
    fig.colorbar(im, ax=ax[1], label="|T| / (ε L² ω)")
    ax[1].set(xlabel="t (s)", ylabel="body coordinate x (µm)", title="longitudinal traction (cf. Fig. 11)")
    for (ts, X, M), color in zip(snapshots, plt.cm.viridis(np.linspace(0, 1, len(snapshots)))):
        ax[2].plot(X[:, 0], X[:, 1], ".", ms=1.5, color=color, label=f"t = {ts:g} s")
        if M is not None:
            ax[2].plot(np.append(M[:, 0], M[0, 0]), np.append(M[:, 1], M[0, 1]), "-", lw=0.8, color=color)
    ax[2].set(aspect="equal", xlabel="µm", ylabel="µm", title="network nodes and membrane")
    ax[2].legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    save_figure_atomic(fig, out / f"crawl_{model}.png", dpi=110)


# -

# ## Running it


# +
def parse(argv):
    parser = ArgumentParser(prog="crawl.py", description="the crawling Physarum cell of Sec. 4.2")
    add_scene_arguments(parser, SCENES, "poroelastic")
    parser.add_argument("--periods", type=float, default=2.0, help="contraction periods to run (default 2)")
    parser.add_argument("--dt", default=None,
                        help="time step in s, or auto (half the stable step estimated by power iteration, rounded "
                             "down); default: the scene's, else auto")
    parser.add_argument("--sample", type=float, default=1.0, help="time between measurements (s)")
    parser.add_argument("--progress", type=float, default=10.0, help="wall seconds between progress lines")
    add_output_arguments(parser, "out/crawl", "network, membrane, fluid")
    parser.add_argument("--snapshots", type=int, default=5, help="network snapshots in the figure")
    args = parser.parse_args(argv)
    check(1 <= args.snapshots <= 20, "snapshots", "must be in 1..20", args.snapshots)
    return args


def main(argv=None):
    quiet_logging()
    args = parse(argv)
    comm = MPI.COMM_WORLD
    say = printer(comm)
    out = check_outputs(args, comm)
    built, sim, recorder = setup(args.model, args.set, args.integrator, args.periods, args.dt, comm,
                                 rtol=args.rtol, atol=args.atol, progress_every=args.progress,
                                 failure_path=str(out / f"crawl_{args.model}.last_good.npz"))
    t_end, period = sim.t_end, built.scene.adhesions[0].period
    within(args.sample, "sample", t_end, "run length")
    net = built.structures["cytoskeleton"]
    stable = f" (estimated stable dt {sim.dt_stable:.3g})" if sim.dt_stable else ""
    say(f"{built.scene.name}: network {net.n_global} nodes" + "".join(f", {c.name} {built.structures[c.name].n} points"
                                                                     for c in built.scene.curves)
        + f"; {sim.integrator.label()}, "
        + (f"dt = {sim.dt:.3g} s{stable}, {round(t_end / sim.dt)} steps" if sim.control.adaptive is None else
           f"error-controlled, first dt {sim.dt:.3g} s") + f" to t = {t_end:g} s "
        f"(forward Euler on the adhesion points alone would need dt < {built.structures['adhesion'].stable_dt():.2g} s)")

    recorder.sample(0.0)
    n_samples = max(1, round(t_end / args.sample))
    snap_at = set(np.linspace(0, n_samples, args.snapshots).round().astype(int).tolist())
    snapshots = []

    def snapshot(t):
        X = net.gather(net.X)
        M = built.structures["membrane"].X.copy() if "membrane" in built.structures else None
        if comm.rank == 0:
            snapshots.append((round(t, 6), X, M))

    with paraview_output(sim, built.structures, args.output) as output:
        def observe(sim):  # every sample time (between steps: read from the step's interpolant)
            i = round(sim.t / t_end * n_samples)  # the sample's number
            if i > 0:
                recorder.sample(sim.t)
            if i == 0 or i in snap_at:
                snapshot(sim.t)
                if output:
                    output.write(sim.t)

        sim.observe(observe, every=t_end / n_samples)
        wall0 = time.perf_counter()
        with sim.interruptible():
            sim.advance_to(t_end)

    summary = recorder.summary(period)
    summary.update(model=args.model, **run_record(sim, time.perf_counter() - wall0), period_s=period, t_end=sim.t,
                   ms_per_step=sim.ms_per_step(), stages=sim.integrator.stages or 1)
    say(f"done: {sim.step_count} steps in {sim.wall:.1f} s ({sim.step_count / max(sim.wall, 1e-9):.0f} steps/s; "
        f"{step_summary(sim)}); speed {summary['speed_um_per_s']:.4g} µm/s over "
        f"{summary['whole_periods']} whole period(s), "
        f"mean |T| {summary['mean_abs_traction']:.4g} pN/µm "
        f"({summary['mean_abs_traction_nondimensional']:.4g} ε L² ω); ms per step: {phases(sim)}")
    if comm.rank == 0:
        summary["traction_abs"] = np.abs(np.array(recorder.traction)).tolist()
        save_summary(args, out, f"crawl_{args.model}", summary)
        plot(built, recorder, summary, snapshots, out, args.model)
        print(f"wrote {out}/crawl_{args.model}.json and .png")
    return 0


if __name__ == "__main__":
    run_main(main)
# -
