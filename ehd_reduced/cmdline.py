"""What the project's command lines (``python -m ehd_reduced``, ``python -m geo``,
``python -m ehd3d``) share: exit codes, one-line errors, an argument parser that
keeps to them, and progress lines for long work. Standard library only.

Exit codes
----------
``EXIT_OK`` (0)
    Success.
``EXIT_FAILED`` (1)
    It ran and failed: a solver that does not converge, a channel that closes,
    out of memory, a disk that fills or a file that
    cannot be written while writing, a missing optional dependency (matplotlib
    for the figures: the request is valid, this installation cannot run it).
``EXIT_REFUSED`` (2)
    The request was refused before anything ran: a bad argument, option, value
    or combination of options, a target that no layer can make (an option that does not apply to the others is
    refused, never ignored), a request above the memory limit, an input file
    that cannot be read, an output file or directory that cannot be written.
``128 + N``
    Killed by signal N: 130 for Ctrl-C (SIGINT), 143 for SIGTERM, 141 when
    stdout is closed early (``| head``: SIGPIPE; nothing is printed then).

Every refusal and failure prints exactly one line on stderr, ``error: ...``
(after any progress lines of the run), and no traceback: a refusal names the option or parameter, the value given and
the allowed range or choices (argparse's usage block is not printed; the line
may end with ``(see PROG --help)``), a failure says where and why. A traceback
is left only for an unexpected exception (a bug), which Python exits with 1.

In the library, input validation raises :class:`ValueError` (2), and so does
a target that no layer can make, :class:`~ehd_reduced.errors.InfeasibleTargetError`
(2: the request is refused before any output is written, with where and why);
the errors of a run that fails, :class:`ehd_reduced.errors.ConvergenceError`
and :class:`~ehd_reduced.errors.ChannelClosedError`, and :class:`OSError` while
writing, are 1; :class:`~ehd_reduced.errors.MemoryLimitError` (refused before
anything is allocated) is 2. :func:`outcome` is that map; a command line raises
:class:`Refused` or :class:`Failed` for its own checks, or any exception with an
integer attribute ``exit_code``.

Progress: work that may take more than a few seconds prints short lines on
stderr (:class:`Progress`), never on stdout, which holds the results (``--json``).

Use::

    parser = cmdline.ArgumentParser(prog="python -m geo")   # sub-parsers inherit it
    args = parser.parse_args(argv)                          # exits 2 with one line
    return cmdline.run(handler, args)                       # 0, 1, 2 or 130
"""
from __future__ import annotations

import argparse
import re
import signal
import sys
import threading
import time

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_REFUSED = 2
EXIT_INTERRUPTED = 128 + signal.SIGINT  # 130
EXIT_BROKEN_PIPE = 128 + signal.SIGPIPE  # 141

__all__ = ["EXIT_OK", "EXIT_FAILED", "EXIT_REFUSED", "EXIT_INTERRUPTED", "EXIT_BROKEN_PIPE", "Refused", "Failed",
           "ArgumentParser", "NEGATIVE_NUMBER", "error", "int_in", "one_line", "outcome", "run", "Progress"]


class Refused(Exception):
    """The request is refused before anything ran (exit 2); the message names the option,
    the value and what is allowed."""
    exit_code = EXIT_REFUSED


class Failed(Exception):
    """The request ran and failed (exit 1); the message says where and why."""
    exit_code = EXIT_FAILED


def int_in(lo: int, hi: int):
    """An argparse ``type=`` for a whole number in [lo, hi] (its refusal names the range)."""
    def parse(text):
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be a whole number in [{lo}, {hi}]; got {text!r}") from None
        if not lo <= v <= hi:
            raise argparse.ArgumentTypeError(f"must lie in [{lo}, {hi}]; got {v}")
        return v
    parse.__name__ = f"int in [{lo}, {hi}]"
    return parse


def one_line(message) -> str:
    """The message with every run of white space (newlines too) squeezed to one space."""
    return " ".join(str(message).split())


def error(message) -> None:
    """Print ``error:``, a space and the message squeezed onto one line, on stderr."""
    print("error: " + one_line(message), file=sys.stderr, flush=True)


def _os_line(exc: OSError) -> str:
    from ._io import describe_os_error  # names a file in a build directory as the output would be named
    return describe_os_error(exc)


def outcome(exc: BaseException):
    """(exit code, one line) for an exception a command line reports, or None for one it
    does not know (a bug: let it raise, with its traceback). The map of the module docstring."""
    from .errors import ChannelClosedError, ConvergenceError, InfeasibleTargetError, MemoryLimitError
    code = getattr(exc, "exit_code", None)
    if isinstance(code, int) and not isinstance(code, bool):
        return code, one_line(exc)
    if isinstance(exc, KeyboardInterrupt):
        return EXIT_INTERRUPTED, "interrupted (Ctrl-C)"
    if isinstance(exc, (argparse.ArgumentError, argparse.ArgumentTypeError, MemoryLimitError, InfeasibleTargetError)):
        return EXIT_REFUSED, one_line(exc)
    if isinstance(exc, (ChannelClosedError, ConvergenceError)):
        return EXIT_FAILED, one_line(exc)
    if isinstance(exc, ValueError):
        return EXIT_REFUSED, one_line(exc)
    if isinstance(exc, OSError):
        return EXIT_FAILED, one_line(_os_line(exc))
    if isinstance(exc, MemoryError):
        return EXIT_FAILED, one_line(f"out of memory ({exc or 'MemoryError'})")
    return None


def run(handler, *args, **kwargs) -> int:
    """``handler(*args, **kwargs)`` as a command: its return value (None is 0) or, for an
    exception :func:`outcome` knows, its one line on stderr and its exit code. stdout closed
    early (BrokenPipeError) is 141, quietly."""
    try:
        rc = handler(*args, **kwargs)
        return EXIT_OK if rc is None else int(rc)
    except BrokenPipeError:  # `| head`: stop quietly, as a tool killed by SIGPIPE would
        _silence_stdout()
        return EXIT_BROKEN_PIPE
    except BaseException as exc:
        if isinstance(exc, SystemExit):
            raise
        got = outcome(exc)
        if got is None:
            raise
        error(got[1])
        return got[0]


def _silence_stdout():
    import os
    try:
        sys.stdout = open(os.devnull, "w")
    except OSError:
        pass


# What float() reads as a negative number: -1, -1.5, -.5, -1., -1e9, -1E-3, -1_000, -inf,
# -infinity, -nan. argparse's own matcher knows only -1 and -1.5, and takes the others for
# options ("--p0-bar -1e9": expected one argument).
_DIGITS = r"\d(?:_?\d)*"
NEGATIVE_NUMBER = re.compile(
    rf"^-(?:(?:(?:{_DIGITS})?\.{_DIGITS}|{_DIGITS}\.?)(?:[eE][-+]?{_DIGITS})?|inf|infinity|nan)$", re.IGNORECASE)


class ArgumentParser(argparse.ArgumentParser):
    """argparse.ArgumentParser that keeps to the convention: a bad argument is one line
    ``error: argument --opt: ... (see PROG --help)`` on stderr and exit 2 (no usage block);
    a negative number in any float spelling is an option's value (``--p0-bar -1e9``,
    ``--x -.5``, ``--lo -inf``). Sub-parsers are of the same class (``add_subparsers``
    makes ``type(self)``). ``--help`` is argparse's own (stdout, exit 0)."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = NEGATIVE_NUMBER

    def error(self, message):
        hint = f" (see {self.prog} --help)" if self.add_help else ""
        self.exit(EXIT_REFUSED, "error: " + one_line(message) + hint + "\n")

    def refuse(self, message):
        """Refuse a combination argparse cannot check (exit 2, one line); does not return."""
        self.error(message)


class Progress:
    """Progress lines on stderr for work that may take more than a few seconds.

    ``with Progress("predict: 3D layer 40 x 2 x 14 cells", after=0) as pr: ...`` prints
    ``what ...`` (or ``what: start ...``) after ``after`` seconds (0: at once), then
    ``what ... 10 s`` every ``every`` seconds while the block runs, and when it ends, if
    anything was printed, ``what: done in 12.3 s`` or ``what: `` + the text given to
    ``pr.done(text)``. A block that ends within ``after`` seconds prints nothing.
    ``pr.note(text)`` prints ``what: text`` at once.
    Lines go to ``stream`` (default: sys.stderr at the time of printing), never to stdout.
    """

    def __init__(self, what: str, *, after: float = 5.0, every: float = 10.0, start: str | None = None,
                 stream=None):
        self.what, self.after, self.every, self._stream = what, float(after), float(every), stream
        self.start = start
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._thread = None
        self._final = None
        self.printed = 0
        self.t0 = None

    @property
    def elapsed(self) -> float:
        return time.perf_counter() - self.t0

    def _print(self, text):
        with self._lock:
            stream = self._stream if self._stream is not None else sys.stderr
            try:
                print(one_line(text), file=stream, flush=True)
            except (OSError, ValueError):  # stderr closed: progress is not worth failing for
                return
            self.printed += 1

    def note(self, text: str) -> None:
        self._print(f"{self.what}: {text}")

    def done(self, text: str) -> None:
        """The line printed when the block ends (instead of ``done in ... s``)."""
        self._final = text

    def _beat(self):
        if self._stop.wait(self.after):
            return
        self._print(f"{self.what}: {self.start} ..." if self.start else f"{self.what} ...")
        while not self._stop.wait(self.every):
            self._print(f"{self.what} ... {self.elapsed:.0f} s")

    def __enter__(self):
        self.t0 = time.perf_counter()
        self._thread = threading.Thread(target=self._beat, name="progress", daemon=True)
        self._thread.start()
        return self

    def __exit__(self, exc_type, exc, tb):
        self._stop.set()
        self._thread.join()
        if exc_type is None and self.printed:
            self.note(self._final if self._final is not None else f"done in {self.elapsed:.1f} s")
        return False
