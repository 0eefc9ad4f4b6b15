"""Views: Morse-Witten bubble shapes, pyvista scenes and movies, figures, export.

Nothing heavy is imported here: pyvista, matplotlib and h5py load inside the functions.

* :mod:`mwsim.views.shapes` — deformed-bubble meshes (numpy): :func:`bubble_shape`,
  :func:`scene_shapes`, :func:`mesh_volume`;
* :mod:`mwsim.views.scene` — a trajectory frame arranged for drawing: :func:`load_frame`;
* :mod:`mwsim.views.render` — off-screen PNG/MP4 and the interactive window;
* :mod:`mwsim.views.figures` — matplotlib: force–length, residual, P(f), model comparison;
* :mod:`mwsim.views.export` — VTP series + PVD (ParaView), extended XYZ (OVITO);
* :mod:`mwsim.views.examples` — small MW-consistent trajectories to try all of it on.

See docs/views.md.
"""

from __future__ import annotations

from mwsim._lazy import lazy_getattr

_LAZY = {
    "bubble_shape": "mwsim.views.shapes",
    "scene_shapes": "mwsim.views.shapes",
    "mesh_volume": "mwsim.views.shapes",
    "load_frame": "mwsim.views.scene",
    "frame_view": "mwsim.views.scene",
    "render_frame": "mwsim.views.render",
    "render_view": "mwsim.views.render",
    "render_movie": "mwsim.views.render",
    "view_interactive": "mwsim.views.render",
    "export_frames": "mwsim.views.export",
    "force_length_figure": "mwsim.views.figures",
    "residual_figure": "mwsim.views.figures",
    "force_distribution_figure": "mwsim.views.figures",
    "compare_figure": "mwsim.views.figures",
}

__all__ = sorted(_LAZY)


__getattr__ = lazy_getattr(__name__, _LAZY)
