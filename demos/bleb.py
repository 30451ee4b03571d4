# # The blebbing cell: viscous against poroelastic cytoplasm
#
# Strychalski, Copos, Lewis & Guy (2015), Sec. 4.1, Table 1.  A cell of radius 10 µm: an
# elastic membrane that moves with the cytosol (eq. 54), an elastic cortex under tension
# dragged through it (eqs. 49–50, 55), and Hookean links between the two (eq. 53).  At t = 0
# the links on the sector |θ| < 11π/160 are cut; cortical tension no longer holds the membrane
# there, the pressure drops locally and cytosol flows into a bleb.  In the poroelastic model a
# spring network (the cytoskeleton, eqs. 57–63) fills the cortex and is tied to it.
#
# The scenes are data: `demos/bleb_viscous.toml` and `demos/bleb_poroelastic.toml`; this script
# loads one, builds exactly what it lists, and records
#
# * the pressure jump across the membrane, p_in − p_out (p_in: mean pressure within 5 µm of the
#   centre, p_out: mean beyond 13 µm), over time;
# * the front-minus-rear pressure difference p(c + 7 µm x̂) − p(c − 7 µm x̂), normalised by its
#   largest magnitude over the run (Fig. 8), and the time of its peak;
# * the bleb height (largest distance of the membrane from the centre within |θ| < π/4, minus
#   its initial radius) and the area the membrane encloses (conserved by an IB membrane);
# * snapshots of the membrane, the cortex and the pressure (Fig. 7);
#
# and with `--output DIR`, every `--output-every` seconds of simulated time, ParaView files: the
# velocity and the pressure on the grid (`fluid.pvd`, VTK ImageData), each curve as a polyline
# coloured by its stretch (`membrane.pvd`, `cortex.pvd`) and the cytoskeleton's displacement
# (`cytoskeleton.xdmf`).
#
#     python3 demos/bleb.py --model poroelastic [--t-end 20] [--json out/bleb.json] [--out out/bleb]

# +
import math
import time
from pathlib import Path

import numpy as np
from mpi4py import MPI

from fem_poroib.cli import (ArgumentParser, add_output_arguments, add_scene_arguments, check_outputs, final_time,
                            printer, quiet_logging, run_main, run_record, save_summary, scene_changes,
                            scene_simulation, within)
from fem_poroib.errors import check
from fem_poroib.fluid import Transfer
from fem_poroib.io import save_figure_atomic
from fem_poroib.io.paraview import ParaViewOutput
from fem_poroib.scene import build, load_scene
from fem_poroib.structures import Curve

HERE = Path(__file__).resolve().parent
SCENES = {"viscous": HERE / "bleb_viscous.toml", "poroelastic": HERE / "bleb_poroelastic.toml"}
CHECK_EVERY = 10  # steps between the checks for NaN and inverted elements (a failed check goes back to the last good one)
PROBE = 7.0  # µm from the centre along ±x: the front and rear pressure probes
# -

# ## The scene
#
# The scene file lists everything the run contains; `build` makes it, and the run is its
# system stepped with the scene's integrator.  `setup` is what a test or a notebook calls:
#
#     built, sim, recorder = setup("viscous", t_end=0.2)
#     sim.advance_to(0.1); recorder.sample(sim.t)


# +
def setup(model="poroelastic", sets=(), integrator=None, t_end=None, dt=None, comm=MPI.COMM_WORLD, **run):
    """The scene ``model`` with the ``--set`` changes ``sets`` (and ``integrator``), built:
    (built scene, Simulation, Recorder).  ``t_end`` and ``dt`` default to the scene's; ``run`` holds
    further :class:`~fem_poroib.stepping.Simulation` keywords (``progress_every``, ``failure_path``)."""
    scene = load_scene(SCENES[model], scene_changes(sets, integrator))
    t_end = final_time(scene.time.t_end if t_end is None else t_end)
    dt = scene.time.dt if dt is None else dt
    if dt is not None:
        within(dt, "dt", t_end, "t-end")
    built = build(scene, comm)
    sim = scene_simulation(built, dt, check_every=CHECK_EVERY, t_end=t_end, **run)
    return built, sim, Recorder(built)


# -

# ## Measurements


# +
class Recorder:
    """Pressure jump, front-rear pressure difference, bleb height and membrane area over time."""

    def __init__(self, built):
        self.built = built
        system = built.system
        grid = system.fluid.grid
        check(system.fluid.layout == "replicated", "fluid.layout",
              "the bleb demo measures the pressure over the whole grid: use the replicated grid", system.fluid.layout)
        self.membrane = built.structures["membrane"]
        self.center = self.membrane.center_ref.copy()
        x = grid.coordinates(mesh=True)
        r = np.hypot(x[0] - self.center[0], x[1] - self.center[1])
        r0 = float(np.linalg.norm(self.membrane.s[0] - self.center))
        self.inside, self.outside = r < 0.5 * r0, r > 1.3 * r0
        self.r0 = r0
        self.front_sector = np.abs(self.membrane.theta) < math.pi / 4
        self.probe = Transfer(grid, system.fluid.transfer.kernel)
        self.probe.set_points(np.array([self.center + [PROBE, 0.0], self.center - [PROBE, 0.0]]))
        self.area0 = self.membrane.enclosed_area()
        self.rows = []
        self.snapshots = []  # (t, pressure, {curve: points}) for the figure

    def snapshot(self, t, p):
        curves = {name: self.built.structures[name].X.copy() for name in ("membrane", "cortex")}
        self.snapshots.append((t, p.copy(), curves))

    def sample(self, t):
        u, p = self.built.system.pressure()
        jump = float(p[self.inside].mean() - p[self.outside].mean())
        front, rear = self.probe.interpolate(np.stack([p, p]))[:, 0]
        rel = self.membrane.X - self.center
        height = float(np.hypot(rel[self.front_sector, 0], rel[self.front_sector, 1]).max() - self.r0)
        area = self.membrane.enclosed_area()
        self.rows.append((t, jump, float(front - rear), height, 100 * (area - self.area0) / self.area0))
        return u, p

    def summary(self):
        t, jump, drop, height, area = (np.array(c) for c in zip(*self.rows))
        peak = int(np.argmax(np.abs(drop)))
        return {
            "pressure_jump_initial": float(jump[0]), "pressure_jump_final": float(jump[-1]),
            "pressure_jump_drop_percent": float(100 * (jump[0] - jump[-1]) / jump[0]),
            "peak_delay_s": float(t[peak]), "pressure_drop_peak": float(drop[peak]),
            "half_peak_s": float(t[np.argmax(np.abs(drop) >= 0.5 * abs(drop[peak]))]),  # rise to half the peak
            "bleb_height_um": float(height[-1]), "area_change_percent": float(area[-1]),
            "max_abs_area_change_percent": float(np.abs(area).max()),
            "history": {"t": t.tolist(), "pressure_jump": jump.tolist(), "pressure_drop": drop.tolist(),
                        "pressure_drop_normalized": (drop / np.abs(drop).max()).tolist() if np.abs(drop).max() > 0
                        else drop.tolist(), "bleb_height_um": height.tolist(), "area_change_percent": area.tolist()},
        }


# -

# ## Figures (rank 0)


# +
def plot(recorder, grid, out, model):
    """Pressure, membrane and cortex at the snapshot times (cf. Fig. 7) and the front−rear curve (Fig. 8)."""
    import matplotlib  # here, not at the top: only rank 0 draws, and only at the end

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    snaps = recorder.snapshots
    fig, ax = plt.subplots(1, len(snaps) + 1, figsize=(4.2 * (len(snaps) + 1), 4.0),
                           constrained_layout=True)
    vmin = min(float(p.min()) for _, p, _ in snaps)
    vmax = max(float(p.max()) for _, p, _ in snaps)
    c = recorder.center
    for axis, (t, p, curves) in zip(ax, snaps):
        im = axis.imshow(p.T, origin="lower", extent=(0, grid.L, 0, grid.L), cmap="coolwarm", vmin=vmin, vmax=vmax)
        for (name, X), style in zip(curves.items(), ("k-", "g--")):
            axis.plot(np.append(X[:, 0], X[0, 0]), np.append(X[:, 1], X[0, 1]), style, lw=1, label=name)
        axis.plot([c[0] + PROBE, c[0] - PROBE], [c[1], c[1]], "ko", ms=3)
        axis.set(title=f"{model}: t = {t:.3g} s", xlabel="µm")
    ax[0].legend(fontsize=7, loc="upper left")
    fig.colorbar(im, ax=list(ax[:len(snaps)]), label="pressure (pN/µm²)", shrink=0.9)
    s = recorder.summary()["history"]
    ax[-1].plot(s["t"], s["pressure_drop_normalized"])
    ax[-1].set(xlabel="t (s)", ylabel="(p_front − p_rear) / max", title="front − rear (cf. Fig. 8)")
    save_figure_atomic(fig, out / f"bleb_{model}.png", dpi=100)


# -

# ## Running it


# +
def parse(argv):
    parser = ArgumentParser(prog="bleb.py", description="the blebbing cell of Sec. 4.1")
    add_scene_arguments(parser, SCENES, "poroelastic")
    parser.add_argument("--t-end", dest="t_end", type=float, default=None, help="final time (s; default: the scene's)")
    parser.add_argument("--dt", type=float, default=None, help="time step (s; default: the scene's)")
    parser.add_argument("--sample", type=float, default=0.05, help="time between measurements (s)")
    parser.add_argument("--progress", type=float, default=10.0, help="wall seconds between progress lines")
    add_output_arguments(parser, "out/bleb", "fluid, curves, network")
    parser.add_argument("--output-every", dest="output_every", type=float, default=None,
                        help="simulated time between ParaView snapshots (s; a multiple of --sample; default 1 s)")
    return parser.parse_args(argv)


def snapshot_every(output_every, sample):
    """Samples between ParaView snapshots: ``output_every`` (default 1 s) as a whole number of samples."""
    if output_every is None:
        return max(1, round(1.0 / sample))
    every = round(output_every / sample) if math.isfinite(output_every) else 0
    check(every >= 1 and abs(every * sample - output_every) <= 1e-9 * output_every,
          "output-every", "must be a positive multiple of --sample", output_every)
    return every


def main(argv=None):
    quiet_logging()
    args = parse(argv)
    comm = MPI.COMM_WORLD
    say = printer(comm)
    out = check_outputs(args, comm)
    built, sim, recorder = setup(args.model, args.set, args.integrator, args.t_end, args.dt, comm,
                                 progress_every=args.progress,
                                 failure_path=str(out / f"bleb_{args.model}.last_good.npz"))
    t_end = sim.t_end
    within(args.sample, "sample", t_end, "t-end")
    every = snapshot_every(args.output_every, args.sample)
    names = ", ".join(f"{b.name} ({b.structure.n if isinstance(b.structure, Curve) else b.structure.n_global})"
                      for b in built.system.bodies)
    say(f"{built.scene.name}: {names}; {sim.integrator.label()}, dt = {sim.dt:.3g} s, {round(t_end / sim.dt)} steps")

    u, p = recorder.sample(0.0)
    recorder.snapshot(0.0, p)
    output = ParaViewOutput(built.system, built.structures, args.output) if args.output else None
    if output:
        output.write(0.0, (u, p))
    n_samples = max(1, round(t_end / args.sample))
    snap_at = {max(1, round(f * n_samples)) for f in (0.05, 0.25, 1.0)}  # t = 1, 5, 20 s of a 20 s run
    wall0 = time.perf_counter()
    try:
        with sim.interruptible():
            for i in range(1, n_samples + 1):
                sim.advance_to(i * t_end / n_samples)
                u, p = recorder.sample(sim.t)
                if i in snap_at:
                    recorder.snapshot(sim.t, p)
                if output and (i % every == 0 or i == n_samples):
                    output.write(sim.t, (u, p))
    finally:
        if output:
            output.close()  # what was written so far stays readable

    summary = recorder.summary()
    summary.update(model=args.model, **run_record(sim, time.perf_counter() - wall0),
                   stages=sim.integrator.stages or 1, ms_per_step=sim.ms_per_step())
    say(f"done: {sim.step_count} steps in {sim.wall:.1f} s ({sim.step_count / max(sim.wall, 1e-9):.0f} steps/s); "
        f"pressure jump {summary['pressure_jump_initial']:.4g} -> {summary['pressure_jump_final']:.4g} "
        f"({summary['pressure_jump_drop_percent']:.1f}% drop), pressure-drop peak at t = {summary['peak_delay_s']:.3g} s, "
        f"bleb height {summary['bleb_height_um']:.3g} µm, membrane area change {summary['area_change_percent']:.3f}%")
    if comm.rank == 0:
        save_summary(args, out, f"bleb_{args.model}", summary)
        plot(recorder, built.system.fluid.grid, out, args.model)
        print(f"wrote {out}/bleb_{args.model}.json and .png")
    return 0


if __name__ == "__main__":
    run_main(main)
# -
