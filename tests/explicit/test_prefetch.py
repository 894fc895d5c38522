"""The second process that builds regions ahead (``SolverSettings.processes = 2``): the partition must
not depend on which process built what, a helper that dies must lose nothing, and the helper must be
stopped however the solve ends."""

from __future__ import annotations

import multiprocessing
import os
import signal
import time
from multiprocessing.connection import Connection

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from services.explicit import ExplicitLaw, RegionLimitExceeded, SolverSettings, solve
from services.explicit import prefetch as prefetch_module
from services.explicit._settings import PREFETCH_AFTER_REGIONS
from services.explicit.active_set import ActiveSetAlgebra
from services.explicit.prefetch import NOT_BUILT, RegionPrefetch, _pack, _unpack
from tests.explicit.test_solver import _mpqp1_problem

#: MPQP1 #1: 3510 regions in ~1 s; the helper starts at the 2000th and answers most of the rest.
_PROBLEM = 1


def _partition(law: ExplicitLaw) -> list[tuple]:
    """Every number of every region, exactly (bytes), in the order found."""
    return [(r.active_set, r.A_r.tobytes(), r.b_r.tobytes(), r.K.tobytes(), r.k.tobytes(),
             r.center.tobytes(), r.radius) for r in law.regions]


class _Counted:
    """Counts the answers the helper gave (facets, or a lower-dimensional verdict) and the regions of
    each RegionPrefetch made while it is installed; remembers those prefetches."""

    def __init__(self, monkeypatch: pytest.MonkeyPatch, kill_helper: bool = False) -> None:
        self.helped = 0
        self.asked = 0
        self.made: list[RegionPrefetch] = []
        answer, init = RegionPrefetch.answer, RegionPrefetch.__init__

        def counted_answer(prefetch: RegionPrefetch, active: tuple[int, ...]):  # noqa: ANN202
            got = answer(prefetch, active)
            self.asked += 1
            self.helped += got is not NOT_BUILT
            return got

        def remembered_init(prefetch: RegionPrefetch, *args, **kwargs) -> None:  # noqa: ANN002, ANN003
            init(prefetch, *args, **kwargs)
            self.made.append(prefetch)
            if kill_helper:
                prefetch._process.kill()
                prefetch._process.join()

        monkeypatch.setattr(RegionPrefetch, "answer", counted_answer)
        monkeypatch.setattr(RegionPrefetch, "__init__", remembered_init)


def test_the_partition_does_not_depend_on_which_process_builds_it(monkeypatch: pytest.MonkeyPatch) -> None:
    """Two runs with the helper, and one whose helper is killed as it starts (the exploration then
    builds every region itself, from the same starts), give the same regions to the last bit."""
    problem = _mpqp1_problem(_PROBLEM)
    parallel = _Counted(monkeypatch)
    first = solve(problem, settings=SolverSettings(processes=2))
    second = solve(problem, settings=SolverSettings(processes=2))
    assert parallel.helped > parallel.asked // 2  # once started, the helper built most of them
    monkeypatch.undo()
    alone = _Counted(monkeypatch, kill_helper=True)
    third = solve(problem, settings=SolverSettings(processes=2))
    assert alone.asked > 1000 and alone.helped == 0
    assert first.n_regions > 3000
    assert _partition(first) == _partition(second) == _partition(third)


def test_two_processes_find_the_regions_one_finds() -> None:
    """Processes 1 and 2 start some facet LPs from other points: the same active sets (MPQP1 #1 has no
    region near RADIUS_TOL), the same laws."""
    problem = _mpqp1_problem(_PROBLEM)
    serial = solve(problem)
    parallel = solve(problem, settings=SolverSettings(processes=2))
    laws = {r.active_set: (r.K, r.k) for r in serial.regions}
    assert sorted(laws) == sorted(r.active_set for r in parallel.regions)
    for r in parallel.regions:
        np.testing.assert_allclose(r.K, laws[r.active_set][0], rtol=0, atol=1e-9)
        np.testing.assert_allclose(r.k, laws[r.active_set][1], rtol=0, atol=1e-9)


def test_the_helper_is_stopped_when_the_solve_fails(monkeypatch: pytest.MonkeyPatch) -> None:
    counted = _Counted(monkeypatch)
    with pytest.raises(RegionLimitExceeded):  # after the helper started, at PREFETCH_AFTER_REGIONS
        solve(_mpqp1_problem(_PROBLEM), settings=SolverSettings(processes=2,
                                                                max_regions=PREFETCH_AFTER_REGIONS + 500))
    (prefetch,) = counted.made
    assert prefetch._process.exitcode is not None  # ended and reaped, not left running


def _solve_telling_the_helper(connection: Connection) -> None:
    """In a spawned process: a long solve with processes=2, which sends its helper's pid first."""
    made = RegionPrefetch.__init__

    def telling(prefetch: RegionPrefetch, *args, **kwargs) -> None:  # noqa: ANN002, ANN003
        made(prefetch, *args, **kwargs)
        connection.send(prefetch._process.pid)

    RegionPrefetch.__init__ = telling
    solve(_mpqp1_problem(28), settings=SolverSettings(processes=2, time_limit=60.0))


def _running(pid: int) -> bool:
    """Whether process ``pid`` exists and is not a zombie."""
    try:
        with open(f"/proc/{pid}/stat") as stat:
            return stat.read().rpartition(")")[2].split()[0] != "Z"
    except FileNotFoundError:
        return False


def test_the_helper_ends_when_the_exploring_process_is_killed() -> None:
    """SIGKILL leaves no time to stop the helper: it must end by itself, on the closed pipe."""
    ours, theirs = multiprocessing.Pipe()
    explorer = multiprocessing.get_context("spawn").Process(target=_solve_telling_the_helper, args=(theirs,))
    explorer.start()
    helper = None
    try:
        assert ours.poll(120.0), "the solve did not start its helper"
        helper = ours.recv()
        time.sleep(1.0)  # well into the exploration: the helper is building
        assert _running(helper)
        explorer.kill()
        explorer.join(10.0)
        deadline = time.monotonic() + 20.0
        while _running(helper) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not _running(helper)
    finally:
        if explorer.is_alive():
            explorer.kill()
            explorer.join(10.0)
        if helper is not None and _running(helper):
            os.kill(helper, signal.SIGKILL)


def test_processes_other_than_one_or_two_are_refused() -> None:
    with pytest.raises(ValueError, match="processes must be 1 or 2"):
        SolverSettings(processes=3)


def test_a_full_pipe_holds_guesses_back_instead_of_blocking(monkeypatch: pytest.MonkeyPatch) -> None:
    """With room for one batch in the pipe, the solve still ends, with the same regions."""
    problem = _mpqp1_problem(_PROBLEM)
    expected = _partition(solve(problem, settings=SolverSettings(processes=2)))
    monkeypatch.setattr(prefetch_module, "_widen", lambda connection: prefetch_module._BATCH_PAGES)
    assert _partition(solve(problem, settings=SolverSettings(processes=2))) == expected


_floats = st.floats(-1e3, 1e3, allow_nan=False)


@st.composite
def _answers(draw: st.DrawFn) -> tuple[int, list]:
    n = draw(st.integers(1, 8))
    answers: list = []
    for _ in range(draw(st.integers(0, 6))):
        kind = draw(st.sampled_from(["facets", "lower", "skipped", "dependent"]))
        head_size = 0 if kind == "dependent" else draw(st.integers(1, 40))
        head = None if kind == "dependent" else np.array(
            draw(st.lists(_floats, min_size=head_size, max_size=head_size)))
        if kind != "facets":
            answers.append((None if kind == "lower" else NOT_BUILT, head))
            continue
        k = draw(st.integers(1, 5))
        size = 2 * k * n + k + n + 1
        values = np.array(draw(st.lists(_floats, min_size=size, max_size=size)))
        rows = np.array(draw(st.lists(st.integers(0, 99), min_size=k, max_size=k)), dtype=np.int64)
        A, b = values[:k * n].reshape(k, n), values[k * n:k * n + k]
        points = values[k * n + k:2 * k * n + k].reshape(k, n)
        answers.append(((rows, A, b, points, values[-n - 1:-1], float(values[-1])), head))
    return n, answers


@settings(max_examples=100, deadline=None)
@given(_answers())
def test_packed_answers_unpack_to_themselves(case: tuple[int, list]) -> None:
    """Each answer and its law's head (None for a set failing LICQ) come back in order, bit for bit."""
    n, answers = case
    unpacked = _unpack(*_pack(answers), n)
    assert len(unpacked) == len(answers)
    for (got, got_head), (sent, sent_head) in zip(unpacked, answers, strict=True):
        if sent_head is None:
            assert got_head is None
        else:
            np.testing.assert_array_equal(got_head, sent_head)
        if sent is None or isinstance(sent, str):
            assert got is sent
            continue
        for got_part, sent_part in zip(got, sent, strict=True):
            np.testing.assert_array_equal(got_part, sent_part)


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_a_law_rebuilt_from_its_head_is_the_same_to_the_bit(seed: int) -> None:
    """The exploration takes a prefetched law's head and rewrites the region's rows itself: every
    array must equal the law computed whole, or the partition would depend on which process built it."""
    problem = _mpqp1_problem(_PROBLEM).scaled()[0]
    algebra = ActiveSetAlgebra(problem)
    rng = np.random.default_rng(seed)
    active = tuple(sorted(rng.choice(problem.m, size=int(rng.integers(0, problem.nz + 1)), replace=False)
                          .tolist()))
    if not algebra.independent(active):
        return
    whole = algebra.law(active)
    rebuilt = algebra.law_from_head(active, whole.head.copy())
    assert rebuilt.active == whole.active
    assert whole.head.size == (problem.nz + len(active)) * (problem.ntheta + 1)  # K, k, L, l
    for name in ("K", "k", "L", "l", "rows_A", "rows_b", "head"):
        assert getattr(rebuilt, name).tobytes() == getattr(whole, name).tobytes(), name
