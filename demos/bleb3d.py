# # The blebbing cell in 3-D: two ways to start a bleb, in a viscous or a poroelastic cytoplasm
#
# The paper's Sec. 4.1 carried to 3-D, as its author did later (W. Strychalski, *3D computational
# modeling of bleb initiation dynamics*, Front. Phys. 9:775465, 2021): a spherical cell whose cortex,
# under tension, pressurises it; its membrane is held to the cortex by links.  At t = 0 a bleb is
# started in a cap about +x, one of two ways:
#
# * **ablation**: the cortex loses its tension and elasticity in the cap (its points there stay linked
#   to the membrane);
# * **detachment**: the membrane–cortex links in the cap are cut (the cortex stays whole).
#
# and the cytoplasm is **viscous** (the fluid alone) or **poroelastic** (a ball network dragged
# through the fluid, linked to the cortex).  The 2021 paper's abstract reports that in a viscous
# cytoplasm ablation gives much broader blebs that expand faster than detachment does, and that in a
# poroelastic one the two give similar blebs.  The scenes, `demos/bleb3d_{viscous,poroelastic}_
# {ablation,detachment}.toml`, carry the 2-D scenes' values to 3-D unit by unit (their headers say
# how); the measures follow.
#
#     .venv/bin/python demos/bleb3d.py --model viscous|poroelastic --init ablation|detachment
#         [--t-end 5] [--quick] [--json out/bleb3d.json] [--output out/bleb3d_files]
#     .venv/bin/python demos/bleb3d.py --plot out/bleb3d/*.json     # the four runs' heights, one figure

# +
import math
import time
from pathlib import Path

import numpy as np
from mpi4py import MPI

from fem_poroib.cli import (ArgumentParser, add_output_arguments, add_scene_arguments, check_outputs, final_time,
                            paraview_output, peak_memory_mb, printer, quiet_logging, run_main, run_record, save_summary,
                            scene_changes, scene_simulation, step_summary, within)
from fem_poroib.errors import check
from fem_poroib.scene import build, load_scene

DEMOS = Path(__file__).resolve().parent
MODELS, INITS = ("viscous", "poroelastic"), ("ablation", "detachment")
SCENES = {(m, i): DEMOS / f"bleb3d_{m}_{i}.toml" for m in MODELS for i in INITS}
# --quick: a coarse cell for a minute's run (a grid spacing of 1.25 µm, a membrane edge of 1.1 µm)
QUICK = ("fluid.N=24", "surfaces.membrane.h=1.1", "networks.cytoskeleton.h=2.5")
DETACHED = 0.05   # µm: a membrane point this far beyond its usual offset from the cortex's sphere,
LEAVES = 0.1      # or this fraction of the bleb's height, has left it
EXPANSION = 0.9   # the expansion time: when the height first reaches this fraction of its final value
# -

# ## The measures
#
# Each is of the membrane against a sphere along the cap's axis a, the whole membrane gathered on rank
# 0: the cortex's original sphere (radius R_c about the cell's centre c) for the height, as the 2021
# paper measures it, and for the rest the sphere fitted now to the cortex outside twice the cap's
# angle (it follows the cell if it moves or shrinks):
#
# * the **height**: the membrane's farthest extent along a, less R_c (and above the fitted sphere);
# * the **base width**: 2 R sin θ_b, θ_b the largest angle from a of a membrane point that has left
#   the fitted sphere (further out than the membrane's median offset from it by `DETACHED`, or by a
#   tenth of the height, `LEAVES`: the membrane sits a few hundredths of a µm outside the cortex, held
#   by its links, and the delta function smooths the bleb's foot over two grid spacings);
# * the **bleb volume**: between the membrane and the fitted sphere over the triangles within θ_b,
#   each triangle's tetrahedron from the centre less the sphere's sector over its solid angle, R³ Ω / 3;
# * the **pressures**: inside the bleb (at c + a (R_c + height/2), or just inside the cortex before the
#   bleb has grown a grid spacing) and at the cell's far side (c − a R_c/2), each less the pressure
#   outside (the box's corner), by trilinear interpolation of the grid's pressure
#   (`FluidCoupling.probe`, on any layout of the grid);
# * the **cell's volume** (its change is a leak: a numerical artefact, not a bleb).


# +
def solid_angles(x0, x1, x2):
    """The solid angles of triangles (x0, x1, x2) seen from the origin (Van Oosterom & Strackee, 1983)."""
    n0, n1, n2 = (np.linalg.norm(v, axis=1) for v in (x0, x1, x2))
    numer = np.sum(x0 * np.cross(x1, x2), axis=1)
    denom = n0 * n1 * n2 + np.sum(x0 * x1, axis=1) * n2 + np.sum(x0 * x2, axis=1) * n1 + np.sum(x1 * x2, axis=1) * n0
    return 2 * np.arctan2(numer, denom)


def fit_sphere(X):
    """(centre, radius) of the least-squares sphere through points X: |x|² = 2 c·x + (R² − |c|²)."""
    A = np.hstack([2 * X, np.ones((len(X), 1))])
    sol = np.linalg.lstsq(A, np.sum(X**2, axis=1), rcond=None)[0]
    return sol[:3], float(np.sqrt(sol[3] + sol[:3] @ sol[:3]))


def bleb_shape(X, triangles, center, axis, radius):
    """(height, base width, bleb volume) of a membrane (nodes X, triangles) against the sphere of ``radius``
    about ``center``, the bleb about the unit ``axis`` (the measures above)."""
    r = X - center
    along = r @ axis
    height = float(along.max() - radius)
    dist = np.linalg.norm(r, axis=1)
    angle = np.arccos(np.clip(along / dist, -1.0, 1.0))
    gap = dist - radius
    off = gap - np.median(gap) > max(DETACHED, LEAVES * height)  # beyond the membrane's usual offset
    theta = float(angle[off & (angle < math.pi / 2)].max()) if np.any(off & (angle < math.pi / 2)) else 0.0
    x0, x1, x2 = (r[triangles[:, k]] for k in range(3))
    centroid = (x0 + x1 + x2) / 3
    inside = np.arccos(np.clip(centroid @ axis / np.linalg.norm(centroid, axis=1), -1, 1)) <= theta
    tets = np.sum(x0 * np.cross(x1, x2), axis=1) / 6
    volume = float(np.sum(tets[inside] - radius**3 * solid_angles(x0[inside], x1[inside], x2[inside]) / 3))
    return height, 2 * radius * math.sin(theta), volume


def cap_of(scene):
    """The cap's axis: the cortex's ablated cap or the membrane–cortex links' cut."""
    (cortex,) = [s for s in scene.surfaces if s.name == "cortex"]
    cap = cortex.ablate or next(link.remove_cap for link in scene.links if link.remove_cap is not None)
    axis = np.asarray(cap["axis"], dtype=float)
    return axis / np.linalg.norm(axis), float(cap["half_angle"])


class Recorder:
    """The measures over time (collective calls; rank 0 holds the series)."""

    def __init__(self, built):
        self.built = built
        system = built.system
        self.membrane, self.cortex = built.structures["membrane"], built.structures["cortex"]
        self.center = self.cortex.center_ref
        s = self.cortex.comm.bcast(self.cortex.gather(self.cortex.s))
        self.radius = float(np.mean(np.linalg.norm(s - self.center, axis=1)))  # the cortex's original sphere
        self.axis, self.half_angle = cap_of(built.scene)
        self.triangles = self.membrane.triangles()[1]
        self.L, self.N = built.scene.fluid.L, built.scene.fluid.N
        self.rows = []
        self.sections = []  # (t, membrane and cortex points near the plane through c along a and z)

    def sample(self, t, section=False):
        u, p = self.built.system.pressure()
        X = self.membrane.gather(self.membrane.X)
        Xc = self.cortex.gather(self.cortex.X)
        volume = self.membrane.enclosed_volume()
        height = None
        if self.membrane.comm.rank == 0:
            height = float(np.max((X - self.center) @ self.axis) - self.radius)
        height = self.membrane.comm.bcast(height)
        dx = self.L / self.N
        inside = self.center + self.axis * (self.radius + (height / 2 if height > dx else -dx))
        far = self.center - self.axis * self.radius / 2
        corner = np.full(3, 0.0)
        p_bleb, p_far, p_out = self.built.system.fluid.probe(p, np.array([inside, far, corner]))  # collective
        if self.membrane.comm.rank != 0:
            return u, p
        r = Xc - self.center
        away = r @ self.axis < np.cos(min(2 * self.half_angle, math.pi / 2)) * np.linalg.norm(r, axis=1)
        center, radius = fit_sphere(Xc[away])  # the cortex now, outside twice the cap's angle
        above, width, bleb = bleb_shape(X, self.triangles, center, self.axis, radius)
        self.rows.append({"t": float(t), "height_um": height, "height_over_cortex_um": above, "base_width_um": width,
                          "bleb_volume_um3": bleb, "cortex_radius_now_um": radius,
                          "p_bleb": float(p_bleb - p_out), "p_far": float(p_far - p_out), "volume_um3": volume})
        if section:
            self.sections.append((float(t), self._section(X), self._section(Xc)))
        return u, p

    def _section(self, X):
        """Points within a grid spacing of the plane through c spanned by a and z (a ⟂ z)."""
        normal = np.cross(self.axis, [0.0, 0.0, 1.0])
        r = X - self.center
        near = np.abs(r @ normal) < self.L / self.N
        return np.stack([r[near] @ self.axis, r[near, 2]], axis=1).tolist()

    def summary(self):
        rows = self.rows
        t = np.array([r["t"] for r in rows])
        height = np.array([r["height_um"] for r in rows])
        final = height[-1]
        reach = np.flatnonzero(height >= EXPANSION * final) if final > 0 else np.array([], int)
        expansion = float(t[reach[0]]) if reach.size else math.nan
        if reach.size and reach[0] > 0:  # between the samples either side of 90%
            k = reach[0]
            expansion = float(t[k - 1] + (EXPANSION * final - height[k - 1]) / (height[k] - height[k - 1])
                              * (t[k] - t[k - 1]))
        last = rows[-1]
        return {"height_um": float(final), "base_width_um": last["base_width_um"],
                "bleb_volume_um3": last["bleb_volume_um3"], "expansion_time_s": expansion,
                "volume_change": float(last["volume_um3"] / rows[0]["volume_um3"] - 1),
                "p_bleb_final": last["p_bleb"], "p_far_final": last["p_far"], "cortex_radius_um": self.radius,
                "cap_half_angle": self.half_angle, "history": {k: [r[k] for r in rows] for k in rows[0]},
                "sections": self.sections}


# -

# ## The run


# +
def setup(model="viscous", init="ablation", quick=False, sets=(), integrator=None, t_end=None, comm=MPI.COMM_WORLD,
          rtol=None, atol=None, **run):
    """(built scene, Simulation, Recorder) of ``model`` started by ``init`` (``quick``: the coarse cell)."""
    check((model, init) in SCENES, "model", f"must be one of {', '.join(MODELS)} with --init one of {', '.join(INITS)}",
          (model, init))
    changes = [c for c in QUICK if model == "poroelastic" or "cytoskeleton" not in c] if quick else []
    scene = load_scene(SCENES[model, init], scene_changes(changes + list(sets), integrator, rtol, atol))
    t_end = final_time(scene.time.t_end if t_end is None else t_end)
    built = build(scene, comm)
    return built, scene_simulation(built, None, t_end=t_end, **run), Recorder(built)


def plot(summaries, path):
    """Sections of each run's bleb at three times and the height against time of every run."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(summaries) + 1, figsize=(4.2 * (len(summaries) + 1), 4.2))
    for ax, s in zip(axes, summaries):
        for (t, mem, cor), colour in zip(s["sections"], ("0.6", "tab:blue", "tab:red")):
            mem, cor = np.array(mem).reshape(-1, 2), np.array(cor).reshape(-1, 2)
            ax.plot(mem[:, 0], mem[:, 1], ".", ms=2, color=colour, label=f"membrane, t = {t:.2g} s")
            ax.plot(cor[:, 0], cor[:, 1], "x", ms=2, color=colour, alpha=0.5)
        R = s["cortex_radius_um"]
        ax.set(xlim=(R - 4, R + 6), ylim=(-5, 5), aspect="equal", xlabel="along the cap's axis (µm)",
               ylabel="z (µm)", title=f"{s['model']}, {s['init']}")
        ax.legend(fontsize=7, loc="lower left")
    for s in summaries:
        h = s["history"]
        axes[-1].plot(h["t"], h["height_um"], label=f"{s['model']}, {s['init']}")
    axes[-1].set(xlabel="t (s)", ylabel="bleb height (µm)", title="height above the cortex's sphere")
    axes[-1].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def parse(argv):
    parser = ArgumentParser(prog="bleb3d.py", description="the blebbing cell in 3-D")
    add_scene_arguments(parser, MODELS, "viscous")
    parser.add_argument("--init", choices=INITS, default="ablation", help="how the bleb starts (default ablation)")
    parser.add_argument("--quick", action="store_true", help="a coarse cell (N = 24, membrane edge 1.1 µm)")
    parser.add_argument("--t-end", dest="t_end", type=float, default=None, help="final time (s; default the scene's)")
    parser.add_argument("--sample", type=float, default=None, help="time between measures (s; default t_end/50)")
    parser.add_argument("--progress", type=float, default=30.0, help="wall seconds between progress lines")
    parser.add_argument("--plot", nargs="+", default=None, metavar="JSON",
                        help="draw the figure of these runs' JSON summaries (no run)")
    add_output_arguments(parser, "out/bleb3d", "fluid, surfaces, network")
    return parser.parse_args(argv)


def main(argv=None):
    quiet_logging()
    args = parse(argv)
    comm = MPI.COMM_WORLD
    say = printer(comm)
    out = check_outputs(args, comm)
    if args.plot:
        import json

        summaries = []
        for p in args.plot:
            try:
                summaries.append(json.loads(Path(p).read_text()))
            except (OSError, ValueError) as exc:
                check(False, "plot", f"must be JSON summaries this demo wrote ({type(exc).__name__})", p)
            check(isinstance(summaries[-1], dict) and {"model", "init", "history", "sections"} <= set(summaries[-1]),
                  "plot", "must be JSON summaries this demo wrote (model, init, history, sections)", p)
        if comm.rank == 0:
            plot(summaries, out / "bleb3d.png")
            print(f"wrote {out}/bleb3d.png")
        return 0
    stem = f"bleb3d_{args.model}_{args.init}" + ("_quick" if args.quick else "")
    built, sim, recorder = setup(args.model, args.init, args.quick, args.set, args.integrator, args.t_end, comm,
                                 rtol=args.rtol, atol=args.atol, progress_every=args.progress,
                                 failure_path=str(out / f"{stem}.last_good.npz"))
    t_end = sim.t_end
    sample = t_end / 50 if args.sample is None else within(args.sample, "sample", t_end, "t-end")
    n = max(1, round(t_end / sample))
    say(f"{built.scene.name}: " + ", ".join(f"{b.name} ({b.structure.n_global})" for b in built.system.bodies)
        + f"; {sim.integrator.label()}, N = {built.scene.fluid.N}, to t = {t_end:g} s")
    wall0 = time.perf_counter()
    with paraview_output(sim, built.structures, args.output) as output, sim.interruptible():
        def observe(sim):  # every sample time (between steps: read from the step's interpolant)
            i = round(sim.t / t_end * n)  # the sample's number
            u, p = recorder.sample(sim.t, section=i in (0, n // 5, n))
            if output:
                output.write(sim.t, (u, p))

        sim.observe(observe, every=t_end / n)
        sim.advance_to(t_end)
    wall = time.perf_counter() - wall0
    memory = peak_memory_mb(comm)  # collective
    if comm.rank != 0:
        return 0
    summary = {"model": args.model, "init": args.init, "quick": args.quick, **recorder.summary(),
               "wall_s": wall, "scene": str(SCENES[args.model, args.init].name),
               "layout": built.system.fluid.layout, "peak_rss_mb_per_rank": memory,
               **{k: v for k, v in run_record(sim, wall).items() if k != "wall_s"}, "ms_per_step": sim.ms_per_step()}
    say(f"done: {sim.step_count} steps in {wall:.1f} s ({step_summary(sim)})")
    say(f"bleb height {summary['height_um']:.3g} µm, base width {summary['base_width_um']:.3g} µm, volume "
        f"{summary['bleb_volume_um3']:.3g} µm³, 90% of its height at t = {summary['expansion_time_s']:.3g} s; "
        f"pressure in the bleb {summary['p_bleb_final']:.3g}, at the far side {summary['p_far_final']:.3g} pN/µm²; "
        f"cell volume {100 * summary['volume_change']:+.3f}%")
    save_summary(args, out, stem, summary)
    plot([summary], out / f"{stem}.png")
    print(f"wrote {out}/{stem}.json and .png")
    return 0


if __name__ == "__main__":
    run_main(main)
# -
