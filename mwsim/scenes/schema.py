"""The scenario-file schema (TOML): every table, key, type, default and allowed value.

``validate(data, source)`` checks a parsed TOML document before anything runs and returns
the *resolved* scenario: defaults filled in, physical units converted to the scene's
dimensionless units (lengths in R0, the mean bubble radius; forces in γR0), the Bond number
computed from ``[units]`` when given. Every error is a :class:`ScenarioError` naming the
file, the table, the key, the value and what is allowed; an unknown key or table is an error
with a "did you mean". docs/scenarios.md documents the same keys (a test checks that every
key of ``SCHEMA`` appears there).
"""

from __future__ import annotations

import difflib
import math
from dataclasses import dataclass, field, replace
from typing import Any

from mwsim.errors import InputError

KINDS = ("capillary_train", "monolayer", "periodic", "custom", "column")
PROTOCOL_KINDS = ("compress", "decompress", "pressure", "jamming", "moduli", "shear", "flow")
LENGTH_UNITS = {"mm": 1e-3, "m": 1.0}


class ScenarioError(InputError):
    """A scenario file that cannot run: names file, table, key, value and what is allowed."""


@dataclass(frozen=True)
class Key:
    """One key of a table: type, default, constraint and its documentation."""

    # "int" | "float" | "bool" | "str" | "vec3" | "ints" | "floats3" | "floats" | "rates"
    # | "int_auto" ("rates": one number or a list of them, read as a list; "int_auto": an
    # integer or the string "auto")
    type: str
    doc: str
    default: Any = None
    choices: tuple | None = None
    min: float | None = None        # inclusive unless min_open
    max: float | None = None
    min_open: bool = False
    max_open: bool = False
    length: bool = False            # a length: converted by [units] length
    size: tuple[int, ...] | None = None   # allowed list lengths


def _length(doc, **kw):
    return Key("float", doc, length=True, min=0.0, min_open=True, **kw)


SCHEMA: dict[str, dict[str, Key]] = {
    "scene": {
        "kind": Key("str", "what is simulated", choices=KINDS),
        "name": Key("str", "free label, copied to outputs", default=""),
    },
    "bubbles": {
        "count": Key("int", "number of bubbles (capillary_train, random packings, column)", min=1),
        "radius": _length("bubble radius (mean radius when polydisperse); defines R0", default=1.0),
        "polydispersity": Key("float", "relative standard deviation of the radii", default=0.0,
                              min=0.0, max=0.5),
        "seed": Key("int", "seed of the radius draw (numpy default_rng)", default=0),
        "file": Key("str", "custom scenes: CSV with header x,y,z,radius, relative to the scenario file"),
        "radii": Key("floats", "random packings: the radii of a discrete mixture (a length)",
                     length=True, min=0.0, min_open=True),
        "fractions": Key("floats", "number fraction of each of radii (default equal)", min=0.0,
                         min_open=True),
    },
    "capillary": {
        "confinement": Key("float", "W_C / 2R0", min=0.0, min_open=True),
        "width": _length("capillary side W_C (instead of confinement)"),
        "tilt_deg": Key("float", "tilt β in degrees: 0 horizontal, 90 vertical", default=90.0,
                        min=0.0, max=90.0),
        "end_cap": Key("bool", "closed end above the train", default=True),
        "period": _length("periodic along the axis with this period (instead of end_cap)"),
    },
    "gravity": {
        "bond": Key("float", "Bond number Bo = Δρ g R0²/γ; 0 or absent: no buoyancy", default=0.0,
                    min=0.0),
        "direction": Key("vec3", "direction of gravity (non-capillary scenes)", default=(0.0, 0.0, -1.0)),
    },
    "model": {},                   # from the registered laws' declarations: model_keys()
    "solver": {
        "method": Key("str", "outer relaxation", default="auto",
                      choices=("auto", "fire", "newton", "lbfgs")),
        "force_tol": Key("float", "largest per-bubble force residual at convergence (γR0)",
                         default=1e-10, min=0.0, min_open=True),
        "max_steps": Key("int", "iteration budget of the outer relaxation", default=200000, min=1),
        "prerelax": Key("str", "pairwise model relaxed first (L-BFGS to 1e-3), then the model "
                        "from there: for starts far outside MW validity", choices=("two-body",
                                                                                "harmonic",
                                                                                "hertz")),
    },
    "output": {
        "trajectory": Key("str", "H5MD trajectory file; a relative path resolves against the current directory"),
        "every": Key("int_auto", "frame interval (outer iterations; with [protocol]: "
                     "states, 1 unless given); \"auto\" (a relaxation's default): frames "
                     "as often as writing them takes at most 1 % of the run", min=1),
    },
    "lattice": {
        "type": Key("str", "lattice", choices=("sc", "bcc", "fcc", "square", "hexagonal")),
        "cells": Key("ints", "unit cells per axis", size=(2, 3)),
        "gas_fraction": Key("float", "periodic 3D lattices: gas volume fraction", min=0.0, max=1.0,
                            min_open=True, max_open=True),
        "spacing": _length("monolayer lattices: nearest-neighbour centre distance"),
    },
    "packing": {
        "gas_fraction": Key("float", "random packings: target gas (packing) fraction", min=0.0,
                            max=1.0, min_open=True, max_open=True),
        "seed": Key("int", "seed of the random start", default=0),
    },
    "plates": {
        "gap": _length("distance between the two plates (monolayer)"),
    },
    "column": {     # kind = "column": a foam column under buoyancy (docs/compression.md)
        "side": _length("side of the square cross-section, periodic in x and y", default=10.0),
        "gas_fraction": Key("float", "gas fraction of the random start below the top wall",
                            default=0.7, min=0.0, max=1.0, min_open=True, max_open=True),
        "seed": Key("int", "seed of the random start", default=0),
    },
    "box": {
        "periodic": Key("floats3", "periodic box lengths; 0 for an axis that is not periodic", size=(3,)),
        "tilt": Key("vec3", "tilt (xy, xz, yz) of a triclinic periodic box, LAMMPS convention: "
                            "edges (Lx, 0, 0), (xy, Ly, 0), (xz, yz, Lz); each couples two periodic "
                            "axes (docs/box.md)", length=True),
    },
    "walls": {  # array of tables [[walls]]
        "name": Key("str", "wall name, used in outputs as wall:<name>"),
        "point": Key("vec3", "a point of the plane", length=True),
        "normal": Key("vec3", "normal pointing to the side the bubbles are on"),
    },
    "dynamics": {   # overdamped dynamics instead of a relaxation (docs/dynamics.md)
        "drag": Key("float", "mean-field drag against the imposed flow (γτ, τ = ηR0/γ)",
                    default=1.0, min=0.0, min_open=True),
        "pair_drag": Key("float", "drag on the velocity relative to each contacting bubble (γτ)",
                         default=0.0, min=0.0),
        "wall_drag": Key("float", "drag per loaded wall contact (γτ)", default=0.0, min=0.0),
        "duration": Key("float", "time to integrate (τ); required (not with [protocol] kind = "
                        "'flow', which runs to [protocol] strain)", min=0.0, min_open=True),
        "every": Key("int", "accepted steps between trajectory frames", default=10, min=1),
        "tolerance": Key("float", "local error allowed per step (R0)", default=1e-6, min=0.0,
                         min_open=True),
        "release_interval": Key("float", "bubbles released in turn, the highest first, one "
                                "every this many τ; 0: all at once", default=0.0, min=0.0),
        "scheme": Key("str", "the time step: heun (explicit, two force evaluations per step) "
                      "or rosenbrock (L-stable ROS2, one factorisation more; ends at rest)",
                      default="heun", choices=("heun", "rosenbrock")),
    },
    "protocol": {
        "kind": Key("str", "protocol across gas fraction (docs/compression.md)",
                    choices=PROTOCOL_KINDS),
        "gas_fraction": Key("floats", "[start, stop]: the scene is built at start (in-plane "
                            "φ₂ for monolayers); kind = 'moduli' or 'shear': [φ], the one "
                            "gas fraction", size=(1, 2), min=0.0, max=1.0, min_open=True,
                            max_open=True),
        "step": Key("float", "gas-fraction step, its direction from kind; kind = 'shear': "
                    "the strain step's magnitude, its sign from strain = [start, stop]; "
                    "kind = 'flow': the strain step of the quasi-static shear whose yield "
                    "stress is reported beside the fit (no quasi-static run without it)",
                    default=0.005, min=0.0, min_open=True),
        "strain": Key("floats", "kind = 'shear': [start, stop] of the simple-shear strain γ "
                      "of x += γ y (dimensionless, either sign; docs/shear.md); kind = 'flow': "
                      "the averaging window, stop the end strain (default [0.5, 1])", size=(2,)),
        "shear_rate": Key("rates", "kind = 'flow': the shear rate γ̇ (1/τ), or a list of rates "
                          "for a flow curve (docs/dynamics.md)", min=0.0, min_open=True),
        "pressure": Key("floats", "kind = 'pressure': target osmotic pressures Π (γ/R0)",
                        min=0.0, min_open=True),
        "moduli": Key("bool", "kind = 'compress' or 'decompress': the elastic moduli of "
                      "each state too (12 more relaxations per state, docs/moduli.md)",
                      default=False),
        "moduli_strain": Key("float", "strain ε of the moduli's ±ε relaxations (default: "
                             "chosen from the packing, docs/moduli.md)", min=0.0, max=0.1,
                             min_open=True),
    },
    "units": {
        "length": Key("str", "unit of every length in the file", choices=tuple(LENGTH_UNITS)),
        "surface_tension": Key("float", "γ in N/m", min=0.0, min_open=True),
        "density_difference": Key("float", "Δρ in kg/m³", min=0.0, min_open=True),
        "g": Key("float", "gravitational acceleration in m/s² (standard gravity)", default=9.80665, min=0.0, min_open=True),
    },
}

def model_keys() -> dict[str, Key]:
    """The ``[model]`` table's keys: ``name`` (every registered law and alias) and each
    parameter a registered law declares (mwsim.models, ``ContactLaw.parameters``), so a
    law added to the registry brings its parameters to the schema, its errors and the
    docs. A parameter declared by several laws is one key (its doc names each law)."""
    from mwsim.models import LAWS, MODEL_ALIASES, model_parameters

    keys = {"name": Key("str", "interaction law (docs/models.md)", default="morse-witten",
                        choices=tuple(LAWS) + tuple(MODEL_ALIASES))}
    for pname, decls in model_parameters().items():
        first = decls[0][1]
        laws = ", ".join(law for law, _ in decls)
        units = f" ({first.units})" if first.units else ""
        defaults = [f"{p.default:.4g} ({law})" for law, p in decls if p.default is not None]
        default = f"; default {', '.join(defaults)}" if defaults else ""
        keys[pname] = Key(first.type, f"{laws}: {first.doc}{units}{default}",
                          choices=first.choices, min=first.min, min_open=first.min_open)
    return keys


def _refresh_model_keys() -> None:
    """Bring SCHEMA["model"] up to date with the registry (a law may have been added)."""
    SCHEMA["model"] = model_keys()


MODEL_DOCS_BEGIN = "<!-- model-keys: generated by mwsim.scenes.schema.model_docs -->"
MODEL_DOCS_END = "<!-- end of model-keys -->"


def model_docs() -> str:
    """The ``[model]`` section of docs/scenarios.md (a markdown table, one row per key and
    law), generated from the registry's declarations; :func:`write_model_docs` puts it
    between MODEL_DOCS_BEGIN and MODEL_DOCS_END."""
    from mwsim.models import LAWS

    rows = ["| key | law | type | default | allowed | meaning |", "|---|---|---|---|---|---|",
            f"| `name` | all | str | `morse-witten` | {', '.join(model_keys()['name'].choices)} "
            f"| interaction law (docs/models.md) |"]
    for name, cls in LAWS.items():
        for p in cls.parameters:
            default = "law's choice" if p.default is None else f"`{p.default:.4g}`"
            units = f" ({p.units})" if p.units else ""
            rows.append(f"| `{p.name}` | {name} | {p.type} | {default} | {p.allowed()} | "
                        f"{p.doc}{units} |")
    return "\n".join([MODEL_DOCS_BEGIN, "", *rows, "", MODEL_DOCS_END])


def write_model_docs(path) -> bool:
    """Replace the generated ``[model]`` section of the markdown file ``path`` with
    :func:`model_docs`; True when the file changed."""
    import pathlib

    f = pathlib.Path(path)
    text = f.read_text()
    i, j = text.find(MODEL_DOCS_BEGIN), text.find(MODEL_DOCS_END)
    if i < 0 or j < i:
        raise InputError(f"{path}: no generated [model] section ({MODEL_DOCS_BEGIN!r} … "
                         f"{MODEL_DOCS_END!r})")
    new = text[:i] + model_docs() + text[j + len(MODEL_DOCS_END):]
    if new != text:
        f.write_text(new)
    return new != text


#: tables each kind may use (besides scene, bubbles, model, solver, output, gravity, units)
COMMON_TABLES = ("scene", "bubbles", "model", "solver", "output", "gravity", "units",
                 "dynamics")
KIND_TABLES = {
    "capillary_train": ("capillary", "protocol"),
    "monolayer": ("lattice", "packing", "plates", "protocol"),
    "periodic": ("lattice", "packing", "protocol"),
    "custom": ("box", "walls", "protocol"),
    "column": ("column",),
}


@dataclass
class Scenario:
    """A validated scenario: ``config`` holds resolved values (dimensionless, R0 = 1).

    ``source`` is the file name used in messages; ``text`` the original TOML (stored in
    trajectories so that a file reproduces its run); ``length_unit_m`` the metres per R0
    when [units] was given (positions are reported in the scene's length unit).
    """

    config: dict
    source: str = "<scenario>"
    text: str = ""
    base_dir: str = "."
    length_unit_m: float | None = None
    R0: float = 1.0           # R0 in the file's length unit
    unit_name: str = "R0"
    notes: list = field(default_factory=list)

    @property
    def kind(self) -> str:
        return self.config["scene"]["kind"]


def _err(source, table, key, value, allowed) -> ScenarioError:
    where = f"[{table}]" + (f" {key}" if key else "")
    shown = "" if value is _MISSING else f" = {value!r}"
    return ScenarioError(f"{source}: {where}{shown}: {allowed}")


_MISSING = object()


def _suggest(word, options) -> str:
    close = difflib.get_close_matches(word, list(options), n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""


def _check_number(source, table, name, key: Key, value):
    if key.min is not None and (value < key.min or (key.min_open and value == key.min)):
        op = ">" if key.min_open else "≥"
        raise _err(source, table, name, value, f"must be {op} {key.min:g}")
    if key.max is not None and (value > key.max or (key.max_open and value == key.max)):
        op = "<" if key.max_open else "≤"
        raise _err(source, table, name, value, f"must be {op} {key.max:g}")


def _coerce(source, table, name, key: Key, value):
    """Type-check one value; return it in its canonical Python type."""
    t = key.type
    if t == "bool":
        if not isinstance(value, bool):
            raise _err(source, table, name, value, "must be true or false")
        return value
    if t == "int_auto":
        if value == "auto":
            return value
        if isinstance(value, bool) or not isinstance(value, int):
            raise _err(source, table, name, value, 'must be an integer or "auto"')
        _check_number(source, table, name, key, value)
    elif t == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            raise _err(source, table, name, value, "must be an integer")
    elif t == "float":
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise _err(source, table, name, value, "must be a number")
        value = float(value)
        if not math.isfinite(value):
            raise _err(source, table, name, value, "must be finite")
    elif t == "str":
        if not isinstance(value, str):
            raise _err(source, table, name, value, "must be a string")
    elif t == "floats":
        return _coerce_floats(source, table, name, key, value)
    elif t == "rates":
        if isinstance(value, list):
            return _coerce_floats(source, table, name, key, value)
        return [_coerce(source, table, name, replace(key, type="float"), value)]
    elif t in ("vec3", "ints", "floats3"):
        size = key.size or (3,)
        if not isinstance(value, list) or len(value) not in size:
            n = " or ".join(str(s) for s in size)
            raise _err(source, table, name, value, f"must be a list of {n} numbers")
        want_int = t == "ints"
        for v in value:
            ok = isinstance(v, int) if want_int else isinstance(v, (int, float))
            if isinstance(v, bool) or not ok or (not want_int and not math.isfinite(v)):
                kind = "integers" if want_int else "finite numbers"
                raise _err(source, table, name, value, f"must be a list of {kind}")
        if want_int and any(v < 1 for v in value):
            raise _err(source, table, name, value, "every entry must be ≥ 1")
        if t == "floats3" and any(v < 0 for v in value):
            raise _err(source, table, name, value, "lengths must be ≥ 0 (0: not periodic)")
        if t == "vec3" and name == "normal" and not any(value):
            raise _err(source, table, name, value, "must be a non-zero vector")
        return [int(v) if want_int else float(v) for v in value]
    if key.choices is not None and value not in key.choices:
        raise _err(source, table, name, value,
                   f"allowed: {', '.join(map(str, key.choices))}{_suggest(str(value), map(str, key.choices))}")
    if t in ("int", "float"):
        _check_number(source, table, name, key, value)
    return value


def _coerce_floats(source, table, name, key: Key, value):
    """A non-empty list of finite numbers (of a length in ``key.size`` when given), each
    within the key's bounds."""
    if not isinstance(value, list) or not value or (key.size and len(value) not in key.size):
        n = " or ".join(str(s) for s in key.size) if key.size else "one or more"
        raise _err(source, table, name, value, f"must be a list of {n} numbers")
    for v in value:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise _err(source, table, name, value, "must be a list of finite numbers")
        try:
            _check_number(source, table, name, key, float(v))
        except ScenarioError as exc:
            raise _err(source, table, name, value, "every entry " + str(exc).split(": ")[-1]
                       ) from None
    return [float(v) for v in value]


def _validate_table(source, table, body, keys):
    if not isinstance(body, dict):
        raise _err(source, table, None, _MISSING, "must be a table")
    out = {}
    for name, value in body.items():
        if name not in keys:
            raise _err(source, table, name, _MISSING,
                       f"unknown key{_suggest(name, keys)}; allowed: {', '.join(keys)}")
        out[name] = _coerce(source, table, name, keys[name], value)
    for name, key in keys.items():
        if name not in out and key.default is not None:
            out[name] = list(key.default) if isinstance(key.default, tuple) else key.default
    return out


def _require(source, cfg, table, key, why):
    if key not in cfg.get(table, {}):
        raise _err(source, table, key, _MISSING, f"is required {why}")


def validate(data: dict, source: str = "<scenario>", base_dir: str = ".") -> dict:
    """Validate a parsed TOML document; return the resolved configuration (see module doc).

    ``base_dir`` resolves relative paths (the CSV of custom scenes, read and checked here:
    its rows land in ``config["bubbles"]["table"]`` as an (N, 4) array x, y, z, radius).
    """
    if not isinstance(data, dict):
        raise ScenarioError(f"{source}: not a TOML document")
    _refresh_model_keys()
    for table in data:
        if table not in SCHEMA:
            raise _err(source, table, None, _MISSING,
                       f"unknown table{_suggest(table, SCHEMA)}; allowed: {', '.join(SCHEMA)}")
    if "scene" not in data or "kind" not in data.get("scene", {}):
        raise _err(source, "scene", "kind", _MISSING, f"is required; allowed: {', '.join(KINDS)}")
    cfg: dict[str, Any] = {}
    for table, body in data.items():
        if table == "walls":
            if not isinstance(body, list):
                raise _err(source, "walls", None, _MISSING, "must be an array of tables [[walls]]")
            cfg["walls"] = [_validate_table(source, f"walls.{i}", w, SCHEMA["walls"])
                            for i, w in enumerate(body)]
        else:
            cfg[table] = _validate_table(source, table, body, SCHEMA[table])
    kind = cfg["scene"]["kind"]
    allowed = COMMON_TABLES + KIND_TABLES[kind]
    for table in cfg:
        if table not in allowed:
            raise _err(source, table, None, _MISSING,
                       f"is not used by kind = {kind!r}; tables allowed there: {', '.join(allowed)}")
    for table in SCHEMA:           # fill defaults of absent tables that have defaults
        if table not in cfg and table in allowed and table not in ("walls", "units",
                                                                    "dynamics", "protocol"):
            cfg[table] = _validate_table(source, table, {}, SCHEMA[table])
    if "dynamics" in cfg and cfg.get("protocol", {}).get("kind") != "flow":
        _require(source, cfg, "dynamics", "duration", "(the time to integrate, in τ = ηR0/γ)")
    _check_kind(source, kind, cfg, data)
    if kind == "custom":
        table = read_bubble_csv(source, base_dir, cfg["bubbles"]["file"])
        cfg["bubbles"]["table"] = table
        cfg["bubbles"]["count"] = int(table.shape[0])
        if "radius" in data.get("bubbles", {}):
            raise _err(source, "bubbles", "radius", data["bubbles"]["radius"],
                       "custom scenes take their radii from the CSV file; remove radius")
        cfg["bubbles"]["radius"] = float(table[:, 3].mean())
    _resolve_units(source, cfg, data)
    return cfg


def _check_tilt(source, box: dict) -> None:
    """A non-zero [box] tilt component couples two axes, both of which must be periodic."""
    tilt = box.get("tilt")
    if tilt is None:
        return
    lengths = box.get("periodic", [0.0, 0.0, 0.0])
    from mwsim.geometry.box import TILTS

    for value, (name, row, col) in zip(tilt, TILTS):
        if value != 0 and not (lengths[row] > 0 and lengths[col] > 0):
            raise _err(source, "box", "tilt", tilt,
                       f"tilt {name} = {value} couples axes {'xyz'[col]} and {'xyz'[row]}: both "
                       f"must be periodic ([box] periodic = {lengths!r} must be > 0 on both)")


def read_bubble_csv(source, base_dir, name):
    """Read the x,y,z,radius CSV of a custom scene; errors name the file, row and column."""
    import csv
    import os

    import numpy as np

    path = name if os.path.isabs(name) else os.path.join(base_dir, name)
    try:
        with open(path, newline="") as fh:
            rows = list(csv.reader(fh))
    except OSError as exc:
        raise _err(source, "bubbles", "file", name, f"cannot be read ({exc.strerror}; looked at {path})")
    if not rows or [c.strip() for c in rows[0]] != ["x", "y", "z", "radius"]:
        raise _err(source, "bubbles", "file", name, "must start with the header line x,y,z,radius")
    out = []
    for i, row in enumerate(rows[1:], start=2):
        if not row or all(not c.strip() for c in row):
            continue
        if len(row) != 4:
            raise _err(source, "bubbles", "file", name, f"line {i}: expected 4 columns, found {len(row)}")
        try:
            vals = [float(c) for c in row]
        except ValueError:
            raise _err(source, "bubbles", "file", name, f"line {i}: not a number in {row}") from None
        if not all(math.isfinite(v) for v in vals) or vals[3] <= 0:
            raise _err(source, "bubbles", "file", name,
                       f"line {i}: values must be finite and the radius > 0, got {row}")
        out.append(vals)
    if not out:
        raise _err(source, "bubbles", "file", name, "has no bubbles")
    return np.array(out, dtype=float)


def _check_kind(source, kind, cfg, raw):
    lat = cfg.get("lattice", {})
    if kind == "capillary_train":
        cap = cfg.get("capillary", {})
        _require(source, cfg, "bubbles", "count", "for kind = 'capillary_train'")
        if ("confinement" in cap) == ("width" in cap):
            raise _err(source, "capillary", "confinement", cap.get("confinement", _MISSING),
                       "give exactly one of confinement (W_C/2R0) or width (W_C)")
        if "period" in cap and raw.get("capillary", {}).get("end_cap") is True:
            raise _err(source, "capillary", "end_cap", True,
                       "a periodic train (period) has no end cap: remove end_cap or period")
        if "period" in cap:
            cap["end_cap"] = False
    elif kind in ("periodic", "monolayer"):
        if ("type" in lat) == ("packing" in raw):
            raise _err(source, "lattice", "type", lat.get("type", _MISSING),
                       f"kind = {kind!r} needs either a [lattice] or a random [packing], not both")
        if "type" in lat:
            three = ("sc", "bcc", "fcc")
            ok = three if kind == "periodic" else ("square", "hexagonal")
            if lat["type"] not in ok:
                raise _err(source, "lattice", "type", lat["type"],
                           f"allowed for kind = {kind!r}: {', '.join(ok)}")
            _require(source, cfg, "lattice", "cells", f"for a {lat['type']} lattice")
            dims = 3 if kind == "periodic" else 2
            if len(lat["cells"]) != dims:
                raise _err(source, "lattice", "cells", lat["cells"], f"must list {dims} integers")
            need = "gas_fraction" if kind == "periodic" else "spacing"
            if "protocol" not in cfg:
                _require(source, cfg, "lattice", need, f"for kind = {kind!r} lattices")
        else:
            if "protocol" not in cfg:
                _require(source, cfg, "packing", "gas_fraction", "for a random packing")
            _require(source, cfg, "bubbles", "count", "for a random packing")
        if kind == "monolayer":
            _require(source, cfg, "plates", "gap", "for kind = 'monolayer'")
    elif kind == "custom":
        _require(source, cfg, "bubbles", "file", "for kind = 'custom' (CSV x,y,z,radius)")
        for i, w in enumerate(cfg.get("walls", [])):
            for key in ("name", "point", "normal"):
                if key not in w:
                    raise _err(source, f"walls.{i}", key, _MISSING, "is required for every [[walls]] entry")
        names = [w["name"] for w in cfg.get("walls", [])]
        dup = {n for n in names if names.count(n) > 1}
        if dup:
            raise _err(source, "walls", "name", sorted(dup)[0], "wall names must be unique")
        _check_tilt(source, cfg.get("box", {}))
    elif kind == "column":
        _check_column(source, cfg, raw)
    _check_mixture(source, kind, cfg)
    if "protocol" in cfg:
        _check_protocol(source, kind, cfg)
    _check_model_parameters(source, cfg.get("model", {}))


def _check_column(source, cfg, raw):
    """A column needs ``[bubbles] count``, buoyancy (``[gravity] bond`` > 0, or ``[units]``
    giving it) along −z, and a cross-section that holds the largest bubble."""
    _require(source, cfg, "bubbles", "count", "for kind = 'column'")
    units = raw.get("units", {})
    if cfg["gravity"]["bond"] <= 0 and "density_difference" not in units:
        raise _err(source, "gravity", "bond", raw.get("gravity", {}).get("bond", _MISSING),
                   "must be > 0 for kind = 'column': buoyancy pushes the bubbles up against "
                   "the top wall")
    if [float(v) for v in cfg["gravity"]["direction"]] != [0.0, 0.0, -1.0]:
        raise _err(source, "gravity", "direction", cfg["gravity"]["direction"],
                   "a column has gravity along −z: allowed [0, 0, -1] (or absent)")
    b = cfg["bubbles"]
    biggest = max(b["radii"]) if "radii" in b else b["radius"] * (1 + 2 * b["polydispersity"])
    if cfg["column"]["side"] < 2 * biggest:
        raise _err(source, "column", "side", cfg["column"]["side"],
                   f"must be at least the largest bubble diameter, {2 * biggest:g}")


def _check_mixture(source, kind, cfg):
    """``[bubbles] radii`` (with ``fractions``) only for random packings, not with
    polydispersity; ``fractions`` one per radius, normalised to sum 1 (default equal)."""
    b = cfg["bubbles"]
    if "radii" not in b:
        if "fractions" in b:
            raise _err(source, "bubbles", "fractions", b["fractions"],
                       "needs radii = [r1, r2, ...] (one fraction per radius)")
        return
    if kind not in ("periodic", "monolayer", "column") or "type" in cfg.get("lattice", {}):
        raise _err(source, "bubbles", "radii", b["radii"],
                   "only random packings ([packing], kind = 'periodic' or 'monolayer') and "
                   "columns take a mixture of radii")
    if b.get("polydispersity", 0.0) > 0:
        raise _err(source, "bubbles", "radii", b["radii"],
                   "give either radii (a discrete mixture) or polydispersity, not both")
    fr = b.get("fractions", [1.0] * len(b["radii"]))
    if len(fr) != len(b["radii"]):
        raise _err(source, "bubbles", "fractions", fr,
                   f"must give one fraction per radius ({len(b['radii'])})")
    b["fractions"] = [v / sum(fr) for v in fr]


def _check_protocol(source, kind, cfg):
    """A ``[protocol]`` needs a periodic scene, builds it at gas_fraction[0] (so ``[lattice]``
    and ``[packing]`` give no gas fraction, a monolayer lattice no spacing), and a stop on
    the side of the start that its kind goes to."""
    pr = cfg["protocol"]
    where = ("[lattice]" if "type" in cfg.get("lattice", {}) else "[packing]")
    if kind == "capillary_train":
        raise _err(source, "protocol", "kind", pr.get("kind", _MISSING),
                   "needs a periodic box; allowed with [scene] kind = 'periodic', "
                   "'monolayer' or 'custom' with [box] periodic along x, y and z")
    if kind == "custom":
        L = cfg.get("box", {}).get("periodic", [0.0, 0.0, 0.0])
        if not all(v > 0 for v in L):
            raise _err(source, "protocol", "kind", pr.get("kind", _MISSING),
                       f"needs a periodic box: [box] periodic = {L!r} must be > 0 along x, y "
                       f"and z (or use kind = 'periodic' or 'monolayer')")
    for table, key in (("lattice", "gas_fraction"), ("packing", "gas_fraction"),
                       ("lattice", "spacing")):
        if key in cfg.get(table, {}):
            raise _err(source, table, key, cfg[table][key],
                       "must be absent with [protocol]: the scene is built at [protocol] "
                       "gas_fraction[0]")
    if "dynamics" in cfg and pr.get("kind") != "flow":
        raise _err(source, "protocol", "kind", pr.get("kind", _MISSING),
                   "is quasi-static and cannot be combined with [dynamics]; remove one of "
                   "the two tables ([dynamics] alone integrates the scene in time)")
    if "kind" not in pr:
        raise _err(source, "protocol", "kind", _MISSING,
                   f"is required; allowed: {', '.join(PROTOCOL_KINDS)}")
    if "gas_fraction" not in pr:
        raise _err(source, "protocol", "gas_fraction", _MISSING,
                   f"is required: [start, stop] (the scene is built at start; "
                   f"{where} gives no gas_fraction then)")
    _check_moduli_keys(source, kind, cfg)
    _check_shear_keys(source, kind, cfg)
    _check_flow_keys(source, kind, cfg)
    if pr["kind"] in ("moduli", "shear", "flow"):
        return
    if len(pr["gas_fraction"]) != 2:
        raise _err(source, "protocol", "gas_fraction", pr["gas_fraction"],
                   f"kind = {pr['kind']!r} needs [start, stop]")
    start, stop = pr["gas_fraction"]
    direction = {"compress": 1, "decompress": -1, "jamming": -1}.get(pr["kind"])
    if direction is not None and direction * (stop - start) <= 0:
        side = "above" if direction > 0 else "below"
        raise _err(source, "protocol", "gas_fraction", pr["gas_fraction"],
                   f"kind = {pr['kind']!r} needs stop {side} start")
    if pr["kind"] == "pressure" and "pressure" not in pr:
        raise _err(source, "protocol", "pressure", _MISSING,
                   "is required for kind = 'pressure': a list of target pressures (γ/R0)")
    if pr["kind"] != "pressure" and "pressure" in pr:
        raise _err(source, "protocol", "pressure", pr["pressure"],
                   "is only used by kind = 'pressure'")


def _check_one_periodic_state(source, kind, pr, verb: str) -> None:
    """The protocol kinds that start from one relaxed 3D periodic packing (moduli, shear):
    a box periodic along x, y and z, and ``gas_fraction = [φ]``."""
    if kind == "monolayer":
        raise _err(source, "protocol", "kind", pr["kind"],
                   "needs a box periodic along x, y and z; allowed with [scene] kind = "
                   "'periodic' or 'custom' with [box] periodic along x, y and z")
    if len(pr["gas_fraction"]) != 1:
        raise _err(source, "protocol", "gas_fraction", pr["gas_fraction"],
                   f"kind = {pr['kind']!r} {verb} one gas fraction: [φ]")


def _check_moduli_keys(source, kind, cfg):
    """kind = 'moduli' needs a box periodic along x, y and z and one gas fraction [φ];
    ``moduli`` is for the gas-fraction walks, ``moduli_strain`` for either."""
    pr = cfg["protocol"]
    if pr["kind"] == "moduli":
        _check_one_periodic_state(source, kind, pr, "measures")
        if pr.get("moduli"):
            raise _err(source, "protocol", "moduli", pr["moduli"],
                       "is only used by kind = 'compress' or 'decompress' (kind = 'moduli' "
                       "always measures them)")
        return
    if pr.get("moduli") and pr["kind"] not in ("compress", "decompress"):
        raise _err(source, "protocol", "moduli", pr["moduli"],
                   "is only used by kind = 'compress' or 'decompress'")
    if pr.get("moduli") and kind == "monolayer":
        raise _err(source, "protocol", "moduli", pr["moduli"],
                   "needs a box periodic along x, y and z; a monolayer between plates has "
                   "no elastic moduli here")
    if "moduli_strain" in pr and not (pr["kind"] == "moduli" or pr.get("moduli")):
        raise _err(source, "protocol", "moduli_strain", pr["moduli_strain"],
                   "is only used by kind = 'moduli' or with moduli = true")


def _check_shear_keys(source, kind, cfg):
    """kind = 'shear' needs a box periodic along x, y and z, one gas fraction [φ] and
    ``strain`` = [start, stop]; ``strain`` is for kind = 'shear' only."""
    pr = cfg["protocol"]
    if pr["kind"] != "shear":
        if "strain" in pr and pr["kind"] != "flow":
            raise _err(source, "protocol", "strain", pr["strain"],
                       "is only used by kind = 'shear' or 'flow'")
        return
    _check_one_periodic_state(source, kind, pr, "shears at")
    if "strain" not in pr:
        raise _err(source, "protocol", "strain", _MISSING,
                   "is required for kind = 'shear': [start, stop], the simple-shear strain "
                   "(either sign)")
    if not all(math.isfinite(v) for v in pr["strain"]) or pr["strain"][0] == pr["strain"][1]:
        raise _err(source, "protocol", "strain", pr["strain"],
                   "must be [start, stop], two finite numbers with stop ≠ start")
    for key in ("moduli", "moduli_strain", "pressure"):
        if key in pr and (key != "moduli" or pr[key]):
            raise _err(source, "protocol", key, pr[key], "is not used by kind = 'shear'")


def _check_flow_keys(source, kind, cfg):
    """kind = 'flow' needs a box periodic along x, y and z, one gas fraction [φ],
    ``shear_rate`` and a ``[dynamics]`` table without ``duration`` (the flow runs to
    ``strain[1]``); ``strain`` = [start, stop] with 0 ≤ start < stop; ``shear_rate`` is for
    kind = 'flow' only (docs/dynamics.md "Shear flow")."""
    pr = cfg["protocol"]
    if pr["kind"] != "flow":
        if "shear_rate" in pr:
            raise _err(source, "protocol", "shear_rate", pr["shear_rate"],
                       "is only used by kind = 'flow'")
        return
    _check_one_periodic_state(source, kind, pr, "flows at")
    if "shear_rate" not in pr:
        raise _err(source, "protocol", "shear_rate", _MISSING,
                   "is required for kind = 'flow': a shear rate > 0 (1/τ) or a list of them")
    if "dynamics" not in cfg:
        raise _err(source, "dynamics", None, _MISSING,
                   "is required for [protocol] kind = 'flow': its drag, pair_drag, wall_drag, "
                   "every and tolerance set the equations of motion (docs/dynamics.md)")
    dyn = cfg["dynamics"]
    if "duration" in dyn:
        raise _err(source, "dynamics", "duration", dyn["duration"],
                   "is not used by [protocol] kind = 'flow': each rate runs to the end strain "
                   "[protocol] strain[1] (time strain[1]/shear_rate); remove duration")
    if dyn.get("release_interval", 0.0) > 0:
        raise _err(source, "dynamics", "release_interval", dyn["release_interval"],
                   "is not used by [protocol] kind = 'flow' (every bubble moves from the start)")
    if "strain" in pr and not 0 <= pr["strain"][0] < pr["strain"][1]:
        raise _err(source, "protocol", "strain", pr["strain"],
                   "kind = 'flow': must be [start, stop] with 0 ≤ start < stop (the averaging "
                   "window; stop the end strain)")
    for key in ("moduli", "moduli_strain", "pressure"):
        if key in pr and (key != "moduli" or pr[key]):
            raise _err(source, "protocol", key, pr[key], "is not used by kind = 'flow'")


def _check_model_parameters(source, model):
    """Each ``[model]`` parameter given must be one the chosen law declares."""
    from mwsim.models import law_class, model_parameters

    if "name" not in model:
        return
    cls = law_class(model["name"])
    mine = {p.name for p in cls.parameters}
    owners = model_parameters()
    for key, value in model.items():
        if key == "name" or key in mine:
            continue
        laws = " or ".join(repr(law) for law, _ in owners.get(key, ()))
        raise _err(source, "model", key, value, f"is only used by name = {laws}; "
                   f"{cls.name!r} takes: {', '.join(sorted(mine)) or 'no parameters'}")


def _resolve_units(source, cfg, raw):
    """Convert to dimensionless units (R0 = 1) and compute Bo from [units] when given."""
    units = cfg.get("units")
    R0 = cfg["bubbles"]["radius"]
    scale = 1.0 / R0
    cfg["_R0_file_units"] = R0
    if units:
        if "length" not in units:
            raise _err(source, "units", "length", _MISSING, f"is required in [units]; allowed: "
                       f"{', '.join(LENGTH_UNITS)}")
        has_phys = [k for k in ("surface_tension", "density_difference") if k in units]
        if len(has_phys) == 1:
            missing = ({"surface_tension", "density_difference"} - set(has_phys)).pop()
            raise _err(source, "units", missing, _MISSING,
                       "surface_tension and density_difference go together (Bo = Δρ g R0²/γ)")
        R0_m = R0 * LENGTH_UNITS[units["length"]]
        cfg["_R0_m"] = R0_m
        if has_phys:
            bo = units["density_difference"] * units["g"] * R0_m ** 2 / units["surface_tension"]
            if "bond" in raw.get("gravity", {}):
                raise _err(source, "gravity", "bond", cfg["gravity"]["bond"],
                           "give the Bond number or [units] surface_tension/density_difference, not both")
            cfg.setdefault("gravity", {})["bond"] = bo
    for table, body in list(cfg.items()):
        if table.startswith("_") or table not in SCHEMA:
            continue
        rows = body if isinstance(body, list) else [body]
        for row in rows:
            for name, value in list(row.items()):
                key = SCHEMA[table].get(name)
                if table == "bubbles" and name == "table":
                    row[name] = value * scale
                elif key is not None and key.length:
                    row[name] = [v * scale for v in value] if isinstance(value, list) else value * scale
    if "box" in cfg and "periodic" in cfg["box"]:
        cfg["box"]["periodic"] = [v * scale for v in cfg["box"]["periodic"]]
    cap = cfg.get("capillary")
    if cap is not None and "width" in cap:
        cap["confinement"] = cap["width"] / 2.0       # W_C / 2R0 with lengths in R0
    if cap is not None:
        cap["width"] = 2.0 * cap["confinement"]


def load(path) -> Scenario:
    """Read and validate a scenario file (TOML, tomllib); errors name the file."""
    import os

    path = os.fspath(path)
    try:
        with open(path, "rb") as fh:
            raw = fh.read()
    except OSError as exc:
        raise ScenarioError(f"{path}: cannot read scenario file ({exc.strerror})") from None
    text = raw.decode("utf-8", errors="replace")
    return loads(text, source=path, base_dir=os.path.dirname(os.path.abspath(path)))


def loads(text: str, source: str = "<scenario>", base_dir: str = ".") -> Scenario:
    """Validate scenario text; see :func:`load`."""
    import tomllib

    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{source}: not valid TOML: {exc}") from None
    cfg = validate(data, source, base_dir)
    R0 = cfg.pop("_R0_file_units")
    R0_m = cfg.pop("_R0_m", None)
    unit = cfg.get("units", {}).get("length", "R0")
    return Scenario(config=cfg, source=source, text=text, base_dir=base_dir,
                    length_unit_m=R0_m, R0=R0, unit_name=unit)


_refresh_model_keys()
