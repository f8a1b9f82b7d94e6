"""The command lines' convention (ehd_reduced.cmdline) and ehd_reduced.cli's use of it: exit 0 / 1 / 2 / 130,
one line ``error: ...`` on stderr, negative numbers as values, options that do not apply refused, progress on
stderr; and the message of a target gap no layer can make (a step)."""
from __future__ import annotations

import argparse
import errno
import io
import json
import math
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from ehd_reduced import cli

ROOT = Path(__file__).resolve().parents[1]
SOLVE = ("solve", "--phi0", "1e-5", "--p0-bar", "1", "--n", "11")


def run_cli(*args):
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    return subprocess.run([sys.executable, "-m", "ehd_reduced", *args], capture_output=True, text=True, env=env,
                          timeout=120)


def one_error_line(err: str) -> str:
    assert err.startswith("error: ") and err.count("\n") == 1, repr(err)
    assert "usage:" not in err and "Traceback" not in err
    return err


# ------------------------------------------------------------ the module
def test_the_exit_codes():
    from ehd_reduced import cmdline
    assert (cmdline.EXIT_OK, cmdline.EXIT_FAILED, cmdline.EXIT_REFUSED, cmdline.EXIT_INTERRUPTED) == (0, 1, 2, 130)
    for word in ("EXIT_OK", "EXIT_FAILED", "EXIT_REFUSED", "128 + N", "one line"):
        assert word in cmdline.__doc__


def _parser():
    from ehd_reduced import cmdline
    p = cmdline.ArgumentParser(prog="prog")
    sub = p.add_subparsers(dest="command", required=True)
    s = sub.add_parser("run")
    s.add_argument("--p0", type=float, required=True)
    s.add_argument("-o", "--output")
    p.add_argument("--top", type=float, default=0.0)
    return p, s


@pytest.mark.parametrize("text", ["-1", "-1.5", "-1e9", "-1E-3", "-.5", "-1.", "-1e+9", "-1_000", "-inf", "-Infinity"])
def test_negative_numbers_in_any_float_spelling_are_values_in_sub_parsers_too(text):
    # argparse's own matcher knows -1 and -1.5 only: "--p0 -1e9" was "expected one argument"
    p, s = _parser()
    assert type(s) is type(p)
    assert p.parse_args(["run", "--p0", text]).p0 == float(text)
    assert p.parse_args(["--top", text, "run", "--p0", "1"]).top == float(text)
    assert p.parse_args(["run", "--p0", "1", "-o", "-"]).output == "-"  # options are still options


def test_a_parser_error_is_one_line_and_exit_2(capsys):
    p, _ = _parser()
    for argv, words in ((["run"], "--p0"), (["run", "--p0", "x"], "invalid float value: 'x'"), (["walk"], "'walk'"),
                        (["run", "--p0", "1", "--nope"], "--nope")):
        with pytest.raises(SystemExit) as e:
            p.parse_args(argv)
        assert e.value.code == 2
        err = one_error_line(capsys.readouterr().err)
        assert words in err and err.rstrip().endswith("--help)"), err


def test_help_is_argparse_own(capsys):
    p, _ = _parser()
    with pytest.raises(SystemExit) as e:
        p.parse_args(["run", "--help"])
    assert e.value.code == 0
    out = capsys.readouterr()
    assert out.out.startswith("usage: prog run") and out.err == ""


def test_error_is_one_line_on_stderr(capsys):
    from ehd_reduced import cmdline
    cmdline.error("a\n  multi-line\tmessage ")
    assert capsys.readouterr() == ("", "error: a multi-line message\n")


def _outcomes():
    from ehd_reduced import cmdline
    from ehd_reduced.errors import ChannelClosedError, ConvergenceError, InfeasibleTargetError, MemoryLimitError
    return [(ValueError("kappa must be in (0, 1]"), 2), (cmdline.Refused("--x: no"), 2),
            (MemoryLimitError("solve", 1e12, 1e9), 2), (argparse.ArgumentTypeError("must be > 0"), 2),
            (ConvergenceError("Newton stalled at x = 1"), 1), (ChannelClosedError(5.0), 1),
            (InfeasibleTargetError("needs suction", 1.0), 2), (cmdline.Failed("cannot write f"), 1),
            (OSError(errno.ENOSPC, "No space left on device", "out.json"), 1), (MemoryError(), 1),
            (KeyboardInterrupt(), 130)]


def test_outcome_maps_the_library_errors_to_the_exit_codes():
    from ehd_reduced import cmdline
    for exc, code in _outcomes():
        got = cmdline.outcome(exc)
        assert got is not None and got[0] == code, (exc, got)
        assert "\n" not in got[1]
    assert cmdline.outcome(OSError(errno.ENOSPC, "No space left on device", "out.json"))[1] == \
        "out.json: No space left on device"
    assert cmdline.outcome(TypeError("a bug")) is None  # a bug keeps its traceback


def test_run_prints_one_line_and_returns_the_code(capsys):
    from ehd_reduced import cmdline

    def raiser(exc):
        raise exc
    for exc, code in _outcomes():
        assert cmdline.run(raiser, exc) == code
        one_error_line(capsys.readouterr().err)
    assert cmdline.run(lambda: None) == 0 and cmdline.run(lambda: 3) == 3
    with pytest.raises(TypeError):
        cmdline.run(raiser, TypeError("a bug"))
    stdout = sys.stdout
    try:
        assert cmdline.run(raiser, BrokenPipeError()) == 141  # `| head`: quietly, as SIGPIPE would
    finally:
        sys.stdout = stdout
    assert capsys.readouterr().err == ""


def test_progress_prints_only_for_long_work_and_never_on_stdout(capsys):
    from ehd_reduced import cmdline
    with cmdline.Progress("job", after=5.0):
        pass
    assert capsys.readouterr() == ("", "")
    with cmdline.Progress("job", after=0.05, every=0.1):
        time.sleep(0.4)
    out, err = capsys.readouterr()
    lines = err.splitlines()
    assert out == "" and lines[0] == "job ..." and re.fullmatch(r"job \.\.\. \d s", lines[1])
    assert re.fullmatch(r"job: done in 0\.\d s", lines[-1])
    buf = io.StringIO()
    with cmdline.Progress("job", after=0, start="40 cells", stream=buf) as pr:
        pr.done("400 dofs")
    assert buf.getvalue() == "job: 40 cells ...\njob: 400 dofs\n"


# ------------------------------------------------------------ ehd_reduced.cli: refusals, exit 2, one line
@pytest.mark.parametrize("args, words", [
    (("solve", "--kappa", "-1", "--phi0", "1e-5", "--p0-bar", "1"), ["--kappa", "must be > 0", "'-1'"]),  # a bad value
    (("design", "--case", "fig3b", "--system", "table9"), ["--system", "'table9'", "table1", "table2"]),  # a choice
    (("solve", "--phi0", "1e-5"), ["required", "--p0-bar"]),  # a missing required option
    (("solve", "--phi0", "1e-5", "--p0-bar", "1", "--bogus", "3"), ["unrecognized", "--bogus"]),  # an unknown one
    (("solve", "--phi0", "1e-5", "--p0-bar", "1", "--n", "3"), ["--n", ">= 5", "3"]),
    (("solve", "--phi0", "1e-5", "--p0-bar", "nan"), ["--p0-bar", "finite", "'nan'"]),
    (("solve", "--xi", "x", "--phi0", "1e-5", "--p0-bar", "1"), ["xi must be > 0", "x = -5"]),  # the library's
    (("frobnicate",), ["COMMAND", "'frobnicate'", "design", "solve"]),
])
def test_a_refused_request_is_exit_2_with_one_line_naming_it(args, words, capsys):
    # before: argparse's usage block before its message (the README promised one line)
    assert cli.main(list(args)) == 2
    err = one_error_line(capsys.readouterr().err)
    for w in words:
        assert w in err, err


def test_a_refusal_in_a_real_process_is_exactly_one_line():
    r = run_cli("solve", "--kappa", "-1", "--phi0", "1e-5", "--p0-bar", "1")
    assert r.returncode == 2 and r.stdout == ""
    assert r.stderr == "error: argument --kappa: must be > 0; got '-1' (see python -m ehd_reduced solve --help)\n"


def test_a_negative_outlet_pressure_in_e_notation_is_a_value(capsys):
    # before: "argument --p0-bar: expected one argument" (exit 2): -1e9 was taken for an option
    assert cli.main(["solve", "--phi0", "1e-5", "--p0-bar", "-1e9"]) == 1  # it is parsed; the channel closes
    err = one_error_line(capsys.readouterr().err)
    assert "the channel closes at x = 5" in err and "p0_bar = -1e+09" in err
    assert cli.main(["solve", "--phi0", "1e-5", "--p0-bar", "-1E-3", "--n", "11", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["p0_bar"] == -1e-3


# ------------------------------------------------------------ options that do not apply
_PR = ("predict", "--case", "fig3b")
_EXT = (*_PR, "--layer-model", "extended")
_WK = (*_PR, "--layer-model", "winkler")


@pytest.mark.parametrize("args, start", [
    ((*_WK, "--width", "0.1"), "--width does not apply to --layer-model winkler"),
    ((*_WK, "--sides", "clamped"), "--sides does not apply to --layer-model winkler"),
    ((*_WK, "--ends", "free"), "--ends does not apply to --layer-model winkler"),
    ((*_WK, "--film", "span"), "--film does not apply to --layer-model winkler"),
    ((*_WK, "--layer-3d"), "--layer-3d does not apply to --layer-model winkler"),
    (("design", "--case", "fig3b", "--layer-model", "winkler", "--nu", "0.3"),
     "--nu does not apply to --layer-model winkler"),
    ((*_PR, "--film", "span"), "--film does not apply with --layer-model auto"),
    ((*_EXT, "--width", "inf", "--sides", "clamped"), "--sides needs a finite --width: --width inf is the 2D slit"),
    ((*_EXT, "--sides", "free"), "--sides needs a finite --width: --width inf (the default) is the 2D slit"),
    ((*_EXT, "--width", "inf", "--film", "span"), "--film needs a finite --width"),
    ((*_EXT, "--film", "averaged"), "--film needs a finite --width"),
    ((*_EXT, "--width", "1", "--sides", "rollers", "--film", "span"),
     "--film span does not apply with --sides rollers"),
    ((*_EXT, "--width", "1", "--layer-3d", "--film", "averaged"), "--film averaged does not apply with --layer-3d"),
    (("design", "--case", "fig3b", "--layer-model", "extended", "--width", "inf", "--sides", "free"),
     "--sides needs a finite --width"),
    (("design", "--case", "fig3b", "--system", "table2", "--layer-model", "extended", "--n", "101"),
     "--n 101: the plane-strain design runs on"),
])
def test_an_option_that_does_not_apply_is_refused_naming_it(args, start, capsys):
    # before: ignored (the run went on without it, exit 0)
    t0 = time.perf_counter()
    assert cli.main(list(args)) == 2
    err = one_error_line(capsys.readouterr().err)
    assert err.startswith("error: " + start), err
    assert time.perf_counter() - t0 < 2.0  # before anything ran


@pytest.mark.parametrize("args, model", [
    ((*_WK,), "winkler"), ((*_WK, "--nu", "0.3"), "winkler"), ((*_EXT,), "plane-strain"),
    ((*_EXT, "--width", "inf", "--ends", "free", "--nu", "0.3"), "plane-strain"),
    ((*_EXT, "--width", "1"), "product"), ((*_EXT, "--width", "1", "--sides", "rollers"), "plane-strain"),
    ((*_EXT, "--width", "1", "--sides", "rollers", "--film", "averaged"), "plane-strain"),
    ((*_EXT, "--width", "1", "--film", "span"), "product-span"), ((*_EXT, "--width", "1", "--layer-3d"), "layer-3d"),
    ((*_EXT, "--width", "1", "--layer-3d", "--film", "span"), "layer-3d"),
    ((*_EXT, "--width", "1", "--layer-3d", "--sides", "rollers"), "layer-3d"),
])
def test_the_combinations_that_apply_pass_with_the_settings_of_before(args, model):
    """--layer-model extended with --film and --layer-3d (the spelling of before) names the model of
    ehd_reduced.layer_models it stood for, with the old defaults (width inf, sides free, ends rollers)."""
    from ehd_reduced import front, params
    a = cli.build_parser().parse_args(list(args))
    cli._check_layer_options(a)
    name, physics = cli._front_layer(a, params.system(a.system))
    spec = front.layer_of(name, **physics)
    width = math.inf if a.width is None else a.width
    assert (spec.nu, spec.ends, spec.width) == (0.46 if a.nu is None else a.nu, a.ends or "rollers", width)
    assert spec.sides == ((a.sides or "free") if math.isfinite(width) else None)
    assert spec.model == model and (spec.cells is None or model == "layer-3d")


def test_predict_with_the_winkler_layer_still_takes_nu(capsys):
    assert cli.main([*_PR, "--json"]) == 0
    d0 = json.loads(capsys.readouterr().out)
    assert cli.main([*_PR, "--nu", "0.3", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["settings"]["nu"] == 0.3 and d["phi0"] != d0["phi0"] and d["gap"] != d0["gap"]


# ------------------------------------------------------------ runs that fail: exit 1, one line; Ctrl-C: 130
def _raising_solve(exc):
    def solve(*a, **k):
        raise exc
    return solve


def test_a_run_that_fails_is_exit_1_and_a_refusal_exit_2(monkeypatch, capsys):
    from ehd_reduced import forward
    from ehd_reduced.errors import ChannelClosedError, ConvergenceError
    # before: 1 for all three (a ValueError of the library's input check was 1, not 2)
    for exc, code in ((ConvergenceError("Newton did not converge at x = 2.5"), 1), (ChannelClosedError(1.25), 1),
                      (ValueError("phi0 must be > 0"), 2)):
        monkeypatch.setattr(forward, "solve", _raising_solve(exc))
        assert cli.main(list(SOLVE)) == code, exc
        err = one_error_line(capsys.readouterr().err)
        assert str(exc) in err


def test_a_write_that_fails_is_exit_1(monkeypatch, capsys, tmp_path):
    from ehd_reduced import _io

    def full(path, text):
        raise OSError(errno.ENOSPC, "No space left on device", str(path))
    monkeypatch.setattr(cli, "write_text", full)
    assert cli.main([*SOLVE, "-o", str(tmp_path / "r.json")]) == 1
    err = one_error_line(capsys.readouterr().err)
    assert f"cannot write {tmp_path / 'r.json'}: No space left on device" in err
    assert _io.write_text is not full


def test_ctrl_c_is_130_in_one_line(monkeypatch, capsys):
    from ehd_reduced import forward
    monkeypatch.setattr(forward, "solve", _raising_solve(KeyboardInterrupt()))
    assert cli.main(list(SOLVE)) == 130  # before: the KeyboardInterrupt's traceback
    assert one_error_line(capsys.readouterr().err) == "error: interrupted (Ctrl-C)\n"


# ------------------------------------------------------------ progress on stderr
def test_a_long_solve_prints_progress_on_stderr_and_json_alone_on_stdout(monkeypatch, capsys):
    from ehd_reduced import forward
    real = forward.solve

    def slow(*a, **k):
        time.sleep(0.35)
        return real(*a, **k)
    monkeypatch.setattr(forward, "solve", slow)
    monkeypatch.setattr(cli, "_PROGRESS_AFTER", 0.05)  # 5 s in use
    monkeypatch.setattr(cli, "_PROGRESS_EVERY", 0.1)
    assert cli.main([*SOLVE, "--json"]) == 0
    out, err = capsys.readouterr()
    assert json.loads(out)["n_nodes"] > 0  # before: no progress at all
    lines = err.splitlines()
    assert lines[0] == "solve ..." and lines[-1].startswith("solve: done in 0.") and len(lines) >= 3


def test_the_help_states_the_measured_time_of_the_3d_layer():
    sub = cli._subparser(cli.build_parser(), "predict")
    text = sub.format_help()
    assert "a few seconds" not in text  # it took 15-50 s
    text = " ".join(text.split())
    assert f"{cli._LAYER_3D_TIME} on an idle machine, progress on stderr" in text


# ------------------------------------------------------------ a step target
def _step_gap(x):
    return np.where(np.asarray(x) < 0.0, 1.5, 1.2)


def test_a_step_target_says_it_must_be_smooth_on_the_scale_of_the_layer_and_where():
    # before: "function not resolved by Chebyshev interpolation on [-0.000610352, 0]"
    from ehd_reduced import inverse_b
    with pytest.raises(ValueError) as e:
        inverse_b(_step_gap, 0.0, gamma=2e-4, kappa=0.2, phi0=1e-4, beta=0.1)
    msg = str(e.value)
    assert msg.startswith("target gap not smooth near x = ")
    x = float(re.search(r"near x = (\S+) ", msg).group(1))
    assert abs(x) < 1e-3
    assert "must be smooth on the scale of the layer" in msg and "a step or a kink is not a gap a layer can make" in msg
    assert "beta / kappa = 0.5" in msg and "wide" in msg


def test_a_step_target_in_the_extended_design_and_inverse_a_too():
    from ehd_reduced import inverse_a, inverse_b
    with pytest.raises(ValueError, match=r"^target gap not smooth near x = -0\.000305"):
        inverse_b(_step_gap, 0.0, gamma=2e-4, kappa=0.2, phi0=1e-4, beta=0.1, layer="extended", nu=0.45)
    with pytest.raises(ValueError, match=r"^target gap not smooth near x = -0\.000305.*on the scale of the layer"):
        inverse_a(_step_gap, 1.0, gamma=2e-4, kappa=0.2, phi0=1e-4)
    with pytest.raises(ValueError, match=r"^b_over_H not smooth near x = 1 "):  # the slip's step, not the target's
        inverse_b(lambda x: 1.5 - 0.3 * np.tanh(x), lambda x: np.where(x < 1, 0.1, 0.2), gamma=2e-4, kappa=0.2,
                  phi0=1e-4, beta=0.1)


def test_cheb_adapt_stays_generic():
    from ehd_reduced import _cheb
    from ehd_reduced.errors import UnresolvedError
    with pytest.raises(UnresolvedError, match=r"function not resolved by Chebyshev interpolation on \[") as e:
        _cheb.adapt(lambda x: np.sign(x - 0.1), -1.0, 1.0)
    assert isinstance(e.value, ValueError) and e.value.a <= 0.1 <= e.value.b

