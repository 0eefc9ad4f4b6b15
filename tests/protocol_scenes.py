"""Scenario text shared by the protocol tests: a one-cell fcc crystal (4 bubbles)
compressed or sheared by ``[protocol]``, and a small harmonic bidisperse packing
(docs/compression.md, docs/shear.md)."""


def fcc_compress(start: float, stop: float, step: float = 0.02) -> str:
    """TOML of an fcc compression from ``start`` to ``stop`` in steps of ``step``."""
    return f"""
[scene]
kind = "periodic"
[lattice]
type = "fcc"
cells = [1, 1, 1]
[solver]
method = "lbfgs"
[protocol]
kind = "compress"
gas_fraction = [{start:.2f}, {stop:.2f}]
step = {step}
"""


def bidisperse_harmonic(kind: str, start: float, stop: float, step: float = 0.03) -> str:
    """TOML of a ``kind`` protocol from ``start`` to ``stop`` on 32 harmonic bubbles of
    radii 1 and 1.4 (random packing, seed 3)."""
    return f"""
[scene]
kind = "periodic"
[bubbles]
count = 32
radii = [1.0, 1.4]
[packing]
seed = 3
[model]
name = "harmonic"
[solver]
method = "lbfgs"
[protocol]
kind = "{kind}"
gas_fraction = [{start:.2f}, {stop:.2f}]
step = {step}
"""


def fcc_shear(phi: str, strain, step, model: str | None = None) -> str:
    """TOML of the AQS shear of a one-cell fcc crystal at gas fraction ``phi`` (written as
    given, e.g. "0.80"), ``strain`` [start, stop] in steps of ``step``, under ``model``
    (None: the scenario default, Morse-Witten)."""
    law = "" if model is None else f'[model]\nname = "{model}"\n'
    return f"""
[scene]
kind = "periodic"
[lattice]
type = "fcc"
cells = [1, 1, 1]
{law}[solver]
method = "lbfgs"
[protocol]
kind = "shear"
gas_fraction = [{phi}]
strain = [{strain[0]}, {strain[1]}]
step = {step}
"""
