"""Off-screen rendering: image content, fast path, movies, the view command."""

import numpy as np
import pytest

pv = pytest.importorskip("pyvista")

from mwsim.cli import main  # noqa: E402
from mwsim.views import examples, render  # noqa: E402
from mwsim.views.scene import frame_view, load_frame  # noqa: E402

SIZE = (400, 400)


@pytest.fixture(scope="module")
def train(tmp_path_factory):
    path = tmp_path_factory.mktemp("views") / "train.h5"
    examples.write_capillary_train(path, n_bubbles=4, confinement=0.91, bond=0.03, frames=3)
    return path


def shot(view, points=(), camera="xz", **scene):
    """(image, pixels of points, actors, colour-bar titles, number of 3D actors)."""
    import vtk

    pl = render.make_plotter(SIZE)
    try:
        actors = render.add_view_actors(pl, view, **scene)
        render.set_camera(pl, camera, view)
        img = pl.screenshot(return_img=True)
        px = render.project(pl, points) if len(points) else np.zeros((0, 2))
        bars = list(pl.scalar_bars.keys())
        n_actors = sum(not isinstance(a, vtk.vtkActor2D) for a in pl.renderer.actors.values())
    finally:
        pl.close()
    return img.astype(int), np.round(px).astype(int), actors, bars, n_actors


def red(img):
    """Pixels of the network colour (crimson): red well above green and blue."""
    return (img[..., 0] - np.maximum(img[..., 1], img[..., 2])) > 40


def nonwhite(img):
    return img.sum(axis=-1) < 3 * 245


def at(img, px, r=1):
    c, w = px
    return img[w - r:w + r + 1, c - r:c + r + 1].reshape(-1, img.shape[-1] if img.ndim == 3 else 1)


def test_network_tubes_visible_exactly_where_forces_exist(train):
    v = load_frame(train, -1)
    # release the +x wall contact of the top bubble: no tube may be drawn there
    top = v.n_bubbles - 1
    released = int(np.flatnonzero((v.a == top) & (v.wall == 0))[0])
    v.force[released] = 0.0
    loaded_x = np.flatnonzero((v.force > 0) & (v.wall == 0))     # +x walls, still loaded
    mids = 0.5 * (v.positions[v.a] + v.point_a)
    pts = np.vstack([mids[loaded_x], mids[[released]], v.positions])
    img_on, px, actors, _, _ = shot(v, pts, network=True)
    img_off, _, _, _, _ = shot(v, pts, network=False, walls=False)
    assert actors["network"] is not None
    r_on, r_off = red(img_on), red(img_off)
    assert r_off.sum() == 0                       # viridis and grey walls have no crimson
    assert r_on.sum() > 500
    for p in px[:len(loaded_x)]:
        assert red(at(img_on, p)[None])[0].all(), "loaded contact without a tube"
    assert not red(at(img_on, px[len(loaded_x)])[None]).any(), "tube drawn on a released contact"
    # bubble pixels present at every centroid
    assert nonwhite(img_off).sum() > 0.1 * img_off.shape[0] * img_off.shape[1]
    for p in px[len(loaded_x) + 1:]:
        assert nonwhite(at(img_off, p)[None]).all()


@pytest.mark.parametrize("color_by", ["max_force", "pressure"])
def test_bubbles_wear_the_colour_map(train, color_by):
    import matplotlib

    v = load_frame(train, -1)
    values, title = v.color_values(color_by)
    lo, hi = int(np.argmin(values)), int(np.argmax(values))
    img, px, _, bars, _ = shot(v, v.positions[[lo, hi]], network=False, walls=False,
                               color_by=color_by)
    assert title in bars                                          # colour bar with its title
    cmap = matplotlib.colormaps["viridis"]
    for p, ref in zip(px, (cmap(0.0)[:3], cmap(1.0)[:3])):
        rgb = at(img, p, r=2).mean(axis=0)
        ref = np.asarray(ref) * 255
        cos = rgb @ ref / (np.linalg.norm(rgb) * np.linalg.norm(ref))
        assert cos > 0.97, (rgb, ref)                             # same hue, shaded
    # the lowest and highest bubbles are far apart in colour
    a, b = (at(img, p, r=2).mean(axis=0) for p in px)
    assert np.linalg.norm(a - b) > 100


def _spheres():
    pos = np.array([[0, 0, 0], [2.5, 0, 0], [0, 0, 2.2]], float)
    return frame_view(pos, [1.0, 0.5, 0.75], {"a": [], "b": [], "wall": [], "shift": np.zeros((0, 3)),
                                              "force": []})


@pytest.mark.parametrize("style", ["points", "glyphs"])
def test_fast_paths_draw_spheres_of_the_bubble_radius(style):
    v = _spheres()
    mesh, _, _, _, _ = shot(v, camera="xz", network=False, style="shapes", color_by="none", level=5)
    fast, _, a2, _, _ = shot(v, camera="xz", network=False, style=style, color_by="none")
    if style == "points":
        assert type(a2["bubbles"].mapper).__name__ == "PointGaussianMapper"
    m1, m2 = nonwhite(mesh), nonwhite(fast)
    iou = (m1 & m2).sum() / (m1 | m2).sum()
    assert iou > 0.97


def test_large_scene_takes_one_points_actor():
    n = render.FAST_PATH_BUBBLES + 1
    g = np.stack(np.meshgrid(*[np.arange(22)] * 3, indexing="ij"), -1).reshape(-1, 3)[:n] * 2.5
    v = frame_view(g.astype(float), np.ones(n), {"a": [], "b": [], "wall": [],
                                                  "shift": np.zeros((0, 3)), "force": []})
    img, _, actors, bars, n_actors = shot(v, camera="iso", network=True, color_by="pressure")
    assert type(actors["bubbles"].mapper).__name__ == "PointGaussianMapper"
    assert n_actors == 1 and len(bars) == 1     # the bubbles (one actor) and the colour bar
    assert nonwhite(img).sum() > 1000


def test_movie_has_the_requested_frames(train, tmp_path):
    import imageio.v2 as imageio

    out = tmp_path / "train.mp4"
    assert render.render_movie(train, out, window_size=(200, 160), fps=5) == 3
    with imageio.get_reader(out) as r:
        assert r.count_frames() == 3
        assert tuple(r.get_meta_data()["size"]) == (192, 160)
        assert nonwhite(r.get_data(2).astype(int)).sum() > 500
    assert main(["render", str(train), "--movie", str(tmp_path / "two.mp4"), "--frames", "0,2",
                 "--size", "160x128"]) == 0
    with imageio.get_reader(tmp_path / "two.mp4") as r:
        assert r.count_frames() == 2


def test_render_command_writes_the_png(train, tmp_path):
    import imageio.v3 as iio

    out = tmp_path / "frame.png"
    assert main(["render", str(train), "--frame", "0", "-o", str(out), "--size", "320x240",
                 "--color-by", "pressure"]) == 0
    img = iio.imread(out).astype(int)
    assert img.shape[:2] == (240, 320)
    assert red(img[..., :3]).sum() > 50 and nonwhite(img[..., :3]).sum() > 2000


def test_view_without_display_says_so(train, monkeypatch, capsys):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr("sys.platform", "linux")
    assert main(["view", str(train)]) == 2
    err = capsys.readouterr().err
    assert "no display" in err and "mwsim render" in err


def test_bad_render_input_is_named(train, tmp_path):
    assert main(["render", str(tmp_path / "missing.h5"), "-o", str(tmp_path / "x.png")]) == 2
    assert main(["render", str(train), "--frame", "7", "-o", str(tmp_path / "x.png")]) == 2
    assert main(["render", str(train), "-o", str(tmp_path / "x.png"), "--size", "big"]) == 2
    junk = tmp_path / "junk.h5"
    junk.write_text("not hdf5")
    assert main(["render", str(junk), "-o", str(tmp_path / "x.png")]) == 2
    with pytest.raises(SystemExit) as exc:                        # argparse: bad choice
        main(["render", str(train), "-o", str(tmp_path / "x.png"), "--style", "blobs"])
    assert exc.value.code == 2


def _tilted_train(tilt_deg=10.0, bond=0.06, n=5):
    from mwsim.engine.state import gravity_from_tilt

    pos = np.zeros((n, 3))
    pos[:, 2] = 2.0 * np.arange(n)
    a = np.arange(n - 1)
    contacts = {"a": a, "b": a + 1, "wall": np.full(n - 1, -1), "shift": np.zeros((n - 1, 3)),
                "force": np.linspace(0.1, 0.3, n - 1)}
    return frame_view(pos, np.ones(n), contacts, gravity=gravity_from_tilt(tilt_deg), bond=bond)


@pytest.mark.parametrize("camera", ["xz", "iso"])
def test_tilted_capillary_is_drawn_tilted_with_gravity_down(camera):
    v = _tilted_train(10.0)
    _, tail, tip = render.gravity_arrow(v)
    _, px, actors, _, _ = shot(v, [v.positions[0], v.positions[-1], tail, tip], camera=camera)
    assert actors["gravity"] is not None
    (c0, r0), (c1, r1), (ct, rt), (cg, rg) = px
    assert r1 < r0                                # the upper end of the train is higher
    assert rg > rt + 10 and abs(cg - ct) <= 2     # gravity points straight down the picture
    if camera == "xz":                            # seen from the side: the tilt itself
        angle = np.degrees(np.arctan2(r0 - r1, abs(c1 - c0)))
        assert angle == pytest.approx(10.0, abs=1.5)


def test_scene_without_gravity_has_no_arrow():
    v = _tilted_train(bond=0.0)
    assert render.gravity_arrow(v) is None
    _, _, actors, _, _ = shot(v)
    assert actors["gravity"] is None


@pytest.mark.parametrize("size", [(400, 400), (800, 600), (320, 240)])
def test_colour_bar_text_clear_of_the_bar_and_the_scene(train, size):
    v = load_frame(train, -1)
    lo, hi = render._walled_extent(v)
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
                        for z in (lo[2], hi[2])])
    pl = render.make_plotter(size)
    try:
        render.add_view_actors(pl, v, network=False)
        render.set_camera(pl, "xz", v)
        img = pl.screenshot(return_img=True).astype(int)
        px = render.project(pl, corners)
    finally:
        pl.close()
    h = size[1]
    top_of_band = int(h * (1 - render.COLOR_BAR_BAND))
    assert px[:, 1].max() < top_of_band                   # the scene stays above the band
    band = img[top_of_band:]
    sat = band.max(-1) - band.min(-1)
    text_rows = np.flatnonzero(((sat < 30) & (band.max(-1) < 120)).any(axis=1))
    bar_rows = np.flatnonzero((sat > 60).sum(axis=1) > 0.3 * size[0])
    assert bar_rows.size and text_rows.size
    assert not set(text_rows) & set(bar_rows)             # no label or title on the bar
    assert text_rows.min() < bar_rows.min() < bar_rows.max() < text_rows.max()  # title, labels


def test_load_frame_takes_gravity_from_the_stored_scenario(tmp_path):
    import pathlib

    from mwsim.engine.state import gravity_from_tilt
    from mwsim.io.h5md import Frame, TrajectoryWriter

    text = (pathlib.Path(__file__).parents[1] / "scenarios" / "capillary_train.toml").read_text()
    p = tmp_path / "t.h5"
    with TrajectoryWriter(p, np.ones(2), [0, 0, 0], scenario_text=text) as w:
        w.append(Frame(step=0, positions=np.array([[0, 0, 0], [0, 0, 2.0]]), contacts={},
                       observables={}))
    v = load_frame(p, -1)
    np.testing.assert_allclose(v.gravity, gravity_from_tilt(10.0))
    assert v.bond == pytest.approx(0.06) and v.has_gravity
