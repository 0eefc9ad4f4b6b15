"""``mwsim view traj.h5 [--frame N]``: an interactive 3D window on a frame.

Needs a display (DISPLAY or WAYLAND_DISPLAY); without one it exits with status 2 and
says so (use ``mwsim render`` for images).
"""

from __future__ import annotations


def register(subparsers) -> None:
    """Add the ``view`` subcommand to *subparsers* (its ``func`` is :func:`run`)."""
    from mwsim.commands.render import add_scene_options

    p = subparsers.add_parser("view", help="interactive 3D window on a frame (needs a display)",
                              description=__doc__)
    p.add_argument("trajectory", help="H5MD trajectory written by mwsim")
    p.add_argument("--frame", type=int, default=-1, help="frame index (default -1: the last)")
    add_scene_options(p)
    p.set_defaults(func=run)


def run(args) -> int:
    """Open the interactive window on the frame of *args*; returns exit status 0 when it closes."""
    from mwsim.commands.render import scene_kwargs
    from mwsim.views.render import view_interactive

    view_interactive(args.trajectory, args.frame, **scene_kwargs(args))
    return 0
