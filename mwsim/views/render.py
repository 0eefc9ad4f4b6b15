"""pyvista scenes of a frame: deformed bubbles, force network, walls, periodic box.

Off screen (no display) pyvista renders through Mesa's EGL; this module selects
``VTK_DEFAULT_OPENGL_WINDOW=vtkEGLRenderWindow`` when no display exists (before VTK is
imported), which also silences VTK's X warning. Movies go through imageio-ffmpeg.

Scene content (:func:`add_view_actors`):

* bubbles: each in its Morse-Witten shape (:mod:`mwsim.views.shapes`), all merged into
  ONE mesh actor, coloured per bubble by ``color_by`` ("pressure": virial pressure Π_b in
  γ/R0; "max_force": largest contact force f in γR; "none") with a colour bar. Scenes with
  more than ``SHAPE_BUBBLES`` (2000) bubbles are drawn as undeformed spheres in one glyph
  actor, and above ``FAST_PATH_BUBBLES`` (10⁴) they take the fast path: one
  ``points_gaussian`` actor drawn as spheres whose radius is the bubble radius (scale array
  "radius", scale factor 1: checked against meshed spheres pixel for pixel in
  tests/test_views_render.py); ``style=`` forces any of the three.
* force network: for each loaded contact, the segments centroid → contact centre on both
  sides, as tubes of radius r = r_min + (r_max − r_min) F/F_max (``tube_radius`` in units
  of the mean bubble radius, default (0.03, 0.18)), one actor, colour ``network_color``.
  With the network shown, bubbles are drawn translucent (``bubble_opacity``, default 0.35)
  so that the tubes inside them are seen.
* walls: translucent rectangles covering the scene's extent; periodic box: outline of
  [0, L) on the periodic axes (the bubbles' extent on the open ones).
* gravity (scenes with Bo > 0): an arrow along ĝ beyond the scene's upper end, labelled
  with Bo; the camera's up direction is −ĝ, so that a tilted capillary is drawn tilted
  and gravity points down the picture (:func:`set_camera`).
* colour bar: horizontal, in a band at the bottom of the picture that the scene leaves
  free (``COLOR_BAR_BAND``): the bar drawn by VTK without text, its labels below it and
  its title above it as text actors placed here (VTK's own horizontal layout lets labels
  and title run into the bar).
"""

from __future__ import annotations

import os
import sys

import numpy as np

from mwsim.errors import InputError, MwsimError

#: Above this many bubbles, bubbles are drawn by the fast path (one points actor).
FAST_PATH_BUBBLES = 10_000
#: Up to this many bubbles, each is drawn in its Morse-Witten shape (merged in one mesh);
#: between it and FAST_PATH_BUBBLES as sphere glyphs (one actor), since each bubble's shape
#: is meshed in numpy for every frame, too slow for 10⁴ bubbles per frame.
SHAPE_BUBBLES = 2_000
STYLES = ("shapes", "glyphs", "points")
#: Default colour of the contact tubes (absent from the default colour map viridis).
NETWORK_COLOR = "crimson"
BACKGROUND = "white"
#: Fraction of the picture's height kept free for the colour bar at the bottom.
COLOR_BAR_BAND = 0.16
#: Colour-bar layout, fractions of the picture (bottom up): labels, bar, title.
_BAR_X = (0.2, 0.8)
_LABELS_Y = 0.012
_BAR_Y = (0.055, 0.095)
_TITLE_Y = 0.105
_BAR_LABELS = 4
GRAVITY_COLOR = "navy"


class NoDisplayError(MwsimError, RuntimeError):
    """An interactive window was asked for but no display exists."""


def has_display() -> bool:
    """True where an interactive window can open (X11/Wayland set, or macOS/Windows)."""
    if sys.platform.startswith(("win", "darwin")):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def import_pyvista(off_screen: bool = True):
    """Import pyvista, choosing EGL off screen when no display exists."""
    if off_screen and not has_display():
        os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")
    try:
        import pyvista as pv
    except ImportError as exc:  # pragma: no cover - depends on the installation
        raise MwsimError("rendering needs pyvista, the view extra: pip install -e '.[view]' "
                         "in the mwsim clone") from exc
    if off_screen:
        pv.OFF_SCREEN = True
    return pv


def _level_for(n: int) -> int:
    """Icosphere level of the bubble meshes by scene size (vertices per bubble)."""
    if n <= 20:
        return 4        # 2562 vertices per bubble
    if n <= 300:
        return 3        # 642
    return 2            # 162


def bubble_mesh(view, level: int | None = None, color_by: str = "max_force"):
    """One PolyData with every bubble in its MW shape (point data: bubble, value, on_contact)."""
    pv = import_pyvista()
    from mwsim.views.shapes import scene_shapes

    lev = _level_for(view.n_bubbles) if level is None else level
    sh = scene_shapes(view.positions, view.radii, view.offsets, view.entry_dir, view.entry_f,
                      level=lev)
    faces = np.hstack([np.full((sh.faces.shape[0], 1), 3), sh.faces]).ravel()
    mesh = pv.PolyData(sh.points, faces)
    mesh.point_data["bubble"] = sh.bubble
    mesh.point_data["on_contact"] = (sh.label >= 0).astype(np.int8)
    values, _ = view.color_values(color_by)
    if values is not None:
        mesh.point_data["value"] = values[sh.bubble]
    return mesh


def bubble_points(view, color_by: str = "max_force"):
    """Fast path: one point per bubble with a "radius" array (undeformed spheres)."""
    pv = import_pyvista()
    pts = pv.PolyData(np.asarray(view.positions, dtype=float))
    pts.point_data["radius"] = view.radii
    values, _ = view.color_values(color_by)
    if values is not None:
        pts.point_data["value"] = values
    return pts


def bubble_glyphs(view, color_by: str = "max_force", resolution: int = 12):
    """Undeformed spheres of radius R_b (scene length unit) as one glyph mesh (the mid-size
    path); ``resolution``: the sphere's θ and φ divisions."""
    pv = import_pyvista()
    sphere = pv.Sphere(radius=1.0, theta_resolution=resolution, phi_resolution=resolution)
    return bubble_points(view, color_by).glyph(geom=sphere, scale="radius", orient=False)


def network_segments(view):
    """(points (2S,3), force (S,)) of the centroid → contact-centre segments of loaded
    contacts (points in the scene's length unit, force f in γR)."""
    load = view.force > 0
    a = view.a[load]
    b = view.b[load]
    F = view.force[load]
    seg_a = np.stack([view.positions[a], view.point_a[load]], axis=1)
    pair = b >= 0
    seg_b = np.stack([view.positions[b[pair]], view.point_b[load][pair]], axis=1)
    segs = np.concatenate([seg_a, seg_b])
    return segs.reshape(-1, 3), np.concatenate([F, F[pair]])


def network_tubes(view, tube_radius=(0.03, 0.18), sides: int = 12):
    """Tubes of the force network, radius r_min + (r_max − r_min) F/F_max, ``tube_radius``
    = (r_min, r_max) in units of the mean bubble radius; None without loaded contacts."""
    pv = import_pyvista()
    pts, F = network_segments(view)
    if F.size == 0:
        return None
    rmin, rmax = (float(v) * float(np.mean(view.radii)) for v in tube_radius)
    if not (0 < rmin <= rmax):
        raise InputError(f"tube_radius must be (r_min, r_max) with 0 < r_min ≤ r_max, got {tube_radius}")
    s = F.size
    lines = np.column_stack([np.full(s, 2), 2 * np.arange(s), 2 * np.arange(s) + 1]).ravel()
    poly = pv.PolyData(pts, lines=lines)
    rad = rmin + (rmax - rmin) * F / F.max()
    poly.point_data["tube_radius"] = np.repeat(rad, 2)
    poly.point_data["force"] = np.repeat(F, 2)
    return poly.tube(scalars="tube_radius", absolute=True, n_sides=sides, capping=True)


def _extent(view, pad: float = 0.15):
    """(lo, hi) corners of the bubbles' bounding box, padded by pad·R_max, grown to the box."""
    r = float(view.radii.max()) if view.n_bubbles else 1.0
    lo = view.positions.min(axis=0) - r * (1 + pad) if view.n_bubbles else -np.ones(3)
    hi = view.positions.max(axis=0) + r * (1 + pad) if view.n_bubbles else np.ones(3)
    edges = view.box_edges
    lo = np.where(edges > 0, np.minimum(lo, 0.0), lo)
    hi = np.where(edges > 0, np.maximum(hi, edges), hi)
    if view.is_triclinic:                       # grown to the parallelepiped's corners
        corners = parallelepiped_corners(view, lo, hi)
        lo = np.where(edges > 0, np.minimum(lo, corners.min(axis=0)), lo)
        hi = np.where(edges > 0, np.maximum(hi, corners.max(axis=0)), hi)
    return lo, hi


def _walled_extent(view):
    """The padded bubble extent, cut by the axis-aligned walls (nothing is drawn beyond one)."""
    lo, hi = _extent(view)
    _, pts, nrm = view.walls
    for p, n in zip(pts, nrm):
        n = n / np.linalg.norm(n)
        k = int(np.argmax(np.abs(n)))
        if abs(abs(n[k]) - 1.0) < 1e-12:
            if n[k] > 0:
                lo[k] = max(lo[k], p[k])
            else:
                hi[k] = min(hi[k], p[k])
    return lo, hi


def gravity_arrow(view):
    """(arrow mesh, tail, tip) of the gravity arrow, or None without gravity (Bo = 0).

    The arrow, of length 2⟨R⟩ along ĝ, sits beyond the end of the scene's longest extent
    that lies against gravity (a capillary's upper end), clear of the bubbles.
    """
    if not view.has_gravity or not view.n_bubbles:
        return None
    pv = import_pyvista()
    g = view.gravity
    lo, hi = _walled_extent(view)
    r = float(np.mean(view.radii))
    length = 2.0 * r
    k = int(np.argmax(hi - lo))
    up_end = hi[k] if g[k] <= 0 else lo[k]
    centre = 0.5 * (lo + hi)
    centre[k] = up_end + np.sign(-g[k] or 1.0) * (0.8 * r + 0.5 * length * abs(g[k]))
    tail, tip = centre - 0.5 * length * g, centre + 0.5 * length * g
    mesh = pv.Arrow(start=tail, direction=g, scale=length, tip_length=0.3, tip_radius=0.12,
                    shaft_radius=0.04)
    return mesh, tail, tip


def _text_2d(plotter, text: str, x: float, y: float, size: int):
    """A black text actor centred at x, bottom at y (fractions of the picture)."""
    import vtk

    actor = vtk.vtkTextActor()
    actor.SetInput(text)
    actor.SetTextScaleModeToNone()
    coord = actor.GetPositionCoordinate()
    coord.SetCoordinateSystemToNormalizedViewport()
    coord.SetValue(x, y)
    prop = actor.GetTextProperty()
    prop.SetFontSize(int(size))
    prop.SetColor(0.0, 0.0, 0.0)
    prop.SetJustificationToCentered()
    prop.SetVerticalJustificationToBottom()
    plotter.add_actor(actor, reset_camera=False)
    return actor


def _color_bar_text(plotter, title: str, clim) -> None:
    """The colour bar's labels (below the bar) and title (above it); the bar itself is
    VTK's, stripped of its own text."""
    bar = plotter.scalar_bars[title]
    bar.SetTitle("")
    bar.SetBarRatio(1.0)
    bar.DrawTickLabelsOff()
    h = plotter.window_size[1]
    lo, hi = (float(v) for v in clim)
    for t in np.linspace(0.0, 1.0, _BAR_LABELS):
        x = _BAR_X[0] + t * (_BAR_X[1] - _BAR_X[0]) * 0.99
        _text_2d(plotter, f"{lo + t * (hi - lo):.3g}", x, _LABELS_Y, max(8, round(0.024 * h)))
    _text_2d(plotter, title, 0.5, _TITLE_Y, max(9, round(0.027 * h)))


def wall_meshes(view):
    """A translucent rectangle per wall, covering the (walled) scene extent in its plane."""
    pv = import_pyvista()
    _, pts, nrm = view.walls
    lo, hi = _walled_extent(view)
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
                        for z in (lo[2], hi[2])])
    out = []
    for p, n in zip(pts, nrm):
        n = n / np.linalg.norm(n)
        a = np.eye(3)[int(np.argmin(np.abs(n)))]
        u = np.cross(n, a)
        u /= np.linalg.norm(u)
        v = np.cross(n, u)
        rel = corners - p
        cu, cv = rel @ u, rel @ v
        quad = np.array([p + cu.min() * u + cv.min() * v, p + cu.max() * u + cv.min() * v,
                         p + cu.max() * u + cv.max() * v, p + cu.min() * u + cv.max() * v])
        out.append(pv.PolyData(quad, faces=[4, 0, 1, 2, 3]))
    return out


def parallelepiped_corners(view, lo, hi):
    """(8,3) corners of the cell: origin 0 on the periodic axes (lo on open ones), edges the
    periodic rows of the box matrix and the bubble extent hi − lo along each open axis;
    corner q = Σ_k bit_k(q) edge_k."""
    periodic = view.box_edges > 0
    E = view.box_matrix.copy()
    for k in range(3):
        if not periodic[k]:
            E[k] = 0.0
            E[k, k] = hi[k] - lo[k]
    origin = np.where(periodic, 0.0, lo)
    bits = np.array([[(q >> k) & 1 for k in range(3)] for q in range(8)], dtype=np.float64)
    return origin + bits @ E


def _parallelepiped(pv, view, lo, hi):
    pts = parallelepiped_corners(view, lo, hi)
    # the 12 edges join corners that differ in one bit
    pairs = [(q, q | (1 << k)) for q in range(8) for k in range(3) if not q & (1 << k)]
    lines = np.array([[2, p, r] for p, r in pairs]).ravel()
    return pv.PolyData(pts, lines=lines)


def box_outline(view):
    """Outline of the periodic box ([0, L) on periodic axes, bubble extent elsewhere), or None;
    a tilted box as its parallelepiped (the twelve edges of the cell spanned by a, b, c)."""
    if not np.any(view.box_edges > 0):
        return None
    pv = import_pyvista()
    lo, hi = _extent(view, pad=0.0)
    if view.is_triclinic:
        return _parallelepiped(pv, view, lo, hi)
    lo = np.where(view.box_edges > 0, 0.0, lo)
    hi = np.where(view.box_edges > 0, view.box_edges, hi)
    return pv.Box(bounds=(lo[0], hi[0], lo[1], hi[1], lo[2], hi[2])).outline()


def add_view_actors(plotter, view, *, color_by: str = "max_force", cmap: str = "viridis",
                    clim=None, network: bool = True, walls: bool = True, box: bool = True,
                    level: int | None = None, style: str | None = None,
                    bubble_opacity: float | None = None, network_color: str = NETWORK_COLOR,
                    tube_radius=(0.03, 0.18), scalar_bar: bool = True) -> dict:
    """Add a frame's actors (bubbles, force network, walls, box, gravity) to a pyvista
    ``plotter``; returns {"bubbles", "network", "walls", "box", "gravity"} (the actors,
    None or [] where absent).

    ``view``: a :class:`mwsim.views.scene.FrameView` (lengths in its scene unit).
    ``color_by``: "pressure" (Π_b, γ/R0), "max_force" (f, γR) or "none". ``style``:
    "shapes" (MW meshes), "glyphs" (spheres, one actor) or "points" (one points_gaussian
    actor); None picks by size: shapes up to SHAPE_BUBBLES, glyphs up to
    FAST_PATH_BUBBLES, points above. ``clim``: colour range in the unit of ``color_by``
    (default: the frame's min/max; pass one for a movie so colours mean the same
    throughout). ``tube_radius``: (r_min, r_max) of the network tubes in units of the mean
    bubble radius; ``bubble_opacity`` in (0, 1] (default 0.35 with the network, else 1).
    """
    values, title = view.color_values(color_by)
    if style is None:
        n = view.n_bubbles
        style = "shapes" if n <= SHAPE_BUBBLES else "glyphs" if n <= FAST_PATH_BUBBLES else "points"
    if style not in STYLES:
        raise InputError(f"style must be one of {', '.join(STYLES)}, got {style!r}")
    opacity = (0.35 if network else 1.0) if bubble_opacity is None else float(bubble_opacity)
    if not 0.0 < opacity <= 1.0:
        raise InputError(f"bubble_opacity must be in (0, 1], got {opacity}")
    actors = {"bubbles": None, "network": None, "walls": [], "box": None, "gravity": None}
    if clim is None and values is not None and len(values):
        lo, hi = float(np.min(values)), float(np.max(values))
        if hi - lo <= 1e-9 * max(1.0, abs(hi)):      # equal values (a crystal): one colour
            pad = 0.05 * max(abs(hi), 1e-12)
            clim = (lo - pad, hi + pad)
    if view.n_bubbles:
        kw = dict(cmap=cmap, clim=clim, show_scalar_bar=scalar_bar and values is not None,
                  opacity=opacity)
        if values is not None:
            kw["scalars"] = "value"
            kw["scalar_bar_args"] = {"title": title, "vertical": False,
                                     "position_x": _BAR_X[0], "position_y": _BAR_Y[0],
                                     "width": _BAR_X[1] - _BAR_X[0],
                                     "height": _BAR_Y[1] - _BAR_Y[0], "color": "black",
                                     "n_labels": 0, "fmt": "%.3g"}
        else:
            kw["color"] = "lightsteelblue"
        if style == "points":
            pts = bubble_points(view, color_by)
            act = plotter.add_mesh(pts, style="points_gaussian", render_points_as_spheres=True,
                                   emissive=False, **kw)
            act.mapper.scale_array = "radius"
            act.mapper.scale_factor = 1.0
        elif style == "glyphs":
            act = plotter.add_mesh(bubble_glyphs(view, color_by), smooth_shading=True, **kw)
        else:
            mesh = bubble_mesh(view, level, color_by)
            act = plotter.add_mesh(mesh, smooth_shading=True, split_sharp_edges=True, **kw)
        actors["bubbles"] = act
        if kw["show_scalar_bar"]:
            _color_bar_text(plotter, title, act.mapper.scalar_range)
    if network:
        tubes = network_tubes(view, tube_radius)
        if tubes is not None:
            actors["network"] = plotter.add_mesh(tubes, color=network_color, smooth_shading=True)
    if walls:
        for m in wall_meshes(view):
            actors["walls"].append(plotter.add_mesh(m, color="lightgray", opacity=0.18))
    if box:
        outline = box_outline(view)
        if outline is not None:
            actors["box"] = plotter.add_mesh(outline, color="black", line_width=2)
    arrow = gravity_arrow(view)
    if arrow is not None:
        mesh, tail, _ = arrow
        actors["gravity"] = plotter.add_mesh(mesh, color=GRAVITY_COLOR)
        plotter.add_point_labels([tail], [f"gravity, Bo = {view.bond:.3g}"], font_size=12,
                                 text_color=GRAVITY_COLOR, shape=None, show_points=False,
                                 always_visible=True)
    return actors


def _level_iso(plotter, gravity) -> None:
    """The iso camera made level: looking horizontally (⟂ ĝ) from the iso azimuth, so
    that what rises in the scene rises in the picture."""
    iso = np.ones(3) / np.sqrt(3.0)
    h = iso - np.dot(iso, gravity) * gravity
    if np.linalg.norm(h) < 0.1:                   # gravity along the iso diagonal
        h = np.cross(gravity, [1.0, 0.0, 0.0] if abs(gravity[0]) < 0.9 else [0.0, 1.0, 0.0])
    plotter.camera_position = [tuple(h / np.linalg.norm(h)), (0.0, 0.0, 0.0), tuple(-gravity)]


def _gravity_up(plotter, gravity) -> None:
    """Turn the camera about its view direction so that −ĝ points up the picture (where
    the view direction is not along gravity)."""
    cam = plotter.camera
    d = np.asarray(cam.focal_point, float) - np.asarray(cam.position, float)
    d /= np.linalg.norm(d)
    up = -gravity - np.dot(-gravity, d) * d
    if np.linalg.norm(up) > 0.1:
        cam.up = tuple(up / np.linalg.norm(up))


def _leave_band_for_color_bar(plotter) -> None:
    """Shrink and lift the scene so that the bottom COLOR_BAR_BAND of the picture is free."""
    b = 2.0 * COLOR_BAR_BAND                 # the band in viewport units ([-1, 1])
    zoom = 1.0 - 0.5 * b
    plotter.camera.zoom(zoom)
    plotter.camera.SetWindowCenter(0.0, -0.5 * b)


def set_camera(plotter, view: str = "iso", frame=None):
    """Point the camera along ``view`` (iso, xy, xz, yz) at the frame's (walled) extent.

    With gravity (Bo > 0) −ĝ is up (a tilted capillary is drawn tilted; "iso" then looks
    horizontally from the iso azimuth) and the gravity arrow is in the picture; with a
    colour bar the scene leaves its band free.
    """
    views = {"iso": None, "xy": "xy", "xz": "xz", "yz": "yz"}
    if view not in views:
        raise InputError(f"camera must be one of {', '.join(views)}, got {view!r}")
    if view == "iso":
        plotter.camera_position = "iso"
    else:
        getattr(plotter, f"view_{view}")()
    if frame is not None and frame.has_gravity:
        if view == "iso":
            _level_iso(plotter, frame.gravity)
        _gravity_up(plotter, frame.gravity)
    if frame is not None and frame.n_bubbles:
        lo, hi = _walled_extent(frame)
        arrow = gravity_arrow(frame)
        if arrow is not None:
            ends = np.array(arrow[1:])
            lo, hi = np.minimum(lo, ends.min(axis=0)), np.maximum(hi, ends.max(axis=0))
        plotter.reset_camera(bounds=(lo[0], hi[0], lo[1], hi[1], lo[2], hi[2]))
    else:
        plotter.reset_camera()
    if len(plotter.scalar_bars):
        _leave_band_for_color_bar(plotter)


def _check_size(window_size):
    w, h = (int(v) for v in window_size)
    if w < 16 or h < 16 or w > 8192 or h > 8192:
        raise InputError(f"window size must be two integers in 16..8192, got {window_size}")
    return w, h


def make_plotter(window_size=(800, 600), off_screen: bool = True):
    """A pyvista Plotter of ``window_size`` (width, height in pixels, 16..8192) on the
    report's background colour; off screen unless ``off_screen`` is False."""
    pv = import_pyvista(off_screen)
    pl = pv.Plotter(off_screen=off_screen, window_size=_check_size(window_size))
    pl.set_background(BACKGROUND)
    return pl


def render_view(view, out=None, *, window_size=(800, 600), camera: str = "iso", **scene):
    """Render a FrameView off screen; write a PNG to ``out`` if given; return the RGB image."""
    pl = make_plotter(window_size)
    try:
        add_view_actors(pl, view, **scene)
        set_camera(pl, camera, view)
        img = pl.screenshot(filename=None, return_img=True)
    finally:
        pl.close()
    if out is not None:
        import imageio.v3 as iio

        iio.imwrite(os.fspath(out), img)
    return img


def render_frame(path, out=None, frame: int = -1, **opts):
    """Render frame ``frame`` of an H5MD trajectory off screen (``out``: PNG path; ``opts``:
    those of :func:`render_view` and :func:`add_view_actors`); returns the RGB image."""
    from mwsim.views.scene import load_frame

    return render_view(_load(path, frame, load_frame), out, **opts)


def _load(path, frame, loader):
    return loader(path, frame)


def render_movie(path, out, frames=None, *, fps: float = 10.0, window_size=(640, 480),
                 camera: str = "iso", color_by: str = "max_force", clim=None, **scene) -> int:
    """Write an MP4 (imageio-ffmpeg) of ``frames`` (default all) of a trajectory.

    The camera is set on the first frame and kept; the colour range ``clim`` defaults to
    the min/max over the frames. Returns the number of frames written.
    """
    from mwsim.views.scene import frame_count, load_frame

    n = _load(path, 0, lambda p, _: frame_count(p))
    idx = list(range(n)) if frames is None else [int(i) for i in frames]
    if not idx:
        raise InputError("frames: no frame to write")
    for i in idx:
        if not -n <= i < n:
            raise InputError(f"frames: frame {i} out of range 0..{n - 1}")
    if not fps > 0:
        raise InputError(f"fps must be > 0, got {fps}")
    w, h = _check_size(window_size)
    w, h = w - w % 16, h - h % 16    # ffmpeg's macro blocks: no resizing, no warning
    views = [load_frame(path, i) for i in idx]
    if clim is None and color_by != "none":
        vals = np.concatenate([v.color_values(color_by)[0] for v in views])
        clim = (float(vals.min()), float(max(vals.max(), vals.min() + 1e-12)))
    import imageio.v2 as imageio

    pl = make_plotter((w, h))
    writer = imageio.get_writer(os.fspath(out), fps=fps, codec="libx264", quality=7,
                                macro_block_size=16)
    try:
        for k, v in enumerate(views):
            pl.clear_actors()
            add_view_actors(pl, v, color_by=color_by, clim=clim, **scene)
            if k == 0:
                set_camera(pl, camera, v)
            writer.append_data(pl.screenshot(return_img=True))
    finally:
        writer.close()
        pl.close()
    return len(views)


def view_interactive(path, frame: int = -1, **scene) -> None:
    """Open an interactive window on a frame; NoDisplayError where no display exists."""
    if not has_display():
        raise NoDisplayError("no display: neither DISPLAY nor WAYLAND_DISPLAY is set, so no "
                             "interactive window can open; use `mwsim render` for a PNG/MP4 "
                             "(or ssh -X / a desktop session)")
    from mwsim.views.scene import load_frame

    v = _load(path, frame, load_frame)
    pl = make_plotter(off_screen=False)
    add_view_actors(pl, v, **scene)
    pl.add_text(f"step {v.step}: {v.n_bubbles} bubbles, {int((v.force > 0).sum())} loaded contacts",
                font_size=10, color="black")
    set_camera(pl, "iso", v)
    pl.show()


def project(plotter, points) -> np.ndarray:
    """Pixel (column, row) of world points in ``plotter``'s screenshot (row 0 at the top)."""
    import vtk

    ren = plotter.renderer
    coord = vtk.vtkCoordinate()
    coord.SetCoordinateSystemToWorld()
    h = plotter.window_size[1]
    out = []
    for p in np.asarray(points, dtype=float).reshape(-1, 3):
        coord.SetValue(*p)
        x, y = coord.GetComputedDoubleDisplayValue(ren)
        out.append((x, h - 1 - y))
    return np.array(out)
