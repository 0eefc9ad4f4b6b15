"""``mwsim render``: PNG of a frame, MP4 of a trajectory, or a figure (residual, P(f)).

    mwsim render traj.h5 [--frame N] -o out.png
    mwsim render traj.h5 --movie out.mp4 [--frames 0:10] [--fps 10]
    mwsim render traj.h5 --figure residual|forces -o fig.png
"""

from __future__ import annotations

from mwsim.errors import InputError


def _size(text: str):
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise InputError(f"--size must look like 800x600, got {text!r}") from None
    return w, h


def _frames(text: str | None):
    if text is None:
        return None
    try:
        if ":" in text:
            parts = [int(p) if p else None for p in text.split(":")]
            return slice(*parts)
        return [int(p) for p in text.split(",")]
    except ValueError:
        raise InputError(f"--frames must be a:b[:step] or a comma list, got {text!r}") from None


def add_scene_options(p) -> None:
    """Add the scene options shared by ``render`` and ``view`` to the parser *p*."""
    p.add_argument("--color-by", choices=["max_force", "pressure", "none"], default="max_force",
                   help="bubble colour: largest contact force f (γR), virial pressure (γ/R0), "
                        "or none (default max_force)")
    p.add_argument("--cmap", default="viridis", help="matplotlib colour map (default viridis)")
    p.add_argument("--no-network", dest="network", action="store_false",
                   help="do not draw the contact-force network")
    p.add_argument("--no-walls", dest="walls", action="store_false", help="do not draw walls")
    p.add_argument("--no-box", dest="box", action="store_false", help="no periodic-box outline")
    p.add_argument("--level", type=int, default=None,
                   help="icosphere level of the bubble meshes (default by scene size)")
    p.add_argument("--style", choices=["shapes", "glyphs", "points"], default=None,
                   help="bubbles as Morse-Witten shapes, sphere glyphs or points "
                        "(default by size: shapes up to 2000 bubbles, glyphs up to 10^4)")


def scene_kwargs(args) -> dict:
    """The scene builders' keyword arguments (colouring, network, walls, box, style) from *args*."""
    return {"color_by": args.color_by, "cmap": args.cmap, "network": args.network,
            "walls": args.walls, "box": args.box, "level": args.level,
            "style": args.style}


def register(subparsers) -> None:
    """Add the ``render`` subcommand to *subparsers* (its ``func`` is :func:`run`)."""
    p = subparsers.add_parser("render", help="render a frame (PNG), a movie (MP4) or a figure",
                              description=__doc__)
    p.add_argument("trajectory", help="H5MD trajectory written by mwsim")
    p.add_argument("--frame", type=int, default=-1, help="frame index (default -1: the last)")
    p.add_argument("-o", "--output", metavar="FILE",
                   help="output file: the frame as PNG, or the --figure (PNG, PDF, SVG)")
    p.add_argument("--movie", metavar="FILE.mp4",
                   help="also write an MP4 of --frames (default all) to this file")
    p.add_argument("--frames", help="movie frames: a:b[:step] or a comma list (default all)")
    p.add_argument("--fps", type=float, default=10.0, help="movie frame rate (default 10)")
    p.add_argument("--size", default="800x600", help="image size WxH in pixels (default 800x600)")
    p.add_argument("--camera", choices=["iso", "xy", "xz", "yz"], default="iso",
                   help="view direction (default iso)")
    p.add_argument("--figure", choices=["residual", "forces"],
                   help="write a matplotlib figure instead: residual history or P(f) of the frame")
    add_scene_options(p)
    p.set_defaults(func=run)


def run(args) -> int:
    """Write the PNG, MP4 or figure asked for in *args*; returns exit status 0.

    A missing trajectory or output, or an output that cannot be written (a directory, a
    missing or read-only folder), raises :class:`~mwsim.errors.InputError` before any
    rendering.
    """
    import os

    from mwsim.io.paths import check_output_path

    if not os.path.exists(args.trajectory):
        raise InputError(f"trajectory {args.trajectory!r} does not exist")
    for flag, path in (("-o/--output", args.output), ("--movie", args.movie)):
        if path:
            check_output_path(path, flag)
    if args.figure:
        if not args.output:
            raise InputError("--figure needs -o/--output")
        from mwsim.views import figures

        if args.figure == "residual":
            steps, _ = figures.residual_history(args.trajectory)
            figures.residual_figure(args.trajectory, path=args.output)
            what = (f"residual history of {args.trajectory} ({len(steps)} frames"
                    + (f", steps {steps[0]}..{steps[-1]})" if len(steps) else ")"))
        else:
            from mwsim.views.scene import load_frame

            v = load_frame(args.trajectory, args.frame)
            figures.force_distribution_figure(v.force, args.output)
            what = (f"P(f/<f>) of the {int((v.force > 0).sum())} loaded contacts of frame "
                    f"{args.frame} (step {v.step}) of {args.trajectory}")
        print(f"wrote {args.output}: {what}")
        return 0
    if not (args.output or args.movie):
        raise InputError("give -o/--output (PNG) and/or --movie (MP4)")
    from mwsim.views import render

    kw = scene_kwargs(args)
    size = _size(args.size)
    if args.output:
        render.render_frame(args.trajectory, args.output, args.frame, window_size=size,
                            camera=args.camera, **kw)
        print(f"wrote {args.output}")
    if args.movie:
        frames = _frames(args.frames)
        if isinstance(frames, slice):
            from mwsim.views.scene import frame_count

            frames = list(range(frame_count(args.trajectory)))[frames]
        n = render.render_movie(args.trajectory, args.movie, frames, fps=args.fps,
                                window_size=size, camera=args.camera, **kw)
        print(f"wrote {args.movie} ({n} frames)")
    return 0
