"""Errors under MPI: every rank ends, with one message and a non-zero exit.

An exception raised on one rank only would leave the others waiting at the
next collective call for ever. Two tools prevent that:

* :func:`agreed` runs a step on every rank and then agrees on the outcome:
  if the step raised on any rank, every rank raises the same
  :class:`RunError` (with the first failing rank's message), so the program
  can stop cleanly on all ranks together. :func:`on_root` does the same for a
  step that only rank 0 performs (file system work), broadcasting its result.
  Use them for the checks that come before the collective work (inputs,
  output directory, design) and for rank-0 output.
* :func:`main` wraps a command-line entry point: a :class:`RunError` (agreed
  on every rank) prints ``error: ...`` once, from rank 0, and returns its
  exit code; any other exception, which may have happened on this rank
  alone, prints where it happened and calls ``MPI_Abort`` so every rank ends
  within seconds with a non-zero status.
"""
from __future__ import annotations

import signal
import sys
import threading
import traceback


class RunError(Exception):
    """An error every rank agrees on; ``code`` is the exit status to return."""

    def __init__(self, message: str, code: int = 1):
        super().__init__(message)
        self.code = code


class Terminated(BaseException):
    """SIGTERM arrived (mpirun passes on Ctrl-C and kills as SIGTERM): unwind, so that
    every ``finally`` runs and no half-built output is left."""


def _on_sigterm(signum, frame):
    raise Terminated(f"terminated by signal {signum}")


def _world():
    from mpi4py import MPI

    return MPI.COMM_WORLD


def agreed(comm, fn, *args, code=1, catch=(ValueError, OSError, RunError), **kwargs):
    """``fn(*args, **kwargs)`` on every rank; if it raised ``catch`` on any rank,
    every rank raises RunError(message, code) (a RunError keeps its own code)."""
    comm = comm or _world()
    value, err = None, None
    try:
        value = fn(*args, **kwargs)
    except catch as exc:
        err = (exc.code if isinstance(exc, RunError) else code, str(exc))
    errs = comm.allgather(err)
    first = next((e for e in errs if e is not None), None)
    if first is not None:
        raise RunError(first[1], first[0])
    return value


def on_root(comm, fn, *args, code=1, catch=(ValueError, OSError, RunError), **kwargs):
    """``fn(*args, **kwargs)`` on rank 0 only; its (picklable) result on every rank,
    or RunError(message, code) on every rank if it raised ``catch``."""
    comm = comm or _world()
    msg = None
    if comm.rank == 0:
        try:
            msg = ("ok", fn(*args, **kwargs))
        except catch as exc:
            msg = ("error", (exc.code if isinstance(exc, RunError) else code, str(exc)))
    msg = comm.bcast(msg, root=0)
    if msg[0] == "error":
        raise RunError(msg[1][1], msg[1][0])
    return msg[1]


def main(fn, prog: str, comm=None) -> int:
    """Run ``fn()`` (returning an exit status) as a command-line entry point under MPI."""
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _on_sigterm)
    try:
        return int(fn() or 0)
    except RunError as exc:
        comm = comm or _world()
        if comm.rank == 0:
            print(f"error: {exc}", file=sys.stderr, flush=True)
        return exc.code
    except SystemExit:
        raise
    except (KeyboardInterrupt, Terminated) as exc:
        comm = comm or _world()
        code = 130 if isinstance(exc, KeyboardInterrupt) else 143
        print(f"{prog}: {exc or 'interrupted'}; nothing of this run was kept", file=sys.stderr, flush=True)
        if comm.size > 1:
            comm.Abort(code)
        return code
    except BaseException as exc:  # noqa: BLE001 - possibly on this rank alone: end every rank
        comm = comm or _world()
        where = f" on rank {comm.rank} of {comm.size}" if comm.size > 1 else ""
        tb = traceback.extract_tb(exc.__traceback__)
        at = f" (at {tb[-1].filename}:{tb[-1].lineno})" if tb else ""
        detail = str(exc) or type(exc).__name__
        print(f"{prog}: error{where}: {type(exc).__name__}: {detail}{at}", file=sys.stderr, flush=True)
        if comm.size > 1:
            traceback.print_exc(file=sys.stderr)
            sys.stderr.flush()
            comm.Abort(1)
        traceback.print_exc(file=sys.stderr)
        return 1
