"""Fixtures shared by several test modules."""

import pytest


@pytest.fixture(scope="session")
def peers_section_tiny(tmp_path_factory):
    """The benchmark's peers section at N = 64, one start, one thread: every method through
    `mwsim run` in its own process, and LAMMPS beside it where installed. Shared by the
    section's own tests and the report's, since each run starts several processes."""
    import time

    from mwsim.bench import peers
    work = tmp_path_factory.mktemp("peers")
    t0 = time.perf_counter()
    section = peers.peers_section((64,), (0,), (1,), workdir=work)
    return dict(section, section_seconds=time.perf_counter() - t0)


@pytest.fixture(scope="session")
def frames_section_tiny(tmp_path_factory):
    """The benchmark's frames section at N = 64, one start: every method through
    `mwsim run` with the default frames and without, each run a process of its own.
    Shared by the section's own tests and the report's."""
    from mwsim.bench import frames
    return frames.frames_section((64,), (0,), workdir=tmp_path_factory.mktemp("frames"))


@pytest.fixture(scope="module")
def one_numba_thread():
    """numba on one thread for a module's tests. Scenes of a few hundred bubbles or fewer
    gain nothing from threads: a step lasts microseconds, and on a shared machine a second
    thread that waits for a core makes every parallel region wait for it. Results do not
    depend on the thread count beyond the last bits."""
    import numba

    before = numba.get_num_threads()
    numba.set_num_threads(1)
    yield
    numba.set_num_threads(before)


@pytest.fixture(scope="session")
def evolver():
    """The Surface Evolver binary (mwsim.evolver.find_evolver). Its tests skip visibly
    where it is not installed, and fail under CI=true, where `.ci/install-system` has
    installed it."""
    import os

    from mwsim.evolver import find_evolver
    from mwsim.evolver.run import EvolverNotFound

    try:
        return find_evolver()
    except EvolverNotFound as exc:
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail(f"CI=true and Surface Evolver is missing: {exc}")
        pytest.skip(str(exc))
