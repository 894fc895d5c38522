"""A second process that builds, ahead of the exploration, the regions it is likely to build next.

Most regions the exploration builds are the combinatorial neighbours of a region across one of its
facets: its active set 𝒜 with the facet's constraint added (a primal row) or removed (a dual row).
When a region is found, the exploration notes for each neighbour not guessed before the points its
facets are to be found from (:func:`facets_from_starts`), and sends it here. This process computes
their laws and facets (``polytope.region_facets``, ~40 % of a serial exploration) while the exploration
goes on. When the exploration then builds such an active set, it takes the answer if it has arrived,
and otherwise computes it itself, from the same points: both give the same numbers, so the partition
does not depend on which process built what, nor on how the two were scheduled. Nothing waits: the
exploration never blocks on this process, which only spares it work.
"""

from __future__ import annotations

import fcntl
import multiprocessing
import pickle
import select
from collections import deque
from multiprocessing.connection import Connection

import numpy as np

from . import polytope
from ._settings import MEMBERSHIP_TOL
from .active_set import ActiveSetAlgebra, ActiveSetLaw
from .problem import MPQP

#: What :func:`facets_from_starts` answers when no start lies in the region, and what
#: :meth:`RegionPrefetch.answer` answers when it has nothing (yet) for an active set.
NOT_BUILT = "not built"
#: Guesses sent in one message: a message costs ~20 µs to pass, a guess ~200 µs to build.
_BATCH = 16
#: Bytes asked for each pipe's buffer (Linux's default limit for a process without privileges). The
#: messages in flight never exceed the buffer, so that sending never blocks the exploration.
_PIPE_BYTES = 1 << 20
#: A pipe's buffer is made of pages; a message may start a new one, and its length header straddle one.
_PAGE_BYTES = 4096
#: Pages a batch of guesses takes in the pipe, for the test of room before it is packed (which a batch
#: larger than this passes again once packed): 16 × (5 × 8 floats + 8 ints) in ~5.5 kB at MPQP1's sizes.
_BATCH_PAGES = 3
#: fcntl's commands to set and get a pipe's buffer size (Linux).
_F_SETPIPE_SZ, _F_GETPIPE_SZ = 1031, 1032
#: Seconds the helper process is given to end before it is killed.
_STOP_SECONDS = 5.0
#: Kinds of answer in a packed batch.
_KIND_NOT_BUILT, _KIND_LOWER_DIMENSIONAL, _KIND_FACETS = 0, 1, 2


def facets_from_starts(law: ActiveSetLaw, starts: np.ndarray, P: np.ndarray, p: np.ndarray
                       ) -> polytope.Facets | str:
    """``polytope.region_facets`` of the law's region {rows_A θ ≤ rows_b} ∩ {P θ ≤ p}, started from the
    first of the points ``starts`` (one a row) that the law's rows hold and that finds it
    full-dimensional; None when those all find it lower-dimensional (a Chebyshev LP from a point on
    its boundary can stop short on a sliver that another start finds: MPQP1 #61, radius 1.06e-7);
    ``NOT_BUILT`` when no start lies in it."""
    found: polytope.Facets | str = NOT_BUILT
    for start in starts:
        if polytope.max_violation(law.rows_A, law.rows_b, start) <= MEMBERSHIP_TOL:
            found = polytope.region_facets(law.rows_A, law.rows_b, P, p, start, MEMBERSHIP_TOL)
            if found is not None:
                return found
    return found


def _serve(problem: MPQP, P: np.ndarray, p: np.ndarray, jobs: Connection, answers: Connection,
           theirs: tuple[Connection, ...]) -> None:
    """The helper process: answer each batch of guesses, (active sets, their starts), in order, until
    the exploration's end of the pipe closes. A guess that fails LICQ has no law here; the exploration
    decides it. ``theirs``, the exploration's ends, which the fork copied, are closed first: a copy
    held here would keep the pipe open after the exploration's process had died."""
    for connection in theirs:
        connection.close()
    algebra = ActiveSetAlgebra(problem)
    while True:
        try:
            actives, starts = pickle.loads(jobs.recv_bytes())
            built: list[tuple[polytope.Facets | str, np.ndarray | None]] = []
            for active, points in zip(actives, starts, strict=True):
                if algebra.independent(active):
                    law = algebra.law(active)
                    built.append((facets_from_starts(law, points, P, p), law.head))
                else:
                    built.append((NOT_BUILT, None))
            answers.send_bytes(pickle.dumps(_pack(built), protocol=pickle.HIGHEST_PROTOCOL))
        except (EOFError, BrokenPipeError):
            return


def _pack(answers: list[tuple[polytope.Facets | str, np.ndarray | None]]) -> tuple[np.ndarray, np.ndarray]:
    """A batch of answers, each with its law's head (``ActiveSetLaw.head``; None for a set that fails
    LICQ), as one integer and one float array: unpickling six small arrays an answer cost the
    exploration ~35 µs each, more than it spared."""
    ints: list[np.ndarray] = [np.empty(0, np.int64)]
    floats: list[np.ndarray] = [np.empty(0)]
    for answer, head in answers:
        head_size = 0 if head is None else head.size
        if isinstance(answer, str) or answer is None:
            kind = _KIND_NOT_BUILT if isinstance(answer, str) else _KIND_LOWER_DIMENSIONAL
            ints.append(np.array([kind, 0, head_size]))
        else:
            rows, A, b, points, centre, radius = answer
            ints += [np.array([_KIND_FACETS, rows.size, head_size]), rows]
            floats += [A.ravel(), b, points.ravel(), centre, np.array([radius])]
        if head is not None:
            floats.append(head)
    return np.concatenate(ints).astype(np.int64), np.concatenate(floats)


def _unpack(ints: np.ndarray, floats: np.ndarray, n: int
            ) -> list[tuple[polytope.Facets | str, np.ndarray | None]]:
    """The answers of :func:`_pack` and their laws' heads, in a parameter space of dimension n (views of
    the two arrays)."""
    answers: list[tuple[polytope.Facets | str, np.ndarray | None]] = []
    at = put = 0
    head = ints.tolist()
    while at < len(head):
        kind, k, head_size = head[at], head[at + 1], head[at + 2]
        at += 3
        answer: polytope.Facets | str
        if kind != _KIND_FACETS:
            answer = NOT_BUILT if kind == _KIND_NOT_BUILT else None
        else:
            rows = ints[at:at + k]
            at += k
            e1 = put + k * n
            e2 = e1 + k
            e3 = e2 + k * n
            e4 = e3 + n
            answer = (rows, floats[put:e1].reshape(k, n), floats[e1:e2], floats[e2:e3].reshape(k, n),
                      floats[e3:e4], float(floats[e4]))
            put = e4 + 1
        answers.append((answer, floats[put:put + head_size] if head_size else None))
        put += head_size
    return answers


def _widen(connection: Connection) -> int:
    """Ask for a ``_PIPE_BYTES`` buffer on the pipe under ``connection``; the pages it has."""
    try:
        fcntl.fcntl(connection.fileno(), _F_SETPIPE_SZ, _PIPE_BYTES)
    except OSError:
        pass  # a lower limit: the buffer keeps its size, read below
    return fcntl.fcntl(connection.fileno(), _F_GETPIPE_SZ) // _PAGE_BYTES


class RegionPrefetch:
    """The helper process and the guesses sent to it; a context manager that stops it on exit.

    The process is forked, so it starts with the compiled kernels of this one and costs no start-up.
    Guesses and answers pass through pipes, each message whole: a queue's feeder thread waits for the
    interpreter lock, which the exploration holds ~5 ms at a time, and passed ~200 messages a second.
    """

    def __init__(self, problem: MPQP, P: np.ndarray, p: np.ndarray) -> None:
        if multiprocessing.current_process().daemon:
            raise ValueError("processes=2 needs a process that may start another: this one is a "
                             "daemonic multiprocessing worker (use processes=1 there)")
        context = multiprocessing.get_context("fork")
        jobs_out, self._jobs = context.Pipe(duplex=False)
        self._answers, answers_in = context.Pipe(duplex=False)
        self._capacity = _widen(self._jobs)
        _widen(answers_in)
        self._process = context.Process(
            target=_serve, args=(problem, P, p, jobs_out, answers_in, (self._jobs, self._answers)),
            daemon=True, name="empc-region-prefetch")
        self._process.start()
        jobs_out.close()
        answers_in.close()
        # Connection.poll builds a selector at each call (~10 µs, 6 % of MPQP1 #32's exploration).
        self._arrivals = select.poll()
        self._arrivals.register(self._answers.fileno(), select.POLLIN)
        self._ntheta = problem.ntheta
        self._backlog: deque[tuple[tuple[int, ...], np.ndarray]] = deque()  # (guess, its starts) unsent
        self._in_flight: list[tuple[list[tuple[int, ...]], int]] = []  # batches unanswered, their pages
        self._pages_in_flight = 0
        self._asked: set[tuple[int, ...]] = set()  # answered by answer(), with facets or NOT_BUILT
        self._answered: dict[tuple[int, ...], polytope.Facets] = {}
        self._heads: dict[tuple[int, ...], np.ndarray] = {}  # of the laws answered, until taken
        self._failed = False

    def __enter__(self) -> RegionPrefetch:
        return self

    def __exit__(self, *_: object) -> None:
        self.stop()

    def send(self, active: tuple[int, ...], starts: np.ndarray) -> None:
        """Ask for :func:`facets_from_starts` of ``active``'s law. It waits its turn here while the pipe
        is full (the exploration may meanwhile build it itself)."""
        self._backlog.append((active, starts))
        if len(self._backlog) >= _BATCH:
            self._read_arrived()
            self._pump()

    def answer(self, active: tuple[int, ...]) -> polytope.Facets | str:
        """The facets computed for ``active`` if they have arrived, else ``NOT_BUILT``; either way
        ``active`` is not asked for any more."""
        if active not in self._answered:
            self._read_arrived()
        self._asked.add(active)
        self._heads.pop(active, None)
        self._pump()
        return self._answered.pop(active, NOT_BUILT)

    def law_head(self, active: tuple[int, ...]) -> np.ndarray | None:
        """The head of ``active``'s law (``ActiveSetLaw.head``) if its answer has arrived (taken: asked
        again, it is None), else None; nothing is read from the pipe for it."""
        return self._heads.pop(active, None)

    def _pump(self) -> None:
        """Send batches from the backlog while the pipe has room: whole batches, or what there is when
        nothing is in flight (the helper is idle), leaving out the active sets asked for already."""
        while (self._backlog and not self._failed and self._pages_in_flight + _BATCH_PAGES <= self._capacity
               and (len(self._backlog) >= _BATCH or not self._in_flight)):
            batch: list[tuple[tuple[int, ...], np.ndarray]] = []
            while self._backlog and len(batch) < _BATCH:
                guess = self._backlog.popleft()
                if guess[0] not in self._asked:
                    batch.append(guess)
            if not batch:
                return
            actives = [active for active, _ in batch]
            message = pickle.dumps((actives, np.array([starts for _, starts in batch])),
                                   protocol=pickle.HIGHEST_PROTOCOL)
            pages = len(message) // _PAGE_BYTES + 2
            if self._pages_in_flight + pages > self._capacity:  # above _BATCH_PAGES: wait for room
                self._backlog.extendleft(reversed(batch))
                return
            self._jobs.send_bytes(message)
            self._in_flight.append((actives, pages))
            self._pages_in_flight += pages

    def _read_arrived(self) -> None:
        """Read every answer that has arrived, without waiting; after a failure of the helper, none."""
        try:
            while not self._failed and self._arrivals.poll(0):
                answers = _unpack(*pickle.loads(self._answers.recv_bytes()), self._ntheta)
                actives, pages = self._in_flight.pop(0)
                self._pages_in_flight -= pages
                for active, (answer, head) in zip(actives, answers, strict=True):
                    if active in self._asked:  # built already
                        continue
                    if answer is not NOT_BUILT:
                        self._answered[active] = answer
                    if head is not None:
                        self._heads[active] = head
        except (EOFError, OSError):
            self._failed = True  # the exploration goes on alone

    def stop(self) -> None:
        """End the helper process, whatever it still had to build (killing it when it does not end
        in ``_STOP_SECONDS``)."""
        self._process.terminate()
        self._process.join(_STOP_SECONDS)
        if self._process.is_alive():
            self._process.kill()
            self._process.join()
        self._jobs.close()
        self._answers.close()
