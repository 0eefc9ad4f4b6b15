"""Benchmarks (folded into ``mwsim bench`` by the validation issue).

``mwsim.bench.yardstick``: FIRE on the bidisperse harmonic packing (issue 3 "Performance").
``mwsim.bench.engine_mw``: its Morse-Witten re-relaxation (ENGINE's module).
"""
