r"""From a photograph (or a grey profile) of a capillary train to L_B, R0 and f(n).

The experiment's analysis of Ginot et al. (sections "Experimental set-up et procedure"
and "Force calculation"):

1. the centre-line grey profile (:mod:`mwsim.analysis.profile`);
2. the bubble borders, central spot of each film's bright triple
   (:mod:`mwsim.analysis.borders`), hence L_B per bubble;
3. R0 per bubble from its length at zero tilt, by the exact isolated-bubble relation
   (eq. aspectratio) and by the paper's cubic fit (eq. IsolatedBubbles)
   (``theory.capillary.radius_from_zero_tilt_length``), or given;
4. f(n) = [F_B(n) + F_B(n+1)]/(2γR0), F_B(n) = sin β g ρ (n − 1)(4/3)π R0³
   (``theory.capillary.experiment_forces``, with Bo = ρ g R0²/γ from the mean R0 of the
   train, as the paper's formula takes one R0 for all bubbles);
5. comparison with the Morse-Witten curve L_B/2R0(f_B) (eq. XBF4) and the effective
   two-body law (eq. masonlaw).

Units: input lengths in mm, pixel size in mm/px, γ in N/m, density in kg/m³, tilt in
degrees; forces in γR0. Defaults: γ = 0.034 N/m and ρ = 1000 kg/m³ (the paper's SDS
solution and water), g = 9.80665 m/s².

Bubbles are numbered n = 1 at the bottom of the train. What the profile cannot tell is
flagged, never guessed silently: ``end_of_train`` (one free pole: pole-to-film length,
not an L_B of the theory), ``cut_by_edge`` (the image edge cuts the bubble),
``missing_film`` (a segment about k bubbles long: a film was not seen; the segment
counts as k bubbles for the numbering), ``suspect_border`` (a segment much shorter
than its neighbours), ``approximate_border`` (a neighbouring film without visible
spots: border at its dark zone's middle).
"""

from __future__ import annotations

import csv
import json
import math
import warnings
from dataclasses import dataclass, field

import numpy as np

from mwsim.errors import InputError, ModelValidityError, ValidityWarning

#: default surface tension, N/m (paper: SDS 7 g/L, γ = 0.034 N/m)
GAMMA_DEFAULT = 0.034
#: default liquid density, kg/m³ (water)
DENSITY_DEFAULT = 1000.0
#: a segment longer than this many typical bubble lengths hides a missing film
MISSING_FILM_RATIO = 1.6
#: a segment shorter than this fraction of the typical length has a suspect border
SHORT_RATIO = 0.55


#: no bubble of a train is longer than this many isolated-bubble lengths (eq. aspectratio):
#: its neighbours only push, which shortens it; the margin covers the measurement's error
LONGEST_OVER_ISOLATED = 1.25


class AnalysisWarning(UserWarning):
    """Something in the picture could not be measured as expected (flagged in the output)."""


@dataclass
class Bubble:
    """One segment of the profile between two borders (positions in px along the profile).

    ``kind``: "interior", "end_of_train", "cut_by_edge" or "missing_film"; ``valid``
    when its L_B is a film-to-film length usable for R0 and f(n). ``count`` is the number
    of bubbles the segment stands for (> 1 for a missing film).
    """

    n: int
    start_px: float
    stop_px: float
    kind: str
    pixel_size: float
    flags: list = field(default_factory=list)
    count: int = 1
    R0_exact_mm: float | None = None
    R0_fit_mm: float | None = None
    R0_source: str | None = None
    f: float | None = None
    f_fit: float | None = None
    f_bottom: float | None = None
    f_top: float | None = None
    f_mw_from_length: float | None = None

    @property
    def L_B_px(self) -> float:
        """Length of the segment, px."""
        return self.stop_px - self.start_px

    @property
    def L_B_mm(self) -> float:
        """Length of the segment, mm."""
        return self.L_B_px * self.pixel_size

    @property
    def valid(self) -> bool:
        """Whether L_B is a film-to-film length usable for R0 and f(n)."""
        return self.kind == "interior" and not {"suspect_border"} & set(self.flags)

    def length_over_2R0(self, method: str = "exact") -> float | None:
        """L_B/2R0 (dimensionless) with R0 from ``method`` ("exact" or "fit"); None without R0."""
        r = self.R0_exact_mm if method == "exact" else self.R0_fit_mm
        return None if r is None else self.L_B_mm / (2.0 * r)


@dataclass
class TrainMeasurement:
    """Borders and bubble lengths measured on one profile (W_C in mm, pixel size in mm/px)."""

    profile: object
    detection: object
    bubbles: list
    width_mm: float
    pixel_size: float
    poles_px: list
    warnings: list = field(default_factory=list)

    @property
    def valid(self):
        """The bubbles whose L_B is a film-to-film length usable for R0 and f(n)."""
        return [b for b in self.bubbles if b.valid]


def _warn(msgs, text):
    msgs.append(text)
    warnings.warn(text, AnalysisWarning, stacklevel=3)


def _pole_position(q: np.ndarray, zone, outward: int) -> float:
    """Outer edge of a cap's dark zone: where the detrended profile, going outward from
    the zone's darkest point, crosses half-way to the bright level (sub-pixel)."""
    from scipy import ndimage
    qs = ndimage.gaussian_filter1d(q, 1.0)
    lo, hi = zone.start, zone.stop
    i0 = lo + int(np.argmin(qs[lo:hi]))
    bright_side = qs[hi:min(q.size, hi + 20)] if outward > 0 else qs[max(0, lo - 20):lo]
    bright = float(np.median(bright_side)) if bright_side.size else 1.0
    level = 0.5 * (qs[i0] + bright)
    i = i0
    while 0 < i < q.size - 1 and qs[i] < level:
        i += outward
    j = i - outward
    a, b = qs[j], qs[i]
    frac = 0.0 if b == a else (level - a) / (b - a)
    return float(j + outward * frac)


def measure_train(profile, width_mm: float, pixel_size: float, first_n: int | None = None,
                  snr_min: float | None = None) -> TrainMeasurement:
    """Borders and L_B per bubble (px, mm) on a centre-line profile (index 0 = train bottom).

    ``width_mm`` W_C (mm) and ``pixel_size`` (mm/px) set the detector's scales; the
    first bubble is numbered ``first_n`` (default 1; give it when the image shows only
    part of the train).
    """
    from mwsim.analysis.borders import SNR_MIN, detect_borders
    _check_positive(width_mm, "--width")
    _check_positive(pixel_size, "--pixel-size")
    if first_n is not None and (int(first_n) != first_n or first_n < 1):
        raise InputError(f"--first-n must be an integer ≥ 1, got {first_n!r}")
    det = detect_borders(profile.grey, width_mm / pixel_size,
                         snr_min=SNR_MIN if snr_min is None else snr_min)
    msgs: list = []
    films = det.films
    if not films:
        raise InputError(f"{profile.source}: no bubble borders (film triples) found on the "
                         f"centre-line profile; check --width, --pixel-size and the "
                         f"capillary direction")
    zones = det.zones
    first_film = zones.index(films[0])
    last_film = zones.index(films[-1])
    caps_below = [z for z in zones[:first_film] if z.kind == "cap"]
    caps_above = [z for z in zones[last_film + 1:] if z.kind == "cap"]
    segs = []      # (start, stop, kind, flags)
    poles = []
    q = det.q
    m = q.size
    if caps_below:
        pole = _pole_position(q, caps_below[-1], -1)
        poles.append(pole)
        segs.append([pole, films[0].border, "end_of_train", []])
    elif films[0].border > 2.0:
        segs.append([0.0, films[0].border, "cut_by_edge", []])
    for a, b in zip(films[:-1], films[1:]):
        flags = []
        if "film_without_spots" in a.flags or "film_without_spots" in b.flags:
            flags.append("approximate_border")
        segs.append([a.border, b.border, "interior", flags])
    if caps_above:
        pole = _pole_position(q, caps_above[0], +1)
        poles.append(pole)
        segs.append([films[-1].border, pole, "end_of_train", []])
    elif films[-1].border < m - 3.0:
        segs.append([films[-1].border, float(m - 1), "cut_by_edge", []])
    # typical length: median of interior segments, else the capillary width
    interior = [s[1] - s[0] for s in segs if s[2] == "interior"]
    width_px = width_mm / pixel_size
    ref = float(np.median(interior)) if len(interior) >= 3 else 1.1 * width_px
    for s in segs:
        L = s[1] - s[0]
        if s[2] in ("interior", "end_of_train") and L > MISSING_FILM_RATIO * ref:
            s[2] = "missing_film"
        elif s[2] == "interior" and L < SHORT_RATIO * ref:
            s[3].append("suspect_border")
    n = 1 if first_n is None else int(first_n)
    bubbles = []
    for s in segs:
        count = max(2, int(round((s[1] - s[0]) / ref))) if s[2] == "missing_film" else 1
        bub = Bubble(n=n, start_px=float(s[0]), stop_px=float(s[1]), kind=s[2],
                     pixel_size=pixel_size, flags=list(s[3]), count=count)
        bubbles.append(bub)
        n += count
    for bub in bubbles:
        if bub.kind == "missing_film":
            _warn(msgs, f"bubbles from n = {bub.n}: a segment {bub.L_B_mm:.4g} mm long "
                        f"({bub.L_B_px / ref:.2f} typical lengths) has no film inside: a film "
                        f"is missing; counted as {bub.count} bubbles, not measured")
        elif "suspect_border" in bub.flags:
            _warn(msgs, f"bubble n = {bub.n}: only {bub.L_B_mm:.4g} mm long "
                        f"({bub.L_B_px / ref:.2f} typical lengths): suspect border, not used")
        elif bub.kind == "cut_by_edge":
            _warn(msgs, f"bubble n = {bub.n}: cut by the image edge, not measured")
        if "approximate_border" in bub.flags:
            _warn(msgs, f"bubble n = {bub.n}: a neighbouring film shows no bright spots; "
                        f"border taken at the middle of its dark zone")
    if bubbles and bubbles[0].kind == "cut_by_edge" and first_n is None:
        _warn(msgs, "the bottom of the train is outside the image: bubbles are numbered "
                    "from the first visible one (n = 1); give --first-n for the true index")
    for z in films:
        if "incomplete_triple" in z.flags:
            msgs.append(f"film at {z.border * pixel_size:.4g} mm: only {z.spots} of 3 spots seen")
    return TrainMeasurement(profile=profile, detection=det, bubbles=bubbles, width_mm=width_mm,
                            pixel_size=pixel_size, poles_px=poles, warnings=msgs)


def _check_positive(value, name):
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be a number, got {value!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise InputError(f"{name} must be > 0, got {value!r}")
    return v


def load_profile(source, pixel_size: float | None = None, width_mm: float | None = None,
                 bottom: str | None = None, axis_deg: float | None = None):
    """(profile, image or None) from a path (PNG/TIFF image or CSV profile) or an array."""
    from mwsim.analysis import profile as prof
    if isinstance(source, np.ndarray):
        img = prof.as_grey(source)
        return prof.extract_profile(img, pixel_size, width_mm, bottom, axis_deg), img
    path = str(source)
    if path.lower().endswith(".csv"):
        if axis_deg is not None:
            raise InputError("--axis-deg applies to images, not to a PROFILE.csv")
        return prof.orient_profile(prof.read_profile_csv(path), bottom), None
    img = prof.read_image(path)
    return prof.extract_profile(img, pixel_size, width_mm, bottom, axis_deg, source=path), img


@dataclass
class Analysis:
    """Result of :func:`analyze`: bubbles with L_B, R0, L_B/2R0 and f(n)."""

    measurement: TrainMeasurement
    zero_tilt: TrainMeasurement | None
    width_mm: float
    pixel_size: float
    tilt_deg: float
    gamma: float
    density: float
    R0_mean_exact_mm: float
    R0_mean_fit_mm: float
    R0_source: str
    bond_exact: float
    bond_fit: float
    image: np.ndarray | None = None
    warnings: list = field(default_factory=list)

    @property
    def bubbles(self):
        """The bubbles (segments) of the measured picture, from the bottom of the train."""
        return self.measurement.bubbles

    @property
    def confinement(self) -> float:
        """W_C/2R0 with the train's mean exact R0 (dimensionless)."""
        return self.width_mm / (2.0 * self.R0_mean_exact_mm)

    # ------------------------------------------------------------------ output
    def rows(self) -> list[dict]:
        """One dict per bubble (CSV columns; lengths mm, forces γR0, None = not measured)."""
        out = []
        for b in self.bubbles:
            out.append({
                "n": b.n, "count": b.count, "kind": b.kind, "valid": b.valid,
                "start_mm": b.start_px * self.pixel_size, "stop_mm": b.stop_px * self.pixel_size,
                "L_B_mm": b.L_B_mm, "L_B_px": b.L_B_px,
                "R0_exact_mm": b.R0_exact_mm, "R0_fit_mm": b.R0_fit_mm, "R0_source": b.R0_source,
                "L_B_over_2R0_exact": b.length_over_2R0("exact"),
                "L_B_over_2R0_fit": b.length_over_2R0("fit"),
                "f": b.f, "f_fit": b.f_fit, "f_bottom": b.f_bottom, "f_top": b.f_top,
                "f_MW_from_length": b.f_mw_from_length,
                "flags": ";".join(b.flags)})
        return out

    UNITS = {"n": "bubble index from the bottom (1)", "count": "bubbles in the segment",
             "start_mm": "mm along the centre line", "stop_mm": "mm along the centre line",
             "L_B_mm": "mm", "L_B_px": "px", "R0_exact_mm": "mm", "R0_fit_mm": "mm",
             "L_B_over_2R0_exact": "1", "L_B_over_2R0_fit": "1", "f": "γR0 (R0 exact)",
             "f_fit": "γR0 (R0 fit)", "f_bottom": "γR0", "f_top": "γR0",
             "f_MW_from_length": "γR0 (eq. XBF4 inverted at the measured L_B/2R0)"}

    def to_dict(self) -> dict:
        """The whole result as JSON-ready dict (lengths in mm, forces in γR0, units listed)."""
        det = self.measurement.detection
        films = [{"position_mm": z.border * self.pixel_size, "kind": z.kind,
                  "spots": z.spots, "snr": z.snr,
                  "spot_spacing_mm": None if z.spacing is None else z.spacing * self.pixel_size,
                  "spot_width_mm": None if z.spot_width is None else z.spot_width * self.pixel_size,
                  "flags": list(z.flags)} for z in det.films]
        prof = self.measurement.profile
        return {
            "input": prof.source, "width_mm": self.width_mm, "pixel_size_mm": self.pixel_size,
            "tilt_deg": self.tilt_deg, "gamma_N_per_m": self.gamma,
            "density_kg_per_m3": self.density, "g_m_per_s2": _g(),
            "capillary_axis_deg": prof.axis_deg, "bottom": prof.bottom,
            "R0_source": self.R0_source,
            "R0_mean_exact_mm": self.R0_mean_exact_mm, "R0_mean_fit_mm": self.R0_mean_fit_mm,
            "confinement_exact": self.width_mm / (2 * self.R0_mean_exact_mm),
            "confinement_fit": self.width_mm / (2 * self.R0_mean_fit_mm),
            "bond_exact": self.bond_exact, "bond_fit": self.bond_fit,
            "films": films,
            "poles_mm": [p * self.pixel_size for p in self.measurement.poles_px],
            "bubbles": self.rows(),
            "zero_tilt": None if self.zero_tilt is None else {
                "input": self.zero_tilt.profile.source,
                "bubbles": [{"n": b.n, "kind": b.kind, "valid": b.valid, "L_B_mm": b.L_B_mm,
                             "flags": ";".join(b.flags)} for b in self.zero_tilt.bubbles]},
            "warnings": list(self.warnings),
            "units": dict(self.UNITS, width_mm="mm", pixel_size_mm="mm/px", tilt_deg="degrees",
                          films="position_mm along the centre line from its start (bottom end)"),
            "notes": list(prof.notes),
        }

    def write_json(self, path) -> None:
        """Write :meth:`to_dict` to *path* as JSON; returns None."""
        with open(path, "w") as fh:
            json.dump(self.to_dict(), fh, indent=2, default=_json_default)

    def write_csv(self, path) -> None:
        """Write :meth:`rows` to *path* as CSV (units and inputs in ``#`` lines); returns None."""
        rows = self.rows()
        cols = list(rows[0].keys()) if rows else ["n"]
        with open(path, "w", newline="") as fh:
            fh.write("# mwsim analyze: " + ", ".join(f"{k} [{v}]" for k, v in self.UNITS.items())
                     + "\n")
            fh.write(f"# width_mm={self.width_mm}, pixel_size_mm_per_px={self.pixel_size}, "
                     f"tilt_deg={self.tilt_deg}, gamma_N_per_m={self.gamma}, "
                     f"density_kg_per_m3={self.density}, R0_source={self.R0_source}\n")
            w = csv.DictWriter(fh, fieldnames=cols)
            w.writeheader()
            for r in rows:
                w.writerow({k: ("" if v is None else v) for k, v in r.items()})

    def plot_profile(self, path) -> None:
        """Write the profile with detected borders (red crosses) to *path* (PNG); returns None."""
        from mwsim.analysis.plots import plot_profile
        plot_profile(self.measurement, path, image=self.image)

    def plot_forces(self, path) -> None:
        """Write f(n) against L_B/2R0 over the MW and two-body curves to *path*; returns None."""
        from mwsim.analysis.plots import plot_forces
        plot_forces(self, path)


def _json_default(o):
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(type(o))


def _g():
    from mwsim.theory.capillary import G_STANDARD
    return G_STANDARD


def _radius_routes(L_mm: float, W_mm: float, msgs: list, n: int):
    """(R0 exact, R0 fit) in mm from a zero-tilt length; validity warnings go to msgs."""
    from mwsim.theory.capillary import radius_from_zero_tilt_length
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", ValidityWarning)
        r_e = float(radius_from_zero_tilt_length(L_mm, W_mm, "exact"))
        r_f = float(radius_from_zero_tilt_length(L_mm, W_mm, "fit"))
    for w in caught:
        msgs.append(f"zero-tilt bubble n = {n}: {w.message}")
    return r_e, r_f


def _mw_force_from_length(bubbles, W):
    """f_B that eq. XBF4 gives at each bubble's measured L_B/2R0 (inverse MW law)."""
    from mwsim.theory.capillary import force_from_length
    if not bubbles:
        return
    L = np.array([b.length_over_2R0("exact") for b in bubbles])
    c = np.array([W / (2 * b.R0_exact_mm) for b in bubbles])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ValidityWarning)
        try:
            f = np.atleast_1d(force_from_length(L, c))
        except ModelValidityError:
            f = []
            for Li, ci in zip(L, c):
                try:
                    f.append(float(force_from_length(Li, ci)))
                except ModelValidityError:
                    f.append(None)
    for b, fi in zip(bubbles, f):
        if fi is None:
            b.flags.append("shorter_than_MW_allows")
        else:
            b.f_mw_from_length = float(fi)


def shortest_possible_length(confinement) -> float:
    """The shortest L_B/2R0 a bubble of volume (4/3)π R0³ can have in a square capillary of
    side W_C: it lies between its two film planes (or pole and film) inside the walls, so
    (4/3)π R0³ ≤ W_C² L_B, i.e. L_B/2R0 ≥ π / (6 (W_C/2R0)²) (dimensionless)."""
    return math.pi / (6.0 * float(confinement) ** 2)


def longest_possible_length(confinement) -> float | None:
    """The longest L_B/2R0 of a bubble in a train: :data:`LONGEST_OVER_ISOLATED` times the
    isolated bubble's length (eq. aspectratio); None where that has no solution
    (W_C/2R0 < 1 − 2/e²)."""
    from mwsim.theory.capillary import isolated_length
    try:
        return LONGEST_OVER_ISOLATED * float(isolated_length(float(confinement)))
    except ModelValidityError:
        return None


def check_lengths_possible(meas: TrainMeasurement, radius_given: bool) -> None:
    """InputError (naming the inputs likely wrong) when every measured bubble length is
    physically impossible for its R0: shorter than :func:`shortest_possible_length` or
    longer than :func:`longest_possible_length`. A length in mm is the pixel count times
    --pixel-size, and L_B/2R0 also scales with 1/R0, so one of these is wrong."""
    checked = [b for b in meas.bubbles if b.count == 1 and b.R0_exact_mm
               and b.kind in ("interior", "end_of_train")]
    if not checked:
        return
    short, long_ = [], []
    for b in checked:
        c = meas.width_mm / (2.0 * b.R0_exact_mm)
        L = b.length_over_2R0("exact")
        hi = longest_possible_length(c)
        if L < shortest_possible_length(c):
            short.append(b)
        elif hi is not None and L > hi:
            long_.append(b)
    if len(short) + len(long_) < len(checked):
        return
    lengths = [b.length_over_2R0("exact") for b in checked]
    R0 = checked[0].R0_exact_mm
    c = meas.width_mm / (2.0 * R0)
    span = f"L_B/2R0 = {min(lengths):.3g}–{max(lengths):.3g}" if len(lengths) > 1 \
        else f"L_B/2R0 = {lengths[0]:.3g}"
    scale = f"--pixel-size {meas.pixel_size:g} mm/px"
    if len(short) >= len(long_):
        why = (f"shorter than a bubble of R0 = {R0:.4g} mm can be in a W_C = "
               f"{meas.width_mm:g} mm capillary (its volume needs L_B/2R0 ≥ π/(6 (W_C/2R0)²) "
               f"= {shortest_possible_length(c):.3g})")
        likely = (f"{scale} is likely too small, or --radius {R0:g} mm too large"
                  if radius_given else f"{scale} is likely too small, or --width too large")
    else:
        why = (f"longer than {LONGEST_OVER_ISOLATED:g} × the isolated bubble's length "
               f"(L_B/2R0 = {longest_possible_length(c):.3g} at W_C/2R0 = {c:.3g}), which no "
               f"bubble of a train exceeds: its neighbours only push")
        likely = (f"{scale} is likely too large, or --radius {R0:g} mm too small"
                  if radius_given else f"{scale} is likely too large, or --width too small")
    raise InputError(f"{meas.profile.source}: every measured bubble length is physically "
                     f"impossible: {span}, {why}; {likely}")


def analyze(source, width_mm: float, pixel_size: float, tilt_deg: float,
            gamma: float = GAMMA_DEFAULT, density: float = DENSITY_DEFAULT,
            zero_tilt=None, radius_mm: float | None = None, bottom: str | None = None,
            axis_deg: float | None = None, first_n: int | None = None) -> Analysis:
    """The whole analysis of one picture (or profile) of a capillary train: an :class:`Analysis`.

    Lengths in mm, R0 in mm, forces f(n) in γR0, Bo dimensionless.

    Parameters
    ----------
    source : path or 2-D array
        PNG/TIFF image, a CSV profile (columns ``position,grey``, position in px), or an
        image array.
    width_mm : float
        W_C, the capillary's inner side, mm.
    pixel_size : float
        mm per pixel.
    tilt_deg : float
        β in degrees (0: horizontal, 90: vertical).
    gamma, density : float
        Surface tension (N/m, default 0.034) and liquid density (kg/m³, default 1000).
    zero_tilt : path or array, optional
        The same train photographed at β = 0, for R0 per bubble.
    radius_mm : float, optional
        R0 given directly (mm), instead of ``zero_tilt``.
    bottom, axis_deg : optional
        Image end of bubble 1 and capillary direction (see ``profile.extract_profile``).
    first_n : int, optional
        Index of the first (lowest) bubble seen, when the image shows part of the train.
    """
    from mwsim.theory.capillary import bond_number, experiment_forces, tilt_trig
    W = _check_positive(width_mm, "--width")
    p = _check_positive(pixel_size, "--pixel-size")
    gam = _check_positive(gamma, "--gamma")
    rho = _check_positive(density, "--density")
    try:
        tilt = float(tilt_deg)
        tilt_trig(tilt)
    except (InputError, TypeError, ValueError):
        raise InputError(f"--tilt-deg must lie in [0, 90] degrees (0: horizontal, 90: "
                         f"vertical), got {tilt_deg!r}") from None
    if zero_tilt is not None and radius_mm is not None:
        raise InputError("give either --zero-tilt or --radius, not both")
    if radius_mm is not None:
        radius_mm = _check_positive(radius_mm, "--radius")
    msgs: list = []
    def measured(src, prefix):
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", AnalysisWarning)
            prof, img = load_profile(src, p, W, bottom, axis_deg)
            m = measure_train(prof, W, p, first_n)
        for w in caught:
            if issubclass(w.category, AnalysisWarning):
                msgs.append(prefix + str(w.message))
            else:
                warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
        return m, img

    meas, image = measured(source, "")
    zt = measured(zero_tilt, "zero-tilt picture: ")[0] if zero_tilt is not None else None
    # --- R0 per bubble
    if radius_mm is not None:
        source_r = "given (--radius)"
        for b in meas.bubbles:
            b.R0_exact_mm = b.R0_fit_mm = radius_mm
            b.R0_source = "given"
        r_mean_e = r_mean_f = radius_mm
    else:
        if zt is None:
            if tilt != 0.0:
                raise InputError("R0 is needed: give --zero-tilt IMAGE (the same train at "
                                 "β = 0) or --radius R0 (mm); only a picture taken at "
                                 "--tilt-deg 0 gives R0 by itself")
            zt = meas
            source_r = "this image (tilt 0)"
        else:
            source_r = "zero-tilt image"
        per_n = {}
        for b in zt.valid:
            try:
                per_n[b.n] = _radius_routes(b.L_B_mm, W, msgs, b.n)
            except ModelValidityError as exc:
                msgs.append(f"zero-tilt bubble n = {b.n}: no R0 ({exc})")
        if not per_n:
            raise InputError(f"{zt.profile.source}: no complete bubble (film to film) on the "
                             f"zero-tilt measurement: R0 cannot be measured")
        r_mean_e = float(np.mean([v[0] for v in per_n.values()]))
        r_mean_f = float(np.mean([v[1] for v in per_n.values()]))
        if zt is not meas and [(b.n, b.count) for b in zt.bubbles] != \
                [(b.n, b.count) for b in meas.bubbles]:
            msgs.append("the zero-tilt and tilted pictures do not show the same bubble "
                        "sequence; bubbles are matched by their index n")
        for b in meas.bubbles:
            if b.n in per_n and b.count == 1:
                b.R0_exact_mm, b.R0_fit_mm = per_n[b.n]
                b.R0_source = "zero-tilt"
            else:
                b.R0_exact_mm, b.R0_fit_mm = r_mean_e, r_mean_f
                b.R0_source = "train mean"
    check_lengths_possible(meas, radius_given=radius_mm is not None)
    bo_e = bond_number(r_mean_e * 1e-3, rho, gam, _g())
    bo_f = bond_number(r_mean_f * 1e-3, rho, gam, _g())
    # --- forces, paper's force calculation
    for b in meas.bubbles:
        if b.count != 1:
            continue
        ef = experiment_forces(b.n, tilt, bo_e)
        b.f, b.f_bottom, b.f_top = float(ef.f), float(ef.f_bottom), float(ef.f_top)
        b.f_fit = float(experiment_forces(b.n, tilt, bo_f).f)
    _mw_force_from_length(meas.valid, W)
    msgs = list(dict.fromkeys(msgs))
    for text in msgs:
        warnings.warn(text, AnalysisWarning, stacklevel=2)
    if any(b.f is not None and b.f > 1.0 for b in meas.bubbles if b.valid):
        msgs.append("some bubbles carry f(n) > 1: beyond the Morse-Witten validity (f < 1)")
        warnings.warn("mwsim analyze: f(n) > 1 for some bubbles, outside the Morse-Witten "
                      "validity range f < 1", ValidityWarning, stacklevel=2)
    return Analysis(measurement=meas, zero_tilt=zt if zt is not meas else None, width_mm=W,
                    pixel_size=p, tilt_deg=tilt, gamma=gam, density=rho,
                    R0_mean_exact_mm=r_mean_e, R0_mean_fit_mm=r_mean_f, R0_source=source_r,
                    bond_exact=bo_e, bond_fit=bo_f, image=image, warnings=msgs)
