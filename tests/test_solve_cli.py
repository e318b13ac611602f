"""``bistrip solve`` in-process through ``main([...])`` (capsys).

Every solve here uses the same shooting configuration (``SHOOT``: 32 segments x 8 Tsit5
steps, Newton <= 40 steps), so the ~25 s compile is paid once per test session and the
other solves take about a second.
"""

import json
import math
import re

import numpy as np
import pytest

import bistrip_jax.solvers
from bistrip_jax.cli import solve as solve_cmd
from bistrip_jax.cli.main import main

# Default scene of sec. 7: Kr_bar = 155, beta0 = 0.535, n = 2.  The paper's n = 2 ridge
# threshold is 0.177 and the ridge fold 0.196 (DESIGN.md): a buckled ridge solution exists
# at beta_n = 0.18 and none at beta_n = 0.4, where the circle is the only one near.
SCENE = ("--Kr", "155", "--beta0", "0.535")
SHOOT = ("--segments", "32", "--steps-per-segment", "8")
KEYS = {"converged", "residual", "iterations", "I_r", "I_c", "energy", "reason", "mu",
        "beta_min", "params", "shooting", "wall_time_s"}


@pytest.fixture(autouse=True)
def _no_persistent_cache(monkeypatch):
    # in-process runs must not point this pytest process's JAX at a cache folder
    monkeypatch.setenv("BISTRIP_JAX_CACHE", "off")
    monkeypatch.setenv("MPLBACKEND", "Agg")


def _run(capsys, *argv):
    rc = main(["solve", *argv])
    out, err = capsys.readouterr()
    return rc, out, err


def test_circle_json_keys_and_outputs(capsys, tmp_path):
    rc, out, err = _run(capsys, *SCENE, "--beta-n", "0.4", "--seed", "ridge", "--n", "2",
                        "--amplitude", "0.05", *SHOOT, "--json", "--out", str(tmp_path))
    assert rc == 0, err
    r = json.loads(out)  # stdout is exactly one JSON object
    assert KEYS <= set(r)
    assert r["converged"] is True and r["reason"] == ""
    # beyond the ridge fold (0.196) the seed falls back to the circle, where
    # beta' = Omega_III = 0 exactly (sec. 4): both indicators vanish to round-off; 1e-8 is
    # far above the ~1e-14 residual and far below the buckled I_r ~ 5e-2
    assert r["I_r"] < 1e-8 and r["I_c"] < 1e-8
    # the default residual tolerance of NewtonOptions
    assert r["residual"] <= 1e-8
    assert r["shooting"] == {"segments": 32, "steps_per_segment": 8, "solver": "tsit5",
                             "max_newton": 40, "residual_tol": 1e-8}
    assert r["params"]["Kr_bar"] == 155.0 and r["params"]["beta_n"] == 0.4
    # circular state: beta = beta0 everywhere (sec. 4), to Newton's tolerance
    assert abs(r["beta_min"] - 0.535) < 1e-8

    with np.load(tmp_path / "solution.npz") as npz:  # closed: no ResourceWarning later
        K = 32 * 8  # segments x points_per_segment (the solve_ring default of 8)
        assert npz["s"].shape == (K,) and npz["X"].shape == (K, 17)
        assert npz["nodes"].shape == (32, 17)
        assert bool(npz["converged"]) and float(npz["I_r"]) == r["I_r"]
        # the saved ridge is the unit circle R = (sin s, 0, cos s - 1) of base_state (sec. 4)
        s = npz["s"]
        circle = np.stack([np.sin(s), 0 * s, np.cos(s) - 1], axis=1)
        np.testing.assert_allclose(npz["X"][:, 0:3], circle, atol=1e-8)  # Newton tolerance
    png = (tmp_path / "solution.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    summary = json.loads((tmp_path / "solution.json").read_text())
    assert summary["converged"] is True and summary["files"]["png"] == "solution.png"
    assert "jax" in summary["versions"]


def test_buckled_ridge_text_output_negative_amplitude(capsys):
    # a negative amplitude is the mode's sign, not an error: it seeds the half-period
    # shifted copy of the same ridge solution
    rc, out, err = _run(capsys, *SCENE, "--beta-n", "0.18", "--amplitude", "-0.05", *SHOOT)
    assert rc == 0, err
    fields = dict(line.split(None, 1) for line in out.splitlines()[3:] if line.startswith("  ")
                  and len(line.split(None, 1)) == 2)
    assert fields["converged"] == "yes"
    for key in ("residual", "iterations", "I_r", "I_c", "energy", "mu", "beta_min",
                "wall_time_s"):
        assert key in fields
    # between the ridge threshold 0.177 and the fold 0.196 (paper, n = 2) the solution is
    # buckled: I_r well away from 0 (the circle has I_r = 0 exactly); ridge solutions keep
    # a planar centerline (pure bending, DESIGN.md "Scenes"), so I_c = 0 to round-off
    assert float(fields["I_r"]) > 1e-2
    assert float(fields["I_c"]) < 1e-8
    # the unfolding unknown mu is 0 on true solutions (DESIGN.md): 1e-8 = residual tol
    assert abs(float(fields["mu"])) < 1e-8


def test_failed_solve_exits_1_with_reason(capsys):
    # amplitude 0.6 > beta0 = 0.535: the seed has beta < 0, outside the model's domain
    # (sec. 4.2), so the solve must come back flagged, never as a success
    rc, out, err = _run(capsys, *SCENE, "--beta-n", "0.4", "--amplitude", "0.6", *SHOOT,
                        "--json")
    assert rc == solve_cmd.EXIT_NOT_CONVERGED == 1
    r = json.loads(out)
    assert r["converged"] is False
    failures = ("max_steps_reached", "not_converged", "singular_jacobian",
                "beta_reached_zero", "nonfinite")
    RESULTS = bistrip_jax.solvers.RESULTS
    assert r["reason"] in {RESULTS[getattr(RESULTS, name)] for name in failures}


@pytest.mark.parametrize("argv, message", [
    (("--beta0", "2.0"), r"beta0 must lie in \(0, pi/2\)"),
    (("--beta0", "0"), r"beta0 must lie in \(0, pi/2\)"),
    (("--Kr", "-1"), r"Kr_bar must be finite and > 0"),
    (("--Kr", "0"), r"Kr_bar must be finite and > 0"),
    (("--Kr", "nan"), r"Kr_bar must be finite"),
    (("--beta-n", "inf"), r"beta_n must be finite"),
    (("--n", "1"), r"n must be an integer >= 2"),
    (("--n", "2.5"), r"n must be an integer >= 2"),
    (("--amplitude", "nan"), r"amplitude must be finite"),
    (("--segments", "1"), r"--segments must be an integer >= 2"),
])
def test_bad_input_exits_2_before_solving(capsys, monkeypatch, argv, message):
    def no_solve(*a, **k):  # bad input must be refused before any solve (or compile)
        raise AssertionError("solve_ring was called")

    monkeypatch.setattr(bistrip_jax.solvers, "solve_ring", no_solve)
    rc, out, err = _run(capsys, *SHOOT, *argv)  # argv last: it overrides SHOOT
    assert rc == 2
    assert out == ""
    assert err.startswith("bistrip: error: ")
    assert re.search(message, err), err


def test_negative_amplitude_is_not_bad_input():
    # the parser/validation side alone: a negative amplitude builds a problem
    import argparse

    sub = argparse.ArgumentParser().add_subparsers()
    p = solve_cmd.add_parser(sub)
    args = p.parse_args(["--amplitude", "-0.3", "--seed", "centerline"])
    params, shooting, newton, seed = solve_cmd.build_problem(args)
    assert seed["amplitude"] == -0.3 and math.isclose(float(params.beta0), 0.535)
