"""Bubble borders on a centre-line grey profile: the central bright spot of each triple.

Paper (Ginot et al., "Experimental set-up et procedure"): "the contact zones between
neighbouring bubbles appear as three bright spots, surrounded by dark areas. The actual
border between two bubbles is the central bright spot." The detector makes no
assumption on the spots' width, spacing or contrast beyond these physical scales:

* each spot is narrower than W_C/4 (W_C the capillary's inner width, known in
  pixels) and a bubble's bright interior is longer than W_C/4;
* the lighting varies slowly on the scale of one bubble.

Steps (all in pixels, on a profile whose index 0 is the train bottom):

1. **Detrend** uneven lighting: divide by a running 90th percentile over 1.5 W_C
   (the bright bubble interiors), giving q ≈ 1 in bright parts.
2. **Dark zones**: a grey opening of q with a flat element of ~W_C/4 erases the
   narrow bright spots and keeps the dark surroundings (an opening keeps valleys of any
   width and removes bright features narrower than its element); zones are runs below
   an Otsu threshold of the opened profile. Each zone's outer extent runs to where the
   opening climbs 85% of the way back to the bright level (side spots may sit there).
3. **Triple by matched filtering**: the top-hat q − opening (inside the outer extent)
   holds the spots alone; it is correlated with unit-norm templates of three Gaussian
   spots (centre c, spacing d, width σ) over a grid of d and σ, c on a 0.25 px grid
   inside the zone; the response is an SNR for white noise (noise from the MAD of the
   profile's first differences). A triple is accepted above ``snr_min`` when its centre
   is a local maximum of the grey profile (a bright spot, not a zone edge); among
   near-best centres the one nearest the zone's middle wins (a lone spot also fits a
   template's side lobe).
4. **Central spot, sub-pixel**: least-squares fit of a Gaussian (σ free) on a linear
   baseline between the two dark gaps bounding the spot nearest c; the border is this
   position averaged with the triple's centre c by inverse variance (∝ SNR², the
   triple's weight halved as its side spots need not be symmetric).
5. Side spots: the next local maxima past the dark gaps on each side (spot count and
   spacing are reported, not used for the border).

Zones without a triple are train end caps at the ends of the train, or films whose
spots are invisible when they lie between two films (reported, border at the zone
middle, flagged).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from mwsim.errors import InputError

#: signal-to-noise ratio of the matched-filter response needed to accept a triple
SNR_MIN = 6.0


@dataclass
class DarkZone:
    """One dark zone of the profile (indices in px; ``stop`` exclusive)."""

    start: int
    stop: int
    depth: float                 # 1 − min of the opened, detrended profile
    kind: str = "unknown"        # "film", "film_without_spots", "cap", "outside", "edge"
    border: float | None = None  # border position (px) for films
    snr: float = 0.0
    spacing: float | None = None  # mean distance side spot – central spot (px)
    spot_width: float | None = None  # σ of the central spot's Gaussian fit (px)
    spots: int = 0               # spots seen (1..3): the central one and resolved sides
    touches_edge: bool = False
    flags: list = field(default_factory=list)

    @property
    def middle(self) -> float:
        """Middle of the zone, px."""
        return 0.5 * (self.start + self.stop - 1)

    @property
    def width(self) -> int:
        """Length of the zone, px."""
        return self.stop - self.start


@dataclass
class BorderDetection:
    """Result of :func:`detect_borders` (positions in px along the profile)."""

    zones: list
    q: np.ndarray            # detrended profile
    opened: np.ndarray       # opened detrended profile
    tophat: np.ndarray
    noise: float
    threshold: float
    scale_px: int

    @property
    def films(self):
        """The zones that are films (with or without visible spots), in profile order."""
        return [z for z in self.zones if z.kind in ("film", "film_without_spots")]

    @property
    def borders(self) -> np.ndarray:
        """Border positions of the films, px along the profile."""
        return np.array([z.border for z in self.films], dtype=np.float64)


def _odd(n):
    n = int(max(3, round(n)))
    return n if n % 2 else n + 1


def detrend(grey: np.ndarray, window: int) -> np.ndarray:
    """grey / (running 90th percentile over ``window`` px), ≈ 1 in bright parts."""
    from scipy import ndimage
    g = np.asarray(grey, dtype=np.float64)
    bg = ndimage.percentile_filter(g, 90, size=_odd(window), mode="reflect")
    bg = ndimage.uniform_filter1d(bg, _odd(window // 2), mode="reflect")
    floor = max(1e-12, 1e-6 * float(np.max(np.abs(g))))
    return g / np.maximum(bg, floor)


def otsu_threshold(values: np.ndarray, bins: int = 256) -> float:
    """Otsu's threshold (maximal between-class variance) of a 1-D sample, in its units."""
    v = np.asarray(values, dtype=np.float64)
    hist, edges = np.histogram(v, bins=bins)
    mids = 0.5 * (edges[1:] + edges[:-1])
    w0 = np.cumsum(hist)
    w1 = w0[-1] - w0
    m0 = np.cumsum(hist * mids)
    mt = m0[-1]
    with np.errstate(divide="ignore", invalid="ignore"):
        mu0 = m0 / w0
        mu1 = (mt - m0) / w1
        between = w0 * w1 * (mu0 - mu1) ** 2
    between[~np.isfinite(between)] = -1.0
    return float(edges[int(np.argmax(between)) + 1])


def noise_level(q: np.ndarray) -> float:
    """Robust white-noise σ from the MAD of first differences (1.4826 MAD/√2)."""
    d = np.diff(q)
    mad = np.median(np.abs(d - np.median(d)))
    return float(max(1.4826 * mad / np.sqrt(2.0), 1e-4))


def _triple_templates(max_spacing: float):
    """Grid of (d, σ) for the triple templates, px (d ≥ 2.2σ: three resolved spots)."""
    out = []
    for sg in (0.7, 1.0, 1.4, 2.0, 2.8):
        d = max(2.0, 2.2 * sg)
        while d <= max_spacing + 1e-9:
            out.append((d, sg))
            d += 0.5 if d < 6.0 else 1.0
    return out


def _gauss3(x, d, sg):
    return (np.exp(-0.5 * (x / sg) ** 2) + np.exp(-0.5 * ((x - d) / sg) ** 2)
            + np.exp(-0.5 * ((x + d) / sg) ** 2))


def _matched_filter(th: np.ndarray, lo: int, hi: int, zone_mid: float, max_spacing: float,
                    noise: float):
    """Best triple (c, d, σ, snr) with its centre c in [lo, hi).

    The response of the unit-norm template T_{d,σ} (three Gaussians at c − d, c, c + d)
    is Σ_i th_i T(i − c) / σ_noise on a 0.25 px grid of c: for white noise it has unit
    standard deviation. Among centres scoring within 10% of the best, the local maximum
    nearest the zone's middle wins (a lone spot also fits a template's side lobe).
    """
    n = th.size
    grid = np.arange(lo, hi, 0.25)
    if grid.size == 0:
        return None
    best = None
    for d, sg in _triple_templates(max_spacing):
        half = int(np.ceil(d + 3.5 * sg))
        a, b = max(0, lo - half), min(n, hi + half)
        x = np.arange(a, b, dtype=np.float64)[None, :] - grid[:, None]
        norm = np.sqrt(np.sqrt(np.pi) * sg * (3.0 + 4.0 * np.exp(-(d / sg) ** 2 / 4.0)
                                               + 2.0 * np.exp(-(d / sg) ** 2)))
        resp = (_gauss3(x, d, sg) @ th[a:b]) / (norm * noise)
        k = int(np.argmax(resp))
        if best is None or resp[k] > best[0]:
            best = (resp[k], resp, d, sg)
    snr, resp_b, d, sg = best
    near = np.flatnonzero(resp_b >= 0.9 * snr)
    runs = np.split(near, np.flatnonzero(np.diff(near) > 1) + 1)
    peaks = [r[np.argmax(resp_b[r])] for r in runs if r.size]
    k = min(peaks, key=lambda j: abs(grid[j] - zone_mid))
    c = float(grid[k])
    if 0 < k < grid.size - 1:           # parabolic interpolation of the response
        a, b, cc = resp_b[k - 1], resp_b[k], resp_b[k + 1]
        den = a - 2.0 * b + cc
        if den < 0:
            c += 0.25 * 0.5 * (a - cc) / den
    return c, float(d), float(sg), float(resp_b[k])


def _spot_window(qs: np.ndarray, c: float, reach: float, tol: float) -> tuple[int, int, int]:
    """(peak, left, right) indices of the bright spot nearest c on the smoothed profile:
    the local maximum within ±reach of c, and the local minima (dark gaps) bounding it,
    ignoring rises smaller than ``tol``."""
    n = qs.size
    a, b = max(1, int(np.floor(c - reach))), min(n - 2, int(np.ceil(c + reach)))
    maxima = [j for j in range(a, b + 1) if qs[j] >= qs[j - 1] and qs[j] >= qs[j + 1]]
    if not maxima:
        return -1, -1, -1
    j = min(maxima, key=lambda m: abs(m - c) - 0.05 * qs[m])
    lim = int(max(3, 3 * reach))
    left = j
    while left > 0 and j - left < lim and qs[left - 1] <= qs[left] + tol:
        left -= 1
    right = j
    while right < n - 1 and right - j < lim and qs[right + 1] <= qs[right] + tol:
        right += 1
    return j, left, right


def _refine_peak(q: np.ndarray, qs: np.ndarray, c: float, d: float, noise: float):
    """Sub-pixel position of the central spot and the t-statistic of its amplitude.

    The spot's window runs between the dark gaps that bound it (:func:`_spot_window`,
    leaving the side spots out); there a + b x + A g(x − c'; σ') (g a Gaussian) is
    fitted by least squares, c' scanned over the window's central part in 0.05 px steps
    (parabolic refinement of the residual), σ' over 0.6–3.5 px. Returns (c', t, σ').
    """
    n = q.size
    j, left, right = _spot_window(qs, c, max(1.5, d / 3.0), 0.25 * noise)
    if j < 0:
        return c, 0.0, None
    left, right = max(0, min(left, j - 2)), min(n - 1, max(right, j + 2))
    i = np.arange(left, right + 1)
    y = q[i]
    span = max(1.0, 0.3 * (right - left))
    cs = np.arange(j - span, j + span + 1e-9, 0.05)
    x = np.broadcast_to(i[None, :] - j, (cs.size, i.size)).astype(np.float64)
    yb = np.broadcast_to(y, (cs.size, i.size))
    best = None
    for s_try in (0.6, 0.8, 1.0, 1.3, 1.7, 2.2, 2.8, 3.5):
        g = np.exp(-0.5 * ((i[None, :] - cs[:, None]) / s_try) ** 2)
        X = np.stack([np.ones_like(g), x, g], axis=-1)
        XtX = np.einsum("gwi,gwj->gij", X, X) + 1e-12 * np.eye(3)
        inv = np.linalg.inv(XtX)
        beta = np.einsum("gij,gwj,gw->gi", inv, X, yb)
        resid = np.sum((np.einsum("gwi,gi->gw", X, beta) - yb) ** 2, axis=1)
        resid = np.where(beta[:, 2] > 0, resid, np.inf)
        k = int(np.argmin(resid))
        if np.isfinite(resid[k]) and (best is None or resid[k] < best[0]):
            best = (resid[k], k, resid, beta, inv, s_try)
    if best is None:
        return c, 0.0, None
    _, k, resid, beta, inv, s_fit = best
    tstat = float(beta[k, 2] / (noise * np.sqrt(max(inv[k, 2, 2], 1e-300))))
    pos = float(cs[k])
    if 0 < k < cs.size - 1 and np.all(np.isfinite(resid[k - 1:k + 2])):
        a, b, cc = resid[k - 1], resid[k], resid[k + 1]
        den = a - 2 * b + cc
        if den > 0:
            pos += 0.05 * 0.5 * (a - cc) / den
    return pos, tstat, float(s_fit)


def _outer_extent(opened: np.ndarray, z, level: float = 0.85) -> tuple[int, int]:
    """[a, b) around zone z where the opened profile stays below floor + level·(bright −
    floor), bright the median of the opened profile within one zone width outside."""
    n = opened.size
    floor = float(opened[z.start:z.stop].min())
    w = max(3, z.width)
    outside = np.concatenate([opened[max(0, z.start - 2 * w):max(0, z.start - w)],
                              opened[min(n, z.stop + w):min(n, z.stop + 2 * w)]])
    bright = float(np.median(outside)) if outside.size else 1.0
    lim = floor + level * (bright - floor)
    a = z.start
    while a > 0 and opened[a - 1] < lim and z.start - a < 2 * w:
        a -= 1
    b = z.stop
    while b < n and opened[b] < lim and b - z.stop < 2 * w:
        b += 1
    return a, b


def _is_bright_spot(qs: np.ndarray, x: float, tol: float) -> bool:
    """A bright spot is a local maximum of the (lightly smoothed) grey profile itself,
    within ``tol`` px of x: edges of the dark zone are not."""
    n = qs.size
    a, b = max(1, int(np.floor(x - tol))), min(n - 2, int(np.ceil(x + tol)))
    return any(qs[j] >= qs[j - 1] and qs[j] >= qs[j + 1] for j in range(a, b + 1))


def _side_spots(qs: np.ndarray, pos: float, a: int, b: int, noise: float) -> list:
    """Positions of the side spots: on each side of the central spot, past the dark gap
    (local minimum) next to it, the next local maximum of the smoothed profile within
    [a, b), if it rises above the gap by more than 3 noise levels."""
    n = qs.size
    j = int(round(pos))
    j = max(1, min(n - 2, j))
    out = []
    for step in (-1, 1):
        k = j
        while a < k < b - 1 and qs[k + step] <= qs[k]:      # down into the gap
            k += step
        gap = k
        while a < k < b - 1 and qs[k + step] >= qs[k]:      # up to the side spot
            k += step
        if k != gap and qs[k] - qs[gap] > 3.0 * noise and a < k < b - 1:
            out.append(float(k))
    return out


def find_dark_zones(q: np.ndarray, scale_px: int):
    """(zones, opened profile, threshold): runs below an Otsu threshold of the opening."""
    from scipy import ndimage
    opened = ndimage.grey_opening(q, size=_odd(scale_px), mode="reflect")
    thr = otsu_threshold(opened)
    below = opened < thr
    labels, count = ndimage.label(below)
    zones = []
    for k in range(1, count + 1):
        ii = np.flatnonzero(labels == k)
        if ii.size < 2:
            continue
        z = DarkZone(start=int(ii[0]), stop=int(ii[-1]) + 1,
                     depth=float(1.0 - opened[ii].min()))
        z.touches_edge = z.start == 0 or z.stop == q.size
        zones.append(z)
    # dark zones much shallower than the typical one are noise, not zones
    if zones:
        typical = np.median([z.depth for z in zones])
        zones = [z for z in zones if z.depth > 0.35 * typical]
    return zones, opened, thr


def detect_borders(grey, width_px: float, snr_min: float = SNR_MIN) -> BorderDetection:
    """Dark zones and the border (central spot of each triple) on a profile, in px.

    Parameters
    ----------
    grey : (m,) array
        Grey values along the centre line, 1 px apart, index 0 at the train bottom.
    width_px : float
        The capillary's inner width W_C in pixels (sets the detrending window 1.5 W_C and
        the opening element W_C/4).
    snr_min : float
        Matched-filter signal-to-noise ratio needed to accept a triple (default 6).
    """
    g = np.asarray(grey, dtype=np.float64)
    if not np.isfinite(width_px) or width_px < 10:
        raise InputError(f"capillary width is {width_px:.3g} px; at least 10 px are needed "
                         f"(check --width and --pixel-size)")
    if g.size < 2 * width_px:
        raise InputError(f"profile of {g.size} px is shorter than two capillary widths "
                         f"({2 * width_px:.0f} px): no bubble train to analyse")
    scale = _odd(width_px / 4.0)
    q = detrend(g, int(round(1.5 * width_px)))
    zones, opened, thr = find_dark_zones(q, scale)
    th = np.maximum(q - opened, 0.0)
    noise = noise_level(q)
    from scipy import ndimage
    qs = ndimage.gaussian_filter1d(q, 0.7)
    for z in zones:
        # triple centres inside the zone, ≥ 1 px from its edges; side spots may sit on
        # the zone's flanks, outside the part below threshold but inside its outer extent
        lo, hi = z.start + 1, z.stop - 1
        a, b = _outer_extent(opened, z)
        thz = np.zeros_like(th)
        thz[a:b] = th[a:b]
        max_spacing = max(2.5, 0.5 * (b - a))
        mf = _matched_filter(thz, lo, hi, z.middle, max_spacing, noise) if hi > lo else None
        if mf is not None and mf[3] >= snr_min:
            c, d, sg, snr = mf
            pos, tstat, s_fit = _refine_peak(q, qs, c, d, noise)
            central_found = tstat >= 3.0 and abs(pos - c) <= max(2.0, d / 2.0)
        if (mf is not None and mf[3] >= snr_min and z.start <= (pos if central_found else c) < z.stop
                and _is_bright_spot(qs, pos if central_found else c, max(1.5, sg))):
            z.kind = "film"
            # the central spot's fit, averaged with the triple's centre by inverse
            # variance (position variance ∝ 1/SNR²; the triple's weight halved for a
            # possible asymmetry of the side spots)
            if central_found:
                w_c, w_t = tstat ** 2, 0.5 * snr ** 2
                z.border = (w_c * pos + w_t * c) / (w_c + w_t)
            else:
                z.border = c
            sides = _side_spots(qs, z.border, a, b, noise)
            z.snr = snr
            z.spots = 1 + len(sides)
            z.spacing = float(np.mean([abs(x - z.border) for x in sides])) if sides else None
            z.spot_width = s_fit if central_found else sg
            if z.spots < 3:
                z.flags.append("incomplete_triple")
            if not central_found:
                z.flags.append("central_spot_not_resolved")
        else:
            z.snr = 0.0 if mf is None else mf[3]
            z.kind = "no_spots"
    _classify_spotless(zones)
    return BorderDetection(zones=zones, q=q, opened=opened, tophat=th, noise=noise,
                           threshold=thr, scale_px=scale)


def _classify_spotless(zones):
    """Spotless zones between films are films without visible spots; at the ends, caps."""
    film_idx = [k for k, z in enumerate(zones) if z.kind == "film"]
    for k, z in enumerate(zones):
        if z.kind != "no_spots":
            continue
        if film_idx and film_idx[0] < k < film_idx[-1]:
            z.kind = "film_without_spots"
            z.border = z.middle
            z.flags.append("film_without_spots")
        elif z.touches_edge:
            z.kind = "edge"
        else:
            z.kind = "cap"
    # zones beyond the outermost caps lie outside the train
    caps = [k for k, z in enumerate(zones) if z.kind == "cap"]
    if film_idx:
        below = [k for k in caps if k < film_idx[0]]
        above = [k for k in caps if k > film_idx[-1]]
        for k, z in enumerate(zones):
            if z.kind in ("cap", "edge"):
                if (below and k < below[-1]) or (above and k > above[0]):
                    z.kind = "outside"
