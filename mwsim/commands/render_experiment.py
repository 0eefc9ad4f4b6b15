"""``mwsim render-experiment``: a synthetic side-view photograph of a capillary train.

    mwsim render-experiment -o OUT.png --count N --width W_C --radius R0 --tilt-deg T
        [--gamma γ] [--density ρ] [--pixel-size S] [--noise σ] [--blur PX]
        [--gradient G] [--band-width MM] [--spot-width MM] [--spot-spacing MM]
        [--spot-contrast C] [--side-contrast C] [--random-optics] [--seed K]
        [--bottom left|right|top|bottom] [--axis-deg A] [--view START:STOP] [--bits 8|16]
        [--source theory|engine]

The train comes from the Bo → 0 closed form per bubble (``train_from_theory``, the
default) or, with ``--source engine``, from relaxing a ``capillary_train`` scene with
the engine (``train_from_engine``). Bo = ρ g R0²/γ. Writes OUT.png plus the ground
truth OUT.truth.json and OUT.truth.csv (L_B per bubble, film positions in mm and image
pixels, f(n)). Lengths in mm. Exit code 0, or 2 on bad input.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os

from mwsim.errors import InputError


def _num(name, text, *, positive=False, nonneg=False, lo=None, hi=None):
    try:
        v = float(text)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be a number, got {text!r}") from None
    if not math.isfinite(v):
        raise InputError(f"{name} must be finite, got {text!r}")
    if positive and not v > 0:
        raise InputError(f"{name} must be > 0, got {text!r}")
    if nonneg and v < 0:
        raise InputError(f"{name} must be ≥ 0, got {text!r}")
    if lo is not None and v < lo or hi is not None and v > hi:
        raise InputError(f"{name} must lie in [{lo}, {hi}], got {text!r}")
    return v


def register(subparsers) -> None:
    """Add the ``render-experiment`` subcommand to *subparsers* (its ``func`` is :func:`run`)."""
    p = subparsers.add_parser(
        "render-experiment", help="draw a synthetic capillary photograph with its ground truth",
        description="Draw a side view of a bubble train in a square capillary (Bo → 0 "
                    "theory shapes): dark bubble borders, three bright spots at each film, "
                    "with noise, blur and a lighting gradient. Lengths in mm.")
    p.add_argument("-o", "--output", metavar="OUT.png",
                   help="output file: the image (PNG or TIFF); the ground truth goes beside "
                        "it as OUT.truth.json and OUT.truth.csv")
    p.add_argument("image", nargs="?", metavar="OUT.png", default=argparse.SUPPRESS,
                   help="the output file given without -o (the same as -o OUT.png)")
    p.add_argument("--json", action="store_true",
                   help="print the ground truth (as in OUT.truth.json) as one JSON object")
    p.add_argument("--count", type=int, default=12, help="number of bubbles (default 12)")
    p.add_argument("--width", required=True, metavar="W_C", help="capillary inner width, mm")
    p.add_argument("--radius", required=True, metavar="R0", help="bubble radius R0, mm")
    p.add_argument("--tilt-deg", required=True, metavar="T",
                   help="tilt β, degrees (0 horizontal, 90 vertical)")
    p.add_argument("--gamma", default="0.034", help="surface tension, N/m (default 0.034)")
    p.add_argument("--density", default="1000", help="liquid density, kg/m³ (default 1000)")
    p.add_argument("--pixel-size", default="0.01", metavar="S", help="mm per pixel (default 0.01)")
    p.add_argument("--noise", default="0.01", help="σ of Gaussian noise, screen = 1 (default 0.01)")
    p.add_argument("--blur", default="0.7", metavar="PX", help="σ of Gaussian blur, px (default 0.7)")
    p.add_argument("--gradient", default="0.2",
                   help="relative lighting change across the image, 0 ≤ G < 1 (default 0.2)")
    p.add_argument("--band-width", metavar="MM", help="dark band along outlines, mm (default 0.08)")
    p.add_argument("--spot-width", metavar="MM", help="σ of each bright spot, mm (default 0.012)")
    p.add_argument("--spot-spacing", metavar="MM",
                   help="distance side spot – central spot, mm (default 0.045)")
    p.add_argument("--spot-contrast", metavar="C", help="central spot amplitude (default 0.55)")
    p.add_argument("--side-contrast", metavar="C", help="side spot amplitude (default 0.45)")
    p.add_argument("--random-optics", action="store_true",
                   help="draw the film optics at random (seeded by --seed)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--bottom", choices=("left", "right", "top", "bottom"), default=None,
                   help="image end of bubble n = 1 (default left, or bottom with a vertical "
                        "--axis-deg)")
    p.add_argument("--axis-deg", default="0", metavar="A",
                   help="capillary direction in the image, degrees (default 0: horizontal)")
    p.add_argument("--view", metavar="START:STOP",
                   help="axial window to show, mm from bubble 1's lower end (default: all)")
    p.add_argument("--bits", type=int, choices=(8, 16), default=8, help="grey depth (default 8)")
    p.add_argument("--source", choices=("theory", "engine"), default="theory",
                   help="bubble shapes from the Bo → 0 closed form per bubble (default) or "
                        "from relaxing the train with the engine (mwsim.engine.relax, "
                        "Morse-Witten, end cap on top)")
    p.set_defaults(func=run)


def _train(args, W, R0, tilt, bo, syn):
    """The train to draw: Bo → 0 theory per bubble, or the engine's relaxed train."""
    if args.source == "engine":
        from mwsim.engine.relax import relax
        from mwsim.scenes.builders import capillary_train
        result = relax(capillary_train(args.count, W / (2 * R0), tilt, bo))
        if not result.converged:
            raise InputError(f"--source engine: the relaxation did not converge "
                             f"({result.reason}); use --source theory")
        return syn.train_from_engine(result, R0_mm=R0)
    return syn.train_from_theory(args.count, W / (2 * R0), tilt, bo, R0_mm=R0)


def run(args) -> int:
    """Draw the synthetic photograph of *args* and write it with its ground truth; returns 0.

    Bad input raises :class:`~mwsim.errors.InputError` (exit status 2 through the CLI).
    """
    import numpy as np
    from mwsim.analysis import synthetic as syn
    from mwsim.theory.capillary import G_STANDARD, bond_number
    if args.count < 2:
        raise InputError(f"--count must be ≥ 2, got {args.count}")
    W = _num("--width", args.width, positive=True)
    R0 = _num("--radius", args.radius, positive=True)
    tilt = _num("--tilt-deg", args.tilt_deg, lo=0.0, hi=90.0)
    gamma = _num("--gamma", args.gamma, positive=True)
    rho = _num("--density", args.density, positive=True)
    pix = _num("--pixel-size", args.pixel_size, positive=True)
    axis = _num("--axis-deg", args.axis_deg)
    args.output = getattr(args, "image", None) or args.output
    if not args.output:
        raise InputError("give the image file to write: -o/--output OUT.png")
    ext = os.path.splitext(args.output)[1].lower()
    if ext not in (".png", ".tif", ".tiff"):
        raise InputError(f"OUT.png must end in .png, .tif or .tiff, got {args.output!r}")
    view = None
    if args.view is not None:
        try:
            a, b = (float(x) for x in args.view.split(":"))
        except ValueError:
            raise InputError(f"--view must be START:STOP in mm, got {args.view!r}") from None
        if not b > a:
            raise InputError(f"--view STOP must exceed START, got {args.view!r}")
        view = (a, b)
    bottom = args.bottom
    if bottom is None:
        bottom = "left" if (axis % 180 < 45 or axis % 180 > 135) else "bottom"
    bo = bond_number(R0 * 1e-3, rho, gamma, G_STANDARD)
    import sys
    import warnings
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        train = _train(args, W, R0, tilt, bo, syn)
    for w in caught:
        print(f"mwsim render-experiment: warning: {w.message}", file=sys.stderr)
    rng = np.random.default_rng(args.seed)
    optics = syn.random_optics(rng, pix, W) if args.random_optics else syn.FilmOptics()
    for flag, field in (("band_width", "band_mm"), ("spot_width", "spot_width_mm"),
                        ("spot_spacing", "spot_spacing_mm")):
        if getattr(args, flag) is not None:
            setattr(optics, field, _num("--" + flag.replace("_", "-"), getattr(args, flag),
                                        positive=True))
    for flag, field in (("spot_contrast", "central_contrast"), ("side_contrast", "side_contrast")):
        if getattr(args, flag) is not None:
            setattr(optics, field, _num("--" + flag.replace("_", "-"), getattr(args, flag),
                                        lo=0.0, hi=1.0))
    camera = syn.Camera(pixel_size=pix, axis_deg=axis, bottom=bottom,
                        noise=_num("--noise", args.noise, nonneg=True),
                        blur_px=_num("--blur", args.blur, nonneg=True),
                        gradient=_num("--gradient", args.gradient, lo=0.0, hi=0.99),
                        view_mm=view, bits=args.bits, seed=args.seed)
    rendered = syn.render_image(train, optics, camera)
    folder = os.path.dirname(os.path.abspath(args.output))
    os.makedirs(folder, exist_ok=True)
    syn.write_image(args.output, rendered.pixels)
    stem = os.path.splitext(args.output)[0]
    truth = rendered.truth(gamma=gamma, density=rho)
    with open(stem + ".truth.json", "w") as fh:
        json.dump(truth, fh, indent=2)
    cols = ["n", "L_B_mm", "L_B_px", "lower_mm", "upper_mm", "lower_kind", "upper_kind",
            "R0_mm", "L_B_over_2R0", "f", "f_C", "visible", "cut_by_edge"]
    with open(stem + ".truth.csv", "w", newline="") as fh:
        fh.write("# mwsim render-experiment ground truth: lengths in mm (positions along the "
                 "axis from bubble 1's lower end), f and f_C in γR0; "
                 f"Bo={bo:.6g}, tilt_deg={tilt}, pixel_size_mm_per_px={pix}\n")
        w = csv.DictWriter(fh, fieldnames=cols, extrasaction="ignore")
        w.writeheader()
        for b in truth["bubbles"]:
            w.writerow(b)
    if args.json:
        print(json.dumps({"image": args.output, "truth_json": stem + ".truth.json",
                          "truth_csv": stem + ".truth.csv", **truth}, indent=1))
        return 0
    print(f"wrote {args.output} ({rendered.pixels.shape[1]}×{rendered.pixels.shape[0]} px, "
          f"{train.count} bubbles, W_C/2R0 = {W / (2 * R0):.4f}, Bo = {bo:.4g}, source: "
          f"{train.source}), {stem}.truth.json, {stem}.truth.csv")
    return 0
