"""`mwsim experiment`: every simulated train bubble agrees with Appendix A; the figures plot
the simulated points on the theory curves."""

import json
import math
import warnings

import numpy as np
import pytest

from mwsim import experiment as ex


def test_plan_keeps_trains_in_the_solvable_range():
    from mwsim.theory.capillary import validity_limit

    specs = ex.plan()
    assert {s.confinement for s in specs} == {1.0, 0.93, 0.91, 0.83}
    assert {s.tilt_deg for s in specs} == set(ex.TILTS_DEG)
    for s in specs:
        top = s.count * 4 * math.pi / 3 * s.bond * math.sin(math.radians(s.tilt_deg))
        assert top < validity_limit(s.confinement) and 1 <= s.count <= 20
        assert 0.04 < s.bond < 0.09           # the paper's 0.044–0.087
    paper_a = next(s for s in specs if s.confinement == 1.0)
    paper_b = next(s for s in specs if s.confinement == 0.91)
    assert paper_a.width_mm == 0.775 and paper_a.bond == pytest.approx(0.0432, abs=1e-3)
    assert paper_b.width_mm == 1.0 and paper_b.bond == pytest.approx(0.0868, abs=1e-3)


def test_cli_runs_and_each_bubble_matches_appendix_a(tmp_path, capsys):
    from mwsim.cli import main
    from mwsim.theory import appendix_a

    rc = main(["experiment", "--tilts", "20", "-o", str(tmp_path)])
    out = capsys.readouterr().out
    assert rc == 0, out
    data = json.loads((tmp_path / "results.json").read_text())
    results = [train_from_json(t) for t in data["simulated_trains"]]
    assert_png_is_the_figure(tmp_path / "force_length.png", ex.draw_force_length(results))
    assert_png_is_the_figure(tmp_path / "gravity.png", ex.draw_gravity(results))
    assert "no measured data" in data["note"]
    for train in data["simulated_trains"]:
        assert train["converged"]
        c, Bo, beta = train["confinement"], train["bond"], train["tilt_deg"]
        for b in train["bubbles"]:     # the bottom one has a free pole, the top one the cap
            sol = appendix_a.solve_train_bubble(b["n"], c, Bo, beta, warn=False)
            assert b["L_B_over_2R0"] == pytest.approx(sol.L_B_over_2R0, rel=3e-5)
            # the paper's force calculation in closed form: the film below bubble n carries
            # the buoyancy of n − 1 bubbles, the one above of n; f is their mean
            unit = 4.0 * math.pi / 3.0 * Bo * math.sin(math.radians(beta))
            assert b["f"] == pytest.approx((b["n"] - 0.5) * unit, rel=1e-12)


def train_from_json(t):
    """A :class:`~mwsim.experiment.TrainResult` back from its results.json record."""
    def col(key):
        return np.array([np.nan if b[key] is None else b[key] for b in t["bubbles"]])
    spec = ex.TrainSpec(t["confinement"], t["width_mm"], t["tilt_deg"], t["count"])
    return ex.TrainResult(spec, t["converged"], 0.0, col("L_B_over_2R0"), col("f"),
                          col("f_top_simulated"), col("f_wall_simulated"), t["wall_s"])


def assert_png_is_the_figure(path, fig):
    """The written PNG has the size of the figure drawn again from results.json at 120 dpi."""
    import imageio.v3 as iio
    import matplotlib.pyplot as plt

    w, h = fig.get_size_inches() * 120
    plt.close(fig)
    img = iio.imread(path)
    assert img.shape[:2] == (round(h), round(w))
    assert img[..., :3].std() > 10            # drawn on, not blank


def simulated_points(ax):
    """(L_B/2R0, f) of each train's simulated f(n) markers in an axes, with their colour."""
    import matplotlib.colors as mc
    out = []
    for line in ax.get_lines():
        if line.get_marker() == "o" and len(line.get_xdata()):
            L, f = (np.asarray(v, float) for v in line.get_data())
            out.append((L, f, mc.to_rgba(line.get_color())))
    return out


@pytest.fixture(scope="module")
def two_examples():
    """The paper's two examples, six bubbles each, simulated by the engine."""
    specs = [ex.TrainSpec(1.0, 0.775, 10.0, 6), ex.TrainSpec(0.91, 1.0, 20.0, 6)]
    results = [ex.simulate_train(s) for s in specs]
    assert all(r.converged for r in results)
    return results


def test_gravity_figure_draws_each_simulated_point_on_its_appendix_a_line(two_examples):
    """In the plotted data, every simulated bubble lies on the dashed Appendix A line of its
    own tilt (same colour): within the linear interpolation of that 60-point line
    (≤ 1e-4 in L_B/2R0 measured; the engine agrees with Appendix A to 3e-5)."""
    import matplotlib.colors as mc
    import matplotlib.pyplot as plt

    fig = ex.draw_gravity(two_examples)
    try:
        drawn = 0
        for ax in fig.axes:
            dashed = {mc.to_rgba(ln.get_color()): ln for ln in ax.get_lines()
                      if ln.get_linestyle() == "--"}
            for L, f, colour in simulated_points(ax):
                Ls, fs = (np.asarray(v, float) for v in dashed[colour].get_data())
                ok = np.isfinite(Ls)
                # the line starts at 1.0001 × the least mean force, f(1) of the bottom bubble
                assert fs[ok].min() <= f.min() * (1 + 2e-4) and f.max() <= fs[ok].max()
                np.testing.assert_allclose(L, np.interp(f, fs[ok], Ls[ok]), rtol=0, atol=2.5e-4)
                drawn += L.size
        assert drawn == 12
    finally:
        plt.close(fig)


def test_force_length_figure_draws_the_points_off_the_bo0_curve_by_gravity(two_examples):
    """The red curve is eq. XBF4 (Bo → 0); each simulated point lies off it along L_B by
    gravity's correction, which Appendix A gives bubble by bubble: the offset read from
    the plotted data equals Appendix A's (measured to 2.5e-5: the 300-point curve's linear
    interpolation near f → 0, and the engine against Appendix A, ≤ 1e-5)."""
    import matplotlib.pyplot as plt

    from mwsim.theory import appendix_a
    from mwsim.theory.capillary import axial_length

    fig = ex.draw_force_length(two_examples)
    try:
        by_conf = {r.spec.confinement: r for r in two_examples}
        for ax in fig.axes:
            pts = simulated_points(ax)
            if not pts:
                continue
            c = float(ax.get_title().split("=")[1])
            r = by_conf[c]
            red = next(ln for ln in ax.get_lines() if ln.get_label().startswith("MW theory f_B"))
            Lr, fr = (np.asarray(v, float) for v in red.get_data())
            (L, f, _), = pts
            np.testing.assert_array_equal(f, r.f_paper)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")      # the curve runs up to f* (past f = 1)
                np.testing.assert_allclose(Lr, axial_length(fr, c), rtol=1e-12)
            sols = [appendix_a.solve_train_bubble(n, c, r.spec.bond, r.spec.tilt_deg, warn=False)
                    for n in range(1, r.spec.count + 1)]
            gravity = np.array([axial_length(fi, c) - s.L_B_over_2R0 for fi, s in zip(f, sols)])
            assert np.all(np.abs(gravity) > 1e-3)     # a visible offset, not a rounding
            np.testing.assert_allclose(np.interp(f, fr, Lr) - L, gravity, rtol=0, atol=5e-5)
    finally:
        plt.close(fig)


def test_force_length_figure_draws_the_extended_law_beside_morse_witten(two_examples):
    """Each panel's "mw-extended" curves are the unit cell under the extended law: at
    plotted points, the law solved at those planes (walls at W_C/2R0, films at L_B/2R0;
    mwsim.models.mw_extended.solve_bubble) gives the plotted film and wall forces. They
    leave MW's curve at the larger forces, where MW over-predicts Surface Evolver."""
    import matplotlib.pyplot as plt

    from mwsim.models import mw_extended as ext
    from mwsim.theory.capillary import axial_length
    from mwsim.theory.capillary_extended import CELL_NORMALS

    fig = ex.draw_force_length(two_examples)
    try:
        panels = 0
        for ax in fig.axes:
            lines = {ln.get_label(): ln for ln in ax.get_lines()}
            if "mw-extended f_B" not in lines:
                continue
            c = float(ax.get_title().split("=")[1])
            L, fb = (np.asarray(v, float) for v in lines["mw-extended f_B"].get_data())
            Lc, fc = (np.asarray(v, float) for v in lines["mw-extended f_C"].get_data())
            np.testing.assert_array_equal(L, Lc)
            for i in (5, 60, 110):
                forces = ext.solve_bubble(CELL_NORMALS, [c - 1.0] * 4 + [L[i] - 1.0] * 2)
                assert forces[4] == pytest.approx(fb[i], rel=1e-7)
                assert forces[0] == pytest.approx(fc[i], rel=1e-7, abs=1e-12)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                apart = [abs(np.interp(f, fb, L) - axial_length(f, c)) for f in (fb[5], 0.9)]
            assert apart[1] > 3 * apart[0] and apart[1] > 5e-3
            panels += 1
        assert panels == 2
    finally:
        plt.close(fig)
