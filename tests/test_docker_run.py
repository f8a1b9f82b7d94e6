"""docker/run seen from the host: host paths in and out, refused paths, killing a
run, exit status and streams, concurrent runs.

These tests call docker/run as a subprocess, so they run on the host (marker
``host``; `make test` runs them in its host step and deselects them inside the
environment). Most need the chroot backend (root and the root filesystem that
`make env` provisions) and are skipped on other backends, e.g. inside the
Docker image, where docker/run runs commands natively.
"""

import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import uuid
from pathlib import Path

import pytest

pytestmark = pytest.mark.host

ROOT = Path(__file__).resolve().parents[1]
RUN = str(ROOT / "docker" / "run")


def _backend():
    """('chroot', ROOTFS), ('docker', IMAGE) or ('native', '-'); None if unknown."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        out = subprocess.run([str(ROOT / "docker" / "provision"), "--print"],
                             capture_output=True, text=True, timeout=900)
    except (OSError, subprocess.TimeoutExpired):
        return None
    return tuple(out.stdout.split()) if out.returncode == 0 else None


BACKEND = _backend()
chroot_only = pytest.mark.skipif(
    BACKEND is None or BACKEND[0] != "chroot" or os.geteuid() != 0,
    reason=f"needs root and docker/run's chroot backend (here: {BACKEND})")


def run(*args, **kw):
    kw.setdefault("capture_output", True)
    kw.setdefault("text", True)
    kw.setdefault("timeout", 120)
    return subprocess.run([RUN, *args], **kw)


@pytest.fixture
def host_dir():
    """A fresh directory in the host's /tmp, outside the checkout."""
    d = Path(tempfile.mkdtemp(prefix="ehd-test-run-", dir="/tmp"))
    yield d
    shutil.rmtree(d)


def test_exit_status_and_streams_pass_through():
    assert run("sh", "-c", "exit 7").returncode == 7
    r = run("sh", "-c", "cat; echo to-stderr >&2; exit 3", input="from-stdin\n")
    assert (r.returncode, r.stdout, r.stderr) == (3, "from-stdin\n", "to-stderr\n")


COPY = "import sys; open(sys.argv[2].split('=', 1)[1], 'w').write(open(sys.argv[1]).read().upper())"


@chroot_only
def test_input_and_output_outside_the_checkout_are_the_hosts(host_dir):
    src = host_dir / "scene.toml"
    src.write_text("case = 'fig3b'\n")
    r = run("python3", "-c", COPY, str(src), f"--out={host_dir / 'out.txt'}")
    assert r.returncode == 0, r.stderr
    assert (host_dir / "out.txt").read_text() == "CASE = 'FIG3B'\n"
    # Relative paths from a working directory outside the checkout.
    r = run("python3", "-c", COPY, "scene.toml", "--out=rel.txt", cwd=host_dir)
    assert r.returncode == 0, r.stderr
    assert (host_dir / "rel.txt").read_text() == "CASE = 'FIG3B'\n"
    # The home directory of the host's user (root here).
    home = Path(tempfile.mkdtemp(prefix=".ehd-test-run-", dir=Path.home()))
    try:
        r = run("sh", "-c", 'cp "$0" "$1"', str(src), str(home / "copy.toml"))
        assert r.returncode == 0, r.stderr
        assert (home / "copy.toml").read_text() == src.read_text()
    finally:
        shutil.rmtree(home)


@chroot_only
@pytest.mark.parametrize("form", ["separate", "equals"])
def test_system_path_is_refused_before_the_command_runs(form):
    rootfs = Path(BACKEND[1])
    name = f"ehd-test-refused-{uuid.uuid4().hex[:8]}"
    path = f"/var/{name}" if form == "separate" else f"/etc/{name}"
    arg = path if form == "separate" else f"--out={path}"
    r = run("sh", "-c", 'echo ran; mkdir -p "${1#--out=}"', "sh", arg)
    assert r.returncode != 0
    assert "ran" not in r.stdout
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and path in lines[0] and "run: error:" in lines[0], r.stderr
    assert not (rootfs / path.lstrip("/")).exists()


@chroot_only
def test_the_environments_own_paths_are_not_refused():
    r = run("/usr/bin/python3", "-c", "import sys; print(sys.argv[1])", "/usr/lib/python3/dist-packages")
    assert (r.returncode, r.stdout) == (0, "/usr/lib/python3/dist-packages\n"), r.stderr


def _pids_with(marker):
    """Host pids of the processes whose command line contains marker."""
    pids = []
    for entry in os.scandir("/proc"):
        if entry.name.isdigit():
            try:
                with open(f"/proc/{entry.name}/cmdline", "rb") as f:
                    if marker.encode() in f.read():
                        pids.append(int(entry.name))
            except OSError:
                pass
    return pids


def _session_dirs(dirs):
    """Open MPI session directories (prterun.*, ompi.*) in dirs."""
    found = set()
    for d in dirs:
        try:
            found |= {str(p) for p in Path(d).iterdir() if p.name.startswith(("prterun.", "ompi."))}
        except OSError:
            pass
    return found


def _start_mpi_sleep(marker, **kw):
    """docker/run mpirun -n 2 python3 sleeping; returns once both ranks run."""
    proc = subprocess.Popen(
        [RUN, "mpirun", "-n", "2", "python3", "-c", "import sys, time; time.sleep(600)", marker],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, **kw)
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        ranks = [p for p in _pids_with(marker) if _is_rank(p)]
        if len(ranks) == 2:
            return proc
        time.sleep(0.1)
    raise AssertionError("the two ranks did not start within 30 s")


def _is_rank(pid):
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            return f.read().startswith(b"python3\0")
    except OSError:
        return False


def _gone_within(marker, seconds):
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        if not _pids_with(marker):
            return []
        time.sleep(0.1)
    return _pids_with(marker)


def _kill_leftovers(marker):
    for pid in _pids_with(marker):
        try:
            os.kill(pid, signal.SIGKILL)
        except OSError:
            pass


def _tty_kwargs():
    """Popen arguments that give the child a terminal of its own (stdin,
    controlling tty), as a shell in a terminal would; returns (kw, master)."""
    import pty
    import termios
    import fcntl
    master, slave = pty.openpty()

    def ctty():
        os.setsid()
        fcntl.ioctl(0, termios.TIOCSCTTY, 0)

    return {"stdin": slave, "preexec_fn": ctty}, master, slave


KILLS = {
    "SIGKILL of the process group": lambda p: os.killpg(p.pid, signal.SIGKILL),
    "SIGKILL of docker/run": lambda p: os.kill(p.pid, signal.SIGKILL),
    "SIGTERM of docker/run": lambda p: os.kill(p.pid, signal.SIGTERM),
    "Ctrl-C in its terminal": None,
}


@chroot_only
@pytest.mark.parametrize("how", list(KILLS))
def test_killing_a_run_leaves_no_process_and_no_session_directory(how):
    marker = f"ehd-test-kill-{uuid.uuid4().hex}"
    tmps = ["/tmp", str(Path(BACKEND[1]) / "tmp")]
    before = _session_dirs(tmps)
    master = slave = None
    try:
        if how == "Ctrl-C in its terminal":
            kw, master, slave = _tty_kwargs()
            proc = _start_mpi_sleep(marker, **kw)
            os.write(master, b"\x03")
        else:
            proc = _start_mpi_sleep(marker, start_new_session=True)
            KILLS[how](proc)
        left = _gone_within(marker, 5)
        assert not left, f"after {how}, still running: {left}"
        proc.wait(timeout=10)
        new = _session_dirs(tmps) - before
        assert not new, f"after {how}, new Open MPI session directories: {sorted(new)}"
    finally:
        _kill_leftovers(marker)
        for fd in (master, slave):
            if fd is not None:
                os.close(fd)


@chroot_only
def test_concurrent_runs_have_their_own_tmp_and_processes():
    # Each run writes its name to $TMPDIR/who and counts the "sleep 3" it
    # sees while both sleep; an overlap of about two seconds.
    script = ('echo "$0" > "$TMPDIR/who"; sleep 3 & sleep 1; '
              'ps -e -o args= | grep -c "^sleep 3$"; wait; cat "$TMPDIR/who"')
    procs = [subprocess.Popen([RUN, "sh", "-c", script, name], stdout=subprocess.PIPE, text=True)
             for name in ("first", "second")]
    outs = [p.communicate(timeout=60)[0].split() for p in procs]
    assert [p.returncode for p in procs] == [0, 0]
    assert outs == [["1", "first"], ["1", "second"]]
