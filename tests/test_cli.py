"""The ``bistrip`` command line: in-process through ``main([...])`` (capsys) and once as
the installed console script in a subprocess."""

import json
import math
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import jax
import numpy as np
import pytest

from bistrip_jax.analysis import ridge_threshold
from bistrip_jax.base_state import transition_beta_n
from bistrip_jax.cli import _common
from bistrip_jax.cli import main as main_module
from bistrip_jax.cli.main import COMMAND_MODULES, load_commands, main

# Default scene of sec. 7: Kr_bar = 155, beta0 = 0.535, n = 2.
KR, BETA0, N = 155.0, 0.535, 2


def _ridge_by_hand(K, b0, n):
    """eq:RidgeModeCriterion solved for beta_n, transcribed here from the paper
    independently of the library: K (2 b0 - 2 bn) / tan b0 = (K + n^2 + tan^2 b0 / 2)
    / (1/2 + tan^2 b0)."""
    t = math.tan(b0)
    return b0 - t / (2 * K) * (K + n**2 + t**2 / 2) / (0.5 + t**2)


def _centerline_by_hand(K, b0, n):
    """eq:centerlineModeCriterion solved for beta_n: K (2 b0 - 2 bn) / tan b0 = 1 - 2 n^2."""
    return b0 - (1 - 2 * n**2) * math.tan(b0) / (2 * K)


@pytest.fixture(autouse=True)
def _no_persistent_cache(monkeypatch):
    # In-process runs must not point this pytest process's JAX at a cache folder; the
    # cache is tested in the subprocess below.
    monkeypatch.setenv("BISTRIP_JAX_CACHE", "off")
    monkeypatch.setenv("MPLBACKEND", "Agg")


def _run(capsys, *argv):
    rc = main(list(argv))
    out, err = capsys.readouterr()
    return rc, out, err


# ---------------------------------------------------------------- bistrip thresholds


def test_thresholds_json_default_scene(capsys):
    rc, out, err = _run(capsys, "thresholds", "--Kr", "155", "--beta0", "0.535", "--n", "2",
                        "--json")
    assert rc == 0, err
    r = json.loads(out)  # stdout is exactly one JSON object
    assert {"Kr_bar", "beta0", "n", "ridge", "centerline", "transition"} <= set(r)
    assert (r["Kr_bar"], r["beta0"], r["n"]) == (KR, BETA0, N)
    # 0.1775 (0.177509 by hand from eq:RidgeModeCriterion); tolerance 1e-4 as the brief
    # asks, well above float64 round-off.
    assert r["ridge"] == pytest.approx(0.1775, abs=1e-4)
    assert r["ridge"] == pytest.approx(_ridge_by_hand(KR, BETA0, N), rel=1e-12)
    # The paper quotes 0.177 (sec. 7): 0.1775 is truncated there, hence abs=1e-3.
    assert r["ridge"] == pytest.approx(0.177, abs=1e-3)
    # transition M_II^0 = 0: beta0 + tan(beta0) / (2 Kr_bar) = 0.536912; the paper
    # quotes 0.537 (sec. 7), 3 decimals.
    assert r["transition"] == pytest.approx(0.5369, abs=1e-4)
    assert r["transition"] == pytest.approx(BETA0 + math.tan(BETA0) / (2 * KR), rel=1e-12)
    assert r["transition"] == pytest.approx(0.537, abs=5e-4)
    # centerline from eq:centerlineModeCriterion: 0.535 + 7 tan(0.535) / 310 = 0.548382
    # (the paper's quoted 2.612 is not what this equation gives at Kr_bar = 155).
    assert r["centerline"] == pytest.approx(0.5484, abs=1e-4)
    assert r["centerline"] == pytest.approx(_centerline_by_hand(KR, BETA0, N), rel=1e-12)
    assert r["admissible"] == {"ridge": True, "centerline": True}
    # ridge thresholds sit below beta0 (overcurved), centerline above the transition
    assert r["at_threshold"]["ridge"]["curvature_class"] == "overcurved"
    assert r["at_threshold"]["centerline"]["curvature_class"] == "undercurved"
    # M_II^0 = 2 (1 + (1 - 2 n^2)) = -12 at any centerline threshold (eq:momentPreStress-
    # Explicit with eq:centerlineModeCriterion); round-off only.
    assert r["at_threshold"]["centerline"]["M_II0"] == pytest.approx(-12.0, rel=1e-12)
    first = r["first_instability"]
    assert (first["decreasing"]["family"], first["decreasing"]["n"]) == ("ridge", 2)
    assert (first["increasing"]["family"], first["increasing"]["n"]) == ("centerline", 2)


def test_thresholds_table_over_n(capsys):
    rc, out, err = _run(capsys, "thresholds", "--n", "3", "--n-max", "8", "--json")
    assert rc == 0, err
    r = json.loads(out)
    t = r["table"]
    assert t["n"] == list(range(2, 9))
    for n, ridge, ctl in zip(t["n"], t["ridge"], t["centerline"]):
        assert ridge == pytest.approx(_ridge_by_hand(KR, BETA0, n), rel=1e-12)
        assert ctl == pytest.approx(_centerline_by_hand(KR, BETA0, n), rel=1e-12)
    assert r["ridge"] == pytest.approx(_ridge_by_hand(KR, BETA0, 3), rel=1e-12)
    # ridge thresholds decrease with n, centerline ones increase (sec. 5)
    assert np.all(np.diff(t["ridge"]) < 0) and np.all(np.diff(t["centerline"]) > 0)


def test_thresholds_paper_centerline_value_is_Kr_bar_1(capsys):
    # The paper's quoted centerline threshold 2.612 is what eq:centerlineModeCriterion
    # gives with Kr_bar = 1: 0.535 + 7 tan(0.535) / 2 = 2.6093 (3 digits agree).
    rc, out, _ = _run(capsys, "thresholds", "--Kr", "1", "--json")
    r = json.loads(out)
    assert r["centerline"] == pytest.approx(2.609, abs=1e-3)
    assert r["centerline"] == pytest.approx(2.612, abs=5e-3)
    assert r["admissible"]["centerline"] is False  # 2.609 > pi/2


def test_thresholds_readable_table(capsys):
    rc, out, err = _run(capsys, "thresholds")
    assert rc == 0 and err == ""
    assert "0.177509" in out and "0.548382" in out and "0.536912" in out
    assert "first as beta_n decreasing" in out and "ridge n = 2" in out
    assert "centerline n = 2" in out


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--beta0", "0"], r"beta0 must lie in \(0, pi/2\)"),
        (["--beta0", "1.6"], r"beta0 must lie in \(0, pi/2\).*got 1.6"),
        (["--beta0", "-0.2"], r"beta0 must lie in"),
        (["--beta0", "nan"], r"beta0 must be finite"),
        (["--Kr", "0"], r"Kr_bar must be finite and > 0, got 0.0"),
        (["--Kr", "-155"], r"Kr_bar must be finite and > 0"),
        (["--Kr", "inf"], r"Kr_bar must be finite, got inf"),
        (["--Kr", "nan"], r"Kr_bar must be finite"),
        (["--n", "1"], r"n must be an integer >= 2"),
        (["--n", "2.5"], r"n must be an integer >= 2, got 2.5"),
        (["--n-max", "1"], r"--n-max must be an integer >= 2"),
    ],
)
def test_thresholds_bad_input(capsys, argv, message):
    rc, out, err = _run(capsys, "thresholds", *argv, "--json")
    assert rc == 2
    assert out == ""
    assert err.startswith("bistrip: error: ")
    assert len(err.strip().splitlines()) == 1  # the message, no traceback
    assert re.search(message, err), err


@pytest.mark.parametrize("argv", [[], ["thresholds", "--n", "abc"], ["nosuchcommand"]])
def test_argparse_errors_exit_2(capsys, argv):
    rc, _, err = _run(capsys, *argv)
    assert rc == 2
    assert "error" in err


def test_version(capsys):
    rc, out, _ = _run(capsys, "--version")
    assert rc == 0
    assert out.startswith("bistrip ")


# ---------------------------------------------------------------- bistrip map


def test_map_writes_files_matching_closed_form(capsys, tmp_path):
    out_dir = tmp_path / "map"
    rc, out, err = _run(capsys, "map", "--Kr-min", "1", "--Kr-max", "1e4", "--num-Kr", "9",
                        "--beta0-min", "0.1", "--beta0-max", "1.5", "--num-beta0", "7",
                        "--n-max", "4", "--out", str(out_dir), "--json")
    assert rc == 0, err
    summary = json.loads(out)
    assert summary["grid"]["Kr_bar"]["num"] == 9 and summary["grid"]["n"] == [2, 3, 4]
    files = {k: Path(v) for k, v in summary["files"].items()}
    assert set(files) == {"png", "npz", "json"}
    assert files["png"].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    meta = json.loads(files["json"].read_text())
    assert meta["versions"]["jax"] == jax.__version__
    assert meta["grid"] == summary["grid"]

    with np.load(files["npz"]) as z:
        d = {k: z[k] for k in z.files}
    Kr, b0, n = d["Kr_bar"], d["beta0"], d["n"]
    assert Kr.shape == (9,) and b0.shape == (7,) and n.tolist() == [2, 3, 4]
    # the grid: log-spaced Kr_bar, linear beta0, end points as asked (round-off only)
    np.testing.assert_allclose(Kr, np.geomspace(1.0, 1e4, 9), rtol=1e-14)
    np.testing.assert_allclose(b0, np.linspace(0.1, 1.5, 7), rtol=1e-14)
    assert d["ridge"].shape == d["centerline"].shape == (9, 7, 3)
    assert d["transition"].shape == (9, 7)
    # a few grid points against ridge_threshold evaluated one at a time, and against the
    # hand transcription of eq:RidgeModeCriterion; same formula, so round-off only.
    for i, j, k in [(0, 0, 0), (4, 3, 1), (8, 6, 2), (2, 5, 0), (8, 0, 1)]:
        expected = float(ridge_threshold(Kr[i], b0[j], int(n[k])))
        assert d["ridge"][i, j, k] == pytest.approx(expected, rel=1e-12, abs=1e-14)
        assert d["ridge"][i, j, k] == pytest.approx(_ridge_by_hand(Kr[i], b0[j], n[k]),
                                                    rel=1e-12, abs=1e-14)
        assert d["centerline"][i, j, k] == pytest.approx(
            _centerline_by_hand(Kr[i], b0[j], n[k]), rel=1e-12)
        assert d["transition"][i, j] == pytest.approx(float(transition_beta_n(Kr[i], b0[j])),
                                                      rel=1e-12)
    np.testing.assert_array_equal(d["ridge_admissible"], np.abs(d["ridge"]) <= math.pi / 2)
    np.testing.assert_array_equal(d["centerline_admissible"],
                                  np.abs(d["centerline"]) <= math.pi / 2)
    # this grid has both admissible and inadmissible centerline points (Kr_bar = 1,
    # beta0 = 1.5 gives beta_n = 1.5 + 7 tan(1.5)/2 >> pi/2), so the masks are not trivial
    assert d["centerline_admissible"].any() and not d["centerline_admissible"].all()


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--Kr-min", "0"], r"--Kr-min must be finite and > 0"),
        (["--Kr-min", "100", "--Kr-max", "10"], r"--Kr-max must exceed --Kr-min"),
        (["--beta0-max", "1.6"], r"--beta0-max must lie in \(0, pi/2\)"),
        (["--beta0-min", "0"], r"--beta0-min must lie in \(0, pi/2\)"),
        (["--num-Kr", "1"], r"--num-Kr must be an integer >= 2"),
        (["--num-beta0", "2.5"], r"--num-beta0 must be an integer >= 2"),
        (["--n-max", "1"], r"--n-max must be an integer >= 2"),
    ],
)
def test_map_bad_input(capsys, tmp_path, argv, message):
    rc, out, err = _run(capsys, "map", "--out", str(tmp_path / "m"), *argv)
    assert rc == 2 and out == ""
    assert err.startswith("bistrip: error: ") and re.search(message, err), err
    assert not (tmp_path / "m").exists()  # nothing written on bad input


def test_map_out_is_a_file(capsys, tmp_path):
    f = tmp_path / "afile"
    f.write_text("x")
    rc, _, err = _run(capsys, "map", "--num-Kr", "3", "--num-beta0", "3", "--out", str(f))
    assert rc == 2 and "--out must be a folder" in err


# ---------------------------------------------------------------- plumbing


def test_command_modules():
    assert set(COMMAND_MODULES) == {"thresholds", "map", "solve", "diagram", "fit", "fold_curve", "phase_map"}
    assert set(load_commands()) == set(COMMAND_MODULES)  # every listed command imports
    mods = load_commands(("thresholds", "map", "no_such_command_module"))
    assert set(mods) == {"thresholds", "map"}  # an absent module is skipped
    for m in mods.values():
        assert callable(m.add_parser) and callable(m.run)


def test_a_command_imports_only_what_it_uses():
    """`bistrip <command>` imports that command's module alone, and the layers are imported
    at first use (`bistrip_jax/__init__.py`): the diagram's job leaves out the fits, the
    maps, the phase map, the pinch test, the other commands and SciPy's splines
    (``docs/profile.md``, lever 25), which the `fit` command imports."""
    assert main_module._named_command(["diagram", "--out", "x"]) == ["diagram"]
    assert main_module._named_command(["fold-curve", "--Kr", "155"]) == ["fold_curve"]
    for argv in ([], ["--help"], ["--version"], ["no-such-command"], ["fold_curve"]):
        assert main_module._named_command(argv) is None, argv  # every command: help, argparse's error

    def imported(command):
        code = ("import json, sys\nfrom bistrip_jax.cli import main\n"
                f"main.build_parser(main.load_commands(main._named_command([{command!r}])))\n"
                "print(json.dumps(sorted(sys.modules)))")
        p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                           env={**os.environ, "BISTRIP_JAX_CACHE": "off"}, check=True)
        return set(json.loads(p.stdout))

    unused = {"bistrip_jax.fitting", "bistrip_jax.maps", "bistrip_jax.scenes._phase_map", "bistrip_jax.scenes._pinch",
              "bistrip_jax.cli.fit", "bistrip_jax.cli.map", "scipy.interpolate", "matplotlib"}
    diagram = imported("diagram")
    assert {"bistrip_jax.cli.diagram", "bistrip_jax.scenes._ring_diagram", "bistrip_jax.stability"} <= diagram
    assert not unused & diagram, sorted(unused & diagram)
    fit = imported("fit")  # the check sees a command that uses them
    assert {"bistrip_jax.fitting", "bistrip_jax.cli.fit"} <= fit and "bistrip_jax.cli.diagram" not in fit


def test_value_error_of_any_command_exits_2(capsys, monkeypatch):
    # a stand-in command module following the interface (add_parser, run) whose run
    # raises ValueError: main must print the message and return 2, for any command
    import types

    import bistrip_jax.cli.main as cli_main

    fake = types.ModuleType("bistrip_jax.cli._fake_cmd")

    def add_parser(sub):
        sub.add_parser("fake").add_argument("--x", type=float, default=1.0)

    def run(args):
        raise ValueError(f"x must be < 0, got {args.x!r}.")

    fake.add_parser, fake.run = add_parser, run
    monkeypatch.setitem(sys.modules, "bistrip_jax.cli._fake_cmd", fake)
    monkeypatch.setattr(cli_main, "COMMAND_MODULES", ("thresholds", "_fake_cmd"))
    rc, out, err = _run(capsys, "fake", "--x", "3")
    assert rc == 2 and out == ""
    assert err == "bistrip: error: x must be < 0, got 3.0.\n"


def test_cache_dir_from_env():
    assert _common.cache_dir_from_env({}) == Path("~/.cache/bistrip_jax/jax").expanduser()
    assert _common.cache_dir_from_env({"BISTRIP_JAX_CACHE": "/x/y"}) == Path("/x/y")
    for off in ("off", "0", "", "None"):
        assert _common.cache_dir_from_env({"BISTRIP_JAX_CACHE": off}) is None


def _console_script():
    exe = shutil.which("bistrip", path=os.path.dirname(sys.executable))
    return [exe] if exe else [sys.executable, "-m", "bistrip_jax.cli.main"]


def _run_script(argv, cache):
    env = {**os.environ, "BISTRIP_JAX_CACHE": str(cache), "MPLBACKEND": "Agg"}
    env.pop("JAX_COMPILATION_CACHE_DIR", None)
    return subprocess.run(_console_script() + argv, capture_output=True, text=True, env=env,
                          timeout=120, check=False)


def test_console_script_map_fills_persistent_cache(tmp_path):
    cache = tmp_path / "cache"
    argv = ["map", "--num-Kr", "5", "--num-beta0", "4", "--n-max", "3", "--out",
            str(tmp_path / "m"), "--json"]
    p = _run_script(argv, cache)
    assert p.returncode == 0, p.stderr
    summary = json.loads(p.stdout)
    assert Path(summary["files"]["npz"]).exists()
    # the jitted map kernel was written to the persistent cache
    assert any("_map_kernel" in f.name for f in cache.iterdir()), list(cache.iterdir())


def test_console_script_ends_with_the_command_status_and_its_output_flushed(tmp_path):
    # the console script ends the process with os._exit (cli.main.entry): the status of
    # the command and everything it printed must still come out, for success and for
    # bad input (status 2, the message on stderr)
    ok = _run_script(["thresholds", "--Kr", "155", "--beta0", "0.535", "--json"], tmp_path / "cache")
    assert ok.returncode == 0, ok.stderr
    assert json.loads(ok.stdout)  # the whole JSON document, not a truncated buffer
    bad = _run_script(["thresholds", "--Kr", "-1", "--beta0", "0.535"], tmp_path / "cache")
    assert bad.returncode == 2
    assert "error" in bad.stderr and "Kr" in bad.stderr


@pytest.mark.slow
def test_console_script_second_run_hits_cache(tmp_path):
    cache = tmp_path / "cache"
    argv = ["map", "--num-Kr", "5", "--num-beta0", "4", "--out", str(tmp_path / "m")]
    assert _run_script(argv, cache).returncode == 0
    first = sorted(f.name for f in cache.iterdir())
    assert _run_script(argv, cache).returncode == 0
    # a cache hit writes nothing: the second run compiled nothing new
    assert sorted(f.name for f in cache.iterdir()) == first
