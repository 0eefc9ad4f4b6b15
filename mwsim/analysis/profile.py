"""Grey-value profiles along a capillary's centre line, from photographs or CSV files.

The paper (Ginot et al., section "Experimental set-up et procedure") measures each
bubble length L_B on "the profile of gray values along the centre line of the
capillary". This module turns an image into that profile:

1. :func:`read_image` reads PNG/TIFF (imageio, Pillow as fallback) as float64 grey
   values (RGB → luminance, no rescaling of the grey levels' meaning: only relative
   values matter downstream).
2. :func:`find_capillary_axis` finds the capillary direction and centre line
   automatically: the capillary walls are long straight lines, so the gradient energy
   of the image, projected across a trial direction, is most sharply peaked when the
   trial direction is the capillary axis (a discrete Radon transform of the edge map).
   The centre line is midway between the outermost wall lines.
3. :func:`extract_profile` samples the image along that line (bilinear interpolation),
   averaging a narrow band across it, oriented so that index 0 is the bottom of the
   train (bubble n = 1).

Units: positions in pixels here; ``pixel_size`` (mm/px) converts in the pipeline.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field

import numpy as np

from mwsim.errors import InputError

#: the allowed values of ``bottom`` (where bubble n = 1 of the train lies in the image)
BOTTOM_CHOICES = ("left", "right", "top", "bottom")


@dataclass
class Profile:
    """A grey-value profile along the capillary axis.

    Attributes
    ----------
    position : (m,) float array
        Position along the axis in pixels, increasing from the train's bottom end
        (bubble n = 1) upwards; uniformly spaced by 1 px.
    grey : (m,) float array
        Grey value (arbitrary units, larger = brighter).
    axis_deg : float or None
        Direction of increasing position in the image, degrees counter-clockwise from
        the image's +x (column) axis with the image's y axis pointing up; None for a CSV.
    centre_px : (2,) float array or None
        (row, column) of the point where position = 0.
    bottom : str
        Which end of the image holds bubble n = 1 ("left", "right", "top", "bottom").
    source : str
        File name or "array".
    band_px : float
        Full width of the band averaged across the centre line, px (0 for a CSV).
    notes : list of str
        What was found or done on the way (axis found or given, profile reversed).
    """

    position: np.ndarray
    grey: np.ndarray
    axis_deg: float | None = None
    centre_px: np.ndarray | None = None
    bottom: str = "left"
    source: str = "array"
    band_px: float = 0.0
    notes: list = field(default_factory=list)

    def image_points(self, positions) -> np.ndarray:
        """(row, column) image coordinates of profile positions (px); needs an image origin."""
        if self.centre_px is None or self.axis_deg is None:
            raise InputError("this profile was not extracted from an image: no image coordinates")
        t = math.radians(self.axis_deg)
        p = np.asarray(positions, dtype=np.float64)
        rows = self.centre_px[0] - p * math.sin(t)
        cols = self.centre_px[1] + p * math.cos(t)
        return np.stack([rows, cols], axis=-1)


# ---------------------------------------------------------------------------
# reading
# ---------------------------------------------------------------------------

def read_image(path) -> np.ndarray:
    """Grey image (rows, columns) as float64 from a PNG/TIFF file.

    Colour images are converted to luminance 0.299 R + 0.587 G + 0.114 B; an alpha
    channel is dropped. Raises InputError naming the file when it cannot be read.
    """
    path = str(path)
    try:
        import imageio.v3 as iio
        img = np.asarray(iio.imread(path))
    except ImportError:  # pragma: no cover - imageio is optional; Pillow ships with matplotlib
        try:
            from PIL import Image
            with Image.open(path) as im:
                img = np.asarray(im)
        except (OSError, ValueError) as exc:
            raise InputError(f"IMAGE {path!r} cannot be read as PNG/TIFF: {exc}") from None
    except (OSError, ValueError, SyntaxError) as exc:
        raise InputError(f"IMAGE {path!r} cannot be read as PNG/TIFF: {exc}") from None
    return as_grey(img, name=f"IMAGE {path!r}")


def as_grey(img, name: str = "image") -> np.ndarray:
    """Float64 grey image from a (rows, cols), (rows, cols, 3|4) or single-frame stack."""
    a = np.asarray(img)
    if a.ndim == 3 and a.shape[0] == 1:
        a = a[0]
    if a.ndim == 3 and a.shape[-1] in (3, 4):
        a = a[..., :3].astype(np.float64) @ np.array([0.299, 0.587, 0.114])
    if a.ndim != 2:
        raise InputError(f"{name} must be a 2-D grey or RGB image, got an array of shape {a.shape}")
    a = a.astype(np.float64)
    if min(a.shape) < 8:
        raise InputError(f"{name} is {a.shape[0]}×{a.shape[1]} px; at least 8 px in each "
                         f"direction are needed")
    if not np.all(np.isfinite(a)):
        raise InputError(f"{name} contains non-finite grey values")
    return a


def read_profile_csv(path) -> Profile:
    """A profile from a CSV file with columns ``position,grey`` (position in pixels).

    Positions must increase strictly; a non-uniform spacing is resampled linearly to
    1 px. Lines starting with '#' are comments.
    """
    path = str(path)
    try:
        with open(path, newline="") as fh:
            rows = [r for r in csv.reader(line for line in fh if not line.lstrip().startswith("#"))
                    if r and any(c.strip() for c in r)]
    except OSError as exc:
        raise InputError(f"PROFILE {path!r} cannot be read: {exc}") from None
    if not rows:
        raise InputError(f"PROFILE {path!r} is empty; expected columns position,grey")
    header = [c.strip().lower() for c in rows[0]]
    if "position" not in header or "grey" not in header:
        raise InputError(f"PROFILE {path!r}: header {rows[0]!r} must name the columns "
                         f"'position' and 'grey'")
    ip, ig = header.index("position"), header.index("grey")
    try:
        pos = np.array([float(r[ip]) for r in rows[1:]])
        grey = np.array([float(r[ig]) for r in rows[1:]])
    except (ValueError, IndexError) as exc:
        raise InputError(f"PROFILE {path!r}: non-numeric or missing value ({exc})") from None
    return profile_from_arrays(pos, grey, source=path)


def profile_from_arrays(position, grey, source: str = "array") -> Profile:
    """Validated, uniformly resampled (1 px) profile from position (px) and grey arrays."""
    pos = np.asarray(position, dtype=np.float64).ravel()
    grey = np.asarray(grey, dtype=np.float64).ravel()
    if pos.shape != grey.shape:
        raise InputError(f"profile {source!r}: {pos.size} positions but {grey.size} grey values")
    if pos.size < 16:
        raise InputError(f"profile {source!r} has {pos.size} samples; at least 16 are needed")
    if not (np.all(np.isfinite(pos)) and np.all(np.isfinite(grey))):
        raise InputError(f"profile {source!r} contains non-finite values")
    if np.any(np.diff(pos) <= 0):
        raise InputError(f"profile {source!r}: column 'position' must increase strictly")
    step = np.diff(pos)
    if np.ptp(step) > 1e-9 * max(1.0, abs(step.mean())) or abs(step[0] - 1.0) > 1e-9:
        uniform = np.arange(pos[0], pos[-1] + 1e-9, 1.0)
        grey = np.interp(uniform, pos, grey)
        pos = uniform
    return Profile(position=pos - pos[0], grey=grey, source=source)


def orient_profile(profile: Profile, bottom: str | None) -> Profile:
    """*profile*, its grey values reversed when its train bottom is at the end of the positions.

    For a profile, "left"/"top" (the default) mean the smallest position is the bottom
    of the train, "right"/"bottom" the largest.
    """
    if bottom is None:
        bottom = "left"
    _check_bottom(bottom)
    profile.bottom = bottom
    if bottom in ("right", "bottom"):
        profile.grey = profile.grey[::-1].copy()
        profile.notes.append("profile reversed: bubble n = 1 at the largest position")
    return profile


def _check_bottom(bottom):
    if bottom not in BOTTOM_CHOICES:
        raise InputError(f"--bottom {bottom!r} is not allowed; choose one of "
                         f"{', '.join(BOTTOM_CHOICES)}")


# ---------------------------------------------------------------------------
# capillary direction and centre line
# ---------------------------------------------------------------------------

def _edge_points(image: np.ndarray, fraction: float = 0.06):
    """(rows, cols, weights) of the strongest-gradient pixels (smoothed by σ = 1 px)."""
    from scipy import ndimage
    sm = ndimage.gaussian_filter(image, 1.0)
    gy = ndimage.sobel(sm, axis=0)
    gx = ndimage.sobel(sm, axis=1)
    mag = np.hypot(gx, gy)
    thr = np.quantile(mag, 1.0 - fraction)
    r, c = np.nonzero(mag > thr)
    return r.astype(np.float64), c.astype(np.float64), mag[r, c]


def _peakiness(v, w, nbins):
    """Σp²/(Σp)² of the weighted histogram of transverse coordinates v (1 px bins)."""
    lo = v.min()
    idx = np.minimum((v - lo).astype(np.int64), nbins - 1)
    p = np.bincount(idx, weights=w, minlength=nbins)
    return float(np.sum(p * p) / np.sum(p) ** 2), p, lo


def find_capillary_axis(image: np.ndarray, axis_deg: float | None = None):
    """(axis_deg, centre, half_width): the capillary's direction, centre line and half-width.

    axis_deg in degrees (0..180, counter-clockwise from the image x axis), centre a point
    (row, col) on the centre line in px, half_width half the spacing of the outermost wall
    lines in px.

    The axis maximises the peakiness of the edge map projected across it (walls are
    the longest straight lines in the picture). ``axis_deg`` fixes the direction and
    only the centre line is searched. The centre line lies midway between the
    outermost projected lines stronger than 30% of the strongest.
    """
    r, c, w = _edge_points(image)
    if r.size < 10:
        raise InputError("IMAGE has no visible edges: no capillary to find")
    y = -r          # image y axis up
    x = c
    nbins = int(math.hypot(*image.shape)) + 3

    def transverse(theta_deg):
        t = math.radians(theta_deg)
        return -x * math.sin(t) + y * math.cos(t)

    if axis_deg is None:
        coarse = np.arange(0.0, 180.0, 1.0)
        scores = [_peakiness(transverse(a), w, nbins)[0] for a in coarse]
        best = float(coarse[int(np.argmax(scores))])
        fine = np.arange(best - 1.0, best + 1.0001, 0.05)
        scores = [_peakiness(transverse(a), w, nbins)[0] for a in fine]
        axis_deg = float(fine[int(np.argmax(scores))]) % 180.0
    v = transverse(axis_deg)
    _, p, lo = _peakiness(v, w, nbins)
    from scipy import ndimage
    ps = ndimage.gaussian_filter1d(p, 1.0)
    strong = np.flatnonzero(ps > 0.3 * ps.max())
    v_centre = lo + 0.5 * (strong[0] + strong[-1]) + 0.5
    half_width = 0.5 * (strong[-1] - strong[0])
    # a point on the centre line: the projection of the image centre onto it
    t = math.radians(axis_deg)
    xc, yc = image.shape[1] / 2.0, -image.shape[0] / 2.0
    along = xc * math.cos(t) + yc * math.sin(t)
    px = along * math.cos(t) - v_centre * math.sin(t)
    py = along * math.sin(t) + v_centre * math.cos(t)
    return axis_deg, np.array([-py, px]), half_width


def _default_bottom(axis_deg: float) -> str:
    a = axis_deg % 180.0
    return "left" if (a < 45.0 or a > 135.0) else "bottom"


def _bottom_direction(axis_deg: float, bottom: str) -> float:
    """Direction (deg) of increasing profile position, pointing away from the bottom end."""
    _check_bottom(bottom)
    a = axis_deg % 180.0
    horizontal = a < 45.0 or a > 135.0
    if horizontal != (bottom in ("left", "right")):
        kind = "horizontal" if horizontal else "vertical"
        raise InputError(f"--bottom {bottom!r} does not fit the capillary found at "
                         f"{a:.1f}° ({kind}); use "
                         f"{'left or right' if horizontal else 'top or bottom'}")
    t = math.radians(a)
    dx, dy = math.cos(t), math.sin(t)
    # flip so that the profile runs away from the named end
    if bottom == "left" and dx < 0 or bottom == "right" and dx > 0:
        a += 180.0
    if bottom == "bottom" and dy < 0 or bottom == "top" and dy > 0:
        a += 180.0
    return a % 360.0


def extract_profile(image, pixel_size: float | None = None, width_mm: float | None = None,
                    bottom: str | None = None, axis_deg: float | None = None,
                    band_px: float | None = None, source: str = "array") -> Profile:
    """Centre-line grey profile of a capillary image, bubble n = 1 at position 0.

    Parameters
    ----------
    image : 2-D array
        Grey image (rows, columns).
    pixel_size, width_mm : float, optional
        mm per pixel and the capillary's inner width W_C (mm); with both, the averaging
        band across the centre line is W_C/8 wide (else 1/4 of the wall spacing found).
    bottom : {"left", "right", "top", "bottom"}, optional
        The image end holding bubble n = 1; default: left for a near-horizontal
        capillary, bottom for a near-vertical one.
    axis_deg : float, optional
        Capillary direction (degrees counter-clockwise from the image x axis); found
        automatically when omitted.
    band_px : float, optional
        Full width of the averaging band across the centre line, px.
    """
    from scipy import ndimage
    img = as_grey(image, name=source)
    found_deg, centre, half_width = find_capillary_axis(img, axis_deg)
    if bottom is None:
        bottom = _default_bottom(found_deg)
    direction = _bottom_direction(found_deg, bottom)
    if band_px is None:
        if pixel_size and width_mm:
            band_px = width_mm / pixel_size / 8.0
        else:
            band_px = half_width / 2.0
    band_px = float(max(1.0, band_px))
    t = math.radians(direction)
    ex = np.array([-math.sin(t), math.cos(t)])          # (row, col) step along the axis
    ey = np.array([-math.cos(t), -math.sin(t)])         # across (90° counter-clockwise)
    # extent of the line inside the image
    nrow, ncol = img.shape
    ts = []
    for k in (0, 1):
        if abs(ex[k]) > 1e-12:
            lim = (nrow - 1) if k == 0 else (ncol - 1)
            ts += [(0.0 - centre[k]) / ex[k], (lim - centre[k]) / ex[k]]
    ts = np.sort(np.array(ts))
    inside = [tt for tt in ts
              if -1e-6 <= centre[0] + tt * ex[0] <= nrow - 1 + 1e-6
              and -1e-6 <= centre[1] + tt * ex[1] <= ncol - 1 + 1e-6]
    if len(inside) < 2:
        raise InputError(f"{source}: the capillary's centre line does not cross the image")
    t0, t1 = min(inside), max(inside)
    s = np.arange(math.ceil(t0), math.floor(t1) + 1, 1.0)
    offsets = np.linspace(-band_px / 2.0, band_px / 2.0, max(3, int(round(band_px)) | 1))
    acc = np.zeros(s.size)
    for o in offsets:
        pts = centre[:, None] + ex[:, None] * s[None, :] + ey[:, None] * o
        acc += ndimage.map_coordinates(img, pts, order=1, mode="nearest")
    grey = acc / offsets.size
    origin = centre + ex * s[0]
    prof = Profile(position=s - s[0], grey=grey, axis_deg=direction, centre_px=origin,
                   bottom=bottom, source=source, band_px=band_px)
    prof.notes.append(f"capillary axis {found_deg:.2f}° ({'given' if axis_deg is not None else 'found'}), "
                      f"bubble n = 1 at the {bottom} end")
    return prof
