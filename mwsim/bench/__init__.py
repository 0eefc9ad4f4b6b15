"""Benchmarks: ``mwsim bench`` (:mod:`mwsim.bench.report`) and two stand-alone programs.

``mwsim.bench.report``: the report (docs/benchmarks.md), its sections measured by
``mwsim.bench.peers`` (``mwsim run`` on scenario files against LAMMPS, the speed
targets), ``mwsim.bench.measure`` and ``mwsim.bench.accuracy``, written by
``mwsim.bench.markdown`` and ``mwsim.bench.plots``.
``mwsim.bench.lammps``: LAMMPS's own ``lmp`` on a given packing, in a subprocess (the
``[peers]`` extra; docs/performance.md, "LAMMPS beside mwsim").
``mwsim.bench.yardstick``: FIRE on the bidisperse harmonic packing (docs/performance.md).
``mwsim.bench.engine_mw``: its Morse-Witten re-relaxation (docs/performance.md,
"The targets"; docs/engine.md "Performance").
"""
