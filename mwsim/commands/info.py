"""``mwsim info TRAJ.h5``: summarise a trajectory file."""

from __future__ import annotations

import json


def register(sub):
    """Add the ``info`` subcommand to *sub* (its ``func`` is :func:`main`)."""
    p = sub.add_parser("info", help="summarise an H5MD trajectory",
                       description="Bubbles, frames, box, walls, model and the last frame's "
                                   "observables of an mwsim H5MD trajectory.")
    p.add_argument("file", help="H5MD trajectory written by mwsim run")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=main)


def main(args) -> int:
    """Print the summary of the trajectory in *args* (text or JSON); returns exit status 0.

    A missing or foreign file raises :class:`~mwsim.errors.InputError`.
    """
    import os

    from mwsim.errors import InputError
    from mwsim.io.h5md import summarize

    if not os.path.exists(args.file):
        raise InputError(f"{args.file}: no such file")
    try:
        s = summarize(args.file)
    except (OSError, KeyError) as exc:
        raise InputError(f"{args.file}: not an mwsim H5MD trajectory ({exc})") from None
    if args.json:
        print(json.dumps(s, indent=1, default=str))
        return 0
    print(f"file        {s['file']}  (written by {s['creator']})")
    print(f"bubbles     {s['bubbles']}")
    print(f"frames      {s['frames']}" + (f"  (last at step {s['last_step']})" if s["frames"] else ""))
    print(f"box         {s['box_edges']}  boundary {s['boundary']}")
    print(f"walls       {', '.join(s['walls']) or 'none'}")
    for k, v in s["parameters"].items():
        print(f"{k:<11} {v}")
    if s["frames"]:
        for k, v in s["last_observables"].items():
            print(f"{k:<11} {'n/a' if v is None else f'{v:.6g}'}")
        print(f"contacts    {s['contacts_in_last_frame']} in the last frame")
    return 0
