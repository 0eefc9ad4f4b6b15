"""Scenario text shared by the protocol tests: a one-cell fcc crystal (4 bubbles) under
Morse-Witten, compressed by ``[protocol]`` (docs/compression.md)."""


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
