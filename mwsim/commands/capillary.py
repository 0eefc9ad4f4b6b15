"""``mwsim capillary``: the capillary-train theory (paper section 2.2, Appendices A and B).

    mwsim capillary --confinement 1.0,0.93,0.91,0.83 [--fb LIST] [--model mw|two-body|all]
                    [--bond B --tilt-deg T [--method newton|iteration]] [--isolated]
                    [--plot FILE] [--json]
    mwsim capillary --micelle-radius NM --micelle-fraction PHI --temperature K
                    --gamma N/m --radius MM [--json]

The second form prints the depletion estimate of Appendix B (mwsim.theory.depletion):
the Derjaguin force F_D(0) between two bubbles of radius R at contact, in N and in γR0,
and the smallest contact force against which it stays below 1 %. JSON::

    {"depletion": {"micelle_radius_nm": .., "micelle_fraction": .., "temperature_K": ..,
                   "gamma_N_per_m": .., "radius_mm": .., "force_N": ..,
                   "force_over_gamma_R0": .., "micelle_pressure_Pa": ..,
                   "surface_free_energy_N_per_m": .., "negligible_above_f": ..}}

Bo → 0 (no --bond): the closed form, eqs. XCf3/XBF4. With --bond: Appendix A, f_B being
the mean of the top and bottom neighbour forces; the points then also carry f_Ct, f_Cb,
f_Cv (and f_Bt, f_Bb), and f_C is the mean of the four wall forces.

JSON: one object per (confinement, model), a list when there are several::

    {"confinement": C, "bond": B, "tilt_deg": T, "model": "morse-witten", "isolated": false,
     "points": [{"f_B": .., "L_B_over_2R0": .., "f_C": .., "valid": true, "status": "ok"}, ...]}

Every requested f_B appears. ``valid`` is false past the model's validity, and
``status`` says why: ``force-above-1`` (a force > 1), ``not-negative-definite`` (∇²Φ of
the six contacts is not negative definite: the stationary point is unstable, values are
still given), ``no-solution`` (W₋₁ has no real value, or the bottom neighbour would have
to pull; lengths and forces are null). Never NaN.

Default f_B range: 0 to 1.5 in steps of 0.025 (61 points); with gravity from the smallest
mean force (2π/3) Bo sin β to 1.5 (61 points).
"""

from __future__ import annotations

import json
import math
import sys
import warnings

import numpy as np

from mwsim.errors import InputError, MwsimError

#: Default f_B grid (γR0): 0 … FB_MAX in FB_POINTS points.
FB_MAX = 1.5
FB_POINTS = 61
#: Points per curve in --plot when --fb is not given.
PLOT_POINTS = 301
CLI_MODELS = ("morse-witten", "two-body")


def register(subparsers) -> None:
    """Add ``mwsim capillary`` (the capillary closed forms, Bo → 0 and Appendix A) to the CLI."""
    p = subparsers.add_parser(
        "capillary", help="bubble train in a square capillary: forces vs length (MW, two-body); "
                          "the depletion estimate",
        description="Morse-Witten theory of a bubble train in a square capillary (Ginot et al., "
                    "section 2.2; Appendix A with --bond): f_B, f_C against L_B/2R0, with the "
                    "effective two-body law for comparison. Forces in γR0. With the depletion "
                    "options instead of --confinement: the Appendix B estimate of the "
                    "depletion force between two bubbles in a micellar solution.")
    p.add_argument("--confinement", metavar="C[,C2,...]",
                   help="W_C/2R0, one value or a comma-separated list (required unless the "
                        "depletion estimate is asked for)")
    p.add_argument("--fb", metavar="LIST",
                   help="bubble-bubble forces f_B (γR0): comma list or START:STOP:NUM "
                        f"(default 0:{FB_MAX}:{FB_POINTS}; with gravity from the smallest "
                        "mean force)")
    p.add_argument("--model", default="morse-witten",
                   help="morse-witten (alias mw), two-body, or all (default morse-witten)")
    p.add_argument("--z", type=int, default=6,
                   help="coordination number of the two-body law's κ(z), α(z) (6, 8, 12; "
                        "default 6: κ = 0.78, α = 2.2)")
    p.add_argument("--bond", type=float, default=None,
                   help="Bond number Bo = Δρ g R0²/γ: use Appendix A (gravity)")
    p.add_argument("--tilt-deg", type=float, default=0.0,
                   help="tilt β in degrees, 0 horizontal … 90 vertical (default 0; with --bond)")
    p.add_argument("--method", default="newton", choices=("newton", "iteration"),
                   help="Appendix A solver (default newton)")
    p.add_argument("--isolated", action="store_true",
                   help="one point: the isolated bubble (f_B = 0, eq. aspectratio)")
    p.add_argument("--plot", metavar="FILE",
                   help="draw f_B and f_C against L_B/2R0 (MW and two-body, one panel per "
                        "confinement) to FILE")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    dep = p.add_argument_group(
        "depletion (Appendix B)",
        "the Derjaguin estimate of the micellar depletion force between two bubbles at "
        "contact; all five options together, without --confinement")
    dep.add_argument("--micelle-radius", type=float, metavar="NM",
                     help="micelle size r in nm (the r of Appendix B)")
    dep.add_argument("--micelle-fraction", type=float, metavar="PHI",
                     help="micelle volume fraction φ, in [0, 1)")
    dep.add_argument("--temperature", type=float, metavar="K", help="temperature T in K")
    dep.add_argument("--gamma", type=float, metavar="N/m", help="surface tension γ in N/m")
    dep.add_argument("--radius", type=float, metavar="MM", help="bubble radius R0 in mm")
    p.set_defaults(func=run)


#: The depletion options: (attribute, flag, what it is).
DEPLETION_OPTIONS = (("micelle_radius", "--micelle-radius", "micelle size r (nm)"),
                     ("micelle_fraction", "--micelle-fraction", "micelle volume fraction φ"),
                     ("temperature", "--temperature", "temperature T (K)"),
                     ("gamma", "--gamma", "surface tension γ (N/m)"),
                     ("radius", "--radius", "bubble radius R0 (mm)"))


# ---------------------------------------------------------------------------
# argument parsing
# ---------------------------------------------------------------------------

def _floats(text: str, flag: str) -> list[float]:
    try:
        vals = [float(v) for v in str(text).split(",") if v.strip() != ""]
    except ValueError:
        raise InputError(f"{flag}: expected numbers separated by commas, got {text!r}") from None
    if not vals:
        raise InputError(f"{flag}: no value given")
    if not all(math.isfinite(v) for v in vals):
        raise InputError(f"{flag}: values must be finite, got {text!r}")
    return vals


def parse_confinements(text: str) -> list[float]:
    """``--confinement``: comma-separated W_C/2R0 values (> 0)."""
    vals = _floats(text, "--confinement")
    bad = [v for v in vals if v <= 0.0]
    if bad:
        raise InputError(f"--confinement: W_C/2R0 must be > 0, got {bad[0]:g}")
    return vals


def parse_forces(text: str) -> list[float]:
    """``--fb``: comma-separated f_B values (≥ 0, units γR0 of the bubble) or a range."""
    text = str(text).strip()
    if ":" in text and "," not in text:
        parts = text.split(":")
        if len(parts) != 3:
            raise InputError(f"--fb: a range is START:STOP:NUM, got {text!r}")
        a, b = _floats(parts[0], "--fb")[0], _floats(parts[1], "--fb")[0]
        try:
            n = int(parts[2])
        except ValueError:
            raise InputError(f"--fb: NUM in START:STOP:NUM must be an integer, got {parts[2]!r}") from None
        if n < 1:
            raise InputError(f"--fb: NUM must be ≥ 1, got {n}")
        vals = list(np.linspace(a, b, n))
    else:
        vals = _floats(text, "--fb")
    bad = [v for v in vals if v < 0.0]
    if bad:
        raise InputError(f"--fb: forces must be ≥ 0 (γR0), got {bad[0]:g}")
    return [float(v) for v in vals]


def parse_models(text: str) -> list[str]:
    """``--model``: the laws with a capillary theory (morse-witten, two-body) or "all"."""
    from mwsim.models import canonical_model_name
    if str(text).strip().lower() == "all":
        return list(CLI_MODELS)
    try:
        name = canonical_model_name(text)
    except InputError as exc:
        raise InputError(f"--model: {exc}; here: morse-witten (mw), two-body or all") from None
    if name not in CLI_MODELS:
        raise InputError(f"--model: {name!r} has no capillary theory here; allowed: "
                         f"morse-witten (alias mw), two-body, all")
    return [name]


def _check_gravity(args) -> tuple[float, float] | None:
    if args.bond is None:
        if args.tilt_deg != 0.0:
            print("mwsim capillary: note: --tilt-deg has no effect without --bond", file=sys.stderr)
        return None
    if not (math.isfinite(args.bond) and args.bond >= 0.0):
        raise InputError(f"--bond: the Bond number must be finite and ≥ 0, got {args.bond:g}")
    if not (math.isfinite(args.tilt_deg) and 0.0 <= args.tilt_deg <= 90.0):
        raise InputError(f"--tilt-deg: β must lie in [0, 90] degrees, got {args.tilt_deg:g}")
    return float(args.bond), float(args.tilt_deg)


def default_forces(gravity, n: int = FB_POINTS) -> list[float]:
    """The default f_B grid: 0 … 1.5 (with gravity from the smallest mean force)."""
    lo = 0.0
    if gravity is not None:
        from mwsim.theory.appendix_a import minimum_mean_force
        lo = minimum_mean_force(*gravity)
    hi = max(FB_MAX, lo)
    return [float(v) for v in np.linspace(lo, hi, n)]


# ---------------------------------------------------------------------------
# computing the points
# ---------------------------------------------------------------------------

def _status(forces, definite=True) -> str:
    from mwsim.theory import capillary as cap
    if not definite:
        return cap.STATUS_NOT_DEFINITE
    return cap.STATUS_ABOVE_1 if max(forces) > cap.F_VALID else cap.STATUS_OK


def _no_solution_point(f_B: float, gravity) -> dict:
    from mwsim.theory import capillary as cap
    pt = {"f_B": f_B, "L_B_over_2R0": None, "f_C": None}
    if gravity is not None:
        pt.update({"f_Bt": None, "f_Bb": None, "f_Ct": None, "f_Cb": None, "f_Cv": None})
    pt.update({"valid": False, "status": cap.STATUS_NO_SOLUTION})
    return pt


def mw_point(f_B: float, c: float, gravity, method: str) -> dict:
    """One Morse-Witten point as a JSON-ready dict (see module docstring)."""
    from mwsim.theory import appendix_a, capillary as cap
    if gravity is None:
        return cap.closed_form_point(f_B, c)
    try:
        sol = appendix_a.solve_mean(f_B, c, gravity[0], gravity[1], method, strict=False,
                                    warn=False)
    except MwsimError:
        return _no_solution_point(f_B, gravity)
    return appendix_a.solution_point(sol)


def two_body_point(f_B: float, c: float, gravity, z: int) -> dict:
    """One two-body (Lacasse) point as a JSON-ready dict."""
    from mwsim.theory import capillary as cap
    if gravity is None:
        pred = cap.two_body_prediction(f_B, c, z)
        L, f_C = float(pred.L_B_over_2R0), float(pred.f_C)
        status = _status((f_B, f_C))
        return {"f_B": f_B, "L_B_over_2R0": L, "f_C": f_C, "valid": status == cap.STATUS_OK,
                "status": status}
    try:
        p = cap.two_body_prediction_gravity(f_B, c, gravity[0], gravity[1], z)
    except MwsimError:
        return _no_solution_point(f_B, gravity)
    status = _status((p.f_Bt, p.f_Bb, p.f_Ct, p.f_Cb, p.f_Cv))
    return {"f_B": f_B, "L_B_over_2R0": p.L_B_over_2R0, "f_C": p.f_C, "f_Bt": p.f_Bt,
            "f_Bb": p.f_Bb, "f_Ct": p.f_Ct, "f_Cb": p.f_Cb, "f_Cv": p.f_Cv,
            "valid": status == cap.STATUS_OK, "status": status}


def isolated_point(c: float, model: str, gravity, method: str, z: int) -> dict:
    """The isolated bubble (f_B = 0): MW eq. aspectratio; two-body L_B/2R0 = 1."""
    if gravity is not None and gravity[1] != 0.0 and gravity[0] > 0.0:
        raise InputError("--isolated with --tilt-deg > 0: a lone bubble in a tilted capillary "
                         "has no axial equilibrium (f_Bt − f_Bb = (4π/3) Bo sin β); use "
                         "--tilt-deg 0 or --fb")
    if model == "morse-witten":
        return mw_point(0.0, c, gravity, method)
    pt = two_body_point(0.0, c, gravity, z)
    pt["L_B_over_2R0"] = 1.0 if pt["L_B_over_2R0"] is not None else None
    return pt


def compute(confinements, models, forces, gravity, method="newton", z=6, isolated=False):
    """The list of JSON objects, one per (confinement, model)."""
    out = []
    bond, tilt = gravity if gravity is not None else (0.0, 0.0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")       # validity is reported per point instead
        for c in confinements:
            for model in models:
                if isolated:
                    pts = [isolated_point(c, model, gravity, method, z)]
                elif model == "morse-witten":
                    pts = [mw_point(f, c, gravity, method) for f in forces]
                else:
                    pts = [two_body_point(f, c, gravity, z) for f in forces]
                obj = {"confinement": c, "bond": bond, "tilt_deg": tilt, "model": model,
                       "isolated": bool(isolated), "points": pts}
                if gravity is not None and model == "morse-witten":
                    obj["method"] = method
                if model == "two-body":
                    obj["z"] = z
                out.append(obj)
    return out


def _finite_or_none(obj):
    if isinstance(obj, dict):
        return {k: _finite_or_none(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_finite_or_none(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


# ---------------------------------------------------------------------------
# output
# ---------------------------------------------------------------------------

def format_table(obj: dict) -> str:
    """The text table of one confinement's curve (f_B, L_B/2R0, wall forces; γR0, R0)."""
    grav = bool(obj["points"]) and "f_Ct" in obj["points"][0]
    head = (f"# {obj['model']}, W_C/2R0 = {obj['confinement']:g}, Bo = {obj['bond']:g}, "
            f"tilt = {obj['tilt_deg']:g}°" + (" (isolated bubble)" if obj["isolated"] else ""))
    cols = ["f_B", "L_B_over_2R0", "f_C"] + (["f_Ct", "f_Cb", "f_Cv"] if grav else [])
    lines = [head, "  ".join(f"{c:>12s}" for c in cols) + "  status"]
    for p in obj["points"]:
        cells = [f"{p[c]:12.6f}" if isinstance(p.get(c), float) else f"{'-':>12s}" for c in cols]
        lines.append("  ".join(cells) + f"  {p['status']}")
    return "\n".join(lines)


def check_mw_confinements(confinements, models) -> None:
    """InputError, said once, when the Morse-Witten model is asked for a confinement below
    1 − 2/e², where none of its points has a solution (mwsim.theory.capillary)."""
    from mwsim.theory import capillary as cap

    low = [c for c in confinements if c < cap.CONFINEMENT_MIN]
    if "morse-witten" in models and low:
        raise InputError(f"--confinement {','.join(f'{c:g}' for c in low)}: "
                         f"{cap.BELOW_CONFINEMENT_MIN}; --model two-body gives the two-body "
                         f"law alone")


# ---------------------------------------------------------------------------
# the depletion estimate (Appendix B)
# ---------------------------------------------------------------------------

def depletion_requested(args) -> bool:
    """True when any of the depletion options is given."""
    return any(getattr(args, attr, None) is not None for attr, _, _ in DEPLETION_OPTIONS)


def check_depletion_args(args) -> None:
    """InputError unless all five depletion options are given, finite and in range, and
    none of the capillary-train options is."""
    missing = [flag for attr, flag, _ in DEPLETION_OPTIONS if getattr(args, attr) is None]
    if missing:
        raise InputError(f"the depletion estimate needs {', '.join(missing)} as well "
                         f"(all of {', '.join(f for _, f, _ in DEPLETION_OPTIONS)})")
    train = [flag for flag, given in (("--confinement", args.confinement is not None),
                                      ("--fb", args.fb is not None),
                                      ("--bond", args.bond is not None),
                                      ("--isolated", args.isolated), ("--plot", args.plot))
             if given]
    if train:
        raise InputError(f"{', '.join(train)} and the depletion options exclude each other: "
                         f"the depletion estimate does not depend on the capillary train")
    for attr, flag, what in DEPLETION_OPTIONS:
        value = getattr(args, attr)
        if attr == "micelle_fraction":
            if not (math.isfinite(value) and 0.0 <= value < 1.0):
                raise InputError(f"{flag}: the {what} must lie in [0, 1), got {value:g}")
        elif not (math.isfinite(value) and value > 0.0):
            raise InputError(f"{flag}: the {what} must be finite and > 0, got {value:g}")


def depletion_payload(args) -> dict:
    """The ``{"depletion": {...}}`` JSON object of the depletion estimate for ``args``."""
    from mwsim.theory.depletion import depletion_at_contact, min_contact_force
    est = depletion_at_contact(args.micelle_radius * 1e-9, args.micelle_fraction,
                               args.temperature, args.gamma, args.radius * 1e-3)
    return {"depletion": {
        "micelle_radius_nm": float(args.micelle_radius),
        "micelle_fraction": float(args.micelle_fraction),
        "temperature_K": float(args.temperature),
        "gamma_N_per_m": float(args.gamma),
        "radius_mm": float(args.radius),
        "force_N": est.force_N,
        "force_over_gamma_R0": est.force_reduced,
        "micelle_pressure_Pa": est.micelle_pressure_Pa,
        "surface_free_energy_N_per_m": est.surface_free_energy_N_per_m,
        "negligible_above_f": min_contact_force(est.force_reduced, 0.01)}}


def format_depletion(payload: dict) -> str:
    """The text form of the depletion estimate."""
    d = payload["depletion"]
    return "\n".join([
        f"# depletion at contact (Appendix B, Derjaguin): r = {d['micelle_radius_nm']:g} nm, "
        f"φ = {d['micelle_fraction']:g}, T = {d['temperature_K']:g} K, "
        f"γ = {d['gamma_N_per_m']:g} N/m, R0 = {d['radius_mm']:g} mm",
        f"F_D(0)          = {d['force_N']:.4e} N (negative: attraction)",
        f"|F_D(0)|/(γR0)  = {d['force_over_gamma_R0']:.4e}",
        f"P_mic           = {d['micelle_pressure_Pa']:.4e} Pa",
        f"σ_∞             = {d['surface_free_energy_N_per_m']:.4e} N/m",
        f"below 1 % of contact forces f > {d['negligible_above_f']:.4g} γR0"])


def run_depletion(args) -> int:
    """Print the depletion estimate (text or ``--json``); exit status 0 or 2."""
    check_depletion_args(args)
    payload = depletion_payload(args)
    if args.json:
        print(json.dumps(payload, indent=1, allow_nan=False))
    else:
        print(format_depletion(payload))
    return 0


def run(args) -> int:
    """Compute, print and optionally plot the closed forms for ``args`` (or the depletion
    estimate); exit status 0 or 2."""
    if depletion_requested(args):
        return run_depletion(args)
    if args.confinement is None:
        raise InputError("--confinement is required (or the depletion options "
                         "--micelle-radius, --micelle-fraction, --temperature, --gamma, "
                         "--radius)")
    confinements = parse_confinements(args.confinement)
    models = parse_models(args.model)
    gravity = _check_gravity(args)
    if args.z not in (6, 8, 12):
        raise InputError(f"--z: the two-body law has κ(z), α(z) for z = 6, 8, 12, got {args.z}")
    if args.isolated and args.fb is not None:
        raise InputError("--isolated and --fb exclude each other (--isolated is f_B = 0)")
    forces = parse_forces(args.fb) if args.fb is not None else default_forces(gravity)
    check_mw_confinements(confinements, models)
    objs = compute(confinements, models, forces, gravity, args.method, args.z, args.isolated)
    if args.plot:
        from mwsim.commands import capillary as me
        plot_forces = forces if args.fb is not None else default_forces(gravity, PLOT_POINTS)
        me.plot(args.plot, confinements, plot_forces, gravity, args.method, args.z,
                isolated=objs if args.isolated else None)
        print(f"mwsim capillary: wrote {args.plot}", file=sys.stderr)
    if args.json:
        payload = objs[0] if len(objs) == 1 else objs
        print(json.dumps(_finite_or_none(payload), indent=1, allow_nan=False))
    else:
        print("\n\n".join(format_table(o) for o in objs))
    return 0


# ---------------------------------------------------------------------------
# --plot (in the spirit of the paper's Fig. 6)
# ---------------------------------------------------------------------------

def _runs(points):
    """Consecutive runs of points with the same status; neighbouring runs share their
    boundary point so that the drawn curve stays continuous."""
    runs = []
    for p in points:
        if runs and runs[-1][0] == p["status"]:
            runs[-1][1].append(p)
        else:
            if runs:
                runs[-1][1].append(p)
            runs.append((p["status"], [p]))
    return runs


def plot(path, confinements, forces, gravity, method="newton", z=6, isolated=None):
    """f_B and f_C against L_B/2R0, one panel per confinement: MW solid, two-body dashed,
    bubble-bubble red, bubble-wall black (the paper's colours). Points past validity are
    drawn faded (a force > 1) or dotted (∇²Φ not negative definite: the unstable branch
    past the turning point of L_B); points without a solution are left out. The line
    f = 1 marks the nominal validity bound.
    """
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from mwsim.theory import capillary as cap

    objs = compute(confinements, list(CLI_MODELS), forces, gravity, method, z)
    n = len(confinements)
    ncols = min(n, 4)
    nrows = int(math.ceil(n / ncols))
    fig, axes = plt.subplots(nrows, ncols, figsize=(3.6 * ncols + 0.6, 3.5 * nrows + 0.9),
                             squeeze=False, sharey=True)
    ymax = 2.0
    for k, c in enumerate(confinements):
        ax = axes[k // ncols][k % ncols]
        for obj in (o for o in objs if o["confinement"] == c):
            mw = obj["model"] == "morse-witten"
            pts = [p for p in obj["points"] if p["L_B_over_2R0"] is not None]
            for key, colour in (("f_B", "tab:red"), ("f_C", "black")):
                for status, run in _runs(pts):
                    xs = [p["L_B_over_2R0"] for p in run]
                    ys = [p[key] for p in run]
                    if status == cap.STATUS_OK:
                        ax.plot(xs, ys, "-" if mw else "--", color=colour, lw=1.8 if mw else 1.3)
                    elif status == cap.STATUS_ABOVE_1:
                        ax.plot(xs, ys, "-" if mw else "--", color=colour, alpha=0.3,
                                lw=1.8 if mw else 1.3)
                    else:
                        ax.plot(xs, ys, ":", color=colour, alpha=0.6, lw=1.3)
            fcs = [p["f_C"] for p in pts]
            if not mw and fcs and min(fcs) > ymax:
                ax.text(0.03, 0.97, f"two-body $f_C$ = {min(fcs):.3g} (off scale)",
                        transform=ax.transAxes, ha="left", va="top", fontsize=8)
        if isolated is not None:
            for obj in (o for o in isolated if o["confinement"] == c and o["model"] == "morse-witten"):
                p = obj["points"][0]
                if p["L_B_over_2R0"] is not None:
                    ax.plot([p["L_B_over_2R0"]], [p["f_C"]], "*", color="tab:blue", ms=10,
                            label="isolated bubble")
        ax.axhline(cap.F_VALID, color="0.6", lw=0.8, ls=":")
        ax.set_title(f"$W_C/2R_0 = {c:g}$")
        ax.set_xlabel("$L_B/2R_0$")
        ax.set_ylim(0.0, ymax)
        ax.grid(alpha=0.25)
        if k % ncols == 0:
            ax.set_ylabel(r"force $F/\gamma R_0$")
    for k in range(n, nrows * ncols):
        axes[k // ncols][k % ncols].set_visible(False)
    # one legend for the figure, with the validity markers explained
    from matplotlib.lines import Line2D
    handles = [Line2D([], [], color="tab:red", lw=1.8, label="$f_B$ Morse-Witten"),
               Line2D([], [], color="black", lw=1.8, label="$f_C$ Morse-Witten"),
               Line2D([], [], color="tab:red", lw=1.3, ls="--", label="$f_B$ two-body"),
               Line2D([], [], color="black", lw=1.3, ls="--", label="$f_C$ two-body"),
               Line2D([], [], color="0.4", lw=1.8, alpha=0.3,
                      label="past validity: a force > 1"),
               Line2D([], [], color="0.4", lw=1.3, ls=":", alpha=0.8,
                      label=r"no stable solution: $\nabla^2\Phi$ not neg. definite")]
    if isolated is not None:
        handles.append(Line2D([], [], color="tab:blue", marker="*", lw=0, ms=10,
                              label="isolated bubble"))
    grav = (" (Bo → 0, eqs. XCf3, XBF4)" if gravity is None
            else f", Bo = {gravity[0]:g}, β = {gravity[1]:g}° (Appendix A; $f_B$, $f_C$: means)")
    fig.suptitle(f"Bubble train in a square capillary{grav}", fontsize=11)
    fig.legend(handles=handles, loc="lower center", ncol=min(len(handles), 4), fontsize=8.5,
               frameon=False)
    fig.tight_layout(rect=(0, 0.1 if nrows == 1 else 0.06, 1, 1))
    fig.savefig(path, dpi=130)
    plt.close(fig)
