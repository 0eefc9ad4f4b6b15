r"""LAMMPS beside mwsim: the same packing, the same law, the same stopping rule, timed from outside.

LAMMPS comes from the ``[peers]`` extra (``pip install 'mwsim[peers]'``, the ``lammps[mpi]``
wheel). Its ``lmp`` program and ``liblammps.so`` are linked against the MPICH library that
the ``mpich`` wheel puts in the environment's ``lib`` folder, which the dynamic loader does
not search: ``import lammps`` in a plain interpreter fails with
``OSError: libmpi.so.12``. This module therefore never imports ``lammps`` into the
benchmark's process: it runs the wheel's own ``lmp`` binary in a subprocess whose
``LD_LIBRARY_PATH`` starts with that folder (:func:`find_lammps`, :func:`lammps_env`). A
missing wheel, binary or MPI library is a :class:`LammpsUnavailable` with the reason, which
the report prints as "skipped: <reason>".

The law. mwsim's harmonic law is U = (k/2)(1 − d/σ)² for d < σ = R_i + R_j (k in γR0²,
docs/models.md). ``pair_style harmonic/cut`` is E = K (r_c − r)² for r < r_c. With r_c = σ,

    (k/2)(1 − d/σ)² = (k/2) (σ − d)²/σ² = [k/(2σ²)] (σ − d)²,

so K = k/(2σ²) and r_c = σ for each pair of types (:func:`harmonic_cut_coefficients`);
forces then agree too, F = k(1 − d/σ)/σ = 2K(r_c − d).

The minimizer: ``min_style fire`` with mwsim's FIRE parameters (FireParams: dt 0.1 growing to
at most 5·0.1, n_min 5, α_start 0.1, f_inc 1.1, f_dec 0.5, f_α 0.99, at most 0.1 R0 per
step), ``min_modify norm max`` (stop on the largest per-particle force |F_i|, mwsim's
criterion), ``minimize 0.0 ftol`` (etol 0: only the force stops it). Lengths are in R0 and
energies in γR0² (``units lj`` with σ_LJ = R0, ε = γR0²), so the numbers read directly.

API
---
``find_lammps() -> LammpsInstall``  (raises LammpsUnavailable with the reason)
``lammps_available() -> (bool, reason)``
``harmonic_cut_coefficients(k, sigma) -> (K, r_c)``
``write_data(path, positions, radii, box_length)``  the LAMMPS data file (types 1, 2 by radius)
``run_lammps(positions, radii, box_length, workdir, k=1, force_tol=1e-10, threads=1,
minimize=True) -> dict``  time to solution (the subprocess, process start included), loop
time, steps, energy, max |F_i|.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

#: mwsim's FIRE defaults (mwsim.engine.fire.FireParams) in LAMMPS's words
FIRE_MODIFY = ("dmax 0.1 tmax 5.0 delaystep 5 alpha0 0.1 dtgrow 1.1 dtshrink 0.5 "
               "alphashrink 0.99")
FIRE_TIMESTEP = 0.1
#: skin of LAMMPS's Verlet list (R0); rebuilt when an atom moved half of it
NEIGHBOUR_SKIN = 0.3
#: the line the input script prints after the minimization (parsed by run_lammps)
RESULT_TAG = "MWSIM-BENCH"


class LammpsUnavailable(RuntimeError):
    """LAMMPS cannot run here; the message says why (for the report's "skipped: …")."""


@dataclass(frozen=True)
class LammpsInstall:
    """The wheel's ``lmp`` binary, the folders its libraries need on LD_LIBRARY_PATH, its
    version line and whether it has the OPENMP package (``-sf omp``)."""

    binary: str
    library_dirs: tuple
    version: str
    has_openmp: bool


def _package_dir() -> Path:
    import importlib.util

    spec = importlib.util.find_spec("lammps")
    if spec is None or not spec.submodule_search_locations:
        raise LammpsUnavailable("the lammps package is not installed "
                                "(pip install 'mwsim[peers]')")
    return Path(list(spec.submodule_search_locations)[0])


def _mpi_library_dirs() -> tuple:
    """Folders holding libmpi.so.*: the mpich wheel's files, else the environment's lib."""
    dirs = []
    try:
        from importlib import metadata
        for f in metadata.files("mpich") or ():
            if "libmpi.so" in str(f):
                dirs.append(str(Path(f.locate()).resolve().parent))
    except Exception:          # no mpich wheel: fall back on the environment's lib folder
        pass
    dirs.append(os.path.join(sys.prefix, "lib"))
    return tuple(dict.fromkeys(d for d in dirs if os.path.isdir(d)))


def lammps_env(install: LammpsInstall, threads: int = 1) -> dict:
    """The environment of an ``lmp`` subprocess: LD_LIBRARY_PATH led by the MPI library's
    folders, OMP_NUM_THREADS = ``threads``."""
    env = dict(os.environ)
    old = env.get("LD_LIBRARY_PATH", "")
    env["LD_LIBRARY_PATH"] = os.pathsep.join(list(install.library_dirs) + ([old] if old else []))
    env["OMP_NUM_THREADS"] = str(int(threads))
    return env


def find_lammps() -> LammpsInstall:
    """Locate the wheel's ``lmp`` and check that it starts; LammpsUnavailable otherwise."""
    pkg = _package_dir()
    binary = pkg / "lmp"
    if not binary.is_file() or not os.access(binary, os.X_OK):
        raise LammpsUnavailable(f"the lammps package at {pkg} has no lmp program")
    probe = LammpsInstall(str(binary), _mpi_library_dirs(), "", False)
    try:
        out = subprocess.run([str(binary), "-h"], env=lammps_env(probe), capture_output=True,
                             text=True, timeout=60)
    except (OSError, subprocess.TimeoutExpired) as exc:
        raise LammpsUnavailable(f"{binary} -h did not run ({type(exc).__name__}: {exc})") from None
    if out.returncode != 0:
        tail = (out.stderr or out.stdout).strip().splitlines()[-1:] or ["no output"]
        raise LammpsUnavailable(f"{binary} -h exited {out.returncode}: {tail[0]}")
    text = out.stdout
    version = next((ln.strip().replace("Large-scale Atomic/Molecular Massively Parallel "
                                       "Simulator", "LAMMPS")
                    for ln in text.splitlines() if "Simulator" in ln), "LAMMPS")
    installed = text.split("Installed packages:", 1)[-1].split("\n\n", 2)[:2]
    has_omp = bool(re.search(r"\bOPENMP\b", " ".join(installed)))
    return LammpsInstall(str(binary), probe.library_dirs, version, has_omp)


def lammps_available() -> tuple[bool, str]:
    """(True, "") when the wheel's ``lmp`` starts, else (False, why)."""
    try:
        find_lammps()
    except LammpsUnavailable as exc:
        return False, str(exc)
    return True, ""


def harmonic_cut_coefficients(k: float, sigma: float) -> tuple[float, float]:
    """``pair_coeff`` K (γR0² / R0², i.e. energy per length²) and r_c (R0) of
    ``pair_style harmonic/cut`` for mwsim's U = (k/2)(1 − d/σ)²: K = k/(2σ²), r_c = σ."""
    if not (k > 0 and sigma > 0):
        raise ValueError(f"k and sigma must be > 0, got k={k!r}, sigma={sigma!r}")
    return float(k) / (2.0 * float(sigma) ** 2), float(sigma)


def radius_types(radii) -> tuple[np.ndarray, np.ndarray]:
    """(type of each particle, 1-based, radius of each type): one type per distinct radius."""
    values, inverse = np.unique(np.asarray(radii, dtype=float), return_inverse=True)
    return inverse + 1, values


def write_data(path, positions, radii, box_length: float) -> None:
    """A LAMMPS data file (atom_style atomic) of the periodic cube [0, L)³: one atom type per
    distinct radius, positions written with 17 significant digits (exact binary64)."""
    types, values = radius_types(radii)
    pos = np.asarray(positions, dtype=float)
    L = float(box_length)
    lines = ["mwsim bench: the packing of a scenario file", "",
             f"{pos.shape[0]} atoms", f"{values.size} atom types", "",
             f"0 {L!r} xlo xhi", f"0 {L!r} ylo yhi", f"0 {L!r} zlo zhi", "",
             "Masses", ""]
    lines += [f"{t} 1.0" for t in range(1, values.size + 1)]
    lines += ["", "Atoms # atomic", ""]
    lines += [f"{i + 1} {types[i]} {x!r} {y!r} {z!r}"
              for i, (x, y, z) in enumerate(pos.tolist())]
    Path(path).write_text("\n".join(lines) + "\n")


def input_script(data_file: str, radii, k: float = 1.0, force_tol: float = 1e-10,
                 minimize: bool = True) -> str:
    """The LAMMPS input: the packing of ``data_file``, harmonic/cut matching U = (k/2)(1 − d/σ)²
    (:func:`harmonic_cut_coefficients`), FIRE with mwsim's parameters to max |F_i| <
    ``force_tol`` (``minimize=False``: ``run 0``, the energy of the packing as it is); then
    one line "MWSIM-BENCH energy E fmax F steps S" (E the total energy, F = max_i |F_i|)."""
    _, values = radius_types(radii)
    cmds = ["units lj", "atom_style atomic", "boundary p p p", f"read_data {data_file}",
            "pair_style harmonic/cut"]
    for i in range(values.size):
        for j in range(i, values.size):
            K, rc = harmonic_cut_coefficients(float(k), float(values[i] + values[j]))
            cmds.append(f"pair_coeff {i + 1} {j + 1} {K!r} {rc!r}")
    cmds += [f"neighbor {NEIGHBOUR_SKIN} bin", "neigh_modify every 1 delay 0 check yes",
             "variable fnorm atom sqrt(fx*fx+fy*fy+fz*fz)",
             "compute fmaxatom all reduce max v_fnorm",
             "thermo_style custom step pe c_fmaxatom", "thermo_modify norm no", "thermo 0",
             f"timestep {FIRE_TIMESTEP}"]
    if minimize:
        cmds += ["min_style fire", f"min_modify norm max {FIRE_MODIFY}",
                 f"minimize 0.0 {force_tol!r} 100000000 100000000"]
    else:
        cmds += ["run 0"]
    cmds.append(f'print "{RESULT_TAG} energy $(pe:%.17g) fmax $(c_fmaxatom:%.17g) '
                f'steps $(step)"')
    return "\n".join(cmds) + "\n"


_LOOP = re.compile(r"Loop time of ([0-9.eE+-]+) on (\d+) procs for (\d+) steps")
_RESULT = re.compile(RESULT_TAG + r" energy (\S+) fmax (\S+) steps (\d+)")


def parse_output(text: str) -> dict:
    """The numbers of one LAMMPS run's screen output: energy (γR0², total), fmax (γR0, the
    largest |F_i|), steps, loop_seconds (LAMMPS's own time of the minimization loop)."""
    m = _RESULT.search(text)
    if m is None:
        raise RuntimeError("LAMMPS printed no result line; its output ends: "
                           + " | ".join(text.strip().splitlines()[-5:]))
    loops = _LOOP.findall(text)
    return {"energy": float(m.group(1)), "fmax": float(m.group(2)), "steps": int(m.group(3)),
            "loop_seconds": float(loops[-1][0]) if loops else float("nan")}


def run_lammps(positions, radii, box_length: float, workdir, *, k: float = 1.0,
               force_tol: float = 1e-10, threads: int = 1, minimize: bool = True,
               install: LammpsInstall | None = None, timeout: float | None = None) -> dict:
    """Run LAMMPS on the packing in a subprocess (serial, or ``threads`` OpenMP threads
    through ``-sf omp``) and time it from outside: ``seconds`` is the subprocess's wall
    time, process start, reading the data and set-up included (time to solution);
    ``loop_seconds`` LAMMPS's loop time, ``us_per_particle_step`` = loop_seconds /
    (steps · N) · 10⁶, plus energy, fmax and steps (:func:`parse_output`)."""
    install = install or find_lammps()
    threads = int(threads)
    if threads > 1 and not install.has_openmp:
        raise LammpsUnavailable("this LAMMPS has no OPENMP package: no threaded runs")
    work = Path(workdir)
    work.mkdir(parents=True, exist_ok=True)
    write_data(work / "start.data", positions, radii, box_length)
    (work / "in.relax").write_text(input_script("start.data", radii, k, force_tol, minimize))
    cmd = [install.binary, "-in", "in.relax", "-log", "none", "-nocite"]
    if threads > 1:
        cmd += ["-sf", "omp", "-pk", "omp", str(threads)]
    t0 = time.perf_counter()
    out = subprocess.run(cmd, cwd=work, env=lammps_env(install, threads), capture_output=True,
                         text=True, timeout=timeout)
    seconds = time.perf_counter() - t0
    if out.returncode != 0:
        tail = " | ".join((out.stdout + out.stderr).strip().splitlines()[-5:])
        raise RuntimeError(f"LAMMPS exited {out.returncode}: {tail}")
    row = parse_output(out.stdout)
    N = int(np.asarray(positions).shape[0])
    row.update(N=N, threads=threads, seconds=seconds,
               us_per_particle_step=row["loop_seconds"] / (max(row["steps"], 1) * N) * 1e6,
               converged=bool(row["fmax"] < force_tol))
    return row
