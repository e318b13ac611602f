"""Linear stability of the circle from the exact Jacobian, one Fourier mode at a time."""

import numpy as np
import pytest

from bistrip_jax import analysis
from bistrip_jax.stability import mode_test_function, numeric_thresholds

from .helpers import DEFAULT_SCENE, OTHER_SCENE

GRID = [DEFAULT_SCENE, OTHER_SCENE, dict(Kr_bar=3.0, beta0=0.3), dict(Kr_bar=1e4, beta0=1.2)]


@pytest.mark.parametrize("scene", GRID)
@pytest.mark.parametrize("n", [2, 3, 4, 7])
def test_numeric_thresholds_recover_the_closed_forms(scene, n):
    """Roots of det(A - i n I) (A: jacfwd of the full ODE in the co-rotating frame) equal
    eq:RidgeModeCriterion and eq:centerlineModeCriterion, and the null vector names the
    right family.  The two routes share no formula: the closed forms use the nearly
    circular law (sec. 3.7), the numeric route the full law (sec. 3.6); Brent's method
    runs to 1e-13, so 1e-9 leaves room for round-off in the 17x17 determinant."""
    K, b0 = scene["Kr_bar"], scene["beta0"]
    roots = numeric_thresholds(K, b0, n)
    expect = {"ridge": float(analysis.ridge_threshold(K, b0, n)),
              "centerline": float(analysis.centerline_threshold(K, b0, n))}
    for fam, b in expect.items():
        if abs(b) > np.pi / 2:  # outside the scanned admissible range: must not be reported
            assert all(f != fam for _, f in roots)
            continue
        got = [r for r, f in roots if f == fam]
        assert len(got) == 1, (fam, roots)
        assert abs(got[0] - b) < 1e-9 * max(1.0, abs(b)), (fam, got, b)
    assert len(roots) == sum(abs(b) <= np.pi / 2 for b in expect.values())


def test_test_function_changes_sign_only_at_thresholds():
    """Between the ridge and centerline thresholds of n = 2 the circle is stable and the
    n = 2 test function keeps one sign; it flips at each threshold."""
    rb = float(analysis.ridge_threshold(155.0, 0.535, 2))
    cb = float(analysis.centerline_threshold(155.0, 0.535, 2))
    grid = np.linspace(rb + 1e-4, cb - 1e-4, 50)
    f, _ = mode_test_function(155.0, 0.535, 2, np.r_[rb - 1e-4, grid, cb + 1e-4])
    assert np.all(np.sign(f[1:-1]) == np.sign(f[1]))
    assert np.sign(f[0]) != np.sign(f[1]) and np.sign(f[-1]) != np.sign(f[-2])


@pytest.mark.slow  # --numeric also compiles the criticality reduction: 150-185 s on 2 cores
def test_cli_thresholds_numeric(capsys):
    """`bistrip thresholds --numeric --json` adds ridge_numeric and centerline_numeric,
    equal to the closed forms (1e-9: Brent tolerance and determinant round-off)."""
    import json

    from bistrip_jax.cli.main import main

    assert main(["thresholds", "--Kr", "155", "--beta0", "0.535", "--n", "2", "--numeric", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert abs(out["ridge_numeric"] - out["ridge"]) < 1e-9
    assert abs(out["centerline_numeric"] - out["centerline"]) < 1e-9


def test_jacobians_in_chunks_equal_the_one_point_jacobian():
    """`corotating_jacobians` (one program, `JACOBIAN_CHUNK` angles a call, the last piece
    padded) at 70 angles, a length that is no multiple of the chunk, equals
    `corotating_jacobian` point by point (the same `jax.jacfwd` unbatched: round-off of
    17 x 17 entries of size ~1e2, 1e-12 absolute)."""

    from bistrip_jax.base_state import RingParameters
    from bistrip_jax.stability import corotating_jacobian, corotating_jacobians
    from bistrip_jax.stability._circle_modes import JACOBIAN_CHUNK

    beta_n = np.linspace(-0.2, 1.5, 70)
    assert len(beta_n) % JACOBIAN_CHUNK != 0
    A = corotating_jacobians(155.0, 0.535, beta_n)
    assert A.shape == (70, 17, 17)
    for k in (0, 33, 63, 64, 69):
        ref = np.asarray(corotating_jacobian(RingParameters(155.0, 0.535, float(beta_n[k]))))
        np.testing.assert_allclose(A[k], ref, rtol=0, atol=1e-12 * max(1.0, np.max(np.abs(ref))))
    assert corotating_jacobians(155.0, 0.535, 0.3).shape == (1, 17, 17)  # a scalar angle
    with pytest.raises(ValueError, match="no natural angle"):
        corotating_jacobians(155.0, 0.535, [])
