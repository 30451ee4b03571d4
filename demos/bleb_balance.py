# # How large a pressure can a bleb hold?
#
# A bleb stops growing when the membrane over it, under its tension T, holds the pressure of the
# cytosol behind it: Laplace's law for a line tension, Δp = T/r.  Where the links are cut
# (|θ| < θ_c) the cortex holds nothing — it is porous, and at rest there is no flow through it —
# so at a steady state the bleb holds the whole pressure jump of the cell.  The cut membrane is
# a circular cap of radius r over the chord 2a = 2 r_mem sin θ_c, made of the membrane's
# reference length ℓ₀ = 2 r_mem θ_c, so its tension is T = γ + k(ℓ/ℓ₀ − 1) (eq. 52) with ℓ the cap's
# arc length.  Over caps of every size (scanned below), Δp = T/r is largest near the half-circle
# r = a, where
#
#     Δp ≈ (γ + k(π a / ℓ₀ − 1)) / a.
#
# If the cell's pressure jump stays above the largest Δp no steady bleb exists: the bleb keeps
# growing, fed by cytosol from inside the cortex, which shrinks (the membrane keeps its area).
# This script evaluates Δp_max for a bleb scene and compares it with the pressure jumps that
# `demos/bleb.py` measured (its JSON summaries, if given).
#
#     python3 demos/bleb_balance.py [--scene demos/bleb_viscous.toml] [out/bleb/bleb_*.json ...]

# +
import json
import math
from pathlib import Path

import numpy as np

from fem_poroib.cli import ArgumentParser, printer, run_main
from fem_poroib.errors import ParameterError
from fem_poroib.scene import load_scene

HERE = Path(__file__).resolve().parent


def cap_pressure(r, a, l0, gamma, k, major=False):
    """Δp = T/r of a circular cap of radius r >= a over the chord 2a (the minor or the major arc)."""
    half = np.arcsin(np.clip(a / r, -1, 1))
    arc = 2 * r * (np.pi - half if major else half)
    return (gamma + k * (arc / l0 - 1)) / r


def largest_bleb_pressure(scene):
    """(Δp_max, a, ℓ₀) for the membrane and the cut sector of a bleb scene; scanned, not assumed."""
    membrane = next((c for c in scene.curves if c.motion == "fluid" and c.tension), None)
    cut = next((link for link in scene.links if link.remove_sector > 0), None)
    if membrane is None or cut is None:
        raise ParameterError("scene", "needs a membrane moving with the fluid and links cut on a sector")
    gamma, k = membrane.tension["gamma"], membrane.tension["k"]
    a = membrane.radius * math.sin(cut.remove_sector)
    l0 = 2 * membrane.radius * cut.remove_sector
    r = a * np.geomspace(1, 1e3, 20001)
    best = max(cap_pressure(r, a, l0, gamma, k, major).max() for major in (False, True))
    return float(best), a, l0


def setup(scene=HERE / "bleb_viscous.toml"):
    """The bleb scene file ``scene``, loaded, and the largest pressure its bleb can hold:
    (scene, Δp_max, a, ℓ₀)."""
    scene = load_scene(scene)
    return (scene, *largest_bleb_pressure(scene))


# -

# ## Against the measured pressure jumps


# +
def main(argv=None):
    parser = ArgumentParser(prog="bleb_balance.py", description="the largest pressure a bleb can hold")
    parser.add_argument("--scene", default=str(HERE / "bleb_viscous.toml"))
    parser.add_argument("summaries", nargs="*", help="JSON summaries written by demos/bleb.py")
    args = parser.parse_args(argv)
    say = printer()
    scene, dp, a, l0 = setup(args.scene)
    say(f"{scene.name}: cut chord 2a = {2 * a:.3f} µm, cut membrane length {l0:.3f} µm; "
        f"the largest pressure jump a bleb can hold is {dp:.2f} pN/µm²")
    for path in args.summaries:
        try:
            s = json.loads(Path(path).read_text())
        except (OSError, ValueError) as exc:
            raise ParameterError("summaries", f"not a readable JSON summary ({exc})", path) from None
        start, end = s["pressure_jump_initial"], s["pressure_jump_final"]
        verdict = "a bleb can stop" if end < dp else "no steady bleb: it keeps growing"
        say(f"  {s.get('model', path)}: pressure jump {start:.2f} -> {end:.2f} pN/µm² ({verdict})")
    return 0


if __name__ == "__main__":
    run_main(main)
# -
