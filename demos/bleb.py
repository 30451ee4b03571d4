# # The blebbing cell: viscous against poroelastic cytoplasm
#
# Strychalski, Copos, Lewis & Guy (2015), Sec. 4.1, Table 1.  A cell of radius 10 µm: an
# elastic membrane that moves with the cytosol (eq. 54), an elastic cortex under tension
# dragged through it (eqs. 49–50, 55), and Hookean links between the two (eq. 53).  At t = 0
# the links on the sector |θ| < 11π/160 are cut; cortical tension no longer holds the membrane
# there, the pressure drops locally and cytosol flows into a bleb.  In the poroelastic model a
# spring network (the cytoskeleton, eqs. 57–63) fills the cortex and is tied to it.
#
# Table 1 can be read two ways, and the scenes hold both (their comments give the derivations):
#
# * **per point** (`demos/bleb_{viscous,poroelastic}_per_point.toml`, the default): the curve
#   stiffnesses k are Table 1's divided by the squared point spacing, k_mem = 4/Δs² = 72.2 and
#   k_cortex = 100/Δs² = 1806 pN/µm.  This reading reproduces the paper: a steady viscous bleb
#   and a pressure peak that comes later in the poroelastic cell;
# * **literal** (`demos/bleb_*_literal.toml`, `--reading literal`): k_mem = 4, k_cortex = 100
#   pN/µm as printed.  The viscous bleb never stops (`demos/bleb_balance.py` says why).
#
# The script loads one scene, builds exactly what it lists, and records the measures described
# under "Measurements" below, a figure like Figs. 7–8 (pressure, membrane and cortex at t = 0, 1,
# 5 and 20 s, with the two pressure probes; the pressure jump across the cell and the probes'
# front−rear difference in pN/µm², the latter's first 3.5 s enlarged), a JSON summary
# with the whole history, and with `--output DIR`, every `--output-every` seconds of simulated
# time, ParaView files: the velocity and the pressure on the grid (`fluid.pvd`, VTK ImageData),
# each curve as a polyline coloured by its stretch (`membrane.pvd`, `cortex.pvd`) and the
# cytoskeleton's displacement (`cytoskeleton.xdmf`).
#
#     .venv/bin/python demos/bleb.py --model poroelastic [--reading per-point|literal] [--t-end 20] [--json out/bleb.json]

# +
import math
import time
from pathlib import Path

import numba
import numpy as np
from mpi4py import MPI

from fem_poroib.cli import (ArgumentParser, add_output_arguments, add_scene_arguments, check_outputs, final_time,
                            paraview_output, printer, quiet_logging, run_main, run_record, save_summary, scene_changes,
                            scene_simulation, step_summary, within)
from fem_poroib.errors import check
from fem_poroib.fluid import Transfer
from fem_poroib.io import save_figure_atomic
from fem_poroib.scene import build, load_scene
from fem_poroib.structures import Curve

HERE = Path(__file__).resolve().parent
MODELS = ("viscous", "poroelastic")
READINGS = ("per-point", "literal")  # of Table 1's curve stiffnesses: see the scene files
SCENES = {(m, r): HERE / f"bleb_{m}_{r.replace('-', '_')}.toml" for m in MODELS for r in READINGS}
CHECK_EVERY = 10  # steps between the checks for NaN and inverted elements (a failed check goes back to the last good one)
PROBE = 7.0  # µm from the centre along ±x: the front and rear pressure probes
# -

# ## The scene
#
# The scene file lists everything the run contains; `build` makes it, and the run is its
# system stepped with the scene's integrator.  `setup` is what a test or a notebook calls:
#
#     built, sim, recorder = setup("viscous", "per-point", t_end=0.2)
#     recorder.observe(sim, every=0.01)  # between steps, from the step's interpolant
#     sim.advance_to(0.1)


# +
def setup(model="poroelastic", reading="per-point", sets=(), integrator=None, t_end=None, dt=None,
          comm=MPI.COMM_WORLD, rtol=None, atol=None, **run):
    """The scene of ``model`` under Table 1's ``reading`` with the ``--set`` changes ``sets`` (and
    ``integrator``, ``rtol``, ``atol``), built: (built scene, Simulation, Recorder).  ``t_end`` and ``dt`` default to the scene's; ``run`` holds
    further :class:`~fem_poroib.stepping.Simulation` keywords (``progress_every``, ``failure_path``)."""
    check((model, reading) in SCENES, "model", f"must be one of {MODELS} read {READINGS}", (model, reading))
    scene = load_scene(SCENES[model, reading], scene_changes(sets, integrator, rtol, atol, dt))
    t_end = final_time(scene.time.t_end if t_end is None else t_end)
    dt = scene.time.dt if dt is None else dt
    if dt is not None:
        within(dt, "dt", t_end, "t-end")
    built = build(scene, comm)
    sim = scene_simulation(built, dt, check_every=CHECK_EVERY, t_end=t_end, **run)
    return built, sim, Recorder(built)


# -

# ## Measurements
#
# Every measure follows the cell as it moves and changes shape, so that it means the same at every
# time:
#
# * the **pressure jump**: the mean pressure at the grid nodes inside the cortex and at least 2h
#   from either curve, minus the mean at the nodes outside the membrane and at least 2h from it
#   (the delta function smears each curve's jump over 2h on each side);
# * the **front−rear difference** p(c + 7 µm x̂) − p(c − 7 µm x̂) at the two fixed points of
#   Fig. 7b (c the cell's initial centre), normalised by its largest magnitude (Fig. 8);
# * the **neck**: the two membrane points still linked beside the cut (at θ = ±0.2236 rad with
#   267 points); its width, and the **bleb tip**, the height of the free membrane above the neck:
#   the largest distance of a free point from the neck's chord, outwards (0.25 µm at t = 0, the
#   height of the arc over its chord);
# * the **areas** inside the cortex and inside the membrane (an impermeable IB membrane keeps its
#   area while its points are close enough together), and the longest free membrane segment
#   against the grid spacing h: when the membrane loses more than 0.5% of its area the run
#   reports the **leak onset**, and the figures up to it.
#
# A sample between two steps reads the geometric measures from the step's interpolated state; the
# two pressure measures need a pressure solve (a stage's cost), so they are solved at the ends of
# the steps about the samples and read at the samples from the cubic spline through them
# (`Recorder.sample`; within 10⁻⁵ of the front−rear curve's maximum of a solve at every sample).

# +
LEAK = 0.5  # % of the membrane's area lost that marks the onset of leak
ANCHOR_MOVE = 0.125  # grid spacings a curve moves before the pressure regions are found afresh
STEADY_OVER = 1.0  # s: the tip's growth rate at the end is measured over this last stretch


def inside_polygon(points, polygon):
    """Whether each of the (P, 2) ``points`` lies inside the closed (M, 2) ``polygon``."""
    from matplotlib.path import Path  # no drawing: the point-in-polygon test only

    return Path(polygon).contains_points(points)


def distance_to_curve(points, curve):
    """The distance from each point to the closed polyline ``curve`` (its segments, not just its points)."""
    a, b = curve, np.roll(curve, -1, axis=0)
    ab = b - a
    t = np.clip(np.einsum("pmk,mk->pm", points[:, None, :] - a[None], ab) / np.einsum("mk,mk->m", ab, ab), 0, 1)
    nearest = a[None] + t[..., None] * ab[None]
    return np.sqrt(((points[:, None, :] - nearest) ** 2).sum(axis=2)).min(axis=1)


def half_segment(curve):
    """Half the longest segment of the closed polyline ``curve``."""
    return _half_segment(np.ascontiguousarray(curve, dtype=float))


def far_from(points, curve, r):
    """Whether each point is at least ``r`` from the closed polyline ``curve``: the distance to the
    nearest curve point decides, except within half the longest segment of r, where the segments do
    (the compiled test of :meth:`Recorder.regions`, point by point)."""
    return _far_each(np.ascontiguousarray(points, dtype=float), np.ascontiguousarray(curve, dtype=float), r,
                     half_segment(curve))


@numba.njit(cache=True)
def _inside(px, py, polygon):
    """The crossing-number test of a point against a closed polygon (the point not on its boundary)."""
    M = polygon.shape[0]
    inside = False
    for m in range(M):
        ax, ay = polygon[m, 0], polygon[m, 1]
        bx, by = polygon[(m + 1) % M, 0], polygon[(m + 1) % M, 1]
        if (ay > py) != (by > py) and px < ax + (py - ay) * (bx - ax) / (by - ay):
            inside = not inside
    return inside


@numba.njit(cache=True)
def _far(px, py, curve, r, half):
    """Whether the point is at least r from the closed polyline (the nearest vertex decides,
    except within ``half``, half the longest segment, of r, where the segments do)."""
    M = curve.shape[0]
    nearest = np.inf
    for m in range(M):
        dx, dy = px - curve[m, 0], py - curve[m, 1]
        nearest = min(nearest, dx * dx + dy * dy)
    nearest = math.sqrt(nearest)
    if nearest < r:
        return False
    return nearest >= r + half or not _segment_within(px, py, curve, r)


@numba.njit(cache=True)
def _band_regions(points, membrane, cortex, r, half_m, half_c):
    """(inside the cortex, outside the membrane), each at least r from both curves, for each point: the
    tests of far_from and inside_polygon in one compiled pass."""
    n = points.shape[0]
    inside = np.zeros(n, dtype=np.bool_)
    outside = np.zeros(n, dtype=np.bool_)
    for p in range(n):
        inside[p], outside[p] = _point_regions(points[p, 0], points[p, 1], membrane, cortex, r, half_m, half_c)
    return inside, outside


@numba.njit(cache=True)
def _point_regions(px, py, membrane, cortex, r, half_m, half_c):
    """(inside the cortex, outside the membrane), each at least r from both curves, for one point."""
    if _far(px, py, membrane, r, half_m) and _far(px, py, cortex, r, half_c):
        return _inside(px, py, cortex), not _inside(px, py, membrane)
    return False, False


@numba.njit(cache=True)
def _segment_within(px, py, curve, r):
    """Whether a segment of the closed polyline comes nearer than r to the point (distance_to_curve's
    arithmetic; the loop stops at the first such segment)."""
    M = curve.shape[0]
    for m in range(M):
        ax, ay = curve[m, 0], curve[m, 1]
        bx, by = curve[(m + 1) % M, 0], curve[(m + 1) % M, 1]
        abx, aby = bx - ax, by - ay
        t = ((px - ax) * abx + (py - ay) * aby) / (abx * abx + aby * aby)
        t = min(max(t, 0.0), 1.0)
        dx, dy = px - (ax + t * abx), py - (ay + t * aby)
        if math.sqrt(dx * dx + dy * dy) < r:
            return True
    return False


@numba.njit(cache=True)
def _from_anchor(points, d_membrane, d_cortex, inside0, outside0, membrane, cortex, membrane0, cortex0, r, limit):
    """(held, inside, outside): the regions of Recorder.regions from its anchor, each point tested again only
    where its anchor distance to a curve is within that curve's largest move of r; held False (and the
    anchor's regions) once a curve has moved more than ``limit``."""
    moved_m, moved_c = _largest_shift(membrane, membrane0), _largest_shift(cortex, cortex0)
    if max(moved_m, moved_c) > limit:
        return False, inside0, outside0
    slack = 1e-9 * r  # the distances' and the tests' rounding
    half_m, half_c = _half_segment(membrane), _half_segment(cortex)
    inside, outside = inside0.copy(), outside0.copy()
    for p in range(points.shape[0]):
        if abs(d_membrane[p] - r) <= moved_m + slack or abs(d_cortex[p] - r) <= moved_c + slack:
            inside[p], outside[p] = _point_regions(points[p, 0], points[p, 1], membrane, cortex, r, half_m, half_c)
    return True, inside, outside


@numba.njit(cache=True)
def _largest_shift(X, Y):
    """The largest distance between corresponding points of X and Y."""
    worst = 0.0
    for i in range(X.shape[0]):
        dx, dy = X[i, 0] - Y[i, 0], X[i, 1] - Y[i, 1]
        worst = max(worst, dx * dx + dy * dy)
    return math.sqrt(worst)


@numba.njit(cache=True)
def _half_segment(curve):
    """Half the longest segment of the closed polyline (half_segment's arithmetic)."""
    M = curve.shape[0]
    longest = 0.0
    for m in range(M):
        dx, dy = curve[(m + 1) % M, 0] - curve[m, 0], curve[(m + 1) % M, 1] - curve[m, 1]
        longest = max(longest, dx * dx + dy * dy)
    return 0.5 * math.sqrt(longest)


@numba.njit(cache=True)
def _distances(points, curve):
    """The distance from each point to the closed polyline (distance_to_curve's arithmetic, compiled)."""
    M = curve.shape[0]
    out = np.empty(points.shape[0])
    for p in range(points.shape[0]):
        px, py = points[p, 0], points[p, 1]
        best = np.inf
        for m in range(M):
            ax, ay = curve[m, 0], curve[m, 1]
            abx, aby = curve[(m + 1) % M, 0] - ax, curve[(m + 1) % M, 1] - ay
            t = min(max(((px - ax) * abx + (py - ay) * aby) / (abx * abx + aby * aby), 0.0), 1.0)
            dx, dy = px - (ax + t * abx), py - (ay + t * aby)
            best = min(best, dx * dx + dy * dy)
        out[p] = math.sqrt(best)
    return out


@numba.njit(cache=True)
def _far_each(points, curve, r, half):
    out = np.empty(points.shape[0], dtype=np.bool_)
    for p in range(points.shape[0]):
        out[p] = _far(points[p, 0], points[p, 1], curve, r, half)
    return out


def cut_of(built):
    """The membrane's free points (links cut) and the two linked points beside the cut: (free, neck)."""
    membrane = built.structures["membrane"]
    specs = [s for s in built.scene.links if s.remove_sector > 0 and "membrane" in (s.a, s.b)]
    check(len(specs) == 1 and specs[0].pairing == "index", "links",
          "the bleb demo needs one membrane link table with remove_sector > 0 and pairing = \"index\"")
    spec = specs[0]
    other = built.structures[spec.b if spec.a == "membrane" else spec.a]
    side = built.structures[spec.a]  # the side whose reference angle decides the cut (as scene.build does)
    theta = np.arctan2(side.s[:, 1] - side.center_ref[1], side.s[:, 0] - side.center_ref[0])
    free = np.flatnonzero(np.abs(theta) < spec.remove_sector)
    check(free.size > 0 and other.n == membrane.n and np.all(np.diff(free) == 1), "links.remove_sector",
          "must cut one run of consecutive membrane points", spec.remove_sector)
    return free, np.array([(free[0] - 1) % membrane.n, (free[-1] + 1) % membrane.n])


class Recorder:
    """The measures above over time (rank 0 and every rank alike: the curves and the grid are replicated)."""

    def __init__(self, built):
        self.built = built
        system = built.system
        grid = system.fluid.grid
        check(system.fluid.layout == "replicated", "fluid.layout",
              "the bleb demo measures the pressure over the whole grid: use the replicated grid", system.fluid.layout)
        self.membrane, self.cortex = built.structures["membrane"], built.structures["cortex"]
        self.center = self.membrane.center_ref.copy()
        self.h = grid.h
        self.nodes = np.stack([c.ravel() for c in grid.coordinates(mesh=True)], axis=1)
        self.free, self.neck = cut_of(built)
        self.chain = np.concatenate([[self.neck[0]], self.free, [self.neck[1]]])  # the free points and the neck's
        self.probe = Transfer(grid, system.fluid.transfer.kernel)
        self.probe.set_points(np.array([self.center + [PROBE, 0.0], self.center - [PROBE, 0.0]]))
        self.area0 = self.membrane.enclosed_area()
        self.cortex_area0 = self.cortex.enclosed_area()
        self.rows = []
        self.knots = []  # (t, jump, front − rear) measured from a pressure solve at a state the run stepped to
        self._pending = False  # a sample between two steps waits for the pressure at the step's end
        self.snapshots = []  # (t, pressure, {curve: points}) for the figure
        self._anchor = None  # the regions and the nodes' distances to the curves where they were found in full
        self.anchors = 0
        self.seconds = {"pressure": 0.0, "regions": 0.0, "samples": 0.0}  # what the samples cost (wall)

    def observe(self, sim, every):
        """Sample every ``every`` of simulated time, and measure the pressure at the ends of the steps
        about the samples (see :meth:`sample` and :meth:`step_end`)."""
        sim.observe(lambda s: self.sample(s.t, s.between_steps), every=every)
        sim.observe(lambda s: self.step_end(s.t, s.dt, every), steps=1)

    def snapshot(self, t, p):
        curves = {name: self.built.structures[name].X.copy() for name in ("membrane", "cortex")}
        self.snapshots.append((t, p.copy(), curves))

    def regions(self):
        """Grid nodes inside the cortex and outside the membrane, each at least 2h from both curves.

        A node's regions change only where its distance to a curve crosses 2h (or 0: its side of the
        curve), and a node's distance to a polyline changes by no more than the farthest vertex has
        moved (every point of a segment moves by at most what its ends move).  So the regions are found
        in full at an *anchor* (with each nearby node's distance to each curve, and for the nodes further
        off a lower bound of it), and at a later sample only
        the nodes within the curve's largest move of the 2h shell are tested again; once a curve has
        moved ``ANCHOR_MOVE`` h from the anchor, a new one is taken.  The result is that of testing
        every node (tested)."""
        membrane, cortex = self.membrane.X, self.cortex.X
        a = self._anchor
        if a is not None:
            held, inside, outside = _from_anchor(self.nodes, a["d_membrane"], a["d_cortex"], a["inside"], a["outside"],
                                                 membrane, cortex, a["membrane"], a["cortex"], 2 * self.h,
                                                 ANCHOR_MOVE * self.h)
            if held:
                return inside, outside
        inside, outside, bound = self.regions_in_annulus()
        # off the annulus widened by the largest move before the next anchor, the lower bound of both
        # distances is above 2h + that move: those nodes are never tested again; on it, the distances
        near = np.flatnonzero(bound <= 2 * self.h + 1.01 * ANCHOR_MOVE * self.h)
        d_membrane, d_cortex = bound.copy(), bound
        nodes = np.ascontiguousarray(self.nodes[near])
        d_membrane[near], d_cortex[near] = _distances(nodes, membrane), _distances(nodes, cortex)
        self._anchor = {"membrane": membrane.copy(), "cortex": cortex.copy(), "inside": inside, "outside": outside,
                        "d_membrane": d_membrane, "d_cortex": d_cortex}
        self.anchors += 1
        return inside.copy(), outside.copy()

    def regions_in_annulus(self):
        """:meth:`regions` found afresh: only the nodes of the annulus about the centre that holds both
        curves (widened by 2h and half the longest segment: no point of a segment lies further in or
        out) are tested point by point; inside the annulus's inner circle every node is inside both
        curves and far from them (the circle holds no curve and its centre is inside the cortex),
        outside its outer circle every node is outside both and far.  Returned with the regions: a lower
        bound of every node's distance to either curve, how far it is from the annulus of radii that
        holds the curves' segments (0 on it)."""
        membrane, cortex = self.membrane.X, self.cortex.X
        both = np.concatenate([membrane, cortex])
        c = cortex.mean(axis=0)
        r_curves = np.linalg.norm(both - c, axis=1)
        half_m, half_c = half_segment(membrane), half_segment(cortex)
        half = max(half_m, half_c)
        r = np.linalg.norm(self.nodes - c, axis=1)
        inner, outer = r < r_curves.min() - half - 2 * self.h, r > r_curves.max() + half + 2 * self.h
        band = np.flatnonzero(~inner & ~outer)
        if inner.any():
            assert _inside(c[0], c[1], cortex), "the cortex's centroid must lie inside it"
        inside, outside = inner.copy(), outer.copy()
        inside[band], outside[band] = _band_regions(np.ascontiguousarray(self.nodes[band]), membrane, cortex,
                                                    2 * self.h, half_m, half_c)
        return inside, outside, np.maximum(np.maximum(r_curves.min() - half - r, r - r_curves.max() - half), 0.0)

    def regions_everywhere(self):
        """:meth:`regions` by testing every node (what the tests compare it with)."""
        membrane, cortex = self.membrane.X, self.cortex.X
        far = far_from(self.nodes, membrane, 2 * self.h) & far_from(self.nodes, cortex, 2 * self.h)
        return far & inside_polygon(self.nodes, cortex), far & ~inside_polygon(self.nodes, membrane)

    def sample(self, t, between_steps=False):
        """The measures at ``t``.  The geometric ones (tip, neck, areas) are read from the state shown,
        the run's own or (``between_steps``) its step's interpolant.  The pressure's, at a state the run
        stepped to, are measured there; between two steps they wait for the step's end
        (:meth:`step_end`) and are read from the cubic spline through the pressure measures at the step
        ends (:meth:`summary`): a pressure solve needs the forces, a spreading and a Stokes solve, the
        cost of a stage, and with steps longer than the samples there are far fewer ends than samples."""
        start = time.perf_counter()
        if between_steps:
            self._pending = True
            jump = drop = math.nan
        else:
            _, jump, drop = self.knots[-1] if self.knots and self.knots[-1][0] == t else self.pressure_measures(t)
        X = self.membrane.X
        mid = X[self.neck].mean(axis=0)
        across = X[self.neck[1]] - X[self.neck[0]]
        neck = float(np.linalg.norm(across))
        normal = np.array([across[1], -across[0]]) / neck
        if np.dot(normal, mid - self.cortex.X.mean(axis=0)) < 0:
            normal = -normal  # away from the cell body
        tip = float(((X[self.free] - mid) @ normal).max())
        step = np.diff(X[self.chain], axis=0)
        segment = math.sqrt(float((step * step).sum(axis=1).max()))
        area = 100 * (self.membrane.enclosed_area() - self.area0) / self.area0
        cortex_area = 100 * (self.cortex.enclosed_area() - self.cortex_area0) / self.cortex_area0
        self.rows.append((t, jump, drop, tip, neck, area, cortex_area, segment / self.h))
        self.seconds["samples"] += time.perf_counter() - start

    def step_end(self, t, dt_next, every):
        """At the end of a step (the run's own state, the next step proposed ``dt_next`` long, samples
        every ``every``): the pressure measures, if a sample fell inside this step or falls inside the
        next, so that every sample between two steps lies between two measures one step apart."""
        if self._pending or (math.floor(t / every + 1e-9) + 1) * every < t + dt_next * (1 + 1e-9):
            start = time.perf_counter()
            self.pressure_measures(t)
            self._pending = False
            self.seconds["samples"] += time.perf_counter() - start

    def pressure_measures(self, t):
        """(t, jump, front − rear) from a pressure solve at the current state, kept as a knot."""
        start = time.perf_counter()
        _, p = self.built.system.pressure()
        solved = time.perf_counter()
        inside, outside = self.regions()
        self.seconds["pressure"] += solved - start
        self.seconds["regions"] += time.perf_counter() - solved
        flat = p.ravel()
        jump = float(flat[inside].mean() - flat[outside].mean())
        front, rear = self.probe.interpolate(np.stack([p, p]))[:, 0]
        self.knots.append((t, jump, float(front - rear)))
        return self.knots[-1]

    def pressure_history(self):
        """(jump, front − rear) at every sample: measured where the sample was at a step's end, else
        read from the not-a-knot cubic spline through the knots (its error O(h⁴) in the step h where the
        pressure is smooth, as the state's own dense output; a sample is never outside the knots: the
        run's first and last times are its own states)."""
        t, jump, drop = (np.array(c, dtype=float) for c in list(zip(*self.rows))[:3])
        wait = np.isnan(jump)
        if wait.any():
            from scipy.interpolate import CubicSpline  # only where samples fell between steps

            tk, jk, dk = (np.array(c) for c in zip(*self.knots))
            check(tk[0] <= t[wait].min() and t[wait].max() <= tk[-1], "samples", "must lie between the pressure's "
                  "measures at the steps' ends (the last sample is at the run's end)", (t[wait].min(), t[wait].max()))
            jump[wait], drop[wait] = CubicSpline(tk, jk)(t[wait]), CubicSpline(tk, dk)(t[wait])
        return jump, drop

    def summary(self):
        t, _, _, tip, neck, area, cortex_area, segment = (np.array(c) for c in zip(*self.rows))
        jump, drop = self.pressure_history()
        peak = int(np.argmax(np.abs(drop)))
        leaked = np.flatnonzero(np.abs(area) > LEAK)
        onset = int(leaked[0]) if leaked.size else None
        last = t >= t[-1] - STEADY_OVER - 1e-9
        growth = float((tip[-1] - tip[last][0]) / (t[-1] - t[last][0])) if t[-1] > t[last][0] else float("nan")
        biggest = float(np.abs(drop).max())
        return {
            "pressure_jump_initial": float(jump[0]), "pressure_jump_final": float(jump[-1]),
            "pressure_jump_change_percent": float(100 * (jump[-1] - jump[0]) / jump[0]),
            "peak_delay_s": float(t[peak]), "pressure_drop_peak": float(drop[peak]),
            "half_peak_s": float(t[np.argmax(np.abs(drop) >= 0.5 * abs(drop[peak]))]),  # rise to half the peak
            "tip_initial_um": float(tip[0]), "tip_um": float(tip[-1]), "tip_growth_um_per_s": growth,
            "neck_initial_um": float(neck[0]), "neck_um": float(neck[-1]),
            "area_change_percent": float(area[-1]), "cortex_area_change_percent": float(cortex_area[-1]),
            "max_free_segment_over_h": float(segment.max()),
            "sample_cost_ms": {"per_sample": 1e3 * self.seconds["samples"] / len(t),
                               "pressure": 1e3 * self.seconds["pressure"] / len(t),
                               "regions": 1e3 * self.seconds["regions"] / len(t), "anchors": self.anchors,
                               "pressure_solves": len(self.knots)},
            "leak_onset_s": None if onset is None else float(t[onset]),
            "before_leak": None if onset is None else {
                "t": float(t[onset]), "pressure_jump": float(jump[onset]),
                "pressure_jump_change_percent": float(100 * (jump[onset] - jump[0]) / jump[0]),
                "tip_um": float(tip[onset]), "neck_um": float(neck[onset]),
                "free_segment_over_h": float(segment[onset]),
                "peak_delay_s": float(t[np.argmax(np.abs(drop[:onset + 1]))])},
            "history": {"t": t.tolist(), "pressure_jump": jump.tolist(), "pressure_drop": drop.tolist(),
                        "pressure_drop_normalized": (drop / biggest if biggest > 0 else drop).tolist(),
                        "tip_um": tip.tolist(), "neck_um": neck.tolist(), "area_change_percent": area.tolist(),
                        "cortex_area_change_percent": cortex_area.tolist(), "free_segment_over_h": segment.tolist()},
        }


# -

# ## Figures (rank 0)


# +
def plot(recorder, grid, path, title):
    """Pressure, membrane and cortex at the snapshot times (cf. Fig. 7), with the two pressure probes; the
    pressure jump across the cell and the probes' front − rear difference in pN/µm² against time, the
    latter's first 3.5 s enlarged (Fig. 8 and its inset), saved to ``path``."""
    import matplotlib  # here, not at the top: only rank 0 draws, and only at the end

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    snaps = recorder.snapshots
    fig, ax = plt.subplots(1, len(snaps) + 2, figsize=(4.2 * (len(snaps) + 2), 4.0),
                           constrained_layout=True)
    vmin = min(float(p.min()) for _, p, _ in snaps)
    vmax = max(float(p.max()) for _, p, _ in snaps)
    c = recorder.center
    for axis, (t, p, curves) in zip(ax, snaps):
        im = axis.imshow(p.T, origin="lower", extent=(0, grid.L, 0, grid.L), cmap="coolwarm", vmin=vmin, vmax=vmax)
        for (name, X), style in zip(curves.items(), ("k-", "g--")):
            axis.plot(np.append(X[:, 0], X[0, 0]), np.append(X[:, 1], X[0, 1]), style, lw=1, label=name)
        axis.plot([c[0] + PROBE, c[0] - PROBE], [c[1], c[1]], "ko", ms=3,
                  label=f"probes: front, rear ({PROBE:g} µm from the centre)")
        axis.set(title=f"t = {t:.3g} s", xlabel="µm")
    ax[0].legend(fontsize=7, loc="upper left")
    fig.colorbar(im, ax=list(ax[:len(snaps)]), label="pressure (pN/µm²)", shrink=0.9)
    s = recorder.summary()["history"]
    tt, jump, drop = np.array(s["t"]), np.array(s["pressure_jump"]), np.array(s["pressure_drop"])
    ax[-2].plot(tt, jump)
    ax[-2].set(xlabel="t (s)", ylabel="inside − outside (pN/µm²)",
               title=f"pressure jump: {jump[0]:.2f} → {jump[-1]:.2f} ({100 * (jump[-1] - jump[0]) / jump[0]:+.1f}%)")
    ax[-1].plot(tt, drop)
    ax[-1].set(xlabel="t (s)", ylabel="p_front − p_rear (pN/µm²)", title="front − rear probes (cf. Fig. 8)")
    inset = ax[-1].inset_axes([0.45, 0.12, 0.5, 0.45])
    early = tt <= 3.5
    inset.plot(tt[early], drop[early])
    inset.tick_params(labelsize=7)
    fig.suptitle(title)
    save_figure_atomic(fig, path, dpi=100)


# -

# ## Running it


# +
def parse(argv):
    parser = ArgumentParser(prog="bleb.py", description="the blebbing cell of Sec. 4.1")
    add_scene_arguments(parser, MODELS, "poroelastic")
    parser.add_argument("--reading", choices=READINGS, default="per-point",
                        help="Table 1's curve stiffnesses as printed (literal) or divided by the squared point "
                             "spacing (per-point, the default: the reading that reproduces the paper)")
    parser.add_argument("--t-end", dest="t_end", type=float, default=None, help="final time (s; default: the scene's)")
    parser.add_argument("--dt", type=float, default=None, help="a fixed time step (s; it removes the scene's tolerance unless --rtol is given, then it is "
                        "the first step tried; default: the scene's steps)")
    parser.add_argument("--sample", type=float, default=0.01, help="time between measurements (s)")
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


def report(summary):
    """The run's findings in two lines: at the end, and up to the leak onset if the membrane leaked."""
    s = summary
    lines = [f"pressure jump {s['pressure_jump_initial']:.4g} -> {s['pressure_jump_final']:.4g} pN/µm² "
             f"({s['pressure_jump_change_percent']:+.1f}%), front-rear peak at t = {s['peak_delay_s']:.3g} s, "
             f"bleb tip {s['tip_um']:.3g} µm above the neck (growing {s['tip_growth_um_per_s']:.3g} µm/s), "
             f"neck {s['neck_initial_um']:.3g} -> {s['neck_um']:.3g} µm, membrane area {s['area_change_percent']:+.3f}%"]
    leak = s["before_leak"]
    if leak:
        lines.append(f"the membrane leaks from t = {leak['t']:.3g} s (area lost > {LEAK}%, free segments "
                     f"{leak['free_segment_over_h']:.2g} h): up to then the jump changed "
                     f"{leak['pressure_jump_change_percent']:+.1f}%, the tip reached {leak['tip_um']:.3g} µm and the "
                     f"front-rear difference peaked at t = {leak['peak_delay_s']:.3g} s; "
                     "the figures after it measure a leaking membrane")
    return lines


def main(argv=None):
    quiet_logging()
    args = parse(argv)
    comm = MPI.COMM_WORLD
    say = printer(comm)
    out = check_outputs(args, comm)
    stem = f"bleb_{args.model}_{args.reading.replace('-', '_')}"
    built, sim, recorder = setup(args.model, args.reading, args.set, args.integrator, args.t_end, args.dt, comm,
                                 rtol=args.rtol, atol=args.atol, progress_every=args.progress,
                                 failure_path=str(out / f"{stem}.last_good.npz"))
    t_end = sim.t_end
    within(args.sample, "sample", t_end, "t-end")
    every = snapshot_every(args.output_every, args.sample)
    names = ", ".join(f"{b.name} ({b.structure.n if isinstance(b.structure, Curve) else b.structure.n_global})"
                      for b in built.system.bodies)
    say(f"{built.scene.name}: {names}; {sim.integrator.label()}, "
        + (f"dt = {sim.dt:.3g} s, {round(t_end / sim.dt)} steps" if sim.control.adaptive is None else
           f"error-controlled, first dt {sim.dt:.3g} s"))

    n_samples = max(1, round(t_end / args.sample))
    snap_at = {0} | {max(1, round(f * n_samples)) for f in (0.05, 0.25, 1.0)}  # t = 0, 1, 5, 20 s of a 20 s run
    with paraview_output(sim, built.structures, args.output) as output, sim.interruptible():
        def fields(sim):  # the figure's snapshots and the ParaView files: the fields at their sample times
            i = round(sim.t / t_end * n_samples)  # the sample's number
            written = output and (i % every == 0 or i == n_samples)
            if i in snap_at or written:
                u, p = built.system.pressure()
                if i in snap_at:
                    recorder.snapshot(sim.t, p)
                if written:
                    output.write(sim.t, (u, p))

        recorder.observe(sim, every=t_end / n_samples)  # every sample time (between steps: the step's interpolant)
        sim.observe(fields, every=t_end / n_samples)
        wall0 = time.perf_counter()
        sim.advance_to(t_end)

    summary = recorder.summary()
    summary.update(model=args.model, reading=args.reading, scene=str(SCENES[args.model, args.reading].name),
                   **run_record(sim, time.perf_counter() - wall0),
                   stages=sim.integrator.stages or 1, ms_per_step=sim.ms_per_step())
    say(f"done: {sim.step_count} steps in {sim.wall:.1f} s ({sim.step_count / max(sim.wall, 1e-9):.0f} steps/s; "
        f"{step_summary(sim)})")
    for line in report(summary):
        say(line)
    if comm.rank == 0:
        save_summary(args, out, stem, summary)
        plot(recorder, built.system.fluid.grid, out / f"{stem}.png", built.scene.name)
        print(f"wrote {out}/{stem}.json and .png")
    return 0


if __name__ == "__main__":
    run_main(main)
# -
