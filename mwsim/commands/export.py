"""``mwsim export traj.h5 -o DIR``: VTP series + .pvd for ParaView (and .xyz for OVITO)."""

from __future__ import annotations


def register(subparsers) -> None:
    """Add the ``export`` subcommand to *subparsers* (its ``func`` is :func:`run`)."""
    p = subparsers.add_parser("export", help="export frames for ParaView/OVITO (VTP + PVD, XYZ)",
                              description=__doc__)
    p.add_argument("trajectory", help="H5MD trajectory written by mwsim")
    p.add_argument("-o", "--output", "--outdir", dest="outdir", required=True, metavar="DIR",
                   help="output folder for the VTP series, .pvd and .xyz (created if missing)")
    p.add_argument("--frames", help="a:b[:step] or a comma list (default all)")
    p.add_argument("--shapes", action="store_true", help="also write the Morse-Witten surfaces")
    p.add_argument("--level", type=int, default=3, help="icosphere level of the surfaces (default 3)")
    p.add_argument("--xyz", action="store_true", help="also write an extended-XYZ trajectory (OVITO)")
    p.set_defaults(func=run)


def run(args) -> int:
    """Write the VTP series, .pvd (and .xyz) of the trajectory in *args*; returns exit status 0."""
    from mwsim.commands.render import _frames
    from mwsim.views.export import export_frames

    frames = _frames(args.frames)
    if isinstance(frames, slice):
        from mwsim.views.scene import frame_count

        frames = list(range(frame_count(args.trajectory)))[frames]
    out = export_frames(args.trajectory, args.outdir, frames, shapes=args.shapes,
                        level=args.level, xyz=args.xyz)
    print(f"wrote {out['pvd']} ({len(out['bubbles'])} frames)" +
          (f" and {out['xyz']}" if out["xyz"] else ""))
    return 0
