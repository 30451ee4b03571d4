"""Output: atomic ``.npz``/JSON files of gathered network state and results.

Every file is written to a temporary name in the destination folder and renamed into
place, so a run killed mid-write leaves either the old file or the new one, never half of
one.  Only rank 0 writes; the arrays come already gathered (see ``Network.gather``).
"""

import json
import os
import tempfile
from pathlib import Path

import numpy as np

__all__ = ["cache_dir", "save_npz_atomic", "save_json_atomic", "save_bytes_atomic", "network_state"]


def cache_dir(*parts):
    """fem_poroib's cache folder (compiled forms, FFTW wisdom): ``$FEM_POROIB_CACHE`` or ``~/.cache/fem_poroib``."""
    base = os.environ.get("FEM_POROIB_CACHE") or os.path.join(os.path.expanduser("~"), ".cache", "fem_poroib")
    return os.path.join(base, *parts)


def _atomic_write(path, write):
    """Call ``write(binary_file)`` on a temporary file beside ``path``, then rename it into place."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600 files; outputs get the usual permissions
    try:
        with os.fdopen(fd, "wb") as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def save_npz_atomic(path, **arrays):
    """Write ``arrays`` to ``path`` (.npz) atomically; returns the path."""
    return _atomic_write(path, lambda fh: np.savez(fh, **arrays))


def save_bytes_atomic(path, data):
    """Write bytes to ``path`` atomically; returns the path."""
    return _atomic_write(path, lambda fh: fh.write(data))


def save_json_atomic(path, data):
    """Write ``data`` as indented JSON to ``path`` atomically; returns the path."""
    return _atomic_write(path, lambda fh: fh.write((json.dumps(data, indent=2) + "\n").encode()))


def save_figure_atomic(fig, path, dpi=110):
    """Write a matplotlib figure to ``path`` (format from its suffix) atomically and close it."""
    import matplotlib.pyplot as plt

    fmt = Path(path).suffix.lstrip(".") or "png"
    try:
        return _atomic_write(path, lambda fh: fig.savefig(fh, format=fmt, dpi=dpi))
    finally:
        plt.close(fig)


def network_state(network, **extra):
    """Gathered reference coordinates, displacement and nodal areas (rank 0: a dict; elsewhere None)."""
    s = network.gather(network.s)
    q = network.gather(network.q_owned)
    dA = network.gather(network.dA)
    if s is None:
        return None
    state = {"s": s, "q": q, "dA": dA}
    state.update(extra)
    return state
