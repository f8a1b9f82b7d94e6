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

Signals. SIGTERM (mpirun passes Ctrl-C and its own kill on as SIGTERM) and
SIGINT unwind the run from wherever Python is (:class:`Terminated`,
KeyboardInterrupt), so every ``finally`` runs and the run's build directory
goes; the exit status is 128 + the signal's number. A Python signal handler
runs only between bytecodes, so a long call into a library (gmsh meshing,
a factorisation) would hold it off for as long as the call lasts: a watcher
thread, woken by the signal through :func:`signal.set_wakeup_fd`, gives the
run :data:`GRACE_S` seconds to unwind, then says where the main thread is,
deletes this process's build directories and locks
(:func:`ehd_reduced._io.emergency_cleanup`) and ends the process with
``os._exit``. It needs the GIL, which gmsh (ctypes), LAPACK and PETSc's
solves release; mpirun ends the other ranks when one exits.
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

    @property
    def exit_code(self) -> int:  # what ehd_reduced.cmdline.outcome reads
        return self.code


class Terminated(BaseException):
    """SIGTERM arrived (mpirun passes on Ctrl-C and kills as SIGTERM): unwind, so that
    every ``finally`` runs and no half-built output is left."""


def _on_sigterm(signum, frame):
    raise Terminated(f"stopped by {signal.Signals(signum).name}")


#: seconds a signalled run has to unwind before the watcher ends the process
GRACE_S = 5.0


class _Watcher:
    """The thread that ends a signalled run stuck in a library call (module docstring)."""

    def __init__(self, prog: str, grace: float = GRACE_S):
        import os
        self.prog, self.grace = prog, grace
        self.done = threading.Event()
        self.r, self.w = os.pipe()
        os.set_blocking(self.w, False)
        self.old_fd = signal.set_wakeup_fd(self.w, warn_on_full_buffer=False)
        self.thread = threading.Thread(target=self._watch, name="ehd-signal-watcher", daemon=True)
        self.thread.start()

    def _watch(self):
        import os
        while True:
            try:
                data = os.read(self.r, 64)
            except OSError:
                return
            if not data or self.done.is_set():
                return
            sig = next((b for b in data if b in (signal.SIGINT, signal.SIGTERM)), None)
            if sig is None:
                continue
            if self.done.wait(self.grace):
                return
            self._end(sig)

    def _end(self, sig):
        import os
        from ehd_reduced._io import emergency_cleanup
        where = ""
        frame = sys._current_frames().get(threading.main_thread().ident)
        if frame is not None:
            code = frame.f_code
            where = f" (the main thread was in {code.co_name} at {code.co_filename}:{frame.f_lineno}, a library call)"
        removed = emergency_cleanup()
        kept = f"; removed its build directory {', '.join(map(str, removed))}" if removed else ""
        name = signal.Signals(sig).name
        try:
            print(f"{self.prog}: stopped by {name}: the run did not unwind within {self.grace:g} s{where}; "
                  f"ended it{kept}; nothing of this run was kept", file=sys.stderr, flush=True)
        finally:
            os._exit(128 + sig)

    def close(self):
        import os
        self.done.set()
        try:
            signal.set_wakeup_fd(self.old_fd)
        except (ValueError, OSError):
            pass
        try:
            os.write(self.w, b"\0")  # wake the thread so that it returns
        except OSError:
            pass
        self.thread.join(1.0)
        if not self.thread.is_alive():
            os.close(self.r)
            os.close(self.w)


def _world():
    from mpi4py import MPI

    return MPI.COMM_WORLD


def _message(exc: BaseException) -> str:
    """The one-line message of an exception: an OSError names its path (as the output would be
    named, not its build directory) and the reason."""
    if isinstance(exc, OSError):
        from ehd_reduced._io import describe_os_error
        return describe_os_error(exc)
    return str(exc)


def agreed(comm, fn, *args, code=1, catch=(ValueError, OSError, RunError), **kwargs):
    """``fn(*args, **kwargs)`` on every rank; if it raised ``catch`` on any rank,
    every rank raises RunError(message, code) (a RunError keeps its own code)."""
    comm = comm or _world()
    value, err = None, None
    try:
        value = fn(*args, **kwargs)
    except catch as exc:
        err = (exc.code if isinstance(exc, RunError) else code, _message(exc))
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
            msg = ("error", (exc.code if isinstance(exc, RunError) else code, _message(exc)))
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
    watcher = None
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _on_sigterm)
        watcher = _Watcher(prog)
    try:
        return _main(fn, prog, comm)
    finally:
        if watcher is not None:
            watcher.close()


def _main(fn, prog: str, comm=None) -> int:
    try:
        return int(fn() or 0)
    except RunError as exc:
        comm = comm or _world()
        if comm.rank == 0:
            print(f"error: {exc}", file=sys.stderr, flush=True)
        return exc.code
    except SystemExit:
        raise
    except OSError as exc:  # a write that failed (disk full, permissions), on this rank
        comm = comm or _world()
        where = f" (on rank {comm.rank} of {comm.size})" if comm.size > 1 else ""
        print(f"error: {prog}: {_message(exc)}{where}", file=sys.stderr, flush=True)
        if comm.size > 1:
            comm.Abort(1)
        return 1
    except (KeyboardInterrupt, Terminated) as exc:
        comm = comm or _world()
        code = 130 if isinstance(exc, KeyboardInterrupt) else 143
        why = str(exc) or ("stopped by SIGINT (Ctrl-C)" if isinstance(exc, KeyboardInterrupt) else "stopped")
        print(f"{prog}: {why}; nothing of this run was kept (its build directory was removed; an earlier "
              f"output is as it was)", file=sys.stderr, flush=True)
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
