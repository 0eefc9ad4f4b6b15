"""Matplotlib figures: the data they show is the data given (and the theory they draw)."""

import numpy as np
import pytest

from mwsim.errors import InputError
from mwsim.theory.capillary import axial_length
from mwsim.views import examples, figures


def test_force_length_draws_points_and_the_closed_form(tmp_path):
    fb = np.array([0.1, 0.3, 0.5])
    L = axial_length(fb, 0.91)
    fig = figures.force_length_figure(L, fb, tmp_path / "fl.png", confinement=0.91)
    assert (tmp_path / "fl.png").stat().st_size > 1000
    ax = fig.axes[0]
    pts, curve = ax.lines[0], ax.lines[1]
    np.testing.assert_array_equal(pts.get_xdata(), L)
    np.testing.assert_array_equal(pts.get_ydata(), fb)
    # the theory curve passes through the closed-form points (interpolated along f_B)
    xc, yc = curve.get_xdata(), curve.get_ydata()
    np.testing.assert_allclose(np.interp(fb, yc, xc), L, rtol=1e-5)
    with pytest.raises(InputError, match="lengths"):
        figures.force_length_figure(L[:2], fb)


def test_residual_history_is_read_from_the_trajectory(tmp_path):
    path = tmp_path / "t.h5"
    examples.write_capillary_train(path, n_bubbles=2, frames=3)
    steps, res = figures.residual_history(path)
    np.testing.assert_array_equal(steps, [0, 1, 2])
    np.testing.assert_allclose(res, [1e-2, 1e-5, 1e-8])
    fig = figures.residual_figure(path, path=tmp_path / "r.svg", tol=1e-6)
    np.testing.assert_allclose(fig.axes[0].lines[0].get_ydata(), res)
    assert fig.axes[0].get_yscale() == "log"


def test_force_distribution_is_a_normalised_density_of_f_over_mean(tmp_path):
    rng = np.random.default_rng(1)
    f = np.concatenate([rng.exponential(0.2, size=4000), np.zeros(50)])   # 50 released
    c, p = figures.force_distribution(f, bins=40)
    width = c[1] - c[0]
    assert np.sum(p) * width == pytest.approx(1.0, rel=1e-12)
    loaded = f[f > 0]
    assert np.sum(c * p) * width == pytest.approx(1.0, abs=0.02)        # mean of f/<f> is 1
    # exponential: P(x) ≈ e^{-x}
    assert p[np.argmin(abs(c - 1.0))] == pytest.approx(np.exp(-1.0), rel=0.15)
    figures.force_distribution_figure(loaded, tmp_path / "pf.png")
    with pytest.raises(InputError, match="no loaded"):
        figures.force_distribution(np.zeros(3))


def test_compare_figure_plots_every_model_against_the_reference(tmp_path):
    fb = np.linspace(0.1, 0.5, 5)
    table = {"mw": {"force": fb, "length": axial_length(fb, 0.91)},
             "two-body": {"force": 1.1 * fb, "length": axial_length(fb, 0.91) * 0.99},
             "harmonic": {"force": 0.9 * fb, "length": axial_length(fb, 0.91) * 1.01}}
    fig = figures.compare_figure(table, tmp_path / "cmp.png")
    ax_idx, ax_ref = fig.axes[0], fig.axes[1]
    assert [ln.get_label() for ln in ax_idx.lines] == ["mw", "two-body", "harmonic"]
    np.testing.assert_array_equal(ax_ref.lines[0].get_xdata(), fb)
    np.testing.assert_allclose(ax_ref.lines[0].get_ydata(), 1.1 * fb)
    assert len(fig.axes) == 4                                           # force and length rows
    fig = figures.compare_figure(table, x="length")
    np.testing.assert_array_equal(fig.axes[0].lines[1].get_xdata(), table["two-body"]["length"])
    with pytest.raises(InputError, match="two or more"):
        figures.compare_figure({"mw": table["mw"]})
    with pytest.raises(InputError, match="has 2 values"):
        figures.compare_figure({"mw": table["mw"], "x": {"force": fb[:2], "length": fb[:2]}})
    with pytest.raises(InputError, match="reference"):
        figures.compare_figure(table, reference="nope")


def test_render_command_writes_figures(tmp_path, capsys):
    from mwsim.cli import main

    path = tmp_path / "t.h5"
    examples.write_capillary_train(path, n_bubbles=3, frames=2)
    said = {"residual": "residual history of", "forces": "loaded contacts of frame -1"}
    for kind in ("residual", "forces"):
        out = tmp_path / f"{kind}.png"
        assert main(["render", str(path), "--figure", kind, "-o", str(out)]) == 0
        assert out.stat().st_size > 1000
        printed = capsys.readouterr().out
        assert printed.startswith(f"wrote {out}: ") and said[kind] in printed
    assert main(["render", str(path), "--figure", "residual"]) == 2          # no -o


def _shown_ticks(ax):
    out = []
    for axis, lim, coord in ((ax.xaxis, sorted(ax.get_xlim()), 0), (ax.yaxis, sorted(ax.get_ylim()), 1)):
        for minor in (False, True):
            for t in axis.get_ticklabels(minor=minor):
                v = t.get_position()[coord]
                if t.get_visible() and t.get_text() and lim[0] <= v <= lim[1]:
                    out.append(t)
    return out


def overlapping_text(fig):
    """Pairs of texts (titles, axis labels, tick labels) whose boxes overlap."""
    import itertools

    fig.canvas.draw()
    r = fig.canvas.get_renderer()
    texts = []
    if fig._suptitle is not None:
        texts.append(("suptitle", fig._suptitle))
    for i, ax in enumerate(fig.axes):
        texts += [(f"ax{i} title", ax.title), (f"ax{i} xlabel", ax.xaxis.label),
                  (f"ax{i} ylabel", ax.yaxis.label)]
        texts += [(f"ax{i} tick {t.get_text()}", t) for t in _shown_ticks(ax)]
    boxes = [(n, t.get_window_extent(r)) for n, t in texts if t.get_text()]
    return [(a, b) for (a, ba), (b, bb) in itertools.combinations(boxes, 2) if ba.overlaps(bb)]


def test_figures_have_no_overlapping_titles_labels_or_ticks(tmp_path):
    rng = np.random.default_rng(0)
    path = tmp_path / "t.h5"
    examples.write_capillary_train(path, n_bubbles=3, frames=3)
    table = {"mw": {"force": np.arange(5.0), "length": np.arange(5.0) + 1},
             "two-body": {"force": 1.1 * np.arange(5.0), "length": np.arange(5.0) + 1.2}}
    made = [figures.residual_figure(path),
            figures.force_distribution_figure(rng.exponential(size=300)),
            figures.force_length_figure(np.linspace(0.9, 1.0, 5), np.linspace(0.1, 0.5, 5),
                                        confinement=0.91),
            figures.compare_figure(table)]
    for fig in made:
        assert overlapping_text(fig) == []
