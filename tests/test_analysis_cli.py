"""``mwsim render-experiment`` and ``mwsim analyze``: the closed loop and the errors.

See docs/analysis.md.
"""

import csv
import json

import pytest

from mwsim.cli import main


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    d = tmp_path_factory.mktemp("render")
    img = d / "train.png"
    rc = main(["render-experiment", str(img), "--count", "6", "--width", "0.9", "--radius", "0.5",
               "--tilt-deg", "20", "--pixel-size", "0.01", "--noise", "0.01", "--random-optics",
               "--seed", "5"])
    assert rc == 0
    zero = d / "zero.png"
    rc = main(["render-experiment", str(zero), "--count", "6", "--width", "0.9", "--radius", "0.5",
               "--tilt-deg", "0", "--pixel-size", "0.01", "--noise", "0.01", "--seed", "6"])
    assert rc == 0
    return d, img, zero


def test_render_writes_image_and_truth(rendered):
    d, img, _ = rendered
    truth = json.loads((d / "train.truth.json").read_text())
    assert truth["units"]["lengths"] == "mm"
    assert len(truth["bubbles"]) == 6 and len(truth["films"]) == 5
    rows = list(csv.DictReader(line for line in open(d / "train.truth.csv") if not line.startswith("#")))
    assert [int(r["n"]) for r in rows] == list(range(1, 7))
    from mwsim.analysis.profile import read_image
    assert read_image(img).shape[1] > 500


def test_analyze_closes_the_loop(rendered, capsys):
    d, img, zero = rendered
    out = d / "res"
    rc = main(["analyze", str(img), "--width", "0.9", "--pixel-size", "0.01", "--tilt-deg", "20",
               "--zero-tilt", str(zero), "--out", str(out)])
    assert rc == 0
    printed = capsys.readouterr().out
    assert "interior" in printed and "wrote" in printed
    for suffix in ("_bubbles.csv", "_analysis.json", "_profile.png", "_forces.png"):
        assert (out / f"train{suffix}").is_file()
    res = json.loads((out / "train_analysis.json").read_text())
    truth = json.loads((d / "train.truth.json").read_text())
    assert res["R0_mean_exact_mm"] == pytest.approx(0.5, rel=3e-3)
    tl = {b["n"]: b["L_B_mm"] for b in truth["bubbles"]}
    interior = [b for b in res["bubbles"] if b["kind"] == "interior"]
    assert len(interior) == 4
    for b in interior:
        assert abs(b["L_B_mm"] - tl[b["n"]]) < 0.01          # within a pixel
        assert b["f"] == pytest.approx(truth["bubbles"][b["n"] - 1]["f"], rel=1e-2)


def test_analyze_profile_csv(rendered, tmp_path):
    d, img, _ = rendered
    from mwsim.analysis.pipeline import load_profile
    prof, _ = load_profile(str(img), 0.01, 0.9)
    path = tmp_path / "prof.csv"
    with open(path, "w") as fh:
        fh.write("position,grey\n")
        for p, g in zip(prof.position, prof.grey):
            fh.write(f"{p},{g}\n")
    rc = main(["analyze", str(path), "--width", "0.9", "--pixel-size", "0.01", "--tilt-deg", "20",
               "--radius", "0.5", "--out", str(tmp_path), "--no-plots"])
    assert rc == 0
    res = json.loads((tmp_path / "prof_analysis.json").read_text())
    assert [b["kind"] for b in res["bubbles"]].count("interior") == 4


@pytest.mark.parametrize("args,needle", [
    (["--width", "0.9", "--pixel-size", "-0.01", "--tilt-deg", "20", "--radius", "0.5"], "--pixel-size"),
    (["--width", "abc", "--pixel-size", "0.01", "--tilt-deg", "20", "--radius", "0.5"], "--width"),
    (["--width", "0.9", "--pixel-size", "0.01", "--tilt-deg", "100", "--radius", "0.5"], "--tilt-deg"),
    (["--width", "0.9", "--pixel-size", "0.01", "--tilt-deg", "20"], "--zero-tilt"),
    (["--width", "0.9", "--pixel-size", "0.01", "--tilt-deg", "20", "--gamma", "0",
      "--radius", "0.5"], "--gamma"),
    (["--width", "0.9", "--pixel-size", "0.01", "--tilt-deg", "20", "--zero-tilt", "nope.png"],
     "--zero-tilt"),
])
def test_analyze_errors_name_the_argument(rendered, capsys, args, needle):
    _, img, _ = rendered
    rc = main(["analyze", str(img)] + args + ["--no-plots", "--out", str(img.parent / "err")])
    assert rc == 2
    assert needle in capsys.readouterr().err


def test_analyze_missing_input_and_conflicting_flags(rendered, capsys):
    _, img, zero = rendered
    rc = main(["analyze", "missing.png", "--width", "0.9", "--pixel-size", "0.01", "--tilt-deg", "0"])
    assert rc == 2 and "missing.png" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        main(["analyze", str(img), "--width", "0.9", "--pixel-size", "0.01", "--tilt-deg", "0",
              "--radius", "0.5", "--zero-tilt", str(zero)])
    assert exc.value.code == 2
    assert "--radius" in capsys.readouterr().err


def test_render_errors(tmp_path, capsys):
    rc = main(["render-experiment", str(tmp_path / "x.png"), "--width", "-1", "--radius", "0.5",
               "--tilt-deg", "0"])
    assert rc == 2 and "--width" in capsys.readouterr().err
    rc = main(["render-experiment", str(tmp_path / "x.jpg"), "--width", "0.9", "--radius", "0.5",
               "--tilt-deg", "0"])
    assert rc == 2 and "OUT.png" in capsys.readouterr().err
    rc = main(["render-experiment", str(tmp_path / "x.png"), "--width", "0.9", "--radius", "0.5",
               "--tilt-deg", "0", "--view", "3:1"])
    assert rc == 2 and "--view" in capsys.readouterr().err


def test_engine_train_image_is_analysed_back_to_the_engine_lengths(tmp_path):
    """The closed loop with the engine's shapes: relax a train, draw it, measure it."""
    img = tmp_path / "engine.png"
    rc = main(["render-experiment", str(img), "--count", "5", "--width", "0.9", "--radius", "0.5",
               "--tilt-deg", "25", "--pixel-size", "0.01", "--noise", "0.01", "--source", "engine",
               "--seed", "3"])
    assert rc == 0
    truth = json.loads((tmp_path / "engine.truth.json").read_text())
    assert truth["source"].startswith("engine")
    out = tmp_path / "res"
    rc = main(["analyze", str(img), "--width", "0.9", "--pixel-size", "0.01", "--tilt-deg", "25",
               "--radius", "0.5", "--out", str(out), "--no-plots"])
    assert rc == 0
    res = json.loads((out / "engine_analysis.json").read_text())
    tl = {b["n"]: b["L_B_mm"] for b in truth["bubbles"]}
    interior = [b for b in res["bubbles"] if b["kind"] == "interior"]
    assert len(interior) == 3
    for b in interior:
        assert abs(b["L_B_mm"] - tl[b["n"]]) < 0.01          # within a pixel


@pytest.mark.parametrize("pixel, words", [
    ("0.005", ["shorter than a bubble", "--pixel-size 0.005 mm/px is likely too small",
               "--radius 0.5 mm too large"]),
    ("0.02", ["longer than", "--pixel-size 0.02 mm/px is likely too large"]),
])
def test_analyze_impossible_lengths_are_an_error(rendered, capsys, pixel, words):
    """A scale that makes every length impossible (half or twice the photograph's 0.01
    mm/px) is exit 2 naming the likely wrong input, not a table of flags; no file is written."""
    _, img, _ = rendered
    out = img.parent / f"impossible{pixel}"
    rc = main(["analyze", str(img), "--width", "0.9", "--pixel-size", pixel, "--tilt-deg", "20",
               "--radius", "0.5", "--no-plots", "--out", str(out)])
    captured = capsys.readouterr()
    assert rc == 2
    assert "physically impossible" in captured.err
    for w in words:
        assert w in captured.err
    assert "interior" not in captured.out and not out.exists()
