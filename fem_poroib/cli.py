"""Command-line front ends: one-line errors, exit codes, and the ``fem-poroib`` command.

Exit status: 0 success, 2 bad input (:class:`ParameterError`, bad option), 3 a run that went
unstable (:class:`InstabilityError`), 130 / 143 a run stopped by SIGINT / SIGTERM after writing a checkpoint
(:class:`Interrupted`).  Only rank 0 prints.

The demos share the options and checks below (``add_*_argument``, :func:`final_time`,
:func:`within`, :func:`time_step`, :func:`check_outputs`, :func:`save_summary`), so that each
parses its command line in a few lines.  The package's heavy modules (dolfinx, gmsh, numba behind
``stepping``, ``scene``, ``fluid``, ``meshes``) are imported inside the functions that use them, so
that ``fem-poroib --help`` and the option parsing start without them.
"""

import argparse
import contextlib
import hashlib
import importlib.util
import logging
import math
import os
import signal
import sys
import tempfile
import time
import traceback
from pathlib import Path

from mpi4py import MPI

from .compiling import COMPILER_LOGGERS, show_compiler_log, warnings_and_above
from .errors import InstabilityError, Interrupted, ParameterError, check, collectively
from .io import ownership
from .io.files import save_json_atomic

__all__ = ["ArgumentParser", "run_main", "main", "quiet_logging", "check_writable", "printer", "load_script",
           "final_time", "within", "parse_dt", "time_step", "add_output_arguments", "check_outputs", "save_summary",
           "add_scene_arguments", "add_integrator_argument", "add_tolerance_arguments", "add_set_argument",
           "add_grid_argument", "add_unstable_argument", "step_summary",
           "scene_changes", "scene_simulation", "run_record", "phases", "check_checkpoint", "last_good_path",
           "run_folder", "claim_outputs", "check_overwrite", "paraview_output"]


def _say(message):
    if MPI.COMM_WORLD.rank == 0:
        print(message, file=sys.stderr, flush=True)


def printer(comm=None):
    """``print`` on rank 0 (flushed, so piped output arrives as it is made), nothing elsewhere."""
    comm = comm or MPI.COMM_WORLD
    if comm.rank != 0:
        return lambda *args, **kwargs: None
    return lambda *args, **kwargs: print(*args, **kwargs, flush=True)


class ArgumentParser(argparse.ArgumentParser):
    """argparse with a one-line error (``prog: error: ...``) and exit status 2, and a ``--verbose``
    option (unless ``verbose=False``): without it, :meth:`parse_args` keeps the compilers' log quiet."""

    def __init__(self, *args, verbose=True, **kwargs):
        super().__init__(*args, **kwargs)
        if verbose:
            self.add_argument("--verbose", action="store_true",
                              help="show the form compiler's log (its INFO lines: the C compiler's commands)")

    def parse_args(self, args=None, namespace=None):
        parsed = super().parse_args(args, namespace)
        quiet_logging(not getattr(parsed, "verbose", False))
        return parsed

    def error(self, message):
        _say(f"{self.prog}: error: {message}")
        sys.exit(2)


_COMPILER_LOGGERS = ("", *COMPILER_LOGGERS)  # the root logger too: setuptools logs the C build there


def quiet_logging(quiet=True):
    """Keep the JIT compilers' INFO lines out of the output (``quiet=False``: let them through).

    The form compiler's C build (cffi → setuptools) resets the root logger's level to INFO while
    it runs, so a level is not enough: a filter on the root logger drops its INFO records.
    """
    show_compiler_log(not quiet)
    root = logging.getLogger()
    if not quiet:
        root.removeFilter(warnings_and_above)
        for name in _COMPILER_LOGGERS:
            logging.getLogger(name).setLevel(logging.INFO)
        if not root.handlers:
            logging.basicConfig(level=logging.INFO)
        return
    for name in _COMPILER_LOGGERS:
        logging.getLogger(name).setLevel(logging.WARNING)
    if warnings_and_above not in root.filters:
        root.addFilter(warnings_and_above)


def load_script(path):
    """Import a demo script as a module (for its ``setup()``), by file path: demos are not a package."""
    path = Path(path)
    spec = importlib.util.spec_from_file_location(path.stem, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # as an import does: numba's cache of the script's kernels looks it up there
    spec.loader.exec_module(module)
    return module


def check_writable(path, name, comm=None, folder=False):
    """Refuse, before a run starts, an output file (or folder) that cannot be written (collective).

    Creates the folder (and the file's parent folder) if needed, and writes and removes a probe file;
    a run that then fails or is refused removes the folders it created if they are still empty
    (:func:`run_main`).
    """
    comm = comm or MPI.COMM_WORLD
    error = None
    if comm.rank == 0:
        target = Path(path) if folder else Path(path).parent
        try:
            ownership.note_made([p for p in (target, *target.parents) if not p.exists()][::-1])
            target.mkdir(parents=True, exist_ok=True)
            with tempfile.NamedTemporaryFile(dir=target, prefix=".write-test-"):
                pass
            if not folder and Path(path).is_dir():
                raise OSError(f"{path} is a folder")
        except OSError as exc:
            error = ParameterError(name, f"cannot write there ({exc.strerror or exc})", str(path))
    error = comm.bcast(error, root=0)
    if error is not None:
        raise error


def _quiet_broken_pipe():
    """A closed standard output (``... | head``) ends the run quietly, as it does any Unix tool.

    PETSc, initialised by dolfinx, installs a SIGPIPE handler that prints an error and aborts MPI;
    the default action is restored after it.
    """
    from petsc4py import PETSc  # noqa: F401  (initialises PETSc and its signal handlers first)

    if hasattr(signal, "SIGPIPE"):
        signal.signal(signal.SIGPIPE, signal.SIG_DFL)


def _escape_what_cannot_be_printed():
    """Standard output in an encoding without µ, Δ or ² (the C locale with Python's UTF-8 mode off:
    ASCII) prints them as escapes (``\\xb5``) instead of failing with a UnicodeEncodeError."""
    for stream in (sys.stdout, sys.stderr):
        if hasattr(stream, "reconfigure"):
            stream.reconfigure(errors="backslashreplace")


EXIT_WAIT = 5.0  # seconds a failing rank waits for the others to fail with it before it aborts the job


def run_main(main, argv=None, prog=None):
    """Call ``main(argv)``, turning bad input into exit 2 and instability into exit 3, without traceback.

    Under MPI the ranks agree on failure, on a communicator of its own: when every rank fails
    (bad input, a collective error), rank 0 prints the one line and all exit with its status.
    A rank that fails alone (the others are still computing, or wait in a collective it will
    never reach) waits :data:`EXIT_WAIT` seconds for them, then prints its line with its rank
    and aborts the whole job (``MPI_Abort``): a fault never leaves a job spinning.  Whatever the
    outcome the run's outputs are released (:func:`claim_outputs`), and a run that failed removes
    the folders its checks created that are still empty.
    """
    prog = prog or os.path.basename(sys.argv[0])
    _escape_what_cannot_be_printed()
    _quiet_broken_pipe()
    world = MPI.COMM_WORLD
    exits = world.Dup() if world.size > 1 else None  # collective, at the start: the exit agreement's channel
    message, code = None, 1
    try:
        code = main(argv)
    except ParameterError as exc:
        code, message = 2, f"{prog}: error: {exc}"
    except InstabilityError as exc:
        code, message = 3, f"{prog}: error: {exc}"
    except Interrupted as exc:
        code, message = exc.status, f"{prog}: {exc}"
    except Exception:  # a bug: its traceback, then the same agreement (no rank is left waiting)
        traceback.print_exc()
        code = 1
    finally:
        ownership.release()
        if code:
            ownership.remove_made()
    if code and exits is not None and not _every_rank_fails(exits):
        print(f"{prog}: error on rank {world.rank} only, aborting the job: {message or 'see the traceback above'}",
              file=sys.stderr, flush=True)
        world.Abort(code)
    if message:
        _say(message)
    sys.exit(code or 0)


def _every_rank_fails(comm, wait=None):
    """True if every rank of ``comm`` calls this within ``wait`` seconds (a non-blocking barrier)."""
    request = comm.Ibarrier()
    deadline = time.monotonic() + (EXIT_WAIT if wait is None else wait)
    while not request.Test():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.01)
    return True


# --- what the demos share -------------------------------------------------------------------
def final_time(value, name="t-end"):
    """A run's final time, refused unless finite and > 0; returned."""
    check(math.isfinite(value) and value > 0, name, "final time must be finite and > 0", value)
    return value


def within(value, name, upper, upper_name):
    """A step or an interval (``--dt``, ``--sample``), refused unless finite and in (0, upper]; returned."""
    check(math.isfinite(value) and 0 < value <= upper, name, f"must be finite and in (0, {upper_name}]", value)
    return value


def parse_dt(text):
    """``--dt`` as given: ``auto`` (None: a safety factor of the estimated explicit limit) or a number."""
    if text is None or str(text).strip().lower() == "auto":
        return None
    try:
        return float(text)
    except ValueError:
        raise ParameterError("dt", "must be auto or a number", text) from None


def time_step(text, upper, upper_name):
    """``--dt`` parsed (:func:`parse_dt`) and, unless auto (None), checked to lie in (0, upper]."""
    dt = parse_dt(text)
    return dt if dt is None else within(dt, "dt", upper, upper_name)


def add_output_arguments(parser, out, paraview):
    """The demos' ``--out`` (figure and JSON summary), ``--json`` and ``--output`` (ParaView files)."""
    parser.add_argument("--out", default=out, help="folder for the figure and the JSON summary")
    parser.add_argument("--json", default=None, help="also write the summary to this JSON file")
    parser.add_argument("--output", default=None, help=f"write ParaView files ({paraview}) to this folder")


def check_outputs(args, comm):
    """Refuse an unwritable ``--out``, ``--json`` or ``--output``, or a ``--json`` file among the
    ParaView files of ``--output``, before the run starts, and take ``--output`` for this run
    (:func:`claim_outputs`; collective)."""
    claim_outputs(comm, output=args.output, files=[("json", args.json)])
    check_writable(args.out, "out", comm, folder=True)
    return Path(args.out)


def claim_outputs(comm, output=None, checkpoint=None, files=()):
    """Take a run's outputs for it before it starts (collective): refuse two that would overwrite each
    other (the same path, one inside a file or a ``.ckpt`` folder another names, a file named like
    one of the ParaView series of ``output``), a checkpoint name of neither layout (:func:`check_checkpoint`)
    and a place that cannot be written (:func:`check_writable`), then lock the ``output`` folder and
    the checkpoint against any other run (:func:`fem_poroib.io.ownership.claim`; released by
    :func:`run_main`).  ``files``: (name, path) of the run's other files (``--save``, ``--json``; a
    name with a space, a file derived from another, e.g. the last good state, is only compared).
    None paths are left out."""
    from .io.checkpoint import per_rank

    files = [(name, path) for name, path in files if path is not None]
    entries = [("output", output, "series"), *((name, path, "file") for name, path in files)]
    if checkpoint is not None:
        entries.insert(1, ("checkpoint", checkpoint, "folder" if per_rank(checkpoint) else "file"))
    error = ownership.collision(entries)
    if error is not None:
        raise error
    if checkpoint is not None:
        _checkpoint_name(checkpoint)
    if output is not None:
        check_writable(output, "output", comm, folder=True)
    for name, path in files:
        if " " not in name:
            check_writable(path, name, comm)
    if checkpoint is not None:  # last: it may be named after another (--save, --output)
        check_checkpoint(checkpoint, comm)
    if output is not None:
        ownership.claim(output, "output", comm, folder=True)
    if checkpoint is not None:
        ownership.claim(checkpoint, "checkpoint", comm)


def save_summary(args, out, stem, summary):
    """A demo's JSON summary: ``<out>/<stem>.json``, the run folder's ``<output>/<stem>.json`` with
    ``--output`` (beside the run's ParaView files, for :func:`fem_poroib.io.load_run`) and, if asked,
    ``--json`` (rank 0 calls it)."""
    save_json_atomic(Path(out) / f"{stem}.json", summary)
    if getattr(args, "output", None):
        save_json_atomic(Path(args.output) / f"{stem}.json", summary)
    if args.json:
        save_json_atomic(args.json, summary)


def phases(sim):
    """Milliseconds per step in each phase, as one line: ``force 0.050, spread 0.000, ...``."""
    return ", ".join(f"{k} {v:.3f}" for k, v in sim.ms_per_step().items())


def run_record(sim, measured_wall_s):
    """What a demo's summary records of its run: Δt, steps, wall time (the stepping loop's and the
    measured loop's), ranks and integrator, and with a tolerance the controller's counts
    (accepted and rejected steps, the smallest and largest Δt, the tolerances)."""
    record = {"dt": sim.dt, "steps": sim.step_count, "wall_s": sim.wall, "ranks": sim.system.comm.size,
              "measured_wall_s": measured_wall_s, "integrator": sim.integrator.name}
    if sim.control.adaptive is not None:
        record["adaptive"] = sim.control.adaptive.stats()
    if sim.integrator.stats():
        record["integrator_stats"] = sim.integrator.stats()
    return record


def peak_memory_mb(comm):
    """Every rank's resident high-water mark in MB (Linux's VmHWM; elsewhere ru_maxrss), on every rank (collective)."""
    try:
        with open("/proc/self/status") as fh:
            mine = int(fh.read().split("VmHWM:")[1].split()[0]) / 1024.0
    except (OSError, IndexError, ValueError):
        import resource

        mine = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    return comm.allgather(mine)


def step_summary(sim):
    """One phrase on how a run stepped: the fixed Δt, or the controller's steps and rejections."""
    stepper = sim.control.adaptive
    limit = sim.integrator.step_limit()
    bound = f"; the part {sim.integrator.name} takes explicitly bounds dt to {limit:.3g}" \
        if math.isfinite(limit) else ""
    if stepper is None:
        return f"dt = {sim.dt:.3g}{bound}"
    s = stepper.stats()
    span = f"dt {s['dt_min']:.3g} to {s['dt_max']:.3g}" if s["accepted"] else "no step accepted"
    return (f"error-controlled (rtol {s['rtol']:.3g}, atol {s['atol']:.3g}): {s['accepted']} steps accepted, "
            f"{s['rejected_accuracy']} rejected for accuracy and {s['rejected_stability']} for stability"
            + (f", {s['rejected_convergence']} for the solver's convergence" if s["rejected_convergence"] else "")
            + f", {span}{bound}")


def add_unstable_argument(parser):
    """``--allow-unstable-dt``: run a given explicit Δt even above the estimated stability limit."""
    parser.add_argument("--allow-unstable-dt", dest="allow_unstable_dt", action="store_true",
                        help="run a given explicit dt even above the stability limit estimated before the run "
                             "(refused otherwise: a study of the limit itself; the state checks still stop a blow-up)")


def add_integrator_argument(parser):
    from .stepping import INTEGRATORS

    parser.add_argument("--integrator", choices=list(INTEGRATORS), default=None,
                        help="time integrator (default: the scene's time.integrator)")


def add_tolerance_arguments(parser):
    parser.add_argument("--rtol", type=float, default=None,
                        help="relative tolerance: choose dt step by step to keep the estimated local error "
                             "within it (and --atol); --dt is then the first step tried")
    parser.add_argument("--atol", type=float, default=None,
                        help="absolute tolerance, a length (default: rtol times the largest initial displacement, "
                             "or 1e-3 of the grid spacing if every structure starts at rest)")


def add_set_argument(parser):
    parser.add_argument("--set", action="append", metavar="KEY=VALUE", default=[],
                        help="change one scene value before validation (repeatable), e.g. links.0.k=1251.25; "
                        "KEY=none removes it (its default applies, e.g. time.rtol=none for fixed steps)")


def add_scene_arguments(parser, scenes, default):
    """A scene demo's ``--model`` (one of ``scenes``), ``--integrator``, ``--rtol``/``--atol`` and ``--set``."""
    parser.add_argument("--model", choices=sorted(scenes), default=default)
    add_integrator_argument(parser)
    add_unstable_argument(parser)
    add_tolerance_arguments(parser)
    add_set_argument(parser)


def add_grid_argument(parser):
    from .fluid import GRID_LAYOUTS

    parser.add_argument("--grid", choices=("auto",) + GRID_LAYOUTS, default="auto",
                        help="where the fluid grid lives under MPI: every rank holds all of it (replicated) or one "
                             "x-slab (distributed: mpi4py-fft, for grids too large for one rank) or one x-y pencil (pencils, 3-D: for "
                             "more ranks than N); auto (default): "
                             "distributed for 3-D grids above 128^3 on several ranks, where it was measured faster")


def scene_overrides(items):
    """``--set KEY=VALUE`` arguments as (key, value) pairs for :func:`fem_poroib.scene.load_scene`."""
    pairs = []
    for item in items or ():
        key, eq, value = item.partition("=")
        check(eq == "=" and key.strip() and value.strip(), "set", "must be KEY=VALUE, e.g. links.0.k=1251.25", item)
        pairs.append((key.strip(), value.strip()))
    return pairs


def scene_changes(sets, integrator=None, rtol=None, atol=None, dt=None):
    """The scene overrides of ``--set KEY=VALUE`` items and of ``--integrator``, ``--rtol``, ``--atol``
    and ``--dt`` (if given).  A tolerance replaces the scene's initial layer (the controller resolves
    it); a ``--dt`` without ``--rtol`` asks for fixed steps of that length, so it also removes the
    scene's tolerance."""
    changes = ["time.rtol=none", "time.atol=none"] if dt is not None and rtol is None else []  # a --set may still give one
    changes += list(sets)
    if integrator:
        changes.append(f'time.integrator="{integrator}"')
    if rtol is not None:
        changes += [f"time.rtol={rtol!r}", "time.initial_layer=0.0"]
    if atol is not None:
        changes.append(f"time.atol={atol!r}")
    return scene_overrides(changes)


def scene_simulation(built, dt, **options):
    """The :class:`~fem_poroib.stepping.Simulation` of a built scene: its system, with the scene's
    ``[time]`` integrator, initial layer and adaptation, the step ``dt`` and the other ``options``."""
    from .stepping import Simulation

    return Simulation(built.system, dt=dt, **options, **built.scene.time.stepping())


def add_restart_arguments(parser):
    parser.add_argument("--restart", default=None, help="continue from this checkpoint")
    parser.add_argument("--force", action="store_true",
                        help="restart even from a checkpoint of another configuration (what differs is printed)")
    parser.add_argument("--overwrite", action="store_true",
                        help="replace the --checkpoint file even if it holds a run of another configuration")


def check_overwrite(sim, path, overwrite=False, restart=None, force=False):
    """Refuse, before the run, to replace a checkpoint at ``path`` that is not of ``sim``'s configuration
    (another scene or settings, or not a checkpoint) unless ``overwrite``, or ``force`` restarts from that
    very file (collective)."""
    if overwrite or (force and restart is not None and os.path.abspath(restart) == os.path.abspath(path)):
        return
    reason = sim.checkpoints.foreign(sim, path)
    check(reason is None, "checkpoint", f"{path} {reason}; name another --checkpoint, or --overwrite replaces it")


def _continued_series(folder, restart, comm):
    """The folder of the series a restart from ``restart`` continues: the unfinished series in ``folder``
    of the run that wrote the checkpoint, if it is there, else ``folder``'s own (collective)."""
    from .io.checkpoint import scalars

    found = None
    with collectively(comm, "restart"):
        if comm.rank == 0:
            try:
                name = str(scalars(restart, ("series",)).get("series", ""))
            except OSError:
                name = ""  # the restart itself says what is wrong with the file
            if name and (Path(folder) / name).is_dir():
                found = Path(folder) / name
    return comm.bcast(found, root=0)


@contextlib.contextmanager
def paraview_output(sim, structures, folder, restart=None, **options):
    """A run's :class:`~fem_poroib.io.paraview.ParaViewOutput` in ``folder`` (None: no files, None is
    yielded), for a ``with`` block around its stepping: the series goes into ``folder`` when the block
    ends well and stays beside it, in ``folder/unfinished-*``, when it does not.  With ``restart``
    (the checkpoint ``sim`` was restored from) the series continues from ``sim.t``: the unfinished
    series of the run that wrote the checkpoint if ``folder`` holds it, else ``folder``'s own; the
    checkpoints of this run name its series, for the next restart."""
    if folder is None:
        yield None
        return
    from .io.paraview import ParaViewOutput

    source = _continued_series(folder, restart, sim.system.comm) if restart else None
    with ParaViewOutput(sim.system, structures, folder, t_start=sim.t if restart else None, source=source,
                        **options) as output:
        sim.checkpoints.metadata["series"] = output.staging.name
        yield output


def restarted(sim, path, force, say):
    """Restore ``sim`` from ``path`` and say so: with ``force``, what differed; and what this run's
    settings replaced (a given dt, a tolerance)."""
    for line in sim.restore(path, force=force):
        if " replaces the checkpoint's " in line:
            say(f"restart: {line}")
        else:
            say(f"warning: restarting despite a difference: {line}")
    say(f"restarted from {path} at step {sim.step_count} (t = {sim.t:.6g}, dt = {sim.dt:.3g})")


def last_good_path(checkpoint):
    """Where a failed run writes its last good state: beside its checkpoint, ``<checkpoint>.last_good.npz``
    (``out/run/checkpoint.last_good.npz`` for ``out/run/checkpoint.npz`` or ``out/run/checkpoint.ckpt``)."""
    return str(Path(checkpoint).with_suffix("")) + ".last_good.npz"


def check_checkpoint(path, comm=None):
    """Refuse, before a run starts, a checkpoint name of neither layout or a place that cannot be written."""
    from .io.checkpoint import per_rank

    _checkpoint_name(path)
    check_writable(path, "checkpoint", comm, folder=per_rank(path))


def _checkpoint_name(path):
    check(path.endswith((".npz", ".ckpt")), "checkpoint",
          "must end in .npz (one file, gathered on rank 0) or .ckpt (a folder, one file per rank)", path)


# --- the fem-poroib command ----------------------------------------------------------------
def _info(args):
    import dolfinx
    import numba
    import numpy

    from . import compat

    if MPI.COMM_WORLD.rank == 0:
        print(f"fem_poroib on dolfinx {dolfinx.__version__}, numpy {numpy.__version__}, numba {numba.__version__}")
        print(f"MPI ranks: {MPI.COMM_WORLD.size}; form cache: {compat.jit_cache_dir()}")
    return 0


def _warm(args):
    from . import warm

    scenes, materials = list(args.scenes), list(args.materials)
    if args.shipped:
        shipped = warm.shipped(Path(__file__).resolve().parent.parent)
        scenes, materials = shipped[0] + scenes, shipped[1] + materials
    for path in scenes + materials:
        check(Path(path).is_file(), "warm", "no such file", str(path))
    return warm.main(scenes, materials, () if args.no_radial else (2, 3), say=printer())


def _reference(args):
    from .reference import RadialExact, RadialProblem

    problem = RadialProblem(R=args.R, mu_E=args.mu_E, lambda_E=args.lambda_E, xi=args.xi, dim=args.dim)
    exact = RadialExact(problem)
    if MPI.COMM_WORLD.rank == 0:
        print(f"slowest relaxation timescale 1/rate_1 = {exact.slowest_timescale:.6f}")
        print("first rates:", " ".join(f"{r:.6g}" for r in exact.rates[:5]))
    return 0


def _mesh(args):
    from . import meshes
    from .structures import Network

    comm = MPI.COMM_WORLD
    if args.output:
        check(args.output.endswith(".xdmf"), "output", "mesh file name must end in .xdmf", args.output)
        check_writable(args.output, "output", comm)
    check(args.shape == "capsule" or not args.symmetric, "symmetric", "a mirror-symmetric mesh is a capsule's")
    if args.shape == "disk":
        h = args.h if args.h is not None else 1 / 64
        msh = meshes.disk(comm, R=args.R, h=h)
        what = f"disk R = {args.R}, h = {h}"
    else:
        h = args.h if args.h is not None else 9.37
        msh = meshes.capsule(comm, length=args.length, width=args.width, h=h, symmetric=args.symmetric)
        what = f"{'mirror-symmetric ' if args.symmetric else ''}capsule {args.length} x {args.width}, h = {h}"
    net = Network(msh)
    qual = net.quality()
    if comm.rank == 0:
        print(f"{what}: {net.n_global} nodes, {msh.topology.index_map(2).size_global} triangles; "
              f"edge mean {qual['edge_mean']:.4g}, cv {qual['edge_cv']:.3f}, min angle {qual['min_angle_deg']:.1f} deg")
    if args.output:
        from dolfinx.io import XDMFFile

        with XDMFFile(comm, args.output, "w") as fh:
            fh.write_mesh(msh)
        if comm.rank == 0:
            print(f"wrote {args.output}")
    return 0


def _check(args):
    from .scene import build, describe, load_scene, overlaps

    scene = load_scene(args.scene, scene_overrides(args.set))
    comm = MPI.COMM_WORLD
    if comm.rank == 0:
        print(f"{args.scene}: scene {scene.name!r} is valid; t_end = {scene.time.t_end:g}, dt = {scene.time.dt}")
        for line in overlaps(scene):
            print(line)
    if args.build:
        for line in describe(build(scene, comm)):
            if comm.rank == 0:
                print("  " + line)
    return 0


RUN_FOLDER = "out"  # without --output, `fem-poroib run SCENE` keeps its checkpoint in RUN_FOLDER/<the scene's stem>/
SNAPSHOTS = 100  # --sample's default: t_end / SNAPSHOTS


def run_folder(scene_path, changes=()):
    """The folder a run of ``scene_path`` keeps its checkpoint in when it has no ``--output``: under the
    current folder, ``out/<scene file's stem>/`` for the scene as it is (``out/bleb_viscous_per_point/``
    for ``demos/bleb_viscous_per_point.toml``), ``out/<stem>-<8 hex digits>/`` when ``changes`` (the
    overrides of :func:`scene_changes`) change it, the digits a hash of the changes: runs of other
    settings keep their checkpoints apart."""
    stem = Path(scene_path).stem
    if changes:
        stem += "-" + hashlib.sha256(repr(list(changes)).encode()).hexdigest()[:8]
    return Path(RUN_FOLDER) / stem


def _run(args):
    from .scene import build, describe, load_scene, overlaps

    comm = MPI.COMM_WORLD
    changes = scene_changes(args.set, rtol=args.rtol, atol=args.atol, dt=args.dt)
    scene = load_scene(args.scene, changes)
    t_end = final_time(scene.time.t_end if args.t_end is None else args.t_end)
    check(math.isfinite(args.checkpoint_every) and args.checkpoint_every >= 0, "checkpoint-every",
          "must be a finite simulated time >= 0", args.checkpoint_every)
    sample = t_end / SNAPSHOTS if args.sample is None else within(args.sample, "sample", t_end, "t-end")
    dt = scene.time.dt if args.dt is None else within(args.dt, "dt", t_end, "t-end")
    checkpoint = args.checkpoint or str(Path(args.output) / "checkpoint.npz" if args.output
                                        else run_folder(args.scene, changes) / "checkpoint.npz")
    claim_outputs(comm, output=args.output, checkpoint=checkpoint)
    built = build(scene, comm)
    say = printer(comm)
    for line in describe(built) + overlaps(scene):
        say(line)
    sim = scene_simulation(built, dt, checkpoint_path=checkpoint, checkpoint_interval=args.checkpoint_every,
                           progress_every=args.progress, t_end=t_end, allow_unstable_dt=args.allow_unstable_dt,
                           failure_path=last_good_path(checkpoint))
    check_overwrite(sim, checkpoint, args.overwrite, args.restart, args.force)
    say(f"checkpoint: {checkpoint}")
    if args.restart:
        restarted(sim, args.restart, args.force, say)
    if sim.control.adaptive is None:
        say(f"dt = {sim.dt:.3g}, {math.ceil((t_end - sim.t) / sim.dt - 1e-9)} steps to t = {t_end:g}")
    else:
        tol = sim.control.adaptive.norm
        say(f"error-controlled steps to t = {t_end:g}: rtol {tol.rtol:.3g}, atol {tol.atol:.3g}, first dt {sim.dt:.3g}")
    if args.output and sim.control.adaptive is None:  # a whole number of steps: snapshots change no step
        sample = max(1, round(sample / sim.dt)) * sim.dt
    with paraview_output(sim, built.structures, args.output, args.restart, force_density=True) as output, \
            sim.interruptible():
        if output is None:
            sim.advance_to(t_end)
        else:
            start = sim.t
            written = [start]
            output.write(start)

            def snapshot(sim):  # every multiple of sample after the start (between steps: from the interpolant)
                if sim.t > start + 1e-9 * sample:
                    output.write(sim.t)
                    written.append(sim.t)

            sim.observe(snapshot, every=sample)
            sim.advance_to(t_end)
            if t_end - written[-1] > 1e-9 * sample:  # and the end, if it is not a multiple
                output.write(sim.t)
    sim.checkpoint(checkpoint)
    surfaces = surface_measures(built)
    for name, m in surfaces.items():
        say(f"surface {name}: area {m['area']:.6g} ({m['area'] / m['area_reference'] - 1:+.2e}), enclosed volume "
            f"{m['volume']:.6g} ({m['volume'] / m['volume_reference'] - 1:+.2e} of the reference)")
    if args.output and comm.rank == 0:  # the run's record beside its files
        record = {"scene": scene.name, "scene_file": str(args.scene), "changes": [f"{k}={v}" for k, v in changes],
                  "t": sim.t, "t_end": t_end, "checkpoint": str(checkpoint), "restart": args.restart}
        if surfaces:
            record["surfaces"] = surfaces
        save_json_atomic(Path(args.output) / "summary.json", {**record, **run_record(sim, sim.wall),
                                                               "steps_this_run": sim.steps_run,
                                                               "ms_per_step": sim.ms_per_step()})
    say(f"done: t = {sim.t:.6g}, step {sim.step_count}; this run {sim.steps_run} steps, {sim.wall:.2f} s in the "
        f"stepping loop ({sim.steps_run / max(sim.wall, 1e-9):.0f} steps/s); {step_summary(sim)}; ms per step: "
        f"{phases(sim)}; final state in {checkpoint}")
    if output is not None:
        say(f"ParaView files in {args.output}: {_paraview_listing(built)}")
    return 0


def surface_measures(built):
    """{name: area, enclosed volume and their reference values} of a built scene's surfaces (collective)."""
    from .structures import Surface

    out = {}
    for name, s in built.structures.items():
        if isinstance(s, Surface):
            out[name] = {"area": s.area(), "volume": s.enclosed_volume(), "area_reference": s.reference_area(),
                         "volume_reference": s.reference_volume_enclosed()}
    return out


def _paraview_listing(built):
    from .structures import Curve, Network

    names = [f"{n}.pvd" for n, s in built.structures.items() if isinstance(s, (Network, Curve))]
    names += [f"{n}.xdmf" for n, s in built.structures.items() if isinstance(s, Network)]
    if built.system.fluid is not None:
        names.append("fluid.pvd")
    return ", ".join(names)


RUN_EPILOG = """files: the final state goes to --checkpoint, by default DIR/checkpoint.npz with --output DIR, else
out/SCENE/checkpoint.npz (SCENE the scene file's name without .toml, under the current folder;
out/SCENE-HASH/ when --set, --dt, --rtol or --atol change the scene, HASH 8 hex digits of the
changes); a failed run leaves its last good state beside it (checkpoint.last_good.npz).  A checkpoint
of another configuration is not replaced without --overwrite.  --output DIR writes ParaView files every
--sample of simulated time: each network as NAME.pvd (one .vtu per snapshot: displacement and
force_density; meshio.read opens each .vtu) and NAME.xdmf (+ .h5, the same fields as one XDMF time
series, which meshio.xdmf.TimeSeriesReader reads), each curve as NAME.pvd (.vtu polylines of line cells,
coloured by stretch), and the fluid's velocity and pressure as fluid.pvd (.vti images, which
fem_poroib.io.read_vti reads), and the run's record as DIR/summary.json (the scene, its changes, the steps,
dt, wall times).  fem_poroib.io.load_run(DIR) reads them all as numpy arrays and
fem-poroib plot DIR draws them, a run in progress too.  They are written into
DIR/unfinished-DATE-TIME/ and replace DIR's series when the run ends well; a run that fails or is
stopped leaves DIR's series as it was and its own in that folder.  A --restart with the same --output
continues the series.  A run takes DIR and its checkpoint for itself: a second run into either is
refused while the first runs."""


SCENE_REFERENCE = "docs/scenes.md"  # what `fem-poroib scene-reference --output` writes, and tests/test_docs.py checks


def scene_reference():
    """The scene-file reference (Markdown): every key of every table, its meaning, unit, allowed values and
    default, from the scene dataclasses' fields (:func:`fem_poroib.scene.key`), so that it cannot drift."""
    from dataclasses import MISSING, fields

    from . import scene as sc

    def default(cls, f):
        if cls is sc.Scene and f.name == "name":
            return "the file's name"
        if f.default is MISSING:
            return "required"
        if f.default is None or f.default == ():
            return "none"
        return f"`{sc._toml_value(f.default)}`"

    def cell(text):
        return str(text).replace("|", "\\|") or "–"

    tables = [("top level", sc.Scene, None),
              ("[fluid]", sc.FluidSpec, None), ("[curves.NAME]", sc.CurveSpec, "one table per curve (2-D)"),
              ("[surfaces.NAME]", sc.SurfaceSpec, "one table per surface (3-D)"),
              ("[networks.NAME]", sc.NetworkSpec, "one table per network"),
              ("[[links]]", sc.LinkSpec, "one table per set of links, repeated"),
              ("[adhesions.NAME]", sc.AdhesionSpec, "one table per adhesion layer"), ("[time]", sc.TimeSpec, None)]
    out = ["# Scene files: every key", "",
           "<!-- Generated from fem_poroib/scene.py by `.venv/bin/fem-poroib scene-reference --output "
           "docs/scenes.md`; tests/test_docs.py checks that it is current. Edit the keys' declarations, not "
           "this file. -->", "",
           "A scene is a TOML file (UTF-8) that lists what a run contains; `.venv/bin/fem-poroib check "
           "SCENE.toml` validates it and `.venv/bin/fem-poroib run SCENE.toml` runs it. Every key, its unit, the "
           "values allowed and its default are below, generated from the scene's dataclasses "
           "(`fem_poroib/scene.py`). An unknown key, a missing required key or a value outside its range is "
           "refused with a one-line error naming the key and its line in the file. Units: any consistent set; "
           "those given are the ones of the shipped cell scenes (µm, s, pN; the radial problem is "
           "dimensionless).", "",
           "## From Python", "",
           "`load_scene` reads and checks a file as `check` does, with changes as (dotted key, TOML value) "
           "pairs (what `--set KEY=VALUE` gives); the `Scene` it returns is these tables as dataclasses. "
           "`build` makes the solver from it: `built.structures` by name, `built.system`, `built.scene`. "
           "A run of it is a `Simulation` with the scene's integrator and step "
           "([a cell from Python](tutorials/a-cell-in-python.md) observes and plots one):", "",
           "```python",
           "from fem_poroib.scene import build, load_scene",
           "from fem_poroib.stepping import Simulation",
           "",
           'scene = load_scene("demos/bleb_viscous_per_point.toml", [("time.t_end", "0.1")])',
           "built = build(scene)",
           "print(scene.fluid.N, [c.name for c in scene.curves], built.structures[\"membrane\"].n)  # 64 "
           "['membrane', 'cortex'] 267",
           "sim = Simulation(built.system, dt=scene.time.dt, **scene.time.stepping())",
           "sim.advance_to(scene.time.t_end)",
           "```", "",
           "## In 3-D", "",
           "`dim = 3` in `[fluid]` makes the box a cube [0, L]³; its structures are then surfaces "
           "(`[surfaces.NAME]`: a membrane, a cortex) and ball networks (`shape = \"ball\"`), links join "
           "any two of them (`remove_cap` cuts those in a cone, the 3-D `remove_sector`), and a surface's "
           "`ablate` takes its tension and elasticity off a cap. A membrane (a surface moving with the "
           "fluid) whose mean edge is more than a grid spacing is refused when built: the fluid would "
           "pass between its points (about half a spacing is the rule; [validation](validation.md) "
           "measures the leak). [`docs/tutorials/sphere_cell_3d.toml`](tutorials/sphere_cell_3d.toml) "
           "is a membrane around a cortex that is a ball network's boundary; `.venv/bin/fem-poroib check "
           "docs/tutorials/sphere_cell_3d.toml --build` lists what it builds.", ""]
    for title, cls, note in tables:
        doc = " ".join((cls.__doc__ or "").split()).replace("``", "`")
        out += [f"## `{title}`" if title.startswith("[") else f"## The {title}", ""]
        out += [" ".join(([doc] if doc else []) + ([note[0].upper() + note[1:] + "."] if note else [])), ""]
        out += ["| key | meaning | unit | allowed | default |", "| --- | --- | --- | --- | --- |"]
        for f in fields(cls):
            if f.name == "name" and cls is not sc.Scene:
                continue  # the NAME of [curves.NAME] etc.
            m = f.metadata
            out.append(f"| `{f.name}` | {cell(m.get('doc', ''))} | {cell(m.get('unit', ''))} | "
                       f"{cell(m.get('allowed', ''))} | {default(cls, f)} |")
        out.append("")
    return "\n".join(out)


def _plot(args):
    from . import plot as drawing
    from .io.runs import load_run

    if MPI.COMM_WORLD.rank != 0:
        return 0
    check(math.isfinite(args.fps) and args.fps > 0, "fps", "must be a number of frames per second > 0", args.fps)
    run = load_run(args.run)
    names = drawing.field_names(run)
    field = args.field or names[0]
    check(field in names, "field", f"this run has no field {field!r}; it has {', '.join(names)}")
    plane = drawing.Plane.parse(args.slice, run)
    indices = drawing.snapshot_indices(run, args.times)
    movie = drawing.movie_writer(args.movie, args.fps) if args.movie else None
    png = args.png or (None if args.movie else str(Path(args.run) / "plot.png"))
    painter = drawing.Painter(run, field, plane)
    wrote = []
    if png:
        drawing.draw_png(painter, indices, png)
        what = "the structures" if field == "none" else field
        wrote.append(f"{png} ({what} at t = {', '.join(f'{run.times[k]:.4g}' for k in indices)})")
    if movie:
        path, frames = drawing.draw_movie(painter, movie)
        wrote.append(f"{path} ({frames} frames, {args.fps:g} per second, {movie[2]})")
    read = {"running": f"; a run in progress, read from {run.source}",
            "unfinished": f"; a run that did not end well, read from {run.source}"}.get(run.status, "")
    print("wrote " + "; ".join(wrote) + read, flush=True)
    return 0


PLOT_EPILOG = """The run is read from its folder alone (fem_poroib.io.load_run): the newest series there, so a run
still writing (its DIR/unfinished-DATE-TIME/ series) is drawn up to its latest snapshot.  Each picture
is one field of the fluid with the structures over it: a network's mesh and outline, a curve's line;
in 3-D the plane of --slice (default z at the middle of the box): the field on it, a network's cut
through it, a curve's points within half a grid spacing of it.  --png draws the snapshots nearest
--times side by side on one colour scale (default DIR/plot.png at the first, middle and last
snapshot); --movie draws every snapshot, one frame each: an .mp4 by ffmpeg (H.264), or a .gif by
pillow, which an .mp4 becomes when ffmpeg is not installed."""


def _scene_reference(args):
    text = scene_reference()
    if MPI.COMM_WORLD.rank != 0:
        return 0
    if args.output:
        from .io.files import save_bytes_atomic

        save_bytes_atomic(args.output, text.encode(), "output")
        print(f"wrote {args.output}")
    else:  # UTF-8, as the file is, whatever the locale's encoding (ASCII in the C locale)
        sys.stdout.flush()
        sys.stdout.buffer.write(text.encode())
        sys.stdout.buffer.flush()
    return 0


def main(argv=None):
    quiet_logging()  # until the command line says otherwise (--verbose)
    parser = ArgumentParser(prog="fem-poroib", description="poroelastic immersed boundary method", verbose=False)
    sub = parser.add_subparsers(dest="command", required=True)
    sub.add_parser("info", help="versions and caches")
    ref = sub.add_parser("reference", help="the 1-D radial relaxation reference (paper Sec. 3)")
    ref.add_argument("--R", type=float, default=0.3)
    ref.add_argument("--mu-E", dest="mu_E", type=float, default=0.05)
    ref.add_argument("--lambda-E", dest="lambda_E", type=float, default=0.05)
    ref.add_argument("--xi", type=float, default=1.0)
    ref.add_argument("--dim", type=int, choices=(2, 3), default=2)
    mesh = sub.add_parser("mesh", help="mesh a disk or capsule with gmsh and report its quality")
    mesh.add_argument("shape", choices=("disk", "capsule"))
    mesh.add_argument("--h", type=float, default=None, help="target edge length (disk: 1/64, capsule: 9.37)")
    mesh.add_argument("--R", type=float, default=0.3, help="disk radius")
    mesh.add_argument("--length", type=float, default=300.0, help="capsule length")
    mesh.add_argument("--width", type=float, default=100.0, help="capsule width")
    mesh.add_argument("--symmetric", action="store_true",
                      help="capsule: mesh the half above the long axis and reflect it (a mirror-symmetric mesh)")
    mesh.add_argument("--output", default=None, help="write the mesh to this .xdmf file")
    chk = sub.add_parser("check", help="validate a scene file without running it")
    chk.add_argument("scene")
    chk.add_argument("--build", action="store_true", help="also build it and list what it contains")
    add_set_argument(chk)
    run = sub.add_parser("run", help="run a scene file", description="run a scene file", epilog=RUN_EPILOG,
                         formatter_class=argparse.RawDescriptionHelpFormatter)
    run.add_argument("scene")
    run.add_argument("--t-end", dest="t_end", type=float, default=None, help="final time (default: the scene's)")
    run.add_argument("--dt", type=float, default=None,
                     help="a fixed time step (s; it removes the scene's tolerance unless --rtol is given, then it is "
                          "the first step tried); default: the scene's time.dt or error control")
    run.add_argument("--output", default=None, metavar="DIR",
                     help="write ParaView files of every network, curve and the fluid to this folder (see below)")
    run.add_argument("--sample", type=float, default=None, metavar="SECONDS",
                     help=f"simulated time between ParaView snapshots (default: t_end/{SNAPSHOTS}; with a fixed dt, "
                          "rounded to a whole number of steps, which the snapshots then leave unchanged; with a "
                          "tolerance a step ends at every snapshot)")
    run.add_argument("--checkpoint", default=None,
                     help="checkpoint file, .npz or a .ckpt folder (default: DIR/checkpoint.npz with --output DIR, "
                          "else out/SCENE/checkpoint.npz; see below)")
    run.add_argument("--checkpoint-every", dest="checkpoint_every", type=float, default=0.0,
                     help="simulated time between checkpoints (0: only at the end and on Ctrl-C)")
    add_unstable_argument(run)
    add_restart_arguments(run)
    run.add_argument("--progress", type=float, default=10.0, help="wall seconds between progress lines")
    add_tolerance_arguments(run)
    add_set_argument(run)
    plot = sub.add_parser("plot", help="draw a run from its --output folder: its structures over a field of the "
                          "fluid, as a PNG or a movie", description="draw a run from its --output folder", verbose=False,
                          epilog=PLOT_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    plot.add_argument("run", metavar="RUN_DIR", help="the run's --output folder")
    plot.add_argument("--field", default=None,
                      help="the fluid's field to draw: pressure (default), speed, velocity_x, velocity_y, velocity_z "
                           "(3-D) or none (the structures alone)")
    plot.add_argument("--times", type=float, nargs="+", default=None, metavar="T",
                      help="the snapshots nearest these times (default: the first, the middle and the last)")
    plot.add_argument("--slice", default=None, metavar="AXIS=VALUE",
                      help="a 3-D run's plane, e.g. z=0.5 (default: z at the middle of the box)")
    plot.add_argument("--png", default=None, metavar="FILE", help="write the picture here (default: RUN_DIR/plot.png "
                      "unless --movie is given alone)")
    plot.add_argument("--movie", default=None, metavar="FILE",
                      help="write every snapshot as a movie: FILE.mp4 (ffmpeg; a .gif by pillow without it) or FILE.gif")
    plot.add_argument("--fps", type=float, default=10.0, help="the movie's frames per second (default 10)")
    warm = sub.add_parser("warm", help="compile ahead what runs need (make setup does it for the shipped scenes, "
                          "demos and tutorials)", description="compile ahead the forms and loops of scenes, the "
                          "radial problem and materials; their first runs then load them from the cache")
    warm.add_argument("scenes", nargs="*", help="scene files to build and step twice")
    warm.add_argument("--shipped", action="store_true",
                      help="also the shipped scenes (demos/*.toml, docs/tutorials/*.toml) and the tutorials' materials")
    warm.add_argument("--materials", nargs="*", default=[], metavar="FILE",
                      help="Python files whose top-level Material objects to compile (their main is not run)")
    warm.add_argument("--no-radial", dest="no_radial", action="store_true",
                      help="leave out the radial problem (2-D and 3-D, every elasticity model)")
    ref = sub.add_parser("scene-reference", help="the scene-file reference: every key, its unit, range and default "
                         f"(Markdown; the text of {SCENE_REFERENCE})")
    ref.add_argument("--output", default=None, help=f"write it to this file (e.g. {SCENE_REFERENCE}) instead of printing it")
    args = parser.parse_args(argv)
    commands = {"info": _info, "warm": _warm, "reference": _reference, "mesh": _mesh, "check": _check, "run": _run,
                "plot": _plot, "scene-reference": _scene_reference}
    return commands[args.command](args)


def entry_point():
    run_main(main, prog="fem-poroib")


if __name__ == "__main__":
    entry_point()
