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
* :func:`output_dir` is the output directory of a run under MPI: a context
  manager that every rank enters; rank 0 owns the
  :class:`ehd_reduced._io.OutputDir` (lock, build directory, swap), every
  rank gets its paths, and a refusal is a RunError on every rank.
* :func:`main` wraps a command-line entry point: a :class:`RunError` (agreed
  on every rank) prints ``error: ...`` once, from rank 0, and returns its
  exit code; any other exception, which may have happened on this rank
  alone, prints where it happened and calls ``MPI_Abort`` so every rank ends
  within seconds with a non-zero status.
"""
from __future__ import annotations

import contextlib
import signal
import sys
import threading
import traceback
from pathlib import Path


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


class SharedOutput:
    """What every rank of :func:`output_dir` holds: ``tmp`` (write there), ``target``,
    ``previous`` (whether the target held an earlier output when it was opened) and the
    collective :meth:`commit`."""

    def __init__(self, comm, tmp, target, previous, owner=None):
        self.comm, self.tmp, self.target, self.previous = comm, Path(tmp), Path(target), previous
        self._owner = owner  # the OutputDir, on rank 0

    def commit(self, code=1):
        """Swap the build directory in (collective: every rank has finished writing first);
        RunError on every rank if it fails."""
        self.comm.barrier()
        on_root(self.comm, lambda: str(self._owner.commit()), code=code)
        return self.target


def _holds_output(target: Path) -> bool:
    return target.is_dir() and any(p.name != ".ehd-output" for p in target.iterdir())


@contextlib.contextmanager
def output_dir(comm, target, tool: str, *, code=1):
    """``with output_dir(comm, target, tool) as out:`` on every rank: rank 0 opens an
    :class:`ehd_reduced._io.OutputDir` (refusing a directory this project did not make
    or one another run is writing: RunError(message, code) on every rank); every rank
    writes into ``out.tmp`` and calls ``out.commit()`` together to swap it in; leaving
    the block without a commit (an exception, or a run that chose not to commit) deletes
    the build directory and leaves the target as it was."""
    from ehd_reduced._io import OutputDir

    comm = comm or _world()
    box = {}

    def _open():
        od = box["out"] = OutputDir(target, tool=tool).__enter__()
        return str(od.tmp), str(od.target), _holds_output(od.target)

    tmp, tgt, previous = on_root(comm, _open, code=code)
    try:
        yield SharedOutput(comm, tmp, tgt, previous, box.get("out"))
        comm.barrier()  # a normal exit: every rank has stopped writing before rank 0 tidies up
    finally:
        if "out" in box:
            box["out"].__exit__(None, None, None)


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
