"""``mwsim compare FILE --models morse-witten,two-body[,harmonic]``: one scene, several models."""

from __future__ import annotations

import json


def register(sub):
    """Add ``mwsim compare`` (one scenario relaxed under several laws, compared) to the CLI."""
    p = sub.add_parser("compare", help="run one scenario under several models and compare",
                       description="Relax the scenario's scene under each model (the first is "
                                   "the reference) and report per-bubble and per-contact "
                                   "differences (forces, positions, axial lengths, pressure). "
                                   "A scene with a [protocol] runs the protocol under each "
                                   "model: Π(φ), z(φ) and P(f) side by side, the differences "
                                   "per gas fraction and the pairwise stiffness used; "
                                   "a kind = 'shear' protocol gives σ_xy(γ) side by side, "
                                   "matched by strain, with each model's yield stress, "
                                   "peak, plastic events and contact swaps.")
    p.add_argument("file", help="scenario file (TOML)")
    p.add_argument("--models", default="morse-witten,two-body",
                   help="comma-separated models (default morse-witten,two-body)")
    p.add_argument("--plot", metavar="FILE", help="write the comparison figure (PNG)")
    p.add_argument("--json", action="store_true", help="print the comparison as JSON")
    p.set_defaults(func=main)


def main(args) -> int:
    """Compare the laws of ``args.models`` on the scenario; exit status 0, or 2 for bad input."""
    from mwsim.compare import comparison_figure, comparison_json, comparison_table, compare_models
    from mwsim.scenes.schema import load

    scenario = load(args.file)
    models = [m.strip() for m in args.models.split(",") if m.strip()]
    if "protocol" in scenario.config:
        return _compare_protocol(scenario, models, args)
    cmp = compare_models(scenario, models)
    _report(args, comparison_json(cmp) if args.json else None, comparison_table,
            comparison_figure, cmp)
    return 0 if all(cmp.converged.values()) else 1


def _report(args, json_object, table, figure, comparison) -> None:
    """Print the comparison as JSON (``json_object``) or as the ``table`` text, and draw
    ``figure`` into ``--plot`` when it is given."""
    if args.json:
        print(json.dumps(json_object, indent=1, allow_nan=False))
    else:
        print(table(comparison))
    if args.plot:
        figure(comparison, args.plot)
        if not args.json:
            print(f"figure: {args.plot}")


def _compare_protocol(scenario, models, args) -> int:
    """``mwsim compare`` on a [protocol] scene: 0 when every model's protocol ended cleanly."""
    from mwsim.compare import (compare_protocol, protocol_comparison_figure,
                               protocol_comparison_json, protocol_comparison_table)
    from mwsim.protocols.run import ended_cleanly

    pc = compare_protocol(scenario, models)
    _report(args, protocol_comparison_json(pc) if args.json else None,
            protocol_comparison_table, protocol_comparison_figure, pc)
    return 0 if all(ended_cleanly(pc.protocols[m]) for m in pc.models) else 1
