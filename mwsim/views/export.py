"""Export trajectories for ParaView and OVITO: a VTK XML (.vtp) series with a .pvd index.

For each exported frame t, in ``outdir``:

* ``{stem}_bubbles_{t:05d}.vtp`` — one point per bubble: point data ``radius`` (R0),
  ``pressure`` (virial Π_b, γ/R0), ``max_force`` (largest f, γR_b), ``id``;
* ``{stem}_contacts_{t:05d}.vtp`` — the contact network: one line cell per contact row of
  the trajectory (the table's order), from bubble a's centroid to the contact centre seen
  from a, then to b's centroid (a polyline of 3 points; wall contacts: 2 points). Cell data:
  ``force`` (F, γR0), ``a``, ``b``, ``wall``, ``x_a``, ``x_b``, ``gap``;
* with ``shapes=True``, ``{stem}_shapes_{t:05d}.vtp`` — the Morse-Witten surfaces
  (:mod:`mwsim.views.shapes`) with point data ``bubble`` and ``on_contact``;
* ``{stem}.pvd`` — ParaView collection (timestep = frame time) of all of the above.

OVITO reads the .vtp files too; ``xyz=True`` adds ``{stem}.xyz``, an extended-XYZ
trajectory (positions, Radius, pressure, max_force per bubble; Lattice from the periodic
box edges where there are any) that OVITO maps to particles with radii directly.
"""

from __future__ import annotations

import os
from xml.sax.saxutils import quoteattr

import numpy as np

from mwsim.errors import InputError


def _bubbles_poly(pv, view):
    poly = pv.PolyData(np.asarray(view.positions, dtype=float))
    poly.point_data["radius"] = view.radii
    poly.point_data["pressure"] = view.pressure
    poly.point_data["max_force"] = view.max_force
    poly.point_data["id"] = np.arange(view.n_bubbles)
    return poly


def _contacts_poly(pv, view):
    m = view.force.shape[0]
    is_wall = view.b < 0
    pts, cells = [], []
    k = 0
    for c in range(m):
        seg = [view.positions[view.a[c]], view.point_a[c]]
        if not is_wall[c]:
            seg.append(view.point_a[c] + (view.positions[view.b[c]] - view.point_b[c]))
        pts.extend(seg)
        cells.append([len(seg), *range(k, k + len(seg))])
        k += len(seg)
    poly = pv.PolyData(np.array(pts, dtype=float).reshape(-1, 3),
                       lines=np.concatenate(cells) if cells else None)
    if m:
        for name in ("force", "a", "b", "wall", "x_a", "x_b", "gap"):
            poly.cell_data[name] = np.asarray(getattr(view, name))
    return poly


def export_frames(path, outdir, frames=None, *, stem: str | None = None, shapes: bool = False,
                  level: int = 3, xyz: bool = False) -> dict:
    """Write the VTP series (and .pvd, optional .xyz) of ``frames`` (default all).

    Returns the paths written: {"pvd": path, "bubbles": [...], "contacts": [...],
    "shapes": [...], "xyz": path or None}; the files' units are listed above.
    """
    from mwsim.views.render import import_pyvista
    from mwsim.views.scene import frame_count, load_frame

    pv = import_pyvista()
    n = frame_count(path)
    if n == 0:
        raise InputError(f"trajectory {os.fspath(path)!r} has no complete frame")
    idx = list(range(n)) if frames is None else [int(i) % n if -n <= int(i) < n else None
                                                 for i in frames]
    if None in idx:
        raise InputError(f"frames: {list(frames)} has a frame outside 0..{n - 1}")
    if not idx:
        raise InputError("frames: no frame to export")
    stem = stem or os.path.splitext(os.path.basename(os.fspath(path)))[0]
    os.makedirs(outdir, exist_ok=True)
    out = {"bubbles": [], "contacts": [], "shapes": [], "xyz": None}
    entries = []
    xyz_lines = []
    for t in idx:
        v = load_frame(path, t)
        time = float(v.step)
        items = [("bubbles", _bubbles_poly(pv, v)), ("contacts", _contacts_poly(pv, v))]
        if shapes:
            from mwsim.views.render import bubble_mesh
            items.append(("shapes", bubble_mesh(v, level, "none")))
        for kind, poly in items:
            fn = f"{stem}_{kind}_{t:05d}.vtp"
            poly.save(os.path.join(outdir, fn))
            out[kind].append(os.path.join(outdir, fn))
            entries.append((time, kind, fn))
        if xyz:
            xyz_lines.extend(_xyz_frame(v))
    pvd = os.path.join(outdir, f"{stem}.pvd")
    parts = {"bubbles": 0, "contacts": 1, "shapes": 2}
    with open(pvd, "w") as fh:
        fh.write('<?xml version="1.0"?>\n<VTKFile type="Collection" version="0.1">\n<Collection>\n')
        for time, kind, fn in entries:
            fh.write(f'  <DataSet timestep="{time:.17g}" group="{kind}" part="{parts[kind]}" '
                     f'file={quoteattr(fn)}/>\n')
        fh.write("</Collection>\n</VTKFile>\n")
    out["pvd"] = pvd
    if xyz:
        out["xyz"] = os.path.join(outdir, f"{stem}.xyz")
        with open(out["xyz"], "w") as fh:
            fh.write("\n".join(xyz_lines) + "\n")
    return out


def _xyz_frame(v) -> list[str]:
    e = v.box_edges
    head = [f'Properties=pos:R:3:Radius:R:1:pressure:R:1:max_force:R:1 step={v.step}']
    if np.any(e > 0):
        if v.is_triclinic:
            # extended XYZ: the cell vectors a, b, c in a row (unit vectors on open axes)
            M = v.box_matrix + np.diag(np.where(e > 0, 0.0, 1.0))
            head.insert(0, 'Lattice="{}" pbc="{} {} {}"'.format(
                " ".join(f"{x:.17g}" for x in M.ravel()), *("T" if k > 0 else "F" for k in e)))
        else:
            L = np.where(e > 0, e, 1.0)
            head.insert(0, 'Lattice="{} 0 0 0 {} 0 0 0 {}" pbc="{} {} {}"'.format(
                *L, *("T" if k > 0 else "F" for k in e)))
    lines = [str(v.n_bubbles), " ".join(head)]
    for p, r, pr, f in zip(v.positions, v.radii, v.pressure, v.max_force):
        lines.append(f"{p[0]:.10g} {p[1]:.10g} {p[2]:.10g} {r:.10g} {pr:.10g} {f:.10g}")
    return lines
