"""Scenes: what a run contains, as data; the solver is built from it.

A :class:`Scene` lists the Lagrangian structures (networks and closed curves), how each moves
(with the fluid, or through it with a drag coefficient), the forces on them (a network's
elasticity, a curve's tension, attachment links between two structures) and whether there is a
fluid.  :func:`build` creates only what the scene lists: no grid or Stokes solver without a
fluid, no finite-element assembly without a network, no link search without links.

Scenes load from TOML (:func:`load_scene`, UTF-8); unknown keys, missing or out-of-range values and
references to undefined structures are refused with a :class:`ParameterError` that names the key
and its line in the file.  So are scenes that would hurt the machine or cannot be meant: more than
``MAX_POINTS`` points on a curve or a network's boundary, an estimated memory need
(:func:`memory_estimate`) above ``MEMORY_FRACTION`` of this machine's memory, a circle or network
outside the periodic box [0, L]², and (when built) links whose ends start more than
``LINK_SPACINGS`` spacings apart unless their table sets ``max_initial_length``::

    name = "viscous bleb"
    [fluid]
    N = 64
    L = 30.0          # box side (µm)
    mu = 1.0          # viscosity (pN s / µm²)
    # shear_speed = 0.5  # a background shear flow U₀ sin(2πy/L) x̂ (µm/s; default 0, fluid at rest)
    [curves.membrane]
    center = [15.0, 15.0]
    radius = 10.0
    points = 267
    motion = "fluid"  # or a drag coefficient (a number)
    tension = { gamma = 40.0, k = 4.0 }
    [[links]]
    a = "cortex"
    b = "membrane"
    k = 2502.5
    pairing = "index"            # same-size curves: point i to point i; or "nearest"
    remove_sector = 0.2160       # half-angle (rad) around θ = 0 whose links are cut at t = 0
    # max_initial_length = 90.0  # allow links that start this long (default: 4 grid/point spacings)
    [time]
    t_end = 20.0
    dt = 5e-5
    integrator = "explicit-euler"  # or heun, rkc2, backward-euler, sdirk2 (fem_poroib.stepping)
    initial_layer = 0.0            # the first seconds in explicit Euler substeps (forces switched on at t = 0)

Every key's meaning, unit, allowed range and default is declared with the key below (:func:`key`:
the field's metadata; the ranges are those ``__post_init__`` checks), and ``docs/scenes.md`` is
generated from them (``.venv/bin/fem-poroib scene-reference``).  Units: any consistent set; the
ones given are those of the shipped cell scenes (µm, s, pN).
"""

import math
import os
import re
import tomllib
from dataclasses import MISSING, dataclass, field, fields
from pathlib import Path

import numpy as np
from mpi4py import MPI

from . import meshes
from .errors import ParameterError, check, is_integer, is_real
from .fluid import DISTRIBUTED, GRID_LAYOUTS, KERNELS, FluidCoupling
from .forces import ELASTICITY_MODELS, ActiveContraction, Adhesions, CurveTension, Links, elastic_force
from .forces.membranes import SurfaceForce, get_surface_material, surface_tension
from .forces.adhesion import FRAMES, UPDATES
from .stepping import INTEGRATORS
from .structures import Curve, Network, Surface
from .system import Body, Clock, ImmersedSystem

__all__ = ["FluidSpec", "CurveSpec", "SurfaceSpec", "NetworkSpec", "LinkSpec", "TimeSpec", "Scene", "load_scene", "dump_scene",
           "build", "describe", "Built", "memory_estimate", "check_memory", "MAX_POINTS", "LINK_SPACINGS"]

# Sanity limits that protect the machine (README "Reliability").  Every count is checked when the
# scene loads, the memory estimate when it loads (one rank) and again when it is built (the ranks
# on this machine), before anything large is allocated.
MAX_POINTS = 1_000_000          # points of one curve, boundary nodes of one network
MEMORY_FRACTION = 0.75          # of this machine's physical memory that a run may be estimated to need
LINK_SPACINGS = 4               # links may start at most this many spacings long (see check_link_lengths)
# Bytes, measured on the Table-1 scenes scaled up (peak RSS of a few steps, fem_poroib on dolfinx 0.5):
_RANK_BYTES = 300 * 2**20       # one rank's interpreter, dolfinx, PETSc, numba (~250 MB measured)
_GRID_NODE_BYTES = 16 * 8       # per grid node on each rank holding the grid (~12 doubles measured)
_CURVE_POINT_BYTES = 400        # per curve point on each rank (~300 measured)
_NETWORK_NODE_BYTES = 4096      # per network node, all ranks together (~2.2 kB measured after meshing)
_NEAREST_PAIR_BYTES = 6 * 8     # per (a point, b point) pair while a "nearest" link pairing is searched (2-D)
# Nodes gmsh makes, measured at R/h = 5 and 10 (sphere surfaces 1.29 and 1.26 per h² of area, balls 1.24
# and 0.97 per h³ of volume): the larger, for the memory and point estimates.
SURFACE_NODES_PER_H2 = 1.3
BALL_NODES_PER_H3 = 1.25
SURFACE_SPACING = 1.0           # a surface's mean edge may be at most this many grid spacings (see check_surface_spacing)


def _surface_nodes(area, h):
    return SURFACE_NODES_PER_H2 * area / h ** 2


def key(doc, unit="", allowed="", default=MISSING):
    """A scene key (a dataclass field): what it means, its unit and the values allowed (as ``__post_init__``
    checks them), for the scene reference ``docs/scenes.md``; without ``default`` the key is required."""
    return field(default=default, metadata={"doc": doc, "unit": unit, "allowed": allowed})


POSITIVE, NON_NEGATIVE = "> 0", ">= 0"


def _positive(name, value, allow_zero=False):
    ok = is_real(value) and (value >= 0 if allow_zero else value > 0)
    check(ok, name, "must be a finite number " + (">= 0" if allow_zero else "> 0"), value)


def _point(name, value, dim=2):
    check(isinstance(value, (list, tuple)) and len(value) == dim and all(is_real(v) for v in value), name,
          "must be two finite numbers [x, y]" if dim == 2 else "must be three finite numbers [x, y, z]", value)


def _direction(name, value):
    _point(name, value, 3)
    check(math.hypot(*value) > 0, name, "must be a direction [x, y, z], not zero", value)


def _cap(name, value):
    """A cap { axis = [x, y, z], half_angle = θ }: the cone of half-angle θ about the axis, from a centre."""
    check(isinstance(value, dict) and set(value) == {"axis", "half_angle"}, name,
          "must be { axis = [x, y, z], half_angle = ... }", value)
    _direction(f"{name}.axis", value["axis"])
    check(is_real(value["half_angle"]) and 0 <= value["half_angle"] <= math.pi, f"{name}.half_angle",
          "must be a half-angle in [0, pi]", value["half_angle"])


def _motion(name, value):
    if value == "fluid":
        return None
    check(is_real(value) and value > 0, name, 'must be "fluid" or a drag coefficient > 0', value)
    return float(value)


@dataclass(frozen=True)
class FluidSpec:
    """Stokes flow on the periodic box [0, L]^d with N^d grid points (d = ``dim``, 2 or 3), at rest or in a
    background shear flow."""

    N: int = key("grid points along each side", "", "an even integer in [8, 4096]")
    L: float = key("side of the periodic box [0, L]²", "µm", POSITIVE)
    mu: float = key("viscosity μ", "pN s/µm²", POSITIVE)
    kernel: str = key("regularized delta function of spreading and interpolation", "",
                      "one of " + ", ".join(KERNELS), "peskin4")
    layout: str = key("where the grid lives under MPI: on every rank (replicated), one x-slab per rank "
                      "(distributed), one x–y pencil per rank (pencils, 3-D: for more ranks than N), or chosen by "
                      "size (auto)", "", "one of auto, " + ", ".join(GRID_LAYOUTS), "auto")
    shear_speed: float = key("peak speed U₀ of a background shear flow u = U₀ sin(2πy/L) x̂, driven by the "
                             "steady body force f = μU₀(2π/L)² sin(2πy/L) x̂ (0: the fluid is at rest; a "
                             "negative speed reverses the flow)", "µm/s", "a finite number", 0.0)
    dim: int = key("dimension d of the box [0, L]^d: 2 (curves, disks, capsules) or 3 (surfaces, balls)", "",
                   "2 or 3", 2)

    def __post_init__(self):
        check(is_integer(self.N) and 8 <= self.N <= 4096 and self.N % 2 == 0, "fluid.N",
              "must be an even integer in [8, 4096]", self.N)
        _positive("fluid.L", self.L)
        _positive("fluid.mu", self.mu)
        check(self.kernel in KERNELS, "fluid.kernel", f"must be one of {', '.join(KERNELS)}", self.kernel)
        check(self.layout in ("auto",) + GRID_LAYOUTS, "fluid.layout", f"must be one of auto, {', '.join(GRID_LAYOUTS)}",
              self.layout)
        check(is_real(self.shear_speed), "fluid.shear_speed", "must be a finite number (0: no background flow)",
              self.shear_speed)
        check(is_integer(self.dim) and self.dim in (2, 3), "fluid.dim", "must be 2 or 3", self.dim)
        check(self.layout != "pencils" or self.dim == 3, "fluid.layout",
              "pencils cut a 3-D grid along x and y; a 2-D grid is cut in x-slabs (distributed)", self.layout)


@dataclass(frozen=True)
class CurveSpec:
    """A closed curve: a circle (``center``, ``radius``, ``points``) or the boundary of a network
    (``boundary_of``: its boundary nodes in order); ``motion`` "fluid" or a drag ζ; tension (γ, k) or none."""

    name: str = key("the table's name: [curves.NAME]")
    motion: object = key('"fluid" (moves with the fluid, eq. 54) or a drag coefficient ζ: moves through it '
                         "(eq. 55)", "ζ: pN s/µm³", '"fluid" or a number > 0', "fluid")
    tension: dict = key("{ gamma = γ, k = k }: tension γ and stiffness k (eqs. 51–52); none: no elastic force",
                        "pN/µm", "gamma >= 0, k >= 0", None)
    center: tuple = key("centre [x, y] of a circle", "µm", "two finite numbers, inside the box", None)
    radius: float = key("radius of a circle", "µm", POSITIVE, None)
    points: int = key("points on a circle", "", f"an integer in [3, {MAX_POINTS}]", None)
    boundary_of: str = key("a network's name: the curve is its boundary nodes, in order (in place of "
                           "center, radius, points)", "", "a network of the scene", None)

    def __post_init__(self):
        key = f"curves.{self.name}"
        if self.boundary_of is not None:
            check(isinstance(self.boundary_of, str), f"{key}.boundary_of", "must name a network", self.boundary_of)
            for extra in ("center", "radius", "points"):
                check(getattr(self, extra) is None, f"{key}.{extra}", "not used with boundary_of (the curve is the "
                      "network's boundary)", getattr(self, extra))
        else:
            for needed in ("center", "radius", "points"):
                check(getattr(self, needed) is not None, f"{key}.{needed}", "missing (a circle needs center, radius "
                      "and points; or give boundary_of = NETWORK)")
            _point(f"{key}.center", self.center)
            _positive(f"{key}.radius", self.radius)
            check(is_integer(self.points) and 3 <= self.points <= MAX_POINTS, f"{key}.points",
                  f"must be an integer in [3, {MAX_POINTS}]", self.points)
        _motion(f"{key}.motion", self.motion)
        if self.tension is not None:
            check(isinstance(self.tension, dict) and set(self.tension) == {"gamma", "k"}, f"{key}.tension",
                  "must be { gamma = ..., k = ... }", self.tension)
            _positive(f"{key}.tension.gamma", self.tension["gamma"], allow_zero=True)
            _positive(f"{key}.tension.k", self.tension["k"], allow_zero=True)

    @property
    def drag(self):
        return _motion("motion", self.motion)


SURFACE_SHAPES = ("sphere", "ellipsoid", "capsule", "file")
SURFACE_MODELS = ("membrane-neo-hookean", "skalak")
_SURFACE_MODULI = {"membrane-neo-hookean": ("mu_s", "K_s"), "skalak": ("G_s", "C")}


@dataclass(frozen=True)
class SurfaceSpec:
    """A closed surface in 3-D (a membrane, a cortex): a sphere, an ellipsoid or a capsule meshed by gmsh
    with edge ``h``, a closed triangle surface from a file (``mesh``), or the boundary of a ball network
    (``boundary_of``: its boundary triangles, on its boundary nodes' positions); ``motion`` "fluid" or a
    drag ζ; a tension γ, an in-plane elasticity, and a cap where neither acts (``ablate``)."""

    name: str = key("the table's name: [surfaces.NAME]")
    shape: str = key("the surface: a sphere (radius), an ellipsoid (semi_axes), a capsule along x (length, "
                     "radius) or a mesh file (mesh)", "", "one of " + ", ".join(SURFACE_SHAPES), None)
    center: tuple = key("centre [x, y, z] of a sphere, ellipsoid or capsule", "µm", "three finite numbers, inside "
                        "the box", None)
    radius: float = key("a sphere's or a capsule's radius", "µm", POSITIVE, None)
    semi_axes: tuple = key("an ellipsoid's semi-axes [a, b, c] along x, y, z", "µm", "three numbers > 0", None)
    length: float = key("a capsule's total length along x", "µm", "> 2 radius", None)
    h: float = key("mesh edge length of a gmsh shape (see check: at most about a grid spacing)", "µm",
                   "> 0, < the radius or smallest semi-axis", None)
    mesh: str = key("a closed triangle surface in any file meshio reads, or a .geo (relative to the scene "
                    "file)", "", "a file", None)
    boundary_of: str = key("a ball network's name: the surface is its boundary triangles (in place of shape)", "",
                           "a 3-D network of the scene", None)
    copy_of: str = key("an earlier surface's name: the surface is its mesh scaled by `scale` about its centre "
                       "(in place of shape: node i of one sits over node i of the other, so links paired by "
                       "index start along the radius)", "", "a surface listed before this one", None)
    scale: float = key("the factor of copy_of (a cortex just inside its membrane: 0.999)", "", POSITIVE, None)
    motion: object = key('"fluid" (a membrane: moves with the fluid) or a drag coefficient ζ: moves through it '
                         "(a cortex, as eq. 55)", "ζ: pN s/µm³", '"fluid" or a number > 0', "fluid")
    tension: float = key("isotropic tension γ: energy γ × area (the 3-D form of the curves' γ)", "pN/µm",
                         NON_NEGATIVE, None)
    elasticity: dict = key("in-plane elasticity { model = ..., moduli }: membrane-neo-hookean { mu_s, K_s } "
                           "(shear and area moduli) or skalak { G_s, C } (shear modulus, area constant; "
                           "fem_poroib.forces.membranes)", "pN/µm (C: none)", "moduli > 0", None)
    ablate: dict = key("{ axis = [x, y, z], half_angle = θ }: the cap of triangles whose centroid is within θ "
                       "of the axis (about the centre) carries no tension or elasticity", "rad",
                       "a direction, θ in [0, pi]", None)

    def __post_init__(self):
        key = f"surfaces.{self.name}"
        check(self.boundary_of is None or self.copy_of is None, f"{key}.copy_of", "not used with boundary_of",
              self.copy_of)
        check((self.scale is None) == (self.copy_of is None), f"{key}.scale", "goes with copy_of (and copy_of with "
              "it)", self.scale)
        if self.scale is not None:
            _positive(f"{key}.scale", self.scale)
        if self.boundary_of is not None or self.copy_of is not None:
            by = "boundary_of" if self.boundary_of is not None else "copy_of"
            check(isinstance(getattr(self, by), str), f"{key}.{by}", "must name a " + (
                  "network" if by == "boundary_of" else "surface"), getattr(self, by))
            for extra in ("shape", "center", "radius", "semi_axes", "length", "h", "mesh"):
                check(getattr(self, extra) is None, f"{key}.{extra}", f"not used with {by} (the surface is "
                      + ("the network's boundary)" if by == "boundary_of" else "the other's mesh, scaled)"),
                      getattr(self, extra))
        else:
            check(self.shape in SURFACE_SHAPES, f"{key}.shape", f"must be one of {', '.join(SURFACE_SHAPES)} (or "
                  "give boundary_of = NETWORK or copy_of = SURFACE)", self.shape)
            needs = {"sphere": ("center", "radius", "h"), "ellipsoid": ("center", "semi_axes", "h"),
                     "capsule": ("center", "length", "radius", "h"), "file": ("mesh",)}[self.shape]
            for n in ("center", "radius", "semi_axes", "length", "h", "mesh"):
                given = getattr(self, n) is not None
                check(given == (n in needs), f"{key}.{n}", f"missing (a {self.shape} needs {', '.join(needs)})"
                      if not given else f"not used by a {self.shape} (it needs {', '.join(needs)})", getattr(self, n))
            if self.shape != "file":
                _point(f"{key}.center", self.center, 3)
                _positive(f"{key}.h", self.h)
                if self.shape == "ellipsoid":
                    _point(f"{key}.semi_axes", self.semi_axes, 3)
                    for v in self.semi_axes:
                        _positive(f"{key}.semi_axes", v)
                else:
                    _positive(f"{key}.radius", self.radius)
                if self.shape == "capsule":
                    check(is_real(self.length) and self.length > 2 * self.radius, f"{key}.length",
                          f"must exceed the capsule's diameter {2 * self.radius:g}", self.length)
                check(self.h < min(self.extent()), f"{key}.h", f"must be < {min(self.extent()):g} (the radius or "
                      "smallest semi-axis)", self.h)
                nodes = self.estimated_nodes()
                check(nodes <= MAX_POINTS, f"{key}.h", f"would mesh about {nodes:,.0f} points, more than {MAX_POINTS:,}",
                      self.h)
            else:
                check(isinstance(self.mesh, str), f"{key}.mesh", "must be a file name", self.mesh)
        _motion(f"{key}.motion", self.motion)
        if self.tension is not None:
            _positive(f"{key}.tension", self.tension, allow_zero=True)
        if self.elasticity is not None:
            e = self.elasticity
            model = e.get("model") if isinstance(e, dict) else None
            check(model in SURFACE_MODELS, f"{key}.elasticity.model", f"must be one of {', '.join(SURFACE_MODELS)}",
                  model)
            moduli = _SURFACE_MODULI[model]
            check(set(e) == {"model", *moduli}, f"{key}.elasticity", f"{model} takes "
                  "{ model = ..., " + ", ".join(f"{m} = ..." for m in moduli) + " }", e)
            for m in moduli:
                _positive(f"{key}.elasticity.{m}", e[m])
        if self.ablate is not None:
            _cap(f"{key}.ablate", self.ablate)

    @property
    def drag(self):
        return _motion("motion", self.motion)

    def extent(self):
        """Half-sizes (x, y, z) of a gmsh shape about its centre."""
        if self.shape == "ellipsoid":
            return tuple(float(v) for v in self.semi_axes)
        if self.shape == "capsule":
            return self.length / 2, self.radius, self.radius
        return (self.radius,) * 3

    def estimated_nodes(self):
        """Nodes of a gmsh shape's mesh (SURFACE_NODES_PER_H2 per h² of area); None for a file or a boundary."""
        if self.shape in (None, "file"):
            return None
        a, b, c = self.extent()
        if self.shape == "capsule":
            area = 2 * math.pi * self.radius * (self.length - 2 * self.radius) + 4 * math.pi * self.radius ** 2
        else:  # an ellipsoid's area, Knud Thomsen's formula (within 1.1%); a sphere's exactly
            p = 1.6075
            area = 4 * math.pi * (((a * b) ** p + (a * c) ** p + (b * c) ** p) / 3) ** (1 / p)
        return _surface_nodes(area, self.h)


def _wave(key, value, names=("A", "wavelength", "period")):
    check(isinstance(value, dict) and set(value) == set(names), key,
          "must be { " + ", ".join(f"{n} = ..." for n in names) + " }", value)
    for n in names:
        _positive(f"{key}.{n}", value[n])


SHAPES = ("disk", "capsule", "ball")
SYMMETRIES = ("none", "mirror")


@dataclass(frozen=True)
class NetworkSpec:
    """A poroelastic network meshed by gmsh: a disk (``radius``, ``boundary_points`` boundary nodes)
    or a capsule (``length`` × ``width``, edge ``h``, a mirror-symmetric mesh with ``mesh_symmetry``)
    in 2-D, a ball (``radius``, edge ``h``) in 3-D; its elasticity, its drag ξ and optionally an
    active contraction wave (eq. 68)."""

    name: str = key("the table's name: [networks.NAME]")
    center: tuple = key("centre [x, y] (a ball's: [x, y, z])", "µm", "two (three) finite numbers, inside the box")
    model: str = key("elasticity: strain energy (neo-hookean, linear) or springs along the edges (spring)", "",
                     "one of " + ", ".join(ELASTICITY_MODELS))
    mu_E: float = key("shear modulus μ_E", "pN/µm", POSITIVE)
    lambda_E: float = key("Lamé constant λ_E", "pN/µm", NON_NEGATIVE)
    drag: float = key("drag ξ of the network through the fluid (eq. 17)", "pN s/µm³", POSITIVE)
    shape: str = key("the meshed region", "", "one of " + ", ".join(SHAPES), "disk")
    radius: float = key("a disk's or a ball's radius", "µm", POSITIVE, None)
    boundary_points: int = key("a disk's boundary nodes (its edge: 2π radius / boundary_points)", "",
                               f"an integer in [8, {MAX_POINTS}]", None)
    length: float = key("a capsule's length along x", "µm", "> 0, >= width", None)
    width: float = key("a capsule's width along y", "µm", POSITIVE, None)
    h: float = key("mesh edge length (a capsule and a ball need it; a disk's default: its boundary spacing)", "µm",
                   "> 0; < width/2 (capsule), < radius (disk, ball)", None)
    mesh_symmetry: str = key("a capsule's mesh: gmsh's over the whole capsule (none: its triangles have no "
                             "symmetry) or over the half above the long axis, reflected about it (mirror: the "
                             "mesh is mirror-symmetric about the axis)", "", "one of " + ", ".join(SYMMETRIES)
                             + " (mirror: capsule only)", "none")
    active: dict = key("{ A = ..., wavelength = ..., period = ... }: an active contraction wave (eq. 68) of "
                       "amplitude A", "A: pN, wavelength: µm, period: s", "each > 0", None)

    def __post_init__(self):
        key = f"networks.{self.name}"
        check(self.shape in SHAPES, f"{key}.shape", f"must be one of {', '.join(SHAPES)}", self.shape)
        _point(f"{key}.center", self.center, self.dim)
        needs, unused = {"disk": (("radius", "boundary_points"), ("length", "width")),
                         "capsule": (("length", "width", "h"), ("radius", "boundary_points")),
                         "ball": (("radius", "h"), ("length", "width", "boundary_points"))}[self.shape]
        for n in needs:
            check(getattr(self, n) is not None, f"{key}.{n}", f"missing (a {self.shape} needs {', '.join(needs)})")
        for n in unused:
            check(getattr(self, n) is None, f"{key}.{n}", f"not used by a {self.shape}", getattr(self, n))
        if self.shape == "disk":
            _positive(f"{key}.radius", self.radius)
            check(is_integer(self.boundary_points) and 8 <= self.boundary_points <= MAX_POINTS,
                  f"{key}.boundary_points", f"must be an integer in [8, {MAX_POINTS}]", self.boundary_points)
        elif self.shape == "ball":
            _positive(f"{key}.radius", self.radius)
        else:
            _positive(f"{key}.length", self.length)
            _positive(f"{key}.width", self.width)
            check(self.length >= self.width, f"{key}.length", f"must be >= width {self.width}", self.length)
        check(self.model in ELASTICITY_MODELS, f"{key}.model", f"must be one of {', '.join(ELASTICITY_MODELS)}",
              self.model)
        _positive(f"{key}.mu_E", self.mu_E)
        _positive(f"{key}.lambda_E", self.lambda_E, allow_zero=True)
        _positive(f"{key}.drag", self.drag)
        if self.h is not None:
            _positive(f"{key}.h", self.h)
        if self.active is not None:
            _wave(f"{key}.active", self.active)
            check(self.dim == 2, f"{key}.active", "the contraction wave (eq. 68) is a 2-D network's", self.active)
        check(self.mesh_symmetry in SYMMETRIES, f"{key}.mesh_symmetry", f"must be one of {', '.join(SYMMETRIES)}",
              self.mesh_symmetry)
        check(self.mesh_symmetry == "none" or self.shape == "capsule", f"{key}.mesh_symmetry",
              "mirror is a capsule's mesh (a disk's is made by gmsh alone)", self.mesh_symmetry)
        if self.shape == "capsule":
            check(self.h < self.width / 2, f"{key}.h", f"must be < width/2 = {self.width / 2:g}", self.h)
        elif self.h is not None:
            check(self.h < self.radius, f"{key}.h", f"must be < radius {self.radius:g}", self.h)

    @property
    def dim(self):
        return 3 if self.shape == "ball" else 2

    def extent(self):
        """Half-sizes (x, y[, z]) of the region the network covers about its centre."""
        if self.shape in ("disk", "ball"):
            return (self.radius,) * self.dim
        return self.length / 2, self.width / 2

    def edge(self):
        """The mesh's edge length: ``h``, or a disk's boundary spacing 2πR / boundary_points."""
        return self.h if self.h is not None else 2 * math.pi * self.radius / self.boundary_points

    def estimated_nodes(self):
        """Nodes of the mesh gmsh will make: 2/√3 per h² of area (equilateral triangles); a ball's,
        BALL_NODES_PER_H3 per h³ of volume."""
        if self.shape == "ball":
            return BALL_NODES_PER_H3 * 4 / 3 * math.pi * self.radius ** 3 / self.h ** 3
        if self.shape == "disk":
            area = math.pi * self.radius ** 2
        else:
            area = (self.length - self.width) * self.width + math.pi * (self.width / 2) ** 2
        return 2 / math.sqrt(3) * area / self.edge() ** 2

    def boundary_count(self):
        """Nodes on the boundary (the points a curve or surface ``boundary_of`` it or a link has there)."""
        if self.shape == "ball":
            return _surface_nodes(4 * math.pi * self.radius ** 2, self.h)
        if self.shape == "disk":
            return self.boundary_points
        return (2 * (self.length - self.width) + math.pi * self.width) / self.h


@dataclass(frozen=True)
class AdhesionSpec:
    """Adhesion points under every node of a network (eqs. 64–67) and their substrate drag wave (eq. 69)."""

    name: str = key("the table's name: [adhesions.NAME]")
    network: str = key("the network whose nodes the adhesion points lie under", "", "a network of the scene")
    k: float = key("stiffness k_adh of the tie between a node and its adhesion point (eq. 64)", "pN/µm³", POSITIVE)
    A: float = key("amplitude A_adh of the substrate drag wave (eq. 69)", "pN s/µm³", NON_NEGATIVE)
    epsilon: float = key("the smallest substrate drag ε (eq. 69)", "pN s/µm³", POSITIVE)
    wavelength: float = key("wavelength of the drag wave", "µm", POSITIVE)
    period: float = key("period of the drag wave", "s", POSITIVE)
    frame: str = key("the frame the wave travels in: the cell's body or the lab", "", "one of " + ", ".join(FRAMES),
                     "body")
    update: str = key("how the adhesion points move over a step: integrated exactly or by explicit Euler", "",
                      "one of " + ", ".join(UPDATES), "exact")

    def __post_init__(self):
        key = f"adhesions.{self.name}"
        _positive(f"{key}.k", self.k)
        _positive(f"{key}.A", self.A, allow_zero=True)
        _positive(f"{key}.epsilon", self.epsilon)
        _positive(f"{key}.wavelength", self.wavelength)
        _positive(f"{key}.period", self.period)
        check(self.frame in FRAMES, f"{key}.frame", f"must be one of {', '.join(FRAMES)}", self.frame)
        check(self.update in UPDATES, f"{key}.update", f"must be one of {', '.join(UPDATES)}", self.update)


@dataclass(frozen=True)
class LinkSpec:
    """Hookean links (eq. 53) from structure ``a`` to ``b``, stiffness ``k`` of the force density on a."""

    a: str = key("the structure the links pull on with stiffness k (a curve, a network or a surface)", "",
                 "a structure of the scene")
    b: str = key("the other structure", "", "a structure of the scene, not a")
    k: float = key("stiffness: force density on a per µm of separation (eq. 53; the network side of a link "
                   "gets k ds/dA, eq. 60)", "pN/µm³", NON_NEGATIVE)
    pairing: str = key("which points are joined: point i to point i (index, same-size structures) or each "
                       "point of a to the nearest point of b (nearest)", "", "index or nearest", "index")
    remove_sector: float = key("2-D: half-angle around θ = 0 (about a's centre) whose links are cut at t = 0",
                               "rad", "in [0, π]", 0.0)
    cut_edge: str = key("2-D, with remove_sector: a link is cut when its point of a lies in the sector, so the cut "
                        "is a whole number of a's points and its angle changes with their count (points); or a is a "
                        "curve and each link keeps the share of its stiffness that its point's arc (halfway to each "
                        "neighbour, in angle about a's centre) has outside the sector, so the cut is the sector at "
                        "any point count (arc)", "",
                        "points or arc", "points")
    remove_cap: dict = key("3-D: { axis = [x, y, z], half_angle = θ }: the links whose point of a is within θ of "
                           "the axis (about a's centre) are cut at t = 0 (the 3-D form of remove_sector)", "rad",
                           "a direction, θ in [0, pi]", None)
    max_initial_length: float = key(f"allow links that start this long (default: {LINK_SPACINGS} grid or point "
                                    "spacings)", "µm", POSITIVE, None)

    def __post_init__(self):
        _positive("links.k", self.k, allow_zero=True)
        if self.max_initial_length is not None:
            _positive("links.max_initial_length", self.max_initial_length)
        check(self.pairing in ("index", "nearest"), "links.pairing", 'must be "index" or "nearest"', self.pairing)
        check(is_real(self.remove_sector) and 0 <= self.remove_sector <= math.pi, "links.remove_sector",
              "must be a half-angle in [0, pi]", self.remove_sector)
        check(self.cut_edge in ("points", "arc"), "links.cut_edge", 'must be "points" or "arc"', self.cut_edge)
        if self.remove_cap is not None:
            _cap("links.remove_cap", self.remove_cap)


@dataclass(frozen=True)
class TimeSpec:
    """The run: its final time, its time step or tolerance, and its integrator."""

    t_end: float = key("final time", "s", POSITIVE)
    dt: float = key("time step (none: a safety factor of the estimated explicit limit; with rtol: the first "
                    "step tried)", "s", "> 0, <= t_end", None)
    integrator: str = key("time integrator (fem_poroib.stepping)", "", "one of " + ", ".join(INTEGRATORS),
                          "explicit-euler")
    initial_layer: float = key("simulated time resolved first by explicit Euler substeps (0: none)", "s",
                               NON_NEGATIVE, 0.0)
    adapt_every: float = key("simulated time between re-estimates of the spectral radius: rkc2's stages, an "
                             "automatic dt (0: once)", "s", NON_NEGATIVE, 0.0)
    rtol: float = key("relative tolerance: Δt chosen step by step by the error controller", "",
                      "in (0, 1); not with initial_layer", None)
    atol: float = key("its absolute part (default: rtol times a length of the scene)", "µm",
                      "> 0; needs rtol", None)
    dense_output: bool = key("with rtol: samples and snapshots between steps are read from each step's cubic "
                             "Hermite interpolant, so that they shorten no step (false: a step ends at each)", "",
                             "true or false", True)

    def __post_init__(self):
        _positive("time.t_end", self.t_end)
        check(isinstance(self.dense_output, bool), "time.dense_output", "must be true or false", self.dense_output)
        _positive("time.initial_layer", self.initial_layer, allow_zero=True)
        _positive("time.adapt_every", self.adapt_every, allow_zero=True)
        if self.rtol is not None:
            check(is_real(self.rtol) and 0 < self.rtol < 1, "time.rtol", "must be a number in (0, 1)", self.rtol)
            check(not self.initial_layer, "time.initial_layer", "with time.rtol the error controller resolves the "
                  "initial layer: give one or the other", self.initial_layer)
        if self.atol is not None:
            check(self.rtol is not None, "time.atol", "needs time.rtol", self.atol)
            _positive("time.atol", self.atol)
        if self.dt is not None:
            _positive("time.dt", self.dt)
            check(self.dt <= self.t_end, "time.dt", "must be <= time.t_end", self.dt)
        check(self.integrator in INTEGRATORS, "time.integrator", f"must be one of {', '.join(INTEGRATORS)}",
              self.integrator)

    def stepping(self):
        """The :class:`~fem_poroib.stepping.Simulation` keywords this table sets (all but dt)."""
        return {"integrator": self.integrator, "initial_layer": self.initial_layer, "adapt_every": self.adapt_every,
                "rtol": self.rtol, "atol": self.atol, "dense_output": self.dense_output}


@dataclass(frozen=True)
class Scene:
    """A whole scene: its name and tables ([time] required; at least one curve or network)."""

    name: str = key("the scene's name", "", "any text")
    time: TimeSpec = key("[time]: the run's final time, step and integrator", "", "a table")
    fluid: FluidSpec = key("[fluid]: the Stokes fluid (none: structures move by their drags alone)", "",
                           "a table", None)
    curves: tuple = key("[curves.NAME]: closed curves (2-D)", "", "tables", ())
    surfaces: tuple = key("[surfaces.NAME]: closed surfaces (3-D)", "", "tables", ())
    networks: tuple = key("[networks.NAME]: meshed networks", "", "tables", ())
    links: tuple = key("[[links]]: Hookean links between two structures", "", "an array of tables", ())
    adhesions: tuple = key("[adhesions.NAME]: adhesion points under a network's nodes", "", "tables", ())

    def __post_init__(self):
        names = self.structure_names()
        check(len(names) > 0, "scene", "needs at least one curve, surface or network", self.name)
        check(len(set(names + [a.name for a in self.adhesions])) == len(names) + len(self.adhesions), "scene",
              "structure and adhesion names must be distinct", names + [a.name for a in self.adhesions])
        networks = [n.name for n in self.networks]
        for c in self.curves:
            check(c.boundary_of is None or c.boundary_of in networks, f"curves.{c.name}.boundary_of",
                  f"must name a network of the scene ({', '.join(networks) or 'none'})", c.boundary_of)
        balls = [n.name for n in self.networks if n.dim == 3]
        for i, c in enumerate(self.surfaces):
            check(c.boundary_of is None or c.boundary_of in balls, f"surfaces.{c.name}.boundary_of",
                  f"must name a 3-D network of the scene ({', '.join(balls) or 'none'})", c.boundary_of)
            earlier = [d.name for d in self.surfaces[:i]]
            check(c.copy_of is None or c.copy_of in earlier, f"surfaces.{c.name}.copy_of",
                  f"must name a surface listed before it ({', '.join(earlier) or 'none'})", c.copy_of)
        dims = self.structure_dims()
        dim = self.fluid.dim if self.fluid is not None else dims[names[0]]
        kinds = {**{c.name: "curves" for c in self.curves}, **{c.name: "surfaces" for c in self.surfaces},
                 **{n.name: "networks" for n in self.networks}}
        for name in names:
            check(dims[name] == dim, f"{kinds[name]}.{name}", f"is {dims[name]}-D in a {dim}-D scene" + (
                  " (fluid.dim)" if self.fluid is not None else ""), dims[name])
        for a in self.adhesions:
            check(a.network in networks, f"adhesions.{a.name}.network",
                  f"must name a network of the scene ({', '.join(networks) or 'none'})", a.network)
        for i, link in enumerate(self.links):
            for side in ("a", "b"):
                check(getattr(link, side) in names, f"links[{i}].{side}",
                      f"must name a structure of the scene ({', '.join(names)})", getattr(link, side))
            check(link.a != link.b, f"links[{i}]", "must join two different structures", link.a)
            if dim == 2:
                check(link.remove_cap is None, f"links[{i}].remove_cap", "is 3-D (in 2-D: remove_sector)",
                      link.remove_cap)
            else:
                check(link.remove_sector == 0, f"links[{i}].remove_sector", "is 2-D (in 3-D: remove_cap)",
                      link.remove_sector)
                check(link.cut_edge == "points", f"links[{i}].cut_edge", '"arc" is 2-D (remove_cap cuts by points)',
                      link.cut_edge)
        if self.fluid is None:
            for kind, c in [("curves", c) for c in self.curves] + [("surfaces", c) for c in self.surfaces]:
                check(c.drag is not None, f"{kind}.{c.name}.motion", "a scene without fluid needs a drag", c.motion)
        else:
            self._check_in_box()
        check_memory(self)

    def _check_in_box(self):
        """Every circle, gmsh surface and network lies inside the periodic box [0, L]^d (none larger than it,
        none across its edges, where it would meet its own periodic image; a surface from a file is
        checked when built)."""
        L, d = self.fluid.L, self.fluid.dim
        shapes = [(f"curves.{c.name}", c.center, (c.radius, c.radius), "radius") for c in self.curves
                  if c.boundary_of is None]
        shapes += [(f"surfaces.{c.name}", c.center, c.extent(), {"sphere": "radius", "ellipsoid": "semi_axes"}.get(
                    c.shape, "length and radius")) for c in self.surfaces if c.shape not in (None, "file")]
        shapes += [(f"networks.{n.name}", n.center, n.extent(), "length and width" if n.shape == "capsule"
                    else "radius") for n in self.networks]
        for key, center, half, sizes in shapes:
            check(2 * max(half) <= L, f"{key}.{sizes.split()[0]}", f"it is {' x '.join(f'{2 * v:g}' for v in half)}, "
                  f"larger than the periodic box (fluid.L = {L:g})", None)
            check_in_box(key, [c - h for c, h in zip(center, half)], [c + h for c, h in zip(center, half)], L, d,
                         f"with its {sizes} it", list(center))

    def structure_names(self):
        """The names of the scene's curves, surfaces and networks (the bodies), in that order."""
        return [c.name for c in self.curves] + [c.name for c in self.surfaces] + [n.name for n in self.networks]

    def structure_dims(self):
        """{name: dimension} of the scene's structures (a surface's: 3)."""
        return {**{c.name: 2 for c in self.curves}, **{c.name: 3 for c in self.surfaces},
                **{n.name: n.dim for n in self.networks}}

    @property
    def dim(self):
        return self.fluid.dim if self.fluid is not None else self.structure_dims()[self.structure_names()[0]]


def check_in_box(key, lo, hi, L, d, what, value, blame="center"):
    """Refuse a structure spanning [lo, hi] (per axis) outside the periodic box [0, L]^d (the error names
    the key ``blame`` of table ``key``)."""
    span = " x ".join(f"[{a:g}, {b:g}]" for a, b in zip(lo, hi))
    check(min(lo) >= 0 and max(hi) <= L, f"{key}.{blame}", f"{what} spans {span}, outside the periodic box "
          f"[0, {L:g}]^{d} (fluid.L); move it inside", value)


# --- sanity: memory and link lengths ------------------------------------------------------------

def _machine_memory():
    """This machine's physical memory in bytes (None where the system does not say)."""
    try:
        return os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def _points(scene, name):
    """How many points structure ``name`` has (a curve's or a surface's, or a network's boundary nodes;
    a surface from a file: 0, its size unknown until read)."""
    for c in scene.curves:
        if c.name == name:
            return c.points if c.boundary_of is None else _points(scene, c.boundary_of)
    for c in scene.surfaces:
        if c.name == name:
            other = c.boundary_of or c.copy_of
            return _points(scene, other) if other is not None else c.estimated_nodes() or 0
    return next(n.boundary_count() for n in scene.networks if n.name == name)


def memory_estimate(scene, ranks=1):
    """Bytes a run of ``scene`` needs on one machine running ``ranks`` of its ranks, by part.

    grid: 16 doubles per node of the N² grid on each rank that holds it (all, unless the layout is
    distributed or pencils); curves: 400 bytes per point on each rank; networks and surfaces: 4 kB per mesh node
    (2/√3 per h² of a disk's area, SURFACE_NODES_PER_H2 per h² of a surface's, BALL_NODES_PER_H3 per h³
    of a ball's volume), shared by the ranks; 2-D links paired "nearest": 48 bytes per pair of points
    searched, on each rank (3-D: a k-d tree, linear in the points); and 300 MB per rank for the
    interpreter and libraries.
    """
    parts = {"libraries": ranks * _RANK_BYTES}
    if scene.fluid is not None:
        holders = 1 if scene.fluid.layout in DISTRIBUTED else ranks
        parts["grid"] = holders * scene.fluid.N ** scene.fluid.dim * _GRID_NODE_BYTES
    parts["curves"] = ranks * sum(_points(scene, c.name) for c in scene.curves) * _CURVE_POINT_BYTES
    parts["networks"] = sum(n.estimated_nodes() for n in scene.networks) * _NETWORK_NODE_BYTES
    parts["surfaces"] = sum(_points(scene, c.name) for c in scene.surfaces) * _NETWORK_NODE_BYTES
    if scene.dim == 2:
        parts["links"] = ranks * sum(_points(scene, link.a) * _points(scene, link.b) for link in scene.links
                                     if link.pairing == "nearest") * _NEAREST_PAIR_BYTES
    return {k: float(v) for k, v in parts.items() if v}


def check_memory(scene, ranks=1):
    """Refuse a scene whose :func:`memory_estimate` exceeds MEMORY_FRACTION of this machine's memory."""
    total = _machine_memory()
    if total is None:
        return
    parts = memory_estimate(scene, ranks)
    need = sum(parts.values())
    if need > MEMORY_FRACTION * total:
        gb = 2.0 ** 30
        what = ", ".join(f"{k} {v / gb:,.1f}" for k, v in sorted(parts.items(), key=lambda kv: -kv[1])
                         if v >= 0.05 * gb)
        on = f" by {ranks} ranks" if ranks > 1 else ""
        raise ParameterError("scene", f"a run would need about {need / gb:,.1f} GB of memory{on} ({what} GB), more "
                             f"than {MEMORY_FRACTION:.0%} of this machine's {total / gb:.1f} GB; make it smaller "
                             "(fluid.N, points, boundary_points, h) or run it on more machines")


def check_link_lengths(i, spec, xa, xb, grid_spacing):
    """Refuse links[i] whose ends (points ``xa`` to ``xb``) start more than LINK_SPACINGS spacings apart.

    The spacing is the larger of the grid spacing and the two structures' point spacings along the
    linked points (in 3-D the mean distance from each linked point to its nearest neighbour among
    them): a zero-rest-length link longer than that pulls with k times its length from the
    first step, across several grid cells (usually a misplaced structure).  ``max_initial_length``
    in the [[links]] table allows longer links deliberately.
    """
    if len(xa) == 0:
        return
    longest = float(np.linalg.norm(xa - xb, axis=1).max())

    def spacing(x):
        if len(x) < 2:
            return 0.0
        if x.shape[1] == 2:  # a curve's points or a 2-D network's boundary nodes, in order around it
            return float(np.linalg.norm(np.roll(x, -1, axis=0) - x, axis=1).mean())
        from scipy.spatial import cKDTree

        x = np.unique(x, axis=0)  # 3-D: no order; each point's distance to its nearest other one
        return float(cKDTree(x).query(x, k=2)[0][:, 1].mean()) if len(x) > 1 else 0.0

    if spec.max_initial_length is not None:
        limit, how = spec.max_initial_length, "its max_initial_length"
    else:
        unit = max(grid_spacing or 0.0, spacing(xa), spacing(xb))
        limit, how = LINK_SPACINGS * unit, f"{LINK_SPACINGS} spacings ({LINK_SPACINGS} x {unit:.3g})"
    check(longest <= limit, f"links[{i}]", f"its ends ({spec.a} to {spec.b}) start up to {longest:.3g} apart, more "
          f"than {how}; move the structures together, or set max_initial_length = {math.ceil(longest * 1.01):g} in "
          "this [[links]] table to allow it")


# --- TOML -------------------------------------------------------------------------------------


def _key_lines(text):
    """(table path, key) → line number, for the error messages (a small scan of the TOML text)."""
    lines = {}
    table = ()
    counts = {}
    for number, raw in enumerate(text.splitlines(), start=1):
        line = raw.split("#", 1)[0].strip()
        header = re.match(r"^\[\[\s*([^\]]+?)\s*\]\]$", line) or re.match(r"^\[\s*([^\]]+?)\s*\]$", line)
        if header:
            path = tuple(p.strip().strip('"') for p in header.group(1).split("."))
            if line.startswith("[["):
                counts[path] = counts.get(path, -1) + 1
                path = path + (counts[path],)
            table = path
            lines.setdefault(table, number)
            continue
        m = re.match(r'^"?([A-Za-z0-9_\-]+)"?\s*=', line)
        if m:
            lines[table + (m.group(1),)] = number
    return lines


def _make(cls, data, where, lines, extra=None):
    if not isinstance(data, dict):
        raise ParameterError(".".join(map(str, where)), f"must be a table ({_at(lines.get(where, '?'))})", data)
    allowed = {f.name for f in fields(cls)} - set(extra or {})
    for key in data:
        if key not in allowed:
            line = lines.get(where + (key,), lines.get(where, "?"))
            raise ParameterError(".".join(map(str, where + (key,))), f"unknown key ({_at(line)}); allowed: "
                                 f"{', '.join(sorted(allowed))}")
    required = {f.name for f in fields(cls) if f.default is MISSING and f.default_factory is MISSING}
    required -= set(extra or {})
    missing = sorted(required - set(data))
    if missing:
        raise ParameterError(".".join(map(str, where + (missing[0],))), f"missing (table on line {lines.get(where, '?')})")
    try:
        return cls(**(extra or {}), **data)
    except ParameterError as exc:
        key = exc.name.split(".")[-1].split("[")[0]
        line = lines.get(where + (key,), lines.get(where, "?"))
        raise ParameterError(exc.name, f"{exc.allowed} ({_at(line)})", exc.value) from None


def _at(line):
    """Where a key was given: ``line N`` of the file, or the command line's ``--set KEY=VALUE``."""
    return line if isinstance(line, str) and line.startswith("--set") else f"line {line}"


def _override(data, key, text):
    """Set ``data[a][b]...`` for ``key`` = "a.b.c" (integers index [[arrays]]) to the TOML value ``text``;
    the bare word ``none`` removes the key (its default applies: ``time.rtol=none`` runs fixed steps)."""
    try:
        value = tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        value = text  # a bare word: a string
    *head, last = [int(p) if p.isdigit() else p for p in key.split(".")]
    node = data
    for part in head:
        try:
            node = node[part]
        except (KeyError, IndexError, TypeError):
            raise ParameterError("set", f"{key}: the scene has no {part!r} here", text) from None
    if not isinstance(node, dict) or (isinstance(last, int)):
        raise ParameterError("set", f"{key}: must name a key of a table", text)
    if value == "none":
        if last not in node:  # nothing to remove: a key of the table (its default applies anyway) or a typo
            keys = _table_keys(tuple(head))
            if keys is None:
                raise ParameterError("set", f"{key}: the scene has no {last!r} here", text)
            if last not in keys:
                raise ParameterError(key, f"unknown key (--set {key}={text}); allowed: {', '.join(sorted(keys))}")
        node.pop(last, None)
    else:
        node[last] = value


_TOP_KEYS = ("name", "fluid", "time", "curves", "surfaces", "networks", "links", "adhesions")


def _table_keys(head):
    """The keys a scene's table at ``head`` (("time",), ("curves", "membrane"), ...) may hold; None for a
    table of named tables ([curves]) or a value's table ({ gamma, k }), whose keys are the file's own."""
    if not head:
        return set(_TOP_KEYS)
    spec = {"fluid": FluidSpec, "time": TimeSpec}.get(head[0]) if len(head) == 1 else \
        {"curves": CurveSpec, "surfaces": SurfaceSpec, "networks": NetworkSpec, "adhesions": AdhesionSpec,
         "links": LinkSpec}.get(head[0]) \
        if len(head) == 2 else None
    return None if spec is None else {f.name for f in fields(spec)} - {"name"}  # a table's name is its key


def _read_text(path):
    """A scene file's text, read as UTF-8 (a byte-order mark allowed); a file that is not text is refused."""
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise ParameterError("scene", f"cannot read the file ({exc.strerror or exc})", str(path)) from None
    if b"\0" in raw:
        raise ParameterError("scene", f"{path} is not a text file (it holds NUL bytes at byte {raw.index(0)}); a "
                             "scene is a TOML text file")
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = raw.count(b"\n", 0, exc.start) + 1
        raise ParameterError("scene", f"{path} is not UTF-8 text (byte {raw[exc.start]:#04x} on line {line}); save "
                             "it as UTF-8") from None


def load_scene(path, overrides=()):
    """Read and validate a scene from a TOML file; every error names the key and its line.

    ``overrides``: ("links.0.k", "1251.25") pairs (a dotted key, integers indexing arrays of
    tables, and a TOML value) applied before validation, for parameter studies.
    """
    text = _read_text(Path(path))
    path = Path(path)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ParameterError("scene", f"not valid TOML: {exc}", str(path)) from None
    for key, value in overrides:
        _override(data, key, value)
    lines = _key_lines(text)
    for key, value in overrides:  # a value given on the command line is blamed on it, not on the file
        lines[tuple(int(p) if p.isdigit() else p for p in key.split("."))] = f"--set {key}={value}"
    allowed = set(_TOP_KEYS)
    for key in data:
        if key not in allowed:
            raise ParameterError(key, f"unknown key ({_at(lines.get((key,), lines.get((), '?')))}); allowed: "
                                 f"{', '.join(sorted(allowed))}")
    if "time" not in data:
        raise ParameterError("time", "missing: the scene needs a [time] table with t_end")
    for key, kind in (("curves", dict), ("surfaces", dict), ("networks", dict), ("links", list), ("adhesions", dict)):
        if key in data and not isinstance(data[key], kind):
            what = f"tables [{key}.NAME]" if kind is dict else "an array of tables [[links]]"
            raise ParameterError(key, f"must be {what} ({_at(lines.get((key,), '?'))})", data[key])
    curves = tuple(_make(CurveSpec, v, ("curves", k), lines, {"name": k}) for k, v in data.get("curves", {}).items())
    for v in data.get("surfaces", {}).values():  # a mesh file is found relative to the scene file
        if isinstance(v, dict) and isinstance(v.get("mesh"), str):
            v["mesh"] = str(path.parent / v["mesh"])
    surfaces = tuple(_make(SurfaceSpec, v, ("surfaces", k), lines, {"name": k})
                     for k, v in data.get("surfaces", {}).items())
    nets = tuple(_make(NetworkSpec, v, ("networks", k), lines, {"name": k})
                 for k, v in data.get("networks", {}).items())
    links = tuple(_make(LinkSpec, v, ("links", i), lines) for i, v in enumerate(data.get("links", [])))
    adhesions = tuple(_make(AdhesionSpec, v, ("adhesions", k), lines, {"name": k})
                      for k, v in data.get("adhesions", {}).items())
    fluid = _make(FluidSpec, data["fluid"], ("fluid",), lines) if "fluid" in data else None
    time_spec = _make(TimeSpec, data["time"], ("time",), lines)
    try:
        return Scene(name=str(data.get("name", path.stem)), time=time_spec, fluid=fluid, curves=curves,
                     surfaces=surfaces, networks=nets, links=links, adhesions=adhesions)
    except ParameterError as exc:
        m = re.match(r"links\[(\d+)\]\.?(\w*)", exc.name)
        where = ("links", int(m.group(1))) + ((m.group(2),) if m and m.group(2) else ()) if m else \
            tuple(exc.name.split("."))
        line = lines.get(where, lines.get(where[:2]))
        raise ParameterError(exc.name, exc.allowed if line is None else f"{exc.allowed} ({_at(line)})",
                             exc.value) from None


# --- building the solver ---------------------------------------------------------------------------

@dataclass
class Built:
    """What :func:`build` made: the system, the structures by name, and the scene."""

    scene: Scene
    system: object
    structures: dict
    links: list


def _link_points(struct):
    """(reference positions, point numbers) a link may join on ``struct``, on every rank (collective): a
    curve's points, a surface's nodes, a network's boundary nodes (in order around a 2-D one)."""
    if isinstance(struct, Curve):
        return struct.s, np.arange(struct.n)
    if isinstance(struct, Surface):
        x = struct.comm.bcast(struct.gather(struct.s))
        return x, np.arange(len(x))
    if struct.dim == 2:
        ids, x = struct.boundary_loop()
        return x, ids
    ids, x, _ = struct.boundary_surface()
    return x, ids


def _link_pairs(spec, a, b, comm):
    sa, ia = _link_points(a)
    sb, ib = _link_points(b)
    if spec.pairing == "index":
        check(len(ia) == len(ib), "links.pairing", f'"index" needs the same number of points ({len(ia)} != {len(ib)})')
        pa, pb, xb = ia, ib, sb
    else:  # each point of a to the nearest point of b
        if a.dim == 2:
            d2 = ((sa[:, None, :] - sb[None, :, :]) ** 2).sum(axis=2)
            nearest = np.argmin(d2, axis=1)
        else:  # a k-d tree: 10⁴ × 10⁴ points would be 800 MB of distances
            from scipy.spatial import cKDTree

            nearest = cKDTree(sb).query(sa)[1]
        pa, pb, xb = ia, ib[nearest], sb[nearest]
    xa = sa
    keep, weights = None, np.ones(len(pa))
    if spec.remove_sector > 0:
        c = a.center_ref
        theta = np.arctan2(sa[:, 1] - c[1], sa[:, 0] - c[0])
        if spec.cut_edge == "arc":
            check(isinstance(a, Curve), "links.cut_edge", '"arc" needs a curve as a (its points\' arcs)', spec.a)
            weights = 1.0 - arc_inside(theta, spec.remove_sector)
            keep = weights > 0
        else:
            keep = np.abs(theta) >= spec.remove_sector
    if spec.remove_cap is not None:
        keep = ~meshes.in_cap(sa, a.center_ref, spec.remove_cap["axis"], spec.remove_cap["half_angle"])
    if keep is not None:
        pa, pb, xa, xb, weights = pa[keep], pb[keep], xa[keep], xb[keep], weights[keep]
    return pa, pb, xa, xb, weights


def arc_inside(theta, half_angle):
    """The share of each point's arc of a closed curve inside the sector |θ| < half_angle: point i's arc runs
    from halfway to point i − 1 to halfway to point i + 1 (in angle about the centre; either orientation)."""
    gap = np.angle(np.exp(1j * (np.roll(theta, -1) - theta)))  # θ_{i+1} − θ_i, in (−π, π]
    lo, hi = theta - 0.5 * np.roll(gap, 1), theta + 0.5 * gap
    lo, hi = np.minimum(lo, hi), np.maximum(lo, hi)
    overlap = np.clip(np.minimum(hi, half_angle) - np.maximum(lo, -half_angle), 0.0, None)
    if half_angle > np.pi / 2:  # an arc across θ = ±π, seen from the other side's 2π turn
        overlap += np.clip(np.minimum(hi - 2 * np.pi, half_angle) - np.maximum(lo - 2 * np.pi, -half_angle), 0, None)
        overlap += np.clip(np.minimum(hi + 2 * np.pi, half_angle) - np.maximum(lo + 2 * np.pi, -half_angle), 0, None)
    return np.clip(overlap / (hi - lo), 0.0, 1.0)


def check_surface_spacing(key, surface, grid_spacing):
    """Refuse a surface moving with the fluid whose mean edge exceeds SURFACE_SPACING grid spacings: the
    fluid flows between its points, and the closed membrane leaks (docs/validation.md: the leak against
    the spacing).  A surface moving through the fluid with a drag (a cortex) is porous by design."""
    edge = surface.quality()["edge_mean"]
    check(edge <= SURFACE_SPACING * grid_spacing, key, f"its mean edge {edge:.3g} is {edge / grid_spacing:.2f} grid "
          f"spacings (fluid.L/fluid.N = {grid_spacing:.3g}), more than {SURFACE_SPACING:g}: the fluid would pass "
          "between its points; make h smaller or fluid.N smaller (about half a grid spacing is the rule)")


def _make_surface(c, structures, comm):
    """The Surface of table ``c``: a gmsh shape, a mesh file, a ball network's boundary or an earlier
    surface's mesh scaled (``copy_of``)."""
    if c.boundary_of is not None:
        ids, x, triangles = structures[c.boundary_of].boundary_surface()
        surface = Surface(meshes.surface_mesh(comm, triangles, x, f"the boundary of networks.{c.boundary_of}"))
        surface.center_ref = x.mean(axis=0)
    elif c.copy_of is not None:
        other = structures[c.copy_of]
        x, triangles = other.triangles()
        center = other.center_ref
        surface = Surface(meshes.surface_mesh(comm, triangles, center + c.scale * (x - center), f"surfaces.{c.name}"))
        surface.center_ref = center.copy()
    else:
        center = None if c.center is None else tuple(c.center)
        if c.shape == "sphere":
            msh = meshes.sphere_surface(comm, R=c.radius, center=center, h=c.h)
        elif c.shape == "ellipsoid":
            msh = meshes.ellipsoid_surface(comm, semi_axes=tuple(c.semi_axes), center=center, h=c.h)
        elif c.shape == "capsule":
            msh = meshes.capsule_surface(comm, length=c.length, radius=c.radius, center=center, h=c.h)
        else:
            msh = meshes.load_surface(comm, c.mesh)
        surface = Surface(msh)
        surface.center_ref = np.asarray(center, dtype=float) if center is not None else \
            comm.bcast(surface.gather(surface.s)).mean(axis=0)
    surface.name = c.name
    return surface


def build(scene, comm=MPI.COMM_WORLD, fft="auto"):
    """Create the structures, forces, fluid and system a scene lists, and nothing else (collective)."""

    if comm.size > 1:  # the ranks on this machine share its memory
        local = comm.Split_type(MPI.COMM_TYPE_SHARED)
        ranks = local.size
        local.Free()
        check_memory(scene, ranks)
    structures, bodies, forces = {}, [], []
    clock = Clock()
    for n in scene.networks:
        if n.shape == "disk":
            msh = meshes.cell(comm, R=n.radius, center=tuple(n.center), boundary_points=n.boundary_points, h=n.h)
        elif n.shape == "ball":
            msh = meshes.ball(comm, R=n.radius, center=tuple(n.center), h=n.h)
        else:
            msh = meshes.capsule(comm, length=n.length, width=n.width, center=tuple(n.center), h=n.h,
                                 symmetric=n.mesh_symmetry == "mirror")
        net = Network(msh)
        net.name = n.name
        net.center_ref = np.asarray(n.center, dtype=float)
        structures[n.name] = net
    for c in scene.curves:  # the curves' bodies first, then the networks' (the order of the grid's points)
        if c.boundary_of is None:
            curve = Curve.circle(c.center, c.radius, c.points, comm=comm, name=c.name)
            curve.center_ref = np.asarray(c.center, dtype=float)
        else:
            _, x = structures[c.boundary_of].boundary_loop()
            curve = Curve(x, comm=comm, name=c.name)
            curve.center_ref = x.mean(axis=0)
            curve.theta = np.arctan2(x[:, 1] - curve.center_ref[1], x[:, 0] - curve.center_ref[0])
        structures[c.name] = curve
        bodies.append(Body(curve, c.drag, c.name))
        if c.tension is not None:
            forces.append(CurveTension(curve, c.tension["gamma"], c.tension["k"]))
    grid_spacing = scene.fluid.L / scene.fluid.N if scene.fluid is not None else None
    for c in scene.surfaces:  # then the surfaces' bodies
        surface = _make_surface(c, structures, comm)
        if grid_spacing is not None and c.drag is None:  # a membrane; a cortex with a drag is porous anyway
            check_surface_spacing(f"surfaces.{c.name}", surface, grid_spacing)
            if c.shape in (None, "file"):
                x = surface.s_local
                lo = x.min(axis=0) if len(x) else np.full(3, np.inf)
                hi = x.max(axis=0) if len(x) else np.full(3, -np.inf)
                comm.Allreduce(MPI.IN_PLACE, lo, op=MPI.MIN)
                comm.Allreduce(MPI.IN_PLACE, hi, op=MPI.MAX)
                check_in_box(f"surfaces.{c.name}", lo, hi, scene.fluid.L, 3, "it", c.mesh or c.boundary_of or c.copy_of,
                             "mesh" if c.mesh else "boundary_of" if c.boundary_of else "copy_of")
        structures[c.name] = surface
        bodies.append(Body(surface, c.drag, c.name))
        keep = None if c.ablate is None else \
            ~surface.cells_in_cap(surface.center_ref, c.ablate["axis"], c.ablate["half_angle"])
        if c.tension is not None:
            forces.append(SurfaceForce(surface, surface_tension(c.tension), cells=keep))
        if c.elasticity is not None:
            moduli = {k: v for k, v in c.elasticity.items() if k != "model"}
            forces.append(SurfaceForce(surface, get_surface_material(c.elasticity["model"], **moduli), cells=keep))
    for n in scene.networks:
        net = structures[n.name]
        bodies.append(Body(net, n.drag, n.name))
        forces.append(elastic_force(n.model, net, n.mu_E, n.lambda_E))
        if n.active is not None:
            forces.append(ActiveContraction(net, n.active["A"], n.active["wavelength"], n.active["period"], clock))
    links = []
    for i, spec in enumerate(scene.links):
        a, b = structures[spec.a], structures[spec.b]
        pa, pb, xa, xb, weights = _link_pairs(spec, a, b, comm)
        check_link_lengths(i, spec, xa, xb, grid_spacing)
        link = Links(a, pa, b, pb, spec.k, weights=None if np.all(weights == 1) else weights)
        links.append(link)
        forces.append(link)
    exact = []
    for spec in scene.adhesions:
        adhesions = Adhesions(structures[spec.network], spec.k, spec.A, spec.epsilon, spec.wavelength, spec.period,
                              clock, frame=spec.frame, update=spec.update, name=spec.name)
        structures[spec.name] = adhesions
        exact.append(adhesions)
        forces.append(adhesions)
    fluid = None
    if scene.fluid is not None:
        f = scene.fluid
        fluid = FluidCoupling.build(f.N, mu=f.mu, L=f.L, dim=f.dim, kernel=f.kernel, comm=comm, fft=fft, layout=f.layout)
        if f.shear_speed:
            fluid.body_force = fluid.shear_force(f.shear_speed)
    system = ImmersedSystem(bodies, forces, fluid, comm=comm, exact=exact, clock=clock)
    return Built(scene, system, structures, links)


def _toml_value(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + " }"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return repr(float(v)) if isinstance(v, float) else str(v)


def dump_scene(scene):
    """The scene as TOML text that :func:`load_scene` reads back to an equal scene."""
    def table(obj, skip=("name",)):
        return [f"{f.name} = {_toml_value(getattr(obj, f.name))}" for f in fields(obj)
                if f.name not in skip and getattr(obj, f.name) is not None]

    out = [f"name = {_toml_value(scene.name)}", ""]
    if scene.fluid is not None:
        out += ["[fluid]", *table(scene.fluid, ()), ""]
    for c in scene.curves:
        out += [f"[curves.{c.name}]", *table(c), ""]
    for c in scene.surfaces:
        out += [f"[surfaces.{c.name}]", *table(c), ""]
    for n in scene.networks:
        out += [f"[networks.{n.name}]", *table(n), ""]
    for link in scene.links:
        out += ["[[links]]", *table(link, ()), ""]
    for a in scene.adhesions:
        out += [f"[adhesions.{a.name}]", *table(a), ""]
    out += ["[time]", *table(scene.time, ())]
    return "\n".join(out) + "\n"


def overlaps(scene):
    """Warnings, one line each, for pairs of networks whose regions overlap or touch (two cells placed
    over one another: their forces would not know it, and the fluid would see one lump).  A disk is
    a circle, a capsule the set of points within width/2 of its axis segment, a ball a ball."""
    def region(net):  # (segment end a, end b, radius)
        c = np.asarray(net.center, dtype=float)
        if net.shape == "capsule":
            half = np.array([0.5 * (net.length - net.width), 0.0])
            return c - half, c + half, 0.5 * net.width
        return c, c, net.radius

    def distance(p, q, r, s):  # between segments pq and rs (2-D)
        def to_segment(x, a, b):
            ab = b - a
            u = 0.0 if not ab.any() else float(np.clip(np.dot(x - a, ab) / np.dot(ab, ab), 0.0, 1.0))
            return float(np.linalg.norm(x - (a + u * ab)))

        d1, d2 = q - p, s - r
        den = d1[0] * d2[1] - d1[1] * d2[0]
        if den:  # crossing segments
            u = ((r - p)[0] * d2[1] - (r - p)[1] * d2[0]) / den
            v = ((r - p)[0] * d1[1] - (r - p)[1] * d1[0]) / den
            if 0 <= u <= 1 and 0 <= v <= 1:
                return 0.0
        return min(to_segment(p, r, s), to_segment(q, r, s), to_segment(r, p, q), to_segment(s, p, q))

    lines, nets = [], list(scene.networks)
    for i, a in enumerate(nets):
        for b in nets[i + 1:]:
            if a.dim == 3:  # two balls
                gap = math.dist(a.center, b.center) - a.radius - b.radius
            else:
                (p, q, ra), (r, s_, rb) = region(a), region(b)
                gap = distance(p, q, r, s_) - ra - rb
            if gap <= 0:
                lines.append(f"warning: networks {a.name} and {b.name} overlap"
                             + (f" by {-gap:.3g}" if gap < 0 else " (they touch)")
                             + ": each is meshed and moved as if the other were not there")
    return lines


def describe(built):
    """One line per thing the solver built: what a run of this scene contains."""
    system = built.system
    lines = []
    for b in system.bodies:
        s = b.structure
        kind = "surface" if isinstance(s, Surface) else "network" if isinstance(s, Network) else "curve"
        size = s.n_global if kind != "curve" else s.n
        motion = "moves with the fluid" if b.drag is None else f"drag {b.drag:g}"
        shape = ""
        if kind == "surface":
            area, volume = s.area(), s.enclosed_volume()
            shape = f" (mean edge {s.quality()['edge_mean']:.3g}), area {area:.4g}, enclosing {volume:.4g}"
        lines.append(f"{kind} {b.name}: {size} points{shape}, {motion}")
    for e in system.exact:
        lines.append(f"adhesion points {e.name}: one under each node of {e.network.name}, k = {e.k:g}, "
                     f"{e.update} update, wave in the {e.frame} frame")
    for term in system.forces:
        what = type(term).__name__
        if term.acts_on is None and hasattr(term, "a"):
            part = int(np.sum(term.weights < 1))
            lines.append(f"force {what}: {term.n_links} links joining {term.a.name} to {term.b.name}, k = {term.k:g}"
                         + (f" ({part} partly cut: {', '.join(f'{w:.3g}' for w in term.weights[term.weights < 1])} of k)"
                            if part else ""))
        elif term.acts_on is None:
            lines.append(f"force {what}: {term.n_links} links")
        elif isinstance(term, SurfaceForce):
            on = term.acts_on
            ablated = 0 if term.cells is None else on.comm.allreduce(int(np.sum(~term.cells[: len(on.cells)])))
            lines.append(f"force {what} on {on.name}: {term.material.name} "
                         f"{', '.join(f'{k} = {v:g}' for k, v in term.material.parameters.items())}, {term.force_path} "
                         "path" + (f", none on {ablated} ablated triangles" if ablated else ""))
        else:
            lines.append(f"force {what} on {term.acts_on.name}")
    if system.fluid is None:
        lines.append("no fluid: no grid, no Stokes solver")
    else:
        g = system.fluid.grid
        lines.append(f"fluid: {g.N}^{g.dim} periodic grid, L = {g.L:g}, mu = {system.fluid.stokes.mu:g}, "
                     f"kernel {system.fluid.transfer.kernel.name}, FFT {system.fluid.stokes.backend}, {system.fluid.layout} grid")
        if built.scene.fluid.shear_speed:
            lines.append(f"background shear flow u = {built.scene.fluid.shear_speed:g} sin(2 pi y/L) x")
    return lines
