r"""Synthetic side-view photographs of a bubble train in a square capillary.

A :class:`CapillaryTrain` describes what the camera sees, independently of where it
comes from: per bubble its centroid position along the axis, its lower and upper ends
(films or free poles), R0 and the outline of its cross-section in the plane of the
image (the section through the axis, normal to the viewing direction). Two sources:

* :func:`train_from_theory`: the Bo → 0 closed form of the paper, per bubble. Bubble n
  (n = 1 at the bottom) carries the mean force f(n) of the paper's force calculation
  (section "Force calculation", :func:`mwsim.theory.capillary.experiment_forces`) on
  both neighbour contacts, its length is L_B/2R0 = axial_length(f(n), W_C/2R0)
  (eq. XBF4) and its wall force f_C from eq. XCf3 (``wall_force``). The end bubbles of a
  train have a free outer pole: five contacts, the inner one carrying the real contact
  force F_B (2 f(1) at the bottom, F_B(N) at the top), f_C solved so that the walls stay
  at W_C/2 (MW law, eq. interactionlaw, via ``morse_witten.displacements``), the free
  pole at r = 1 − Σ G f (``morse_witten.free_surface``).
* :func:`train_from_engine`: a relaxed engine result, when ``mwsim.engine`` provides
  one (positions, axial lengths, contact forces).

Outlines: r(n) = 1 − Σ_j G(θ(n, n_j)) f_j away from contacts, the flat contact plane
at distance 1 + x_i inside each contact disk of half-angle √(f_i/2π), and never beyond
any wall or film plane.

:func:`render_image` draws the picture: bright screen, glass walls with dark edges,
bubbles bright inside with a dark band along their outline (total reflection at the
gas-liquid interface makes borders look black, paper ref. VanDerNet_Blondel_2006), the
three bright spots of each film (the central one on the film plane), a lighting
gradient, Gaussian blur and noise. All lengths in mm unless named ``_px``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, asdict

import numpy as np

from mwsim.errors import InputError

#: θ samples of each outline (θ from the +axis direction towards +transverse)
N_THETA = 1441
_DIRS = {"top": (0.0, 0.0, 1.0), "bottom": (0.0, 0.0, -1.0), "+y": (0.0, 1.0, 0.0),
         "-y": (0.0, -1.0, 0.0), "+x": (1.0, 0.0, 0.0), "-x": (-1.0, 0.0, 0.0)}


@dataclass
class CapillaryTrain:
    """What the camera sees of a train (lengths in mm; index 0 = bubble n = 1, the bottom).

    ``theta`` (N_THETA,) is the polar angle in the image plane from the +axis (up the
    train) direction towards +transverse; ``outline_mm`` (N, N_THETA) the distance of
    each bubble's outline from its centroid. ``lower_mm``/``upper_mm`` are the ends of
    each bubble along the axis, ``lower_kind``/``upper_kind`` "film" or "pole".
    ``f`` is f(n) of the force calculation, ``f_C`` the wall force, both in γR0.
    """

    width_mm: float
    radius_mm: np.ndarray
    centres_mm: np.ndarray
    lower_mm: np.ndarray
    upper_mm: np.ndarray
    lower_kind: list
    upper_kind: list
    theta: np.ndarray
    outline_mm: np.ndarray
    f: np.ndarray
    f_C: np.ndarray
    tilt_deg: float
    bond: float
    source: str = "theory"

    @property
    def count(self) -> int:
        """Number of bubbles in the train."""
        return int(self.centres_mm.size)

    @property
    def lengths_mm(self) -> np.ndarray:
        """L_B per bubble: film to film (end bubbles: free pole to film), mm."""
        return self.upper_mm - self.lower_mm

    @property
    def films_mm(self) -> np.ndarray:
        """Axial positions of the films (borders between bubbles n and n+1), mm."""
        return self.upper_mm[:-1].copy()

    def outline(self, b: int, theta) -> np.ndarray:
        """Outline radius (mm) of bubble b at angles theta (periodic interpolation)."""
        t = np.mod(theta, 2 * math.pi)
        return np.interp(t, self.theta, self.outline_mm[b], period=2 * math.pi)


@dataclass
class FilmOptics:
    """How films and outlines look (lengths in mm, levels relative to the bright screen = 1).

    ``band_mm``: width of the dark band inside each bubble's outline; ``spot_width_mm``:
    σ of each bright spot; ``spot_spacing_mm``: distance of the side spots from the
    central one; ``spot_asymmetry``: relative difference of the two side spacings;
    ``central_contrast``/``side_contrast``: spot amplitudes; ``spot_height_mm``: σ of the
    spots across the axis (default W_C/8).
    """

    band_mm: float = 0.08
    spot_width_mm: float = 0.012
    spot_spacing_mm: float = 0.045
    spot_asymmetry: float = 0.0
    central_contrast: float = 0.55
    side_contrast: float = 0.45
    spot_height_mm: float | None = None
    dark_level: float = 0.12
    interior_level: float = 0.85
    liquid_level: float = 0.93
    glass_level: float = 0.8
    wall_thickness_mm: float = 0.12
    wall_line_mm: float = 0.02

    def check(self):
        """Raise :class:`~mwsim.errors.InputError` naming the first field out of range."""
        for name in ("band_mm", "spot_width_mm", "spot_spacing_mm", "wall_thickness_mm",
                     "wall_line_mm"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise InputError(f"film optics {name} must be > 0 (mm), got {v!r}")
        for name in ("central_contrast", "side_contrast", "dark_level", "interior_level",
                     "liquid_level", "glass_level"):
            v = getattr(self, name)
            if not (np.isfinite(v) and 0 <= v <= 1):
                raise InputError(f"film optics {name} must lie in [0, 1], got {v!r}")
        if not (0 <= self.spot_asymmetry < 0.5):
            raise InputError(f"film optics spot_asymmetry must lie in [0, 0.5), got "
                             f"{self.spot_asymmetry!r}")


@dataclass
class Camera:
    """Image geometry and degradations.

    ``pixel_size`` mm/px; ``axis_deg`` the capillary direction in the image (degrees
    counter-clockwise from the image x axis); ``bottom`` the image end holding bubble 1;
    ``noise`` σ of additive Gaussian noise (screen = 1); ``blur_px`` σ of a Gaussian blur;
    ``gradient`` the relative lighting change across the image (linear ramp along
    ``gradient_deg``); ``view_mm`` (start, stop) along the axis to show (default: the
    whole train with ``margin_mm`` around it); ``bits`` 8 or 16; ``supersample`` per axis.
    """

    pixel_size: float = 0.01
    axis_deg: float = 0.0
    bottom: str = "left"
    noise: float = 0.0
    blur_px: float = 0.7
    gradient: float = 0.0
    gradient_deg: float = 30.0
    view_mm: tuple | None = None
    margin_mm: float = 0.4
    bits: int = 8
    supersample: int = 2
    seed: int | None = 0

    def check(self):
        """Raise :class:`~mwsim.errors.InputError` naming the first field out of range."""
        if not (np.isfinite(self.pixel_size) and self.pixel_size > 0):
            raise InputError(f"--pixel-size must be > 0 (mm per pixel), got {self.pixel_size!r}")
        for name in ("noise", "blur_px", "gradient", "margin_mm"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise InputError(f"{name} must be ≥ 0, got {v!r}")
        if self.gradient >= 1.0:
            raise InputError(f"gradient must be < 1 (relative lighting change), got {self.gradient!r}")
        if self.bits not in (8, 16):
            raise InputError(f"bits must be 8 or 16, got {self.bits!r}")
        if self.supersample not in (1, 2, 3, 4):
            raise InputError(f"supersample must be 1..4, got {self.supersample!r}")


# ---------------------------------------------------------------------------
# trains
# ---------------------------------------------------------------------------

def _wall_force_five(f_inner: float, inner: str, confinement: float) -> float:
    """f_C of an end bubble: four walls at x_C = c − 1, one neighbour with force f_inner
    on side ``inner`` ("top"/"bottom"), a free outer pole (MW law, eq. interactionlaw)."""
    from scipy.optimize import brentq
    from mwsim.models.morse_witten import F_TURN, displacements
    normals = np.array([_DIRS[inner], _DIRS["+y"], _DIRS["-y"], _DIRS["+x"], _DIRS["-x"]])
    x_C = confinement - 1.0

    def gap(fc):
        return displacements(normals, np.array([f_inner, fc, fc, fc, fc]))[1] - x_C

    if gap(0.0) <= 0.0:     # the free surface does not reach the walls
        return 0.0
    hi = F_TURN * (1 - 1e-9)
    if gap(hi) > 0.0:
        from mwsim.errors import ModelValidityError
        raise ModelValidityError(f"end bubble: no wall force keeps the walls at W_C/2R0 = "
                                 f"{confinement:g} (Morse-Witten law has no solution)")
    return float(brentq(gap, 0.0, hi, xtol=1e-15, rtol=1e-14))


def bubble_outline(forces: dict, plane_mm: dict, R0: float, theta: np.ndarray) -> np.ndarray:
    """Outline radius (mm) at angles theta of a bubble with contact forces ``forces``
    (direction name → f, γR0) and contact planes ``plane_mm`` (name → distance, mm).

    Free surface r = R0 [1 − Σ G f] (``morse_witten.free_surface``), replaced by the flat
    plane inside each contact disk (half-angle √(f/2π)), clipped to every plane.
    """
    from mwsim.models.morse_witten import free_surface
    names = [k for k, v in forces.items() if v > 0.0]
    dirs = np.stack([np.zeros_like(theta), np.sin(theta), np.cos(theta)], axis=1)
    if names:
        normals = np.array([_DIRS[k] for k in names])
        fvals = np.array([forces[k] for k in names])
        r = R0 * free_surface(normals, fvals, dirs)
    else:
        r = np.full(theta.shape, R0)
    for k, dist in plane_mm.items():
        n = np.array(_DIRS[k])
        cosang = dirs @ n
        f = forces.get(k, 0.0)
        with np.errstate(divide="ignore"):
            plane_r = np.where(cosang > 1e-12, dist / np.maximum(cosang, 1e-12), np.inf)
        if f > 0.0:
            inside = cosang >= math.cos(math.sqrt(f / (2.0 * math.pi)))
            r = np.where(inside, plane_r, r)
        r = np.minimum(r, plane_r)
    return r


def train_from_theory(count: int, confinement: float, tilt_deg: float, bond: float,
                      R0_mm: float = 0.5, ends: str = "poles") -> CapillaryTrain:
    """A train of ``count`` equal bubbles from the Bo → 0 closed form (see module doc), in mm.

    Parameters
    ----------
    count : int
        Number of bubbles (≥ 2 with free end poles, ≥ 1 with ``ends="films"``).
    confinement : float
        W_C/2R0.
    tilt_deg : float
        β in degrees, 0 horizontal, 90 vertical.
    bond : float
        Bo = Δρ g R0²/γ.
    R0_mm : float
        Bubble radius, mm (default 0.5).
    ends : {"poles", "films"}
        "poles": the end bubbles have a free outer pole (a whole train);
        "films": every bubble is drawn as an interior bubble (a section of a longer
        train: crop it with ``Camera.view_mm``).
    """
    from mwsim.theory.capillary import axial_length, experiment_forces, wall_force
    if int(count) != count or count < 1:
        raise InputError(f"count must be an integer ≥ 1, got {count!r}")
    count = int(count)
    if ends not in ("poles", "films"):
        raise InputError(f"ends must be 'poles' or 'films', got {ends!r}")
    if ends == "poles" and count < 2:
        raise InputError("count must be ≥ 2 for a train with free end poles")
    if not (np.isfinite(R0_mm) and R0_mm > 0):
        raise InputError(f"R0_mm must be > 0, got {R0_mm!r}")
    c = float(confinement)
    W = 2.0 * R0_mm * c
    n = np.arange(1, count + 1)
    ef = experiment_forces(n, tilt_deg, bond)
    f = np.atleast_1d(np.asarray(ef.f, dtype=np.float64))
    f_top = np.atleast_1d(np.asarray(ef.f_top, dtype=np.float64))
    f_bot = np.atleast_1d(np.asarray(ef.f_bottom, dtype=np.float64))
    theta = np.linspace(0.0, 2 * math.pi, N_THETA)
    half_lo = np.empty(count)     # centroid → lower end, mm
    half_hi = np.empty(count)
    lower_kind, upper_kind = [], []
    outlines = np.empty((count, N_THETA))
    f_C = np.empty(count)
    walls = {"+y": W / 2, "-y": W / 2}
    for b in range(count):
        pole_lo = ends == "poles" and b == 0
        pole_hi = ends == "poles" and b == count - 1
        if not (pole_lo or pole_hi):
            L = 2.0 * R0_mm * float(axial_length(f[b], c))
            fc = float(wall_force(f[b], c))
            forces = {"top": f[b], "bottom": f[b], "+y": fc, "-y": fc, "+x": fc, "-x": fc}
            half_lo[b] = half_hi[b] = L / 2.0
            planes = dict(walls, top=L / 2.0, bottom=L / 2.0)
            lower_kind.append("film")
            upper_kind.append("film")
        else:
            from mwsim.models.morse_witten import displacements, free_surface
            inner = "top" if pole_lo else "bottom"
            outer = "bottom" if pole_lo else "top"
            f_in = f_top[b] if pole_lo else f_bot[b]
            fc = _wall_force_five(f_in, inner, c)
            forces = {inner: f_in, "+y": fc, "-y": fc, "+x": fc, "-x": fc}
            normals = np.array([_DIRS[k] for k in forces])
            fv = np.array(list(forces.values()))
            x_in = float(displacements(normals, fv)[0])
            r_pole = float(free_surface(normals, fv, np.array([_DIRS[outer]]))[0])
            d_in, d_out = R0_mm * (1.0 + x_in), R0_mm * r_pole
            planes = dict(walls, **{inner: d_in})
            if pole_lo:
                half_lo[b], half_hi[b] = d_out, d_in
                lower_kind.append("pole")
                upper_kind.append("film")
            else:
                half_lo[b], half_hi[b] = d_in, d_out
                lower_kind.append("film")
                upper_kind.append("pole")
        f_C[b] = fc
        outlines[b] = bubble_outline(forces, planes, R0_mm, theta)
    # stack the bubbles: bubble 1's lower end at 0
    centres = np.empty(count)
    pos = 0.0
    for b in range(count):
        centres[b] = pos + half_lo[b]
        pos = centres[b] + half_hi[b]
    return CapillaryTrain(width_mm=W, radius_mm=np.full(count, float(R0_mm)), centres_mm=centres,
                          lower_mm=centres - half_lo, upper_mm=centres + half_hi,
                          lower_kind=lower_kind, upper_kind=upper_kind, theta=theta,
                          outline_mm=outlines, f=f, f_C=f_C, tilt_deg=float(tilt_deg),
                          bond=float(bond), source="theory (Bo → 0 closed form per bubble)")


def _outline_general(normals, f, planes, R0: float, axis_vec, trans_vec, theta) -> np.ndarray:
    """Outline radius (mm) in the plane spanned by ``axis_vec`` (θ = 0) and ``trans_vec``
    (θ = π/2) of a bubble with loaded contacts (unit ``normals``, forces ``f`` in γR,
    plane distances ``planes`` in mm): free surface, flat inside each contact disk of
    half-angle √(f/2π), clipped to every contact plane."""
    from mwsim.models.morse_witten import free_surface
    dirs = np.cos(theta)[:, None] * axis_vec[None, :] + np.sin(theta)[:, None] * trans_vec[None, :]
    if len(f):
        r = R0 * free_surface(normals, f, dirs)
    else:
        r = np.full(theta.shape, R0)
    for n, fi, dist in zip(normals, f, planes):
        cosang = dirs @ n
        plane_r = np.where(cosang > 1e-12, dist / np.maximum(cosang, 1e-12), np.inf)
        inside = cosang >= math.cos(math.sqrt(fi / (2.0 * math.pi)))
        r = np.where(inside, plane_r, r)
        r = np.minimum(r, plane_r)
    return r


def train_from_engine(result, R0_mm: float = 0.5, transverse_axis: int | None = None
                      ) -> CapillaryTrain:
    """A train from a relaxed engine result (``mwsim.engine.relax.relax`` of a
    ``scenes.builders.capillary_train`` scene).

    Per bubble (ordered along ``scene.axis``): its centroid, its contacts (direction,
    force f = F/R_b, plane at R_b(1 + x)), the ends along the axis (the plane of the
    contact nearest each end within 45°, else the free pole r = 1 − Σ G f, as
    ``engine.relax.axial_lengths``), the outline in the image plane and f(n) = the mean of
    its two axial contact forces (the paper's F(n) = [F_B(n) + F_B(n+1)]/2, a missing
    contact counting 0). The image plane holds the axis and ``transverse_axis`` (default:
    the other axis with the largest gravity component: the camera tilts with the
    capillary and looks across the plane of tilt). Lengths are scaled so that the scene's
    R0 is ``R0_mm``. An end cap wall is not drawn: the top bubble's flat face shows as
    its upper end.
    """
    scene = getattr(result, "scene", None)
    if scene is None or getattr(scene, "axis", None) is None:
        raise InputError("train_from_engine needs a RelaxResult whose scene has an axis "
                         "(a capillary_train scene)")
    if not getattr(result, "converged", True):
        import warnings as _w
        _w.warn(f"train_from_engine: the relaxation did not converge ({result.reason})",
                UserWarning, stacklevel=2)
    conf = scene.meta.get("confinement") if scene.meta else None
    if conf is None:
        raise InputError("train_from_engine: the scene does not record its confinement "
                         "(build it with mwsim.scenes.builders.capillary_train)")
    ax = int(scene.axis)
    if transverse_axis is None:
        g = np.abs(np.asarray(scene.gravity, dtype=np.float64))
        g[ax] = -1.0
        transverse_axis = int(np.argmax(g)) if g.max() > 1e-12 else (ax + 1) % 3
    axis_vec = np.eye(3)[ax]
    trans_vec = np.eye(3)[int(transverse_axis)]
    scale = float(R0_mm) / float(scene.r0)
    pos = np.asarray(result.positions, dtype=np.float64)
    order = np.argsort(pos[:, ax])
    ct = result.contacts
    theta = np.linspace(0.0, 2 * math.pi, N_THETA)
    count = order.size
    centres = np.empty(count)
    lower = np.empty(count)
    upper = np.empty(count)
    lower_kind, upper_kind = [], []
    outlines = np.empty((count, N_THETA))
    f_n = np.empty(count)
    f_C = np.empty(count)
    radii = np.empty(count)
    cos45 = math.cos(math.radians(45.0))
    from mwsim.models.morse_witten import free_surface
    for k, b in enumerate(order):
        R = float(result.radii[b])
        normals, f, planes, is_pair = [], [], [], []
        for i in ct.of_bubble(int(b)):
            side_a = ct.a[i] == b
            n = ct.normal[i] if side_a else -ct.normal[i]
            x = ct.x_a[i] if side_a else ct.x_b[i]
            normals.append(n)
            f.append(ct.force[i] / R)
            planes.append(R * (1.0 + x) * scale)
            is_pair.append(ct.b[i] >= 0)
        normals = np.array(normals).reshape(-1, 3)
        f = np.array(f)
        planes = np.array(planes)
        ends, kinds, axial_f = [], [], []
        for sgn in (-1.0, 1.0):
            proj = sgn * (normals @ axis_vec) if len(f) else np.zeros(0)
            cand = np.flatnonzero(proj > cos45)
            if cand.size:
                i = cand[np.argmax(proj[cand])]
                ends.append(planes[i] / proj[i])
                kinds.append("film" if is_pair[i] else "wall")
                axial_f.append(f[i])
            else:
                r = free_surface(normals, f, sgn * axis_vec[None, :])[0] if len(f) else 1.0
                ends.append(R * scale * float(r))
                kinds.append("pole")
                axial_f.append(0.0)
        centres[k] = pos[b, ax] * scale
        lower[k], upper[k] = centres[k] - ends[0], centres[k] + ends[1]
        lower_kind.append(kinds[0])
        upper_kind.append(kinds[1])
        f_n[k] = 0.5 * (axial_f[0] + axial_f[1])
        lateral = [fi for fi, n in zip(f, normals) if abs(n @ axis_vec) < cos45]
        f_C[k] = float(np.mean(lateral)) if lateral else 0.0
        radii[k] = R * scale
        outlines[k] = _outline_general(normals, f, planes, R * scale, axis_vec, trans_vec, theta)
    shift = lower[0]
    meta = scene.meta or {}
    return CapillaryTrain(width_mm=2.0 * float(conf) * float(scene.r0) * scale, radius_mm=radii,
                          centres_mm=centres - shift, lower_mm=lower - shift,
                          upper_mm=upper - shift, lower_kind=lower_kind, upper_kind=upper_kind,
                          theta=theta, outline_mm=outlines, f=f_n, f_C=f_C,
                          tilt_deg=float(meta.get("tilt_deg", float("nan"))),
                          bond=float(getattr(scene, "bond", meta.get("bond", 0.0))),
                          source=f"engine ({result.model}, {result.method}, "
                                 f"residual {result.residual:.2g})")


# ---------------------------------------------------------------------------
# drawing
# ---------------------------------------------------------------------------

@dataclass
class RenderedImage:
    """A synthetic photograph and its ground truth.

    ``image`` float64 in [0, 1] (rows, columns); ``pixels`` the quantised integers;
    ``film_px`` (row, col) of each film's central point; ``axis_origin_px`` (row, col)
    of the axial coordinate 0 (bubble 1's lower end) on the centre line;
    ``direction_deg`` the direction of increasing axial coordinate in the image.
    """

    image: np.ndarray
    pixels: np.ndarray
    train: CapillaryTrain
    optics: FilmOptics
    camera: Camera
    film_px: np.ndarray
    axis_origin_px: np.ndarray
    direction_deg: float
    visible: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    cut: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))

    def to_image_px(self, axial_mm) -> np.ndarray:
        """(row, col) of centre-line points at axial positions (mm)."""
        t = math.radians(self.direction_deg)
        s = np.asarray(axial_mm, dtype=np.float64) / self.camera.pixel_size
        return np.stack([self.axis_origin_px[0] - s * math.sin(t),
                         self.axis_origin_px[1] + s * math.cos(t)], axis=-1)

    def truth(self, gamma: float | None = None, density: float | None = None) -> dict:
        """Ground truth as a JSON-ready dict (units in the keys' ``units`` entry)."""
        tr = self.train
        p = self.camera.pixel_size
        bubbles = []
        for b in range(tr.count):
            bubbles.append({
                "n": b + 1, "L_B_mm": float(tr.lengths_mm[b]), "L_B_px": float(tr.lengths_mm[b] / p),
                "lower_mm": float(tr.lower_mm[b]), "upper_mm": float(tr.upper_mm[b]),
                "lower_kind": tr.lower_kind[b], "upper_kind": tr.upper_kind[b],
                "R0_mm": float(tr.radius_mm[b]),
                "L_B_over_2R0": float(tr.lengths_mm[b] / (2 * tr.radius_mm[b])),
                "f": float(tr.f[b]), "f_C": float(tr.f_C[b]),
                "visible": bool(self.visible[b]) if self.visible.size else True,
                "cut_by_edge": bool(self.cut[b]) if self.cut.size else False})
        films = [{"between": [b + 1, b + 2], "axial_mm": float(tr.films_mm[b]),
                  "row_px": float(self.film_px[b, 0]), "col_px": float(self.film_px[b, 1])}
                 for b in range(tr.count - 1)]
        out = {"source": tr.source, "width_mm": tr.width_mm, "tilt_deg": tr.tilt_deg,
               "bond": tr.bond, "confinement": float(tr.width_mm / (2 * tr.radius_mm[0])),
               "pixel_size_mm": p, "axis_deg": self.camera.axis_deg,
               "bottom": self.camera.bottom, "direction_deg": self.direction_deg,
               "axis_origin_px": [float(v) for v in self.axis_origin_px],
               "bubbles": bubbles, "films": films,
               "optics": asdict(self.optics),
               "camera": {k: (list(v) if isinstance(v, tuple) else v)
                          for k, v in asdict(self.camera).items()},
               "units": {"lengths": "mm", "positions": "mm along the axis from bubble 1's "
                         "lower end; *_px: image pixels (row, column)", "f": "γR0",
                         "pixel_size_mm": "mm/px", "tilt_deg": "degrees"}}
        if gamma is not None:
            out["gamma_N_per_m"] = gamma
        if density is not None:
            out["density_kg_per_m3"] = density
        return out


def _smooth_dark(depth_mm, band):
    """Dark-band factor in [0, 1]: 1 on the outline, 0 deep inside (flat-bottomed)."""
    return np.exp(-(np.maximum(depth_mm, 0.0) / band) ** 4)


def _intensity(u, v, train: CapillaryTrain, optics: FilmOptics, spot_params) -> np.ndarray:
    """Noise-free scene (screen = 1) at axial u and transverse v (mm, arrays)."""
    W = train.width_mm
    av = np.abs(v)
    img = np.ones(u.shape)
    in_cap = av < W / 2
    glass = (av >= W / 2) & (av <= W / 2 + optics.wall_thickness_mm)
    img[glass] = optics.glass_level
    lw = optics.wall_line_mm
    for edge in (W / 2, W / 2 + optics.wall_thickness_mm):
        line = np.abs(av - edge) < lw / 2
        img[line] = optics.dark_level
    img[in_cap] = optics.liquid_level
    # bubbles: bright interior, dark band along the outline
    for b in range(train.count):
        lo = train.lower_mm[b] - 1e-9
        hi = train.upper_mm[b] + 1e-9
        sel = in_cap & (u >= lo) & (u <= hi)
        if not np.any(sel):
            continue
        du = u[sel] - train.centres_mm[b]
        dv = v[sel]
        rho = np.hypot(du, dv)
        th = np.arctan2(dv, du)
        depth = train.outline(b, th) - rho
        inside = depth > 0
        val = img[sel]
        band = _smooth_dark(depth[inside], optics.band_mm)
        val[inside] = optics.interior_level - (optics.interior_level - optics.dark_level) * band
        img[sel] = val
    # film spots: three bright Gaussians per film, the central one on the film plane
    sh = optics.spot_height_mm if optics.spot_height_mm else W / 8.0
    for k, uf in enumerate(train.films_mm):
        d_lo, d_hi, a_c, a_s = spot_params[k]
        near = in_cap & (np.abs(u - uf) < d_hi + d_lo + 5 * optics.spot_width_mm)
        if not np.any(near):
            continue
        uu = u[near] - uf
        gv = np.exp(-0.5 * (v[near] / sh) ** 2)
        s2 = 2 * optics.spot_width_mm ** 2
        add = (a_c * np.exp(-uu ** 2 / s2) + a_s * np.exp(-(uu + d_lo) ** 2 / s2)
               + a_s * np.exp(-(uu - d_hi) ** 2 / s2)) * gv
        img[near] = img[near] + add
    return img


def render_image(train: CapillaryTrain, optics: FilmOptics | None = None,
                 camera: Camera | None = None, spotless_films=()) -> RenderedImage:
    """Draw the side view of ``train`` (see module doc); deterministic for a given seed.

    ``spotless_films``: indices of films (0 = between bubbles 1 and 2) drawn without
    their bright spots (an optical defect the analysis must report).
    """
    from scipy import ndimage
    from mwsim.analysis.profile import _bottom_direction
    optics = optics or FilmOptics()
    camera = camera or Camera()
    optics.check()
    camera.check()
    p = camera.pixel_size
    direction = _bottom_direction(camera.axis_deg, camera.bottom)
    t = math.radians(direction)
    ax = np.array([math.cos(t), math.sin(t)])        # (x, y) of +u in the image, y up
    tr_ = np.array([-math.sin(t), math.cos(t)])      # +v
    if camera.view_mm is None:
        u0 = train.lower_mm[0] - camera.margin_mm
        u1 = train.upper_mm[-1] + camera.margin_mm
    else:
        u0, u1 = (float(x) for x in camera.view_mm)
        if not u1 > u0:
            raise InputError(f"view_mm must be (start, stop) with stop > start, got {camera.view_mm!r}")
    vh = train.width_mm / 2 + optics.wall_thickness_mm + camera.margin_mm
    # bounding box of the rotated strip, in image mm (x right, y up)
    corners = np.array([ax * uu + tr_ * vv for uu in (u0, u1) for vv in (-vh, vh)])
    xmin, ymin = corners.min(axis=0)
    xmax, ymax = corners.max(axis=0)
    ncol = int(math.ceil((xmax - xmin) / p))
    nrow = int(math.ceil((ymax - ymin) / p))
    if ncol * nrow > 40_000_000:
        raise InputError(f"image would be {nrow}×{ncol} px; raise --pixel-size")
    ss = camera.supersample
    sub = (np.arange(ss) + 0.5) / ss - 0.5
    acc = np.zeros((nrow, ncol))
    rows, cols = np.mgrid[0:nrow, 0:ncol].astype(np.float64)
    rng = np.random.default_rng(camera.seed)
    films = train.films_mm
    spot_params = []
    spotless = {int(k) for k in spotless_films}
    for k in range(films.size):
        a = optics.spot_asymmetry * (2 * rng.random() - 1)
        d = optics.spot_spacing_mm
        amp = (0.0, 0.0) if k in spotless else (optics.central_contrast, optics.side_contrast)
        spot_params.append((d * (1 - a), d * (1 + a)) + amp)
    for dr in sub:
        for dc in sub:
            x = xmin + (cols + 0.5 + dc) * p
            y = ymax - (rows + 0.5 + dr) * p
            u = x * ax[0] + y * ax[1]
            v = x * tr_[0] + y * tr_[1]
            acc += _intensity(u, v, train, optics, spot_params)
    img = acc / ss ** 2
    if camera.blur_px > 0:
        img = ndimage.gaussian_filter(img, camera.blur_px, mode="nearest")
    if camera.gradient > 0:
        g = math.radians(camera.gradient_deg)
        xx = (cols - ncol / 2) * math.cos(g) - (rows - nrow / 2) * math.sin(g)
        span = max(np.ptp(xx), 1.0)
        img = img * (1.0 + camera.gradient * (xx / span))
        img = img / (1.0 + camera.gradient / 2)
    if camera.noise > 0:
        img = img + rng.normal(0.0, camera.noise, img.shape)
    img = np.clip(img, 0.0, 1.0)
    top = 2 ** camera.bits - 1
    pixels = np.round(img * top).astype(np.uint8 if camera.bits == 8 else np.uint16)
    # ground truth in image pixels: axial position 0 on the centre line
    origin_x, origin_y = 0.0, 0.0
    col0 = (origin_x - xmin) / p - 0.5
    row0 = (ymax - origin_y) / p - 0.5
    origin = np.array([row0, col0])
    rendered = RenderedImage(image=img, pixels=pixels, train=train, optics=optics, camera=camera,
                             film_px=np.zeros((0, 2)), axis_origin_px=origin,
                             direction_deg=direction)
    rendered.film_px = rendered.to_image_px(films) if films.size else np.zeros((0, 2))
    visible = (train.upper_mm > u0) & (train.lower_mm < u1)
    cut = visible & ((train.lower_mm < u0) | (train.upper_mm > u1))
    rendered.visible, rendered.cut = visible, cut
    return rendered


def random_optics(rng, pixel_size: float, width_mm: float) -> FilmOptics:
    """Film optics drawn at random within broad ranges (tests, ``--random-optics``).

    Spot σ 0.8–2 px, side-spot spacing 3σ + 1 px to 3σ + 5 px, contrasts 0.25–0.7 each,
    side spacing asymmetry up to 10%, dark level 0.05–0.3, bubble interior 0.75–0.9; the
    dark band along outlines 0.10–0.16 W_C, widened where needed so that the triple
    lies in dark surroundings (spacing + 2σ ≤ 0.85 band).
    """
    sig_px = rng.uniform(0.8, 2.0)
    spacing_px = rng.uniform(3.0 * sig_px + 1.0, 3.0 * sig_px + 5.0)
    band = max(rng.uniform(0.10, 0.16) * width_mm,
               (spacing_px + 2.0 * sig_px) * pixel_size / 0.85)
    return FilmOptics(band_mm=band, spot_width_mm=sig_px * pixel_size,
                      spot_spacing_mm=spacing_px * pixel_size,
                      spot_asymmetry=rng.uniform(0.0, 0.1),
                      central_contrast=rng.uniform(0.25, 0.7),
                      side_contrast=rng.uniform(0.25, 0.7),
                      dark_level=rng.uniform(0.05, 0.3),
                      interior_level=rng.uniform(0.75, 0.9))


def write_image(path, pixels: np.ndarray) -> None:
    """Write integer grey pixels to *path* as PNG/TIFF (imageio, else Pillow); returns None."""
    path = str(path)
    try:
        import imageio.v3 as iio
        iio.imwrite(path, pixels)
    except ImportError:  # pragma: no cover
        from PIL import Image
        Image.fromarray(pixels).save(path)
