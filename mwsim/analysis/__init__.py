"""From capillary photographs to forces, and synthetic photographs (docs/analysis.md).

* :mod:`~mwsim.analysis.profile`: images/CSV → centre-line grey profile (automatic
  capillary direction);
* :mod:`~mwsim.analysis.borders`: the central bright spot of each film's triple;
* :mod:`~mwsim.analysis.pipeline`: L_B per bubble, R0 (exact and fitted isolated-bubble
  relation), f(n) from the paper's force calculation, CSV/JSON output;
* :mod:`~mwsim.analysis.synthetic`: side-view images of a train (Bo → 0 theory shapes)
  with controllable film optics, blur, noise and lighting;
* :mod:`~mwsim.analysis.plots`: the profile with borders, f(n) over the MW and
  two-body curves.

Nothing heavy is imported here.
"""

from __future__ import annotations

from mwsim._lazy import lazy_getattr

_LAZY = {
    "analyze": "mwsim.analysis.pipeline",
    "measure_train": "mwsim.analysis.pipeline",
    "Analysis": "mwsim.analysis.pipeline",
    "detect_borders": "mwsim.analysis.borders",
    "extract_profile": "mwsim.analysis.profile",
    "read_image": "mwsim.analysis.profile",
    "read_profile_csv": "mwsim.analysis.profile",
    "find_capillary_axis": "mwsim.analysis.profile",
    "CapillaryTrain": "mwsim.analysis.synthetic",
    "FilmOptics": "mwsim.analysis.synthetic",
    "Camera": "mwsim.analysis.synthetic",
    "train_from_theory": "mwsim.analysis.synthetic",
    "train_from_engine": "mwsim.analysis.synthetic",
    "render_image": "mwsim.analysis.synthetic",
    "random_optics": "mwsim.analysis.synthetic",
}

__all__ = sorted(_LAZY)


__getattr__ = lazy_getattr(__name__, _LAZY)
