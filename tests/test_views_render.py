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
    pl = render.make_plotter(SIZE)
    try:
        actors = render.add_view_actors(pl, view, **scene)
        render.set_camera(pl, camera, view)
        img = pl.screenshot(return_img=True)
        px = render.project(pl, points) if len(points) else np.zeros((0, 2))
        bars = list(pl.scalar_bars.keys())
        n_actors = len(pl.renderer.actors)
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
    img, _, actors, _, n_actors = shot(v, camera="iso", network=True, color_by="pressure")
    assert type(actors["bubbles"].mapper).__name__ == "PointGaussianMapper"
    assert n_actors == 2                        # the bubbles and the colour bar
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
