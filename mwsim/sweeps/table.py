"""The summary table of a sweep (CSV, HDF5) and its plots."""

from __future__ import annotations

import csv
import math
import os

import numpy as np

from mwsim.errors import InputError
from mwsim.sweeps.points import PointSpec
from mwsim.sweeps.worker import OUTPUT_COLUMNS, PER_BUBBLE


#: the statuses of a point, as the summary counts them (mwsim.sweeps.worker.outcome_record)
STATUS_LABELS = {"ok": "converged", "no-solution": "no solution",
                 "not-converged": "not converged", "failed": "failed"}
#: statuses that answer the point: the model converged, or it has no equilibrium there
ANSWERED_STATUSES = ("ok", "no-solution")


def exit_status(table) -> int:
    """Exit status of ``mwsim sweep`` for a finished sweep: 0 when every point is answered
    (converged, or "no-solution": the model has no equilibrium at that point, which is a
    result of the sweep: where the model stops holding), 1 when some point did not converge
    within its iteration budget or failed (an exception, a lost worker)."""
    return 0 if table.all_answered else 1


#: float columns of the summary (units in the module docstring)
FLOAT_OUTPUTS = ("residual", "energy", "pressure", "max_force", "mean_force",
                 "axial_length_min", "axial_length_mean", "axial_length_max", "wall_s")
INT_OUTPUTS = ("iterations", "contacts_above_1", "n_contacts", "attempts")


class SweepTable:
    """The summary of a sweep: one row (dict) per point, in sweep order.

    ``columns`` lists the column names (index, key, the varied keys, OUTPUT_COLUMNS);
    ``table["residual"]`` is a column (a float array for numeric columns with NaN only
    in this in-memory view where a value is missing; a list otherwise); ``rows`` the dicts;
    ``varied`` the varied keys; ``futures`` the Dask futures when asked for;
    ``csv_path``/``h5_path`` the files written.
    """

    def __init__(self, rows: list[dict], varied: list[str], zip_mode: bool = False):
        self.rows = rows
        self.varied = list(varied)
        self.zip_mode = zip_mode
        self.columns = ["index", "key", *self.varied, *OUTPUT_COLUMNS]
        self.futures = None
        self.csv_path = None
        self.h5_path = None
        self.plot_paths = []

    def __len__(self):
        return len(self.rows)

    def __getitem__(self, name):
        if name not in self.columns:
            raise KeyError(f"no column {name!r}; columns: {', '.join(self.columns)}")
        vals = [r.get(name) for r in self.rows]
        if name in FLOAT_OUTPUTS:
            return np.array([np.nan if v is None else float(v) for v in vals])
        if name in INT_OUTPUTS or name == "index":
            if all(v is not None for v in vals):
                return np.array(vals, dtype=np.int64)
        if name == "converged":
            return np.array([bool(v) for v in vals])
        return vals

    @property
    def failed(self) -> int:
        """Number of points with status "failed"."""
        return sum(r["status"] == "failed" for r in self.rows)

    @property
    def all_converged(self) -> bool:
        """Whether every point has status "ok"."""
        return all(r["status"] == "ok" for r in self.rows)

    def status_counts(self) -> dict:
        """Points per status, every status of STATUS_LABELS listed (zeros included)."""
        counts = dict.fromkeys(STATUS_LABELS, 0)
        for r in self.rows:
            counts[r["status"]] = counts.get(r["status"], 0) + 1
        return counts

    @property
    def all_answered(self) -> bool:
        """Whether every point ended with an answer of the model: converged ("ok") or
        "no-solution" (the model has no equilibrium there); see :func:`exit_status`."""
        return all(r["status"] in ANSWERED_STATUSES for r in self.rows)

    def counts_text(self) -> str:
        """"4 points: 3 converged, 1 no solution, 0 not converged, 0 failed"."""
        counts = self.status_counts()
        return (f"{len(self)} point{'s' if len(self) != 1 else ''}: "
                + ", ".join(f"{n} {STATUS_LABELS.get(s, s)}" for s, n in counts.items()))

    def to_pandas(self):
        """The table as a pandas DataFrame (needs pandas, not a dependency of mwsim)."""
        try:
            import pandas as pd
        except ImportError:
            raise InputError("to_pandas needs pandas (pip install pandas); the table is also "
                             "in summary.csv") from None
        return pd.DataFrame([{c: r.get(c) for c in self.columns} for r in self.rows])

    def text(self) -> str:
        """A fixed-width view: varied keys, status, residual, pressure, max_force, …, error."""
        cols = [*self.varied, "status", "residual", "pressure", "max_force",
                "axial_length_mean", "wall_s"]

        def cell(v):
            return "" if v is None else (f"{v:.4g}" if isinstance(v, float) else str(v))

        cells = [[cell(r.get(c)) for c in cols] for r in self.rows]
        widths = [max([len(c), *(len(row[k]) for row in cells)]) for k, c in enumerate(cols)]
        lines = ["  ".join(c.rjust(w) for c, w in zip(cols, widths)) + "  error"]
        for r, row in zip(self.rows, cells):
            lines.append(("  ".join(v.rjust(w) for v, w in zip(row, widths))
                          + "  " + (r.get("error") or "")[:80]).rstrip())
        return "\n".join(lines)

    def __repr__(self):
        return f"SweepTable({self.counts_text()})\n{self.text()}"


def _row(spec: PointSpec, rec: dict) -> dict:
    row = {"index": spec.index, "key": spec.key, **spec.overrides}
    for c in OUTPUT_COLUMNS:
        row[c] = rec.get(c)
    row["reason"] = rec.get("reason")
    return row


def _csv_cell(v):
    if v is None:
        return ""
    if isinstance(v, list):
        return ";".join(f"{x:.12g}" if isinstance(x, float) else str(x) for x in v)
    if isinstance(v, float):
        return repr(v)
    return str(v)


def write_summary_csv(table: SweepTable, path: str) -> None:
    """summary.csv (atomic): header = table.columns; missing values left empty."""
    tmp = f"{path}.tmp-{os.getpid()}"
    with open(tmp, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(table.columns)
        for r in table.rows:
            w.writerow([_csv_cell(r.get(c)) for c in table.columns])
    os.replace(tmp, path)


def read_summary_csv(path: str) -> list[dict]:
    """summary.csv back as a list of dicts of strings (empty string: missing)."""
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def write_summary_h5(table: SweepTable, path: str) -> None:
    """summary.h5 (atomic): /summary/<column>, /summary_valid/<column>, /bubbles/<key>/...

    Numeric columns are float64/int64 arrays, strings UTF-8; a missing value is 0 or ""
    with False in /summary_valid/<column> (written only for columns that miss values).
    Per-bubble arrays of each point: /bubbles/<key>/axial_lengths, bubble_max_forces.
    Attributes of /summary: varied (the varied keys), zip (bool).
    """
    import h5py

    tmp = f"{path}.tmp-{os.getpid()}"
    str_dt = h5py.string_dtype("utf-8")
    with h5py.File(tmp, "w") as f:
        g = f.create_group("summary")
        gv = f.create_group("summary_valid")
        g.attrs["varied"] = np.array(table.varied, dtype=object).astype(str_dt) \
            if table.varied else np.zeros(0, dtype=str_dt)
        g.attrs["zip"] = bool(table.zip_mode)
        for c in table.columns:
            if c in PER_BUBBLE:
                continue
            vals = [r.get(c) for r in table.rows]
            valid = np.array([v is not None for v in vals])
            data = _h5_column(c, vals)
            g.create_dataset(c, data=data)
            if not valid.all():
                gv.create_dataset(c, data=valid)
        b = f.create_group("bubbles")
        for r in table.rows:
            if r["key"] in b:
                continue
            p = b.create_group(r["key"])
            for name in PER_BUBBLE:
                p.create_dataset(name, data=np.asarray(r.get(name) or [], dtype=float))
    os.replace(tmp, path)


def _h5_column(name, vals):
    import h5py

    present = [v for v in vals if v is not None]
    if name in FLOAT_OUTPUTS or (present and all(isinstance(v, float) or
                                                 (isinstance(v, int) and not isinstance(v, bool))
                                                 for v in present)
                                 and any(isinstance(v, float) for v in present)):
        return np.array([0.0 if v is None else float(v) for v in vals], dtype=np.float64)
    if present and all(isinstance(v, bool) for v in present):
        return np.array([bool(v) for v in vals])
    if name in INT_OUTPUTS or name == "index" or (
            present and all(isinstance(v, int) and not isinstance(v, bool) for v in present)):
        return np.array([0 if v is None else int(v) for v in vals], dtype=np.int64)
    return np.array(["" if v is None else str(v) for v in vals], dtype=h5py.string_dtype("utf-8"))


# ---------------------------------------------------------------------------
# plots
# ---------------------------------------------------------------------------

#: outputs plotted by --plot, with their axis labels
PLOT_OUTPUTS = {"residual": "residual (γR0)", "energy": "energy (γR0²)",
                "pressure": "pressure (γ/R0)", "max_force": "max force f",
                "mean_force": "mean force f", "axial_length_mean": "mean axial length",
                "iterations": "iterations", "wall_s": "wall time (s)"}


def _axis(values):
    """Positions and tick labels for the values of a varied key (numbers or categories)."""
    numeric = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)
    uniq = list(dict.fromkeys(values))
    if numeric:
        return [float(v) for v in values], None, sorted(uniq)
    return [uniq.index(v) for v in values], [str(u) for u in uniq], uniq


def plot_sweep(table: SweepTable, folder: str) -> list[str]:
    """Figures of a one- or two-parameter sweep; returns the files written.

    One varied key (or a zip sweep, plotted against its first key): ``sweep.png``, one
    panel per output (a line of that output against the varied value, failed points left
    out). Two varied keys (Cartesian product): ``heatmap_<output>.png``, a heat map per
    output over the grid, with missing points blank. Outputs: :data:`PLOT_OUTPUTS` that
    have at least one value. Other sweeps: nothing (returns []).
    """
    import matplotlib
    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    if not table.varied or (len(table.varied) > 2 and not table.zip_mode):
        return []
    os.makedirs(folder, exist_ok=True)
    outputs = [o for o in PLOT_OUTPUTS if np.isfinite(np.asarray(table[o], float)).any()]
    if not outputs:
        return []
    files = []
    if len(table.varied) == 1 or table.zip_mode:
        k = table.varied[0]
        xs, labels, _ = _axis(table[k])
        ncol = min(3, len(outputs))
        nrow = math.ceil(len(outputs) / ncol)
        fig, axes = plt.subplots(nrow, ncol, figsize=(4.2 * ncol, 3.2 * nrow), squeeze=False)
        for ax, o in zip(axes.flat, outputs):
            y = np.asarray(table[o], float)
            ok = np.isfinite(y)
            order = np.argsort(np.asarray(xs)[ok], kind="stable")
            ax.plot(np.asarray(xs)[ok][order], y[ok][order], "o-")
            ax.set_xlabel(k)
            ax.set_ylabel(PLOT_OUTPUTS[o])
            if o == "residual" and (y[ok] > 0).all():
                ax.set_yscale("log")
            if labels:
                ax.set_xticks(range(len(labels)), labels)
        for ax in list(axes.flat)[len(outputs):]:
            ax.set_visible(False)
        fig.tight_layout()
        path = os.path.join(folder, "sweep.png")
        fig.savefig(path, dpi=110)
        plt.close(fig)
        return [path]
    kx, ky = table.varied
    _, _, ux = _axis(table[kx])
    _, _, uy = _axis(table[ky])
    for o in outputs:
        z = np.full((len(uy), len(ux)), np.nan)
        for r, val in zip(table.rows, np.asarray(table[o], float)):
            z[uy.index(r[ky]), ux.index(r[kx])] = val
        fig, ax = plt.subplots(figsize=(5.2, 4.2))
        im = ax.imshow(np.ma.masked_invalid(z), origin="lower", aspect="auto", cmap="viridis")
        ax.set_xticks(range(len(ux)), [f"{v:g}" if isinstance(v, float) else str(v) for v in ux])
        ax.set_yticks(range(len(uy)), [f"{v:g}" if isinstance(v, float) else str(v) for v in uy])
        ax.set_xlabel(kx)
        ax.set_ylabel(ky)
        fig.colorbar(im, ax=ax, label=PLOT_OUTPUTS[o])
        fig.tight_layout()
        path = os.path.join(folder, f"heatmap_{o}.png")
        fig.savefig(path, dpi=110)
        plt.close(fig)
        files.append(path)
    return files
