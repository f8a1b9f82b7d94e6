"""Atomic output, for ehd_reduced and for geo and ehd3d.

Files: :func:`atomic_path` writes under a temporary name in the target's own
directory and renames into place, so an interrupted run never leaves a file
that looks complete; :func:`write_text`, :func:`write_json` and
:func:`save_figure` write text, JSON (ending in a newline, :func:`json_text`)
and PNG figures through it. :func:`jsonable` turns numpy values and NaN into
what JSON holds; :func:`git_commit` is the checkout's commit for the records.
:func:`read_points` is the one reader of a two-column CSV of points (a layer
profile, a device's target, slip or layer): header, numbers, finite values, x
strictly increasing, the value's sign, each failure named by file and line.

Directories: :class:`OutputDir` builds a whole output directory beside its
target and swaps it in only when it is complete, so the target is always
either the previous complete output or the new one:

* :func:`check_output_dir` runs before anything is computed: it refuses, with
  an :class:`OutputError` naming the path, a target that exists but is not a
  directory, a non-empty directory that this project did not make (it has no
  ``.ehd-output`` marker: ``--out .`` or ``--out scenes`` must never delete the
  user's files), an output of another of the project's tools (the marker names
  the tool that made it: ``ehd3d layer-check --out`` an hour-long ``ehd3d
  design`` output is refused, not replaced), a mount point (the finished output
  is swapped in by a rename, which a mount point refuses), a parent that cannot
  be made or written, and a name longer than the file system allows.
* :class:`OutputDir` takes an exclusive lock on the target (``flock`` on a
  lock file beside it) for the whole run, so a second run into the same
  directory is refused at once instead of mixing its files with the first's;
  builds into a hidden sibling directory with the marker; and on
  :meth:`OutputDir.commit` exchanges it with the target in one
  ``renameat2(RENAME_EXCHANGE)`` (two renames where that call is missing),
  then deletes the previous output, which it has just checked is one of ours.
  :meth:`OutputDir.abort` (a failed run) deletes only the sibling it made.
* Leftovers of a killed run (SIGKILL, a power cut: no ``finally`` ran): the
  next :class:`OutputDir` opened in the same parent directory, by any tool and
  for any target, deletes the build directories there whose marker names a
  target whose lock is free (so the run that made them is dead), and the free
  lock files. A SIGINT or SIGTERM unwinds the run, which removes its own.
"""
from __future__ import annotations

import ctypes
import errno
import fcntl
import hashlib
import json
import os
import math
import shutil
import subprocess
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np

#: Name of the file that marks a directory as an output of this project.
MARKER = ".ehd-output"


class OutputError(ValueError):
    """An output path that cannot be used; the message names the path and why."""


def read_points(path, where: str, *, value: str = "value", zero_ok: bool = False, min_points: int = 2,
                error=ValueError, check_header=None):
    """The header and points of a two-column CSV ``x,value``: ``(header, rows)`` with header the
    first line's two stripped names and rows a list of ``(line number, x, value)``, floats.
    Blank lines and lines starting with ``#`` are skipped. Checked, raising ``error`` with
    ``where`` (the file as the caller names it) and the line: the file can be read; it has a
    header of two names; every other line holds two numbers, finite; x increases strictly;
    ``value`` (its name in the messages) is > 0 (>= 0 with ``zero_ok``); at least
    ``min_points`` rows. ``check_header`` (the header's list of names -> anything; it raises on a
    wrong header) runs before the rows are read, and its value is returned in place of the header.
    The caller checks the header's names and units and the range of x."""
    try:
        lines = Path(path).read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise error(f"{where}: cannot read: {getattr(exc, 'strerror', None) or exc}") from None
    numbered = [(i + 1, ln) for i, ln in enumerate(lines) if ln.strip() and not ln.lstrip().startswith("#")]
    if not numbered:
        raise error(f"{where}: empty; expected a header of two columns and points")
    header = [c.strip() for c in numbered[0][1].split(",")]
    checked = header if check_header is None else check_header(header)
    if len(header) != 2 or not all(header):
        raise error(f"{where}: line {numbered[0][0]}: expected a header of two column names; got {numbered[0][1]!r}")
    rows = []
    for n, ln in numbered[1:]:
        cells = ln.split(",")
        try:
            if len(cells) != 2:
                raise ValueError
            a, b = float(cells[0]), float(cells[1])
        except ValueError:
            raise error(f"{where}: line {n}: expected two numbers {','.join(header)}; got {ln!r}") from None
        if not (math.isfinite(a) and math.isfinite(b)):
            raise error(f"{where}: line {n}: not finite: {ln!r}")
        if rows and a <= rows[-1][1]:
            raise error(f"{where}: line {n}: x must increase strictly; {cells[0].strip()} follows {rows[-1][1]!r}")
        if b < 0 or (b == 0 and not zero_ok):
            raise error(f"{where}: line {n}: {value} must be {'>= 0' if zero_ok else '> 0'}; got {ln!r}")
        rows.append((n, a, b))
    if len(rows) < min_points:
        raise error(f"{where}: needs at least {min_points} points; got {len(rows)}")
    return checked, rows


@contextmanager
def atomic_path(path):
    """Yield a temporary file name beside ``path``; on success it becomes ``path``
    (mode 0644), on error it is removed."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".ehd-tmp-", suffix=path.suffix or ".tmp")
    except OSError as exc:
        exc.filename = exc.filename or str(path)
        raise
    os.close(fd)
    try:
        yield tmp
        os.chmod(tmp, 0o644)  # mkstemp creates 0600; outputs are meant to be read by others
        os.replace(tmp, path)
    except OSError as exc:  # a write() that fails (a full disk) names no file: name the one being written
        if not exc.filename:
            exc.filename = str(path)
        raise
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def write_text(path, text: str) -> Path:
    with atomic_path(path) as tmp:
        Path(tmp).write_text(text, encoding="utf-8")
    return Path(path)


def json_text(obj, **dumps_kw) -> str:
    """``json.dumps(obj, **dumps_kw)`` with the newline that ends every JSON file of this project."""
    return json.dumps(obj, **dumps_kw) + "\n"


def write_json(path, obj, **dumps_kw) -> Path:
    """``obj`` as JSON (:func:`json_text`), written atomically."""
    return write_text(path, json_text(obj, **dumps_kw))


def jsonable(obj):
    """NaN and inf to None, numpy scalars and arrays to Python, dict keys to str, recursively."""
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, (np.floating, float)):
        v = float(obj)
        return v if math.isfinite(v) else None
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj


def git_commit() -> str | None:
    """The commit this code is checked out at (``git rev-parse HEAD`` in its own directory), or
    None outside a git checkout (an installed package) or without git."""
    try:
        out = subprocess.run(["git", "-C", str(Path(__file__).resolve().parent), "rev-parse", "HEAD"],
                             capture_output=True, text=True, timeout=10)
    except (OSError, ValueError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() or None


def save_figure(fig, path, dpi: int = 120) -> Path:
    """A matplotlib Figure saved as PNG, atomically."""
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=dpi)
    return Path(path)


# ------------------------------------------------------------ output directories
def is_output_dir(path) -> bool:
    """True if ``path`` is a directory that this project made (it holds the marker)."""
    return (Path(path) / MARKER).is_file()


def _why(exc: OSError) -> str:
    return exc.strerror or str(exc)


def output_tool(path) -> str | None:
    """The tool that made the output directory ``path`` (from its marker), or None if the
    marker is missing or names no tool."""
    try:
        stamp = json.loads((Path(path) / MARKER).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return stamp.get("tool") if isinstance(stamp, dict) else None


def _describe(p: Path, entries) -> str:
    shown = sorted(e for e in entries if e != MARKER)
    more = f", ... ({len(shown)} entries)" if len(shown) > 6 else ""
    return ", ".join(shown[:6]) + more


def check_output_dir(path, what: str = "--out", tool: str | None = None) -> Path:
    """The absolute target directory, or an OutputError saying why it cannot be used.

    Nothing is created or changed. ``what`` names the option in messages; ``tool`` (e.g.
    ``"ehd3d run"``), if given, is the tool that will write it: an earlier output of another
    tool is refused."""
    raw = str(path)
    if not raw.strip():
        raise OutputError(f"{what}: empty path")
    p = Path(os.path.realpath(os.path.expanduser(raw)))  # a symbolic link: its directory is the target
    if p == Path(p.anchor):
        raise OutputError(f"{what} {raw}: the root directory cannot be an output directory")
    try:
        limit = os.pathconf(_existing_parent(p), "PC_NAME_MAX")
    except OSError:
        limit = 255
    for part in p.parts[1:]:
        if len(os.fsencode(part)) > limit:
            raise OutputError(f"{what} {raw}: the name {part[:40]!r}... has {len(os.fsencode(part))} bytes; "
                              f"this file system allows at most {limit}")
    if p.exists() or p.is_symlink():
        if not p.is_dir():
            raise OutputError(f"{what} {raw}: exists and is not a directory")
        try:
            entries = [e for e in os.listdir(p)]
        except OSError as exc:
            raise OutputError(f"{what} {raw}: cannot read the directory: {_why(exc)}") from None
        if entries and MARKER not in entries:
            raise OutputError(f"{what} {raw}: the directory exists, is not empty and was not made by this "
                              f"project (no {MARKER} in it); its files would be replaced: choose a new or "
                              f"empty directory")
        if tool is not None and entries and MARKER in entries:
            made_by = output_tool(p)
            if made_by != tool:
                by = f"the output of `{made_by}`" if made_by else "an output of this project whose tool is not recorded"
                raise OutputError(f"{what} {raw}: the directory holds {by} ({_describe(p, entries)}), not of "
                                  f"`{tool}`; it would be replaced: choose another directory")
        if os.path.ismount(p):
            raise OutputError(f"{what} {raw}: is a mount point; a finished output is swapped in by renaming "
                              f"a directory built beside it, which a mount point refuses: give a directory "
                              f"inside it, e.g. {p / 'results'}")
    parent = _existing_parent(p.parent)
    if not parent.is_dir():
        raise OutputError(f"{what} {raw}: {parent} is not a directory")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise OutputError(f"{what} {raw}: no permission to write in {parent}")
    return p


def _existing_parent(p: Path) -> Path:
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


def _exchange(a: Path, b: Path) -> bool:
    """Swap two paths atomically (Linux renameat2); False if the call is unavailable."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        fn = libc.renameat2
    except (OSError, AttributeError):
        return False
    AT_FDCWD, RENAME_EXCHANGE = -100, 2
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    if fn(AT_FDCWD, os.fsencode(a), AT_FDCWD, os.fsencode(b), RENAME_EXCHANGE) == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.ENOSYS, errno.EINVAL, errno.EOPNOTSUPP):
        return False
    raise OSError(err, os.strerror(err), str(b))


def build_target(build) -> Path | None:
    """The output directory that the build directory ``build`` will become (its marker), or None
    if it holds no readable marker."""
    try:
        return Path(json.loads((Path(build) / MARKER).read_text(encoding="utf-8"))["target"])
    except (OSError, ValueError, KeyError, TypeError):
        return None


def describe_os_error(exc: OSError) -> str:
    """One line for an OSError met while writing: the path (a file in a build directory
    named by where it would have gone: ``DIR/gap.png``, not ``.ehd-new-x/gap.png``) and the
    reason, e.g. ``results/run/gap.png: No space left on device (nothing of this run was
    kept; results/run is as it was)``."""
    name = exc.filename
    reason = exc.strerror or str(exc) or type(exc).__name__
    if not name:
        return reason
    path = Path(os.fsdecode(name))
    for i, part in enumerate(path.parts):
        if part.startswith(".ehd-new-") or part.startswith(".ehd-tmp-"):
            build = Path(*path.parts[:i + 1])
            target = build_target(build)
            if target is None:
                if part.startswith(".ehd-tmp-"):  # a file written atomically beside its final name
                    stem = Path(*path.parts[:i])
                    return f"{stem}: {reason} (while writing a file there; nothing half-written was left)"
                continue
            rest = list(path.parts[i + 1:])
            cut = next((k for k, q in enumerate(rest) if q.startswith(".ehd-tmp-")), None)
            shown = target.joinpath(*rest[:cut])  # a file written under a temporary name: its directory
            return f"{shown}: {reason} (nothing of this run was kept; {target} is as it was)"
    return f"{path}: {reason}"


#: the OutputDirs open in this process (for :func:`emergency_cleanup`)
_OPEN: set = set()


def emergency_cleanup() -> list:
    """Delete the build directories and lock files of every OutputDir open in this process,
    from any thread, without waiting for the run to unwind: for a process that must end now
    (a signal that arrived while the main thread is inside a long library call). Returns the
    build directories removed."""
    removed = []
    for od in list(_OPEN):
        if od.tmp is not None:
            shutil.rmtree(od.tmp, ignore_errors=True)
            removed.append(od.tmp)
        if od._lock_fd is not None:
            try:
                os.unlink(od._lock_path)
            except OSError:
                pass
    return removed


#: how long a run waits for a target's lock before it says another run holds it (a cleanup
#: of leftovers by another run holds a free lock for a moment)
LOCK_WAIT_S = 2.0


def lock_path(target: Path) -> Path:
    """The lock file of output directory ``target`` (beside it)."""
    target = Path(target)
    return target.parent / f".ehd-lock-{hashlib.sha1(os.fsencode(target.name)).hexdigest()[:16]}"


def _try_lock(fd, wait_s: float = 0.0) -> bool:
    """An exclusive flock on ``fd``, retried for ``wait_s`` seconds; whether it was taken."""
    deadline = time.monotonic() + wait_s
    while True:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            return True
        except BlockingIOError:
            if time.monotonic() >= deadline:
                return False
            time.sleep(0.05)


def remove_stale(parent, held=()) -> list:
    """Delete, in directory ``parent``, what killed runs left there: build directories
    (``.ehd-new-*`` holding this project's marker) whose target's lock is free, so the run
    that made them is dead, and the free lock files (``.ehd-lock-*``). A directory or lock
    that a live run holds is left alone, as is anything without the marker (not ours).
    ``held``: lock files this process holds (an OutputDir's own: build directories for its
    target are a killed earlier run's, since no other run can hold that lock). Returns the
    paths removed."""
    parent = Path(parent)
    removed = []
    try:
        names = os.listdir(parent)
    except OSError:
        return removed
    for name in sorted(names):
        p = parent / name
        if name.startswith(".ehd-new-"):
            try:
                stamp = json.loads((p / MARKER).read_text(encoding="utf-8"))
                target = Path(stamp["target"])
            except (OSError, ValueError, KeyError, TypeError):
                continue  # no marker (not ours, or a run that is just making it): left alone
            if target.parent != parent:
                continue
            if lock_path(target) in held:
                shutil.rmtree(p, ignore_errors=True)
                removed.append(p)
            elif _with_free_lock(lock_path(target), lambda: shutil.rmtree(p, ignore_errors=True)):
                removed.append(p)
        elif name.startswith(".ehd-lock-") and p not in held:
            if _with_free_lock(p, None):
                removed.append(p)
    return removed


def _with_free_lock(path: Path, action) -> bool:
    """If the lock file ``path`` is free (or missing): run ``action`` holding it, then delete
    the lock file; True. False if a live run holds it."""
    try:
        fd = os.open(path, os.O_RDWR)
    except FileNotFoundError:
        if action is not None:
            action()
        return True
    except OSError:
        return False
    try:
        if not _try_lock(fd):
            return False
        try:
            if os.stat(path).st_ino != os.fstat(fd).st_ino:
                return False  # replaced meanwhile: somebody else's now
        except FileNotFoundError:
            pass
        if action is not None:
            action()
        try:
            os.unlink(path)
        except OSError:
            pass
        return True
    finally:
        os.close(fd)


class OutputDir:
    """One run's output directory, built beside ``target`` and swapped in whole.

    ``with OutputDir(target, tool="ehd3d run") as out:`` yields the object;
    write into ``out.tmp``; call ``out.commit()`` to swap it in. Leaving the
    block without a commit (an exception, or a failed run that chose not to
    commit) deletes the temporary directory and leaves the target as it was.

    ``keep``: names of entries of the previous target that another tool writes
    there (``ehd3d validate`` keeps ``design``, the output of ``ehd3d
    design-report`` inside validation/); at the commit each is copied into the
    new directory unless the new one has it, so the swap never deletes them
    (copied, not moved: an interruption leaves either the old target or the
    new one, each with them).
    """

    def __init__(self, target, tool: str, what: str = "--out", keep: tuple = ()):
        self.target = check_output_dir(target, what, tool)
        self.tool, self.what = tool, what
        self.keep = tuple(keep)
        self.tmp: Path | None = None
        self._lock_fd = None
        self._lock_path = lock_path(self.target)
        self.committed = False

    # -- lock
    def _lock(self):
        parent = self.target.parent
        try:
            parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise OutputError(f"{self.what} {self.target}: cannot make {parent}: {_why(exc)}") from None
        while True:
            try:
                fd = os.open(self._lock_path, os.O_RDWR | os.O_CREAT, 0o644)
            except OSError as exc:
                raise OutputError(f"{self.what} {self.target}: cannot make a lock file in {parent}: "
                                  f"{_why(exc)}") from None
            if not _try_lock(fd, LOCK_WAIT_S):
                os.close(fd)
                raise OutputError(f"{self.what} {self.target}: another run is writing this directory now "
                                  f"(it holds {self._lock_path}); wait for it or choose another directory") from None
            # the holder before us may have unlinked the file after we opened it
            try:
                same = os.stat(self._lock_path).st_ino == os.fstat(fd).st_ino
            except FileNotFoundError:
                same = False
            if same:
                self._lock_fd = fd
                return
            os.close(fd)

    def _unlock(self):
        if self._lock_fd is not None:
            try:
                os.unlink(self._lock_path)
            except OSError:
                pass
            os.close(self._lock_fd)
            self._lock_fd = None

    # -- life cycle
    def __enter__(self) -> "OutputDir":
        self._lock()
        try:
            check_output_dir(self.target, self.what, self.tool)  # again, under the lock
            remove_stale(self.target.parent, held=(self._lock_path,))
            self.tmp = Path(tempfile.mkdtemp(prefix=".ehd-new-", dir=self.target.parent))
            self.tmp.chmod(0o755)
            stamp = dict(tool=self.tool, target=str(self.target), pid=os.getpid(),
                         started=time.strftime("%Y-%m-%dT%H:%M:%S%z"))
            _OPEN.add(self)
            (self.tmp / MARKER).write_text(json_text(stamp), encoding="utf-8")
        except OSError as exc:
            self.abort()
            self._unlock()
            _OPEN.discard(self)
            raise OutputError(f"{self.what} {self.target}: cannot make a directory beside it: {_why(exc)}") from None
        except BaseException:
            self.abort()
            self._unlock()
            _OPEN.discard(self)
            raise
        return self

    def commit(self) -> Path:
        """Swap the complete new directory in; the previous output (ours) is deleted."""
        if self.committed:
            return self.target
        t, new = self.target, self.tmp
        if t.exists() or t.is_symlink():
            check_output_dir(t, self.what, self.tool)  # still ours or empty: nobody put files there meanwhile
            for name in self.keep:
                src = t / name
                if (src.exists() or src.is_symlink()) and not (new / name).exists():
                    if src.is_dir() and not src.is_symlink():
                        shutil.copytree(src, new / name, symlinks=True)
                    else:
                        shutil.copy2(src, new / name, follow_symlinks=False)
            if _exchange(new, t):
                shutil.rmtree(new, ignore_errors=True)  # now the previous output
            else:
                old = Path(tempfile.mkdtemp(prefix=".ehd-old-", dir=t.parent))
                os.rename(t, old / "previous")
                os.rename(new, t)
                shutil.rmtree(old, ignore_errors=True)
        else:
            os.rename(new, t)
        self.tmp = None
        self.committed = True
        return t

    def abort(self):
        """Delete the temporary directory (only it); the target stays as it was."""
        if self.tmp is not None:
            shutil.rmtree(self.tmp, ignore_errors=True)
            self.tmp = None

    def __exit__(self, exc_type, exc, tb):
        try:
            if not self.committed:
                self.abort()
        finally:
            self._unlock()
            _OPEN.discard(self)
        return False
