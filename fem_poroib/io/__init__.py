"""Input and output: atomic files, ParaView output, checkpoints.

* :mod:`~fem_poroib.io.files` -- atomic ``.npz``/JSON/figure writers (a failed write is one
  :class:`FileWriteError` line, the previous file intact) and the cache folder, which numba's
  cache follows (the bottom layer: everything may use it);
* :mod:`~fem_poroib.io.paraview` -- network XDMF, grid VTK ImageData, curve polylines;
* :mod:`~fem_poroib.io.checkpoint` -- a system's state gathered in one ``.npz`` or written by every
  rank into a ``.ckpt`` folder.

Only :mod:`files` is imported here (the other two sit above the structures and the system).
"""

from .files import (FileWriteError, cache_dir, network_state, save_bytes_atomic, save_figure_atomic, save_json_atomic,
                    save_npz_atomic)

__all__ = ["cache_dir", "save_npz_atomic", "save_json_atomic", "save_bytes_atomic", "save_figure_atomic",
           "network_state", "FileWriteError"]
