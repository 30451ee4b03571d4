"""Command-line front ends: one-line errors, exit codes, and the ``fem-poroib`` command.

Exit status: 0 success, 2 bad input (:class:`ParameterError`, bad option), 3 a run that went
unstable (:class:`InstabilityError`), 130 a run stopped by Ctrl-C after writing a checkpoint
(:class:`Interrupted`).  Only rank 0 prints.
"""

import argparse
import logging
import os
import sys

from mpi4py import MPI

from .errors import InstabilityError, Interrupted, ParameterError, check

__all__ = ["ArgumentParser", "run_main", "main", "quiet_logging", "check_writable"]


def _say(message):
    if MPI.COMM_WORLD.rank == 0:
        print(message, file=sys.stderr, flush=True)


class ArgumentParser(argparse.ArgumentParser):
    """argparse with a one-line error (``prog: error: ...``) and exit status 2."""

    def error(self, message):
        _say(f"{self.prog}: error: {message}")
        sys.exit(2)


def _warnings_and_above(record):
    return record.levelno >= logging.WARNING


def quiet_logging():
    """Keep the JIT compilers' INFO lines out of the demos' output.

    The form compiler's C build (cffi → setuptools) resets the root logger's level to INFO while
    it runs, so a level is not enough: a filter on the root logger drops its INFO records.
    """
    for name in ("", "ffcx", "UFL", "dolfinx"):
        logging.getLogger(name).setLevel(logging.WARNING)
    root = logging.getLogger()
    if _warnings_and_above not in root.filters:
        root.addFilter(_warnings_and_above)


def check_writable(path, name, comm=None, folder=False):
    """Refuse, before a run starts, an output file (or folder) that cannot be written (collective).

    Creates the folder (and the file's parent folder) if needed; writes and removes a probe file.
    """
    import tempfile
    from pathlib import Path

    comm = comm or MPI.COMM_WORLD
    error = None
    if comm.rank == 0:
        target = Path(path) if folder else Path(path).parent
        try:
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


def run_main(main, argv=None, prog=None):
    """Call ``main(argv)``, turning bad input into exit 2 and instability into exit 3, without traceback."""
    prog = prog or os.path.basename(sys.argv[0])
    try:
        code = main(argv)
    except ParameterError as exc:
        _say(f"{prog}: error: {exc}")
        sys.exit(2)
    except InstabilityError as exc:
        _say(f"{prog}: error: {exc}")
        sys.exit(3)
    except Interrupted as exc:
        _say(f"{prog}: {exc}")
        sys.exit(130)
    sys.exit(code or 0)


def _info(args):
    import dolfinx
    import numba
    import numpy

    from . import compat

    if MPI.COMM_WORLD.rank == 0:
        print(f"fem_poroib on dolfinx {dolfinx.__version__}, numpy {numpy.__version__}, numba {numba.__version__}")
        print(f"MPI ranks: {MPI.COMM_WORLD.size}; form cache: {compat.jit_cache_dir()}")
    return 0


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
    if args.shape == "disk":
        h = args.h if args.h is not None else 1 / 64
        msh = meshes.disk(comm, R=args.R, h=h)
        what = f"disk R = {args.R}, h = {h}"
    else:
        h = args.h if args.h is not None else 9.37
        msh = meshes.capsule(comm, length=args.length, width=args.width, h=h)
        what = f"capsule {args.length} x {args.width}, h = {h}"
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


def main(argv=None):
    quiet_logging()
    parser = ArgumentParser(prog="fem-poroib", description="poroelastic immersed boundary method")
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
    mesh.add_argument("--output", default=None, help="write the mesh to this .xdmf file")
    args = parser.parse_args(argv)
    return {"info": _info, "reference": _reference, "mesh": _mesh}[args.command](args)


def entry_point():
    run_main(main, prog="fem-poroib")


if __name__ == "__main__":
    entry_point()
