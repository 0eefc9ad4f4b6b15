"""Steady shear flow in time (mwsim.dynamics.flow, ``[protocol] kind = "flow"``) against
independent references: the affine map and the Lees-Edwards images of bubbles without
contacts, an independent solve_ivp integration of the two-bubble equation in the sheared
frame, a cold Morse-Witten solve across a tilt flip, the quasi-static (AQS) curve of the
same packing, and a Herschel–Bulkley law recovered from synthetic data."""

import json
import math
import pathlib

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from cli_runs import flow_scenario
from mwsim.dynamics import flow
from mwsim.dynamics.shear_flow import (herschel_bulkley, herschel_bulkley_fit, lees_edwards_box,
                                 time_average)
from mwsim.engine.forcefield import ForceField
from mwsim.engine.state import Scene
from mwsim.errors import InputError
from mwsim.geometry import Box
from mwsim.models import get_law

SCEN = pathlib.Path(__file__).parents[1] / "scenarios"


pytestmark = pytest.mark.usefixtures("one_numba_thread")


def _recorder():
    frames = []

    def on_frame(step, t, ev, box):
        frames.append((t, ev.positions.copy(), box))

    return frames, on_frame


def test_bubbles_without_contacts_move_affinely_through_lees_edwards_images():
    """Three small bubbles rising along +y (gravity −y) at v_y = (4π/3) Bo R³/drag, no
    contacts: x(t) = x0 + γ̇ (y0 t + v_y t²/2) exactly (Heun integrates a flow linear in
    t exactly). The box tilt at t is γ̇ t L_y brought into [−L_x/2, L_x/2); the positions
    brought into the cell differ from the unwrapped ones by lattice vectors of that box,
    and a bubble that crossed the top y face moves on in x at γ̇ (y − L_y): the
    Lees-Edwards velocity jump −γ̇ L_y."""
    rate, drag, bond, R = 0.2, 2.0, 0.3, 0.5
    L = np.array([8.0, 6.0, 8.0])
    p0 = np.array([[1.0, 0.5, 1.0], [4.0, 3.0, 4.0], [6.0, 5.5, 2.0]])
    scene = Scene(p0, R, box=Box(L, [True] * 3), bond=bond, gravity=[0.0, -1.0, 0.0])
    frames, on_frame = _recorder()
    res = flow(scene, "harmonic", rate, strain=(0.5, 2.0), drag=drag, tolerance=1e-6,
                every=1, relax_first=False, on_frame=on_frame)
    vy = 4.0 * math.pi / 3.0 * bond * R ** 3 / drag
    times = np.array([f[0] for f in frames])
    assert times[-1] == pytest.approx(2.0 / rate)
    flips = 0
    for t, pos, box in frames:
        ref = p0.copy()
        ref[:, 1] += vy * t
        ref[:, 0] += rate * (p0[:, 1] * t + 0.5 * vy * t * t)
        np.testing.assert_allclose(pos, ref, atol=1e-11)
        xy = (rate * t * L[1] + 0.5 * L[0]) % L[0] - 0.5 * L[0]
        assert box.tilt[0] == pytest.approx(xy, abs=1e-9)
        flips += box.tilt[0] < 0
        wrapped = box.wrap(pos)
        s = (wrapped - pos) @ np.linalg.inv(box.edges)
        np.testing.assert_allclose(s, np.rint(s), atol=1e-9)
    assert flips > 0                                  # the tilt re-wrapped on the way
    # bubble 2 crosses y = L_y at t_c; in the cell its x-velocity drops by γ̇ L_y
    wrapped = np.array([box.wrap(pos)[2] for _, pos, box in frames])
    dt = np.diff(times)
    vx = np.diff(wrapped[:, 0]) / dt
    smooth = np.all(np.abs(np.diff(wrapped[:, :2], axis=0)) < 0.5, axis=1)  # no re-entry
    y_mid = 0.5 * (wrapped[1:, 1] + wrapped[:-1, 1])
    np.testing.assert_allclose(vx[smooth], rate * y_mid[smooth], atol=1e-9)
    t_c = (L[1] - p0[2, 1]) / vy
    before = smooth & (times[1:] < t_c)
    after = smooth & (times[:-1] > t_c)
    assert before.any() and after.any()
    jump = vx[after][0] - rate * (p0[2, 1] + vy * times[1:][after][0]
                                  - 0.5 * vy * dt[after][0])
    assert jump == pytest.approx(-rate * L[1], rel=1e-9)
    assert res.states[0].stress == pytest.approx(np.zeros((3, 3)))


@pytest.mark.parametrize("pair_drag", [0.0, 0.5])
def test_two_harmonic_bubbles_across_the_sheared_boundary_follow_the_pair_equation(pair_drag):
    """Two harmonic bubbles touching through the y boundary (bubble 1's image below bubble
    0) in simple shear at γ̇. The image moves with v_1 + γ̇ L_y x̂, so the relative vector
    d = r_1 + s·edges(t) − r_0 (the minimum image in the box of time t) obeys
    (drag + 2 pair_drag) ḋ = drag γ̇ d_y x̂ + 2 F(|d|) d̂, F = (k/σ)(1 − |d|/σ), while
    |d| < σ, and ḋ = γ̇ d_y x̂ once they part (docs/models.md; the local drag acts on the
    velocity relative to the partner's image). Integrated here by solve_ivp, through the
    tilt re-wrap at γ = 1/2, against the engine's pair at every frame."""
    k, drag, rate, sigma = 2.0, 1.0, 0.5, 2.0
    L = np.array([6.0, 6.0, 6.0])
    p = np.array([[3.0, 0.4, 3.0], [3.5, 6.0 - 1.2, 3.0]])
    scene = Scene(p, 1.0, box=Box(L, [True] * 3))
    frames, on_frame = _recorder()
    flow(scene, get_law("harmonic", k=k), rate, strain=(0.5, 1.5), drag=drag,
          pair_drag=pair_drag, tolerance=1e-7, every=1, relax_first=False,
          on_frame=on_frame)

    def rhs(t, d):
        r = math.sqrt(d @ d)
        if r >= sigma:
            return np.array([rate * d[1], 0.0, 0.0])
        f = (k / sigma) * (1.0 - r / sigma)
        return (drag * np.array([rate * d[1], 0.0, 0.0]) + 2.0 * f * d / r) \
            / (drag + 2.0 * pair_drag)

    def parting(t, d):
        return math.sqrt(d @ d) - sigma

    times = np.array([f[0] for f in frames])
    d0 = scene.box.minimum_image(p[1] - p[0])
    ref = solve_ivp(rhs, (0.0, times[-1]), d0, t_eval=times, rtol=1e-11, atol=1e-13,
                    method="DOP853", events=parting)
    assert ref.t_events[0].size == 1                         # they part once
    got = np.array([box.minimum_image(pos[1] - pos[0]) for _, pos, box in frames])
    np.testing.assert_allclose(got, ref.y.T, atol=1e-6)
    assert min(box.tilt[0] for _, _, box in frames) < 0        # crossed the flip


def _fcc_at_the_flip():
    """An fcc crystal with L_y = 2 L_x (it re-wraps at γ = 1/4), its bubbles displaced a
    little, mapped by simple shear to the tilt L_x/2: (positions, box lengths)."""
    from mwsim.geometry.box import deform
    from mwsim.scenes.builders import periodic_lattice

    scene = periodic_lattice("fcc", (1, 2, 1), 0.8)
    rng = np.random.default_rng(4)
    pos = scene.positions + 0.02 * rng.standard_normal(scene.positions.shape)
    L = scene.box.lengths.copy()
    F = np.eye(3)
    F[0, 1] = 0.5 * L[0] / L[1]
    return deform(pos, F), L


def _forces_by_image(ev):
    """{(a, b, rounded centre-to-image vector): F} of the loaded pair contacts."""
    cs = ev.contacts
    out = {}
    for c in np.flatnonzero(ev.forces > 0):
        v = np.round(cs.normal[c] * cs.distance[c], 4) + 0.0
        out[(int(cs.a[c]), int(cs.b[c]), *v.tolist())] = float(ev.forces[c])
    return out


def test_morse_witten_forces_are_continuous_across_the_tilt_flip():
    """Evaluate the same positions in the box just before the tilt reaches L_x/2 and just
    after it (re-wrapped to −L_x/2: a new lattice basis, the same lattice): every contact
    carries the same force to 1e-9, equal to a cold solve in the re-wrapped box (the
    reference, no warm start), and the warm start survives the flip: the solve after it
    needs no more inner iterations than the same tilt change without a flip."""
    eps = 1e-11
    pos, L = _fcc_at_the_flip()
    Lx = L[0]
    before = Box(L, [True] * 3, (0.5 * Lx - eps, 0.0, 0.0))
    unwrapped = Box(L, [True] * 3, (0.5 * Lx + eps, 0.0, 0.0))
    after, M = unwrapped.rewrapped()
    assert not np.array_equal(M, np.eye(3)) and after.tilt[0] < 0
    law = get_law("morse-witten")
    runs = {}
    for name, box in (("flip", after), ("plain", unwrapped)):
        ff = ForceField(Scene(pos, 1.0, box=before), law)
        ev1 = ff.evaluate(pos)
        n1 = ff.inner_iterations
        ff.set_box(box)
        ev2 = ff.evaluate(pos)
        runs[name] = (ev1, ev2, ff.inner_iterations - n1)
    cold_ff = ForceField(Scene(pos, 1.0, box=after), law)
    cold = cold_ff.evaluate(pos)
    ev1, ev2, warm_iterations = runs["flip"]
    f1, f2, fc = _forces_by_image(ev1), _forces_by_image(ev2), _forces_by_image(cold)
    assert len(f1) >= 40 and f1.keys() == f2.keys() == fc.keys()
    for key in f1:
        assert f2[key] == pytest.approx(f1[key], abs=1e-9)
        assert f2[key] == pytest.approx(fc[key], abs=1e-9)
    assert warm_iterations <= runs["plain"][2]
    assert warm_iterations < cold_ff.inner_iterations


def test_morse_witten_fcc_flows_affinely_with_the_strained_lattice_stress():
    """An fcc crystal under Morse-Witten: every bubble is a centre of inversion, so at the
    affine positions no bubble feels a net force and it moves with the flow, at any rate.
    The stress after every accepted step of the flow is then that of the lattice strained
    to γ̇ t, the 12-contact system of eq. interactionlaw solved at the strained contact
    directions and distances (mwsim.theory.lattices.mw_lattice_stress), to 1e-6."""
    from mwsim.scenes.builders import periodic_lattice
    from mwsim.theory import lattices as lat

    phi = 0.8
    scene = periodic_lattice("fcc", (1, 1, 1), phi)
    state = flow(scene, "morse-witten", 0.05, strain=(0.01, 0.03), tolerance=1e-6,
                  relax_first=False).states[0]
    curve = state.curve
    assert len(curve["strain"]) >= 4
    for gamma, sxy, p in zip(curve["strain"], curve["stress_xy"], curve["pressure"]):
        ref = lat.mw_lattice_stress("fcc", phi, lat.voigt_gradient(5, gamma))
        scale = np.abs(ref).max()
        assert sxy == pytest.approx(ref[0, 1], abs=1e-6 * scale)
        assert p == pytest.approx(-np.trace(ref) / 3.0, abs=1e-6 * scale)
    assert state.result.residual < 1e-9


def test_set_box_refuses_a_jump_it_cannot_read_as_a_deformation():
    L = np.array([6.0, 6.0, 6.0])
    ff = ForceField(Scene(np.array([[1.0, 1.0, 1.0]]), 1.0, box=Box(L, [True] * 3)),
                    "harmonic")
    with pytest.raises(InputError, match="no small deformation"):
        ff.set_box(Box(L, [True] * 3, (2.0, 0.0, 0.0)))


def _bidisperse(n, phi, seed=1):
    from mwsim.scenes.builders import random_packing
    return random_packing(n, phi, mixture=([1.0, 1.4], [0.5, 0.5]), seed=seed)


def test_slow_flow_is_near_the_quasistatic_curve_and_its_stress_grows_with_rate():
    """A 16-bubble harmonic packing at φ = 0.85 relaxed, then sheared over strain 0–0.06
    (its elastic branch: no plastic event) in four ways from that same state: AQS in steps
    of 0.003 (mwsim.protocols.shear, the quasi-static reference) and in time at γ̇ = 1e-3,
    1e-2 and 1e-1 (drag 1, k 1: γ̇ drag/k is the distance from quasi-static). At
    γ̇ = 1e-3 the flow curve stays within 0.5 % of the pressure Π₀ of the AQS curve at
    every AQS strain, and its σ_xy time-averaged over 0.02 ≤ γ ≤ 0.06 within 3 % of the
    AQS curve's mean over the same strains. The distance from the AQS curve and σ_xy
    grow with the rate: the drag against the flow pushes the bubbles into one another."""
    from mwsim.protocols.quasistatic import protocol_options, relax_warm
    from mwsim.protocols.shear import shear

    law = get_law("harmonic")
    relaxed = relax_warm(_bidisperse(16, 0.85), law, protocol_options(), None).scene
    window = (0.02, 0.06)
    aqs = shear(relaxed, law, strain=(0.0, window[1]), step=0.003)
    assert aqs.shear["events"] == []
    g = np.array([s.strain for s in aqs.states])
    sxy = np.array([s.stress[0, 1] for s in aqs.states])
    p0 = aqs.states[0].pressure
    reference = time_average(g, sxy, *window)       # strain ∝ time at a constant rate
    means, distances = [], []
    for rate in (1e-3, 1e-2, 1e-1):
        state = flow(relaxed, law, rate, strain=window, tolerance=1e-4,
                      relax_first=False).states[0]
        means.append(float(state.stress[0, 1]))
        curve = np.interp(g, state.curve["strain"], state.curve["stress_xy"])
        distances.append(float(np.max(np.abs(curve - sxy))))
    assert distances[0] <= 0.005 * p0
    assert means[0] == pytest.approx(reference, rel=0.03)
    assert distances[0] < distances[1] < distances[2]
    assert means[0] < means[1] < means[2]


def test_herschel_bulkley_fit_recovers_known_parameters_from_noisy_data():
    """Synthetic flow curve σ = 0.02 + 0.3 γ̇^0.45 at eight rates with 0.5 % Gaussian
    noise (seeded): the fit returns (σ_y, k, n) within three of its own standard errors
    (and within 10 %) of the truth."""
    truth = (0.02, 0.3, 0.45)
    rates = np.logspace(-4, -1, 8)
    rng = np.random.default_rng(7)
    exact = herschel_bulkley(rates, *truth)
    err = 0.005 * exact
    noisy = exact + err * rng.standard_normal(rates.size)
    fit = herschel_bulkley_fit(rates, noisy, err)
    for name, value in zip(("yield_stress", "consistency", "exponent"), truth):
        assert abs(fit[name] - value) <= 3 * fit[f"{name}_error"]
        assert fit[name] == pytest.approx(value, rel=0.1)


def test_herschel_bulkley_fit_refuses_fewer_than_three_rates():
    with pytest.raises(InputError, match="at least 3 shear rates"):
        herschel_bulkley_fit([1e-3, 1e-2], [0.1, 0.2])
    res = flow(Scene(np.array([[1.0, 1.0, 1.0]]), 1.0, box=Box.periodic_cube(6.0)),
                "harmonic", [0.1, 0.2], strain=(0.1, 0.2), relax_first=False)
    assert res.flow["herschel_bulkley"] is None
    assert "needs at least 3 shear rates" in res.flow["note"]


def test_lees_edwards_box_tilt_is_rate_times_time_times_height_mod_the_flip():
    box = Box(np.array([4.0, 5.0, 6.0]), [True] * 3)
    for gamma in (0.0, 0.3, 0.4, 0.41, 1.0, 2.7):
        xy = (gamma * 5.0 + 2.0) % 4.0 - 2.0
        assert lees_edwards_box(box, gamma).tilt[0] == pytest.approx(xy)


# -- mwsim run ------------------------------------------------------------------------
SCENARIO = flow_scenario((0.1, 0.2, 0.4), (0.2, 0.6))


def run_json(tmp_path, capsys, text, *extra):
    from mwsim.cli import main

    tmp_path.mkdir(exist_ok=True)
    (tmp_path / "s.toml").write_text(text)
    code = main(["run", str(tmp_path / "s.toml"), "-o", str(tmp_path / "t.h5"), "--json",
                 "--quiet", *extra])
    out = capsys.readouterr()
    return code, (json.loads(out.out) if code == 0 else out.err)


def _aqs_yield_stress(tmp_path, capsys, step):
    """The yield stress `mwsim run` reports for SCENARIO's packing under [protocol]
    kind = "shear" from strain 0 to 1 in steps of ``step`` (the AQS protocol)."""
    head = SCENARIO[:SCENARIO.index("[protocol]")]
    aqs = head + ('[protocol]\nkind = "shear"\ngas_fraction = [0.75]\nstrain = [0.0, 1.0]\n'
                  f'step = {step}\n')
    code, out = run_json(tmp_path / "aqs", capsys, aqs)
    assert code == 0, out
    return out["shear"]["yield_stress"]


def test_run_flow_json_frames_with_time_and_box_and_movie(tmp_path, capsys):
    """`mwsim run` of a flow scenario: one state per rate with the contract keys, the
    "flow" object (with ``[protocol] step`` its quasi-static yield stress is the AQS
    protocol's on the same packing), frames carrying their time (τ) and their own sheared
    box (tilt γ̇ t L_y of the rate's start box, re-wrapped), and `mwsim render --movie`."""
    from mwsim.io.h5md import frame_box, read_frame, read_static

    code, out = run_json(tmp_path, capsys, SCENARIO.replace("strain = [0.2, 0.6]",
                                                            "strain = [0.2, 0.6]\nstep = 0.1"))
    assert code == 0, out
    assert [s["shear_rate"] for s in out["states"]] == [0.1, 0.2, 0.4]
    for s in out["states"]:
        assert {"shear_rate", "strain", "stress", "stress_error", "pressure", "z"} <= set(s)
        assert s["strain"] == 0.6
        assert np.shape(s["stress"]) == (3, 3) == np.shape(s["stress_error"])
        assert s["pressure"] == pytest.approx(-np.trace(s["stress"]) / 3.0)
    fl = out["flow"]
    assert set(fl) == {"shear_rate", "stress", "stress_error", "herschel_bulkley",
                       "quasistatic_yield_stress"}
    assert fl["stress"] == [s["stress"][0][1] for s in out["states"]]
    assert set(fl["herschel_bulkley"]) == {"yield_stress", "yield_stress_error",
                                           "consistency", "consistency_error", "exponent",
                                           "exponent_error"}
    assert fl["quasistatic_yield_stress"] == pytest.approx(
        _aqs_yield_stress(tmp_path, capsys, 0.1), rel=1e-9)
    assert out["time"] == pytest.approx(0.6 / 0.1 + 0.6 / 0.2 + 0.6 / 0.4)
    path = str(tmp_path / "t.h5")
    static = read_static(path)
    frames = [read_frame(path, i) for i in range(static["frames"])]
    times = np.array([f.time for f in frames])
    assert times[0] == 0.0 and np.all(np.diff(times) > 0)
    assert times[-1] == pytest.approx(out["time"])
    L = frame_box(frames[0]).lengths
    t_end1 = 0.6 / 0.1
    for f in frames:
        if f.time <= t_end1:           # the first rate starts from the untilted box
            xy = (0.1 * f.time * L[1] + 0.5 * L[0]) % L[0] - 0.5 * L[0]
            assert frame_box(f).tilt[0] == pytest.approx(xy, abs=1e-9)
    assert len({float(frame_box(f).tilt[0]) for f in frames}) > 3
    pytest.importorskip("pyvista")
    from mwsim.cli import main
    from mwsim.views.scene import load_frame

    picks = [0, len(frames) // 3, 2 * len(frames) // 3]
    for i in picks:                 # the view draws each frame in its own box
        np.testing.assert_array_equal(load_frame(path, i).box_matrix, frames[i].box)
    assert len({float(frames[i].box[1, 0]) for i in picks}) == 3
    movie = tmp_path / "flow.mp4"
    assert main(["render", path, "--movie", str(movie), "--size", "160x120", "--frames",
                 ",".join(map(str, picks))]) == 0
    assert movie.stat().st_size > 0


def test_flow_scenario_file_runs(tmp_path):
    """scenarios/flow.toml with 8 bubbles and its strains shortened: a flow curve of four
    rates with its fit, each rate's mean stress the time average of its own curve."""
    from mwsim.runner import outcome_json, run_scenario
    from mwsim.scenes.scenario import apply_overrides
    from mwsim.scenes.schema import load

    path = SCEN / "flow.toml"
    sc = apply_overrides(load(path).text, {"protocol.strain": [0.02, 0.05],
                                           "bubbles.count": 8}, str(path), str(SCEN))
    out = run_scenario(sc, trajectory="")
    assert out.ok, out.error
    js = outcome_json(out)
    assert [s["shear_rate"] for s in js["states"]] == [0.03, 0.1, 0.3, 1.0]
    assert js["flow"]["herschel_bulkley"] is not None
    for state in out.protocol.states:
        curve = state.curve
        assert state.stress[0, 1] == pytest.approx(
            time_average(curve["strain"], curve["stress_xy"], 0.02, 0.05), rel=1e-9)


@pytest.mark.parametrize("old, new, named", [
    ("shear_rate = [0.1, 0.2, 0.4]", "shear_rate = -0.001",
     "[protocol] shear_rate = -0.001: must be > 0"),
    ("shear_rate = [0.1, 0.2, 0.4]", "shear_rate = 0.0",
     "[protocol] shear_rate = 0.0: must be > 0"),
    ("shear_rate = [0.1, 0.2, 0.4]", "shear_rate = [0.1, -0.2]",
     "[protocol] shear_rate = [0.1, -0.2]: every entry must be > 0"),
    ("shear_rate = [0.1, 0.2, 0.4]\n", "", "[protocol] shear_rate: is required for kind = 'flow'"),
    ("[dynamics]\ndrag = 1.0\nevery = 10\ntolerance = 1e-4\n", "",
     "[dynamics]: is required for [protocol] kind = 'flow'"),
    ("drag = 1.0", "drag = 1.0\nduration = 10.0",
     "[dynamics] duration = 10.0: is not used by [protocol] kind = 'flow': each rate runs to "
     "the end strain [protocol] strain[1]"),
    ("drag = 1.0", "drag = -1.0", "[dynamics] drag = -1.0: must be > 0"),
    ("strain = [0.2, 0.6]", "strain = [0.6, 0.2]", "[protocol] strain = [0.6, 0.2]: kind = "
     "'flow': must be [start, stop] with 0 ≤ start < stop"),
    ('kind = "periodic"\n[bubbles]\ncount = 8\nradii = [1.0, 1.4]\n[packing]\nseed = 2',
     'kind = "monolayer"\n[lattice]\ntype = "square"\ncells = [2, 2]\n[plates]\ngap = 2.0',
     "[protocol] kind = 'flow': needs a box periodic along x, y and z"),
    ('kind = "periodic"\n[bubbles]\ncount = 8\nradii = [1.0, 1.4]\n[packing]\nseed = 2',
     'kind = "capillary_train"\n[bubbles]\ncount = 3\n[capillary]\nconfinement = 0.9',
     "[protocol] kind = 'flow': needs a periodic box"),
])
def test_bad_flow_input_exits_2_naming_table_key_value(tmp_path, capsys, old, new, named):
    assert old in SCENARIO
    code, err = run_json(tmp_path, capsys, SCENARIO.replace(old, new))
    assert code == 2
    assert named in err


def test_flow_run_resume_refuses_a_file_of_another_scenario(tmp_path, capsys):
    """``--resume`` of a flow run goes on from the trajectory's last frame
    (tests/test_flow_resume.py); a file written by another scenario is refused before
    anything runs."""
    from mwsim.io.h5md import TrajectoryWriter

    TrajectoryWriter(str(tmp_path / "t.h5"), np.ones(8), np.full(3, 5.0),
                     scenario_text="[scene]\nkind = 'periodic'\n", lock=False).close()
    code, err = run_json(tmp_path, capsys, SCENARIO, "--resume")
    assert code == 2
    assert "written by a different scenario" in err
