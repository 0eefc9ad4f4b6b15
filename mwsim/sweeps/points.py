"""Sweep points: ``--vary`` parsing, the grid (product or zip), resolved scenarios and keys."""

from __future__ import annotations

import hashlib
import json
import math
import os
import re
from dataclasses import dataclass, field
from itertools import product

import numpy as np

from mwsim.errors import InputError

#: largest number of points one sweep may have (a guard against a mistyped range)
MAX_POINTS = 100_000
#: tolerance, in steps, for ``stop`` to count as on the grid of ``start:stop:step``
RANGE_TOL = 1e-9

_INT = re.compile(r"[+-]?\d+\Z")


def parse_scalar(text: str):
    """One value of a ``--vary`` list: int, float, bool (true/false) or string."""
    t = text.strip()
    if _INT.match(t):
        return int(t)
    if t.lower() in ("true", "false"):
        return t.lower() == "true"
    try:
        v = float(t)
    except ValueError:
        return t.strip("'\"")
    if not math.isfinite(v):
        raise InputError(f"--vary value {text!r}: must be finite")
    return v


def parse_range(text: str, where: str = "--vary") -> list:
    """``start:stop:step`` → the grid start, start+step, … up to stop (stop included when
    it lies within RANGE_TOL steps of the grid); ints when all three are ints.

    Float values are rounded to 12 significant digits (so 0:0.3:0.1 gives 0.3, not
    0.30000000000000004).
    """
    parts = text.split(":")
    if len(parts) != 3 or not all(p.strip() for p in parts):
        raise InputError(f"{where} range {text!r}: expected start:stop:step, e.g. 0:30:5")
    vals = [parse_scalar(p) for p in parts]
    if any(isinstance(v, (bool, str)) for v in vals):
        raise InputError(f"{where} range {text!r}: start, stop and step must be numbers")
    start, stop, step = vals
    if step == 0:
        raise InputError(f"{where} range {text!r}: step must be non-zero")
    span = (stop - start) / step
    if span < -RANGE_TOL:
        raise InputError(f"{where} range {text!r}: stop {stop!r} cannot be reached from "
                         f"start {start!r} with step {step!r} (allowed: a step of the sign "
                         f"of stop - start)")
    n = int(math.floor(span + RANGE_TOL)) + 1
    if n > MAX_POINTS:
        raise InputError(f"{where} range {text!r}: {n} values, more than {MAX_POINTS}")
    if all(isinstance(v, int) for v in vals):
        return [start + i * step for i in range(n)]
    return [float(f"{start + i * step:.12g}") for i in range(n)]


def parse_vary(spec: str) -> tuple[str, list]:
    """``table.key=VALUES`` (a ``v1,v2`` list or a ``start:stop:step`` range) → (key, values)."""
    if not isinstance(spec, str) or "=" not in spec:
        raise InputError(f"--vary {spec!r}: expected table.key=v1,v2,... or "
                         f"table.key=start:stop:step, e.g. capillary.tilt_deg=0:30:5")
    key, _, values = spec.partition("=")
    key = key.strip()
    parts = key.split(".")
    if len(parts) != 2 or not all(parts):
        raise InputError(f"--vary {spec!r}: key {key!r} must be table.key, "
                         f"e.g. capillary.tilt_deg")
    values = values.strip()
    if not values:
        raise InputError(f"--vary {spec!r}: no values after '='")
    if ":" in values and "," not in values:
        return key, parse_range(values, where=f"--vary {key}")
    items = [v for v in values.split(",")]
    if any(not v.strip() for v in items):
        raise InputError(f"--vary {spec!r}: empty value in the list")
    return key, [parse_scalar(v) for v in items]


def _normalize_vary(vary) -> list[tuple[str, list]]:
    """Accept ["k=v1,v2", ...], {"k": [v1, v2]} or [("k", [v1, v2])]; check duplicates."""
    if vary is None:
        return []
    if isinstance(vary, str):
        vary = [vary]
    if isinstance(vary, dict):
        items = list(vary.items())
    else:
        items = []
        for v in vary:
            items.append(parse_vary(v) if isinstance(v, str) else tuple(v))
    out = []
    seen = set()
    for key, values in items:
        if isinstance(values, str):
            values = parse_vary(f"{key}={values}")[1]
        if isinstance(values, (int, float)) and not isinstance(values, bool):
            values = [values]
        values = [v.item() if isinstance(v, np.generic) else v for v in values]
        if not values:
            raise InputError(f"vary {key!r}: no values")
        if key in seen:
            raise InputError(f"vary {key!r} given twice; allowed: each key once")
        seen.add(key)
        out.append((key, list(values)))
    return out


def grid(vary, zip_mode: bool = False) -> list[dict]:
    """The points of a sweep: dicts {dotted key: value}, in sweep order.

    Cartesian product (first key slowest) or, with ``zip_mode``, the element-wise
    pairing of lists of equal length. No ``vary`` gives one point (the scenario itself).
    """
    items = _normalize_vary(vary)
    if not items:
        return [{}]
    keys = [k for k, _ in items]
    lists = [v for _, v in items]
    if zip_mode:
        lengths = {k: len(v) for k, v in items}
        if len(set(lengths.values())) != 1:
            raise InputError("--zip needs lists of one length, got "
                             + ", ".join(f"{k}: {n}" for k, n in lengths.items()))
        combos = list(zip(*lists))
    else:
        n = math.prod(len(v) for v in lists)
        if n > MAX_POINTS:
            raise InputError(f"the sweep has {n} points, more than {MAX_POINTS}")
        combos = list(product(*lists))
    return [dict(zip(keys, c)) for c in combos]


# ---------------------------------------------------------------------------
# points: resolved scenarios and their keys
# ---------------------------------------------------------------------------

def _canonical(obj):
    """JSON-ready canonical form of a resolved config (sorted keys, arrays → lists)."""
    if isinstance(obj, dict):
        return {str(k): _canonical(v) for k, v in sorted(obj.items())}
    if isinstance(obj, (list, tuple)):
        return [_canonical(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _canonical(obj.tolist())
    if isinstance(obj, np.generic):
        return obj.item()
    return obj


def _resolved_model(model: dict) -> dict:
    """``[model]`` with the canonical name and every declared parameter default filled in."""
    from mwsim.models import canonical_model_name, law_class

    name = canonical_model_name(model["name"])
    out = {p.name: p.default for p in law_class(name).parameters if p.default is not None}
    out.update(model, name=name)
    return out


def scenario_key(scenario) -> str:
    """16 hex digits of the SHA-256 of the canonical resolved config of ``scenario``.

    The config is the validated one (defaults filled in, lengths in R0, Bo computed), so
    two files that describe the same run share a key; the model name is canonical ("mw"
    is "morse-witten") and the law's declared defaults are filled in; ``[output] trajectory`` (where a trajectory goes, not what is
    computed) is left out.
    """
    cfg = dict(scenario.config)
    if "model" in cfg:
        cfg["model"] = _resolved_model(cfg["model"])
    if "output" in cfg:
        cfg["output"] = {k: v for k, v in cfg["output"].items() if k != "trajectory"}
    text = json.dumps(_canonical(cfg), sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


@dataclass
class PointSpec:
    """One point of a sweep: its overrides, key, scenario text and validated Scenario.

    ``scenario`` travels to the worker as it is (a custom scene's CSV rows included), so
    workers read no file of the client's; without it the worker re-validates ``text``.
    """

    index: int
    overrides: dict
    key: str
    text: str
    source: str
    base_dir: str
    scenario: object = field(default=None, repr=False, compare=False)


def _load_base(scenario):
    """A Scenario from a path or a Scenario (anything with .text/.source/.base_dir)."""
    from mwsim.scenes.schema import Scenario, load

    if isinstance(scenario, Scenario):
        return scenario
    if isinstance(scenario, (str, os.PathLike)):
        if not os.path.isfile(scenario):
            raise InputError(f"scenario file {os.fspath(scenario)!r} does not exist")
        return load(os.fspath(scenario))
    raise InputError(f"scenario must be a path or a Scenario, got {type(scenario).__name__}")


def make_points(base, points: list[dict]) -> list[PointSpec]:
    """Validate every point (apply_overrides) and key it; errors name the point."""
    from mwsim.scenes.scenario import apply_overrides

    specs = []
    for i, ov in enumerate(points):
        try:
            sc = apply_overrides(base.text, ov, base.source, base.base_dir)
        except InputError as exc:
            shown = ", ".join(f"{k}={v!r}" for k, v in ov.items())
            raise InputError(f"sweep point {i} ({shown}): {exc}") from None
        specs.append(PointSpec(i, dict(ov), scenario_key(sc), sc.text, base.source, base.base_dir,
                               sc))
    return specs

