"""Problem builders shared by the tests."""

import numpy as np

#: the paper's default scene (sec. 7)
DEFAULT_SCENE = dict(Kr_bar=155.0, beta0=0.535)
#: a second scene, far from the first (stiffer ridge, larger angle)
OTHER_SCENE = dict(Kr_bar=40.0, beta0=0.9)


def random_bistrip_states(seed, size, beta_range=(0.2, 1.3)):
    """Random points `(beta, beta', Omega_II, Omega_III, Lambda_+, Lambda_-)` away from
    the singular set sigma = 0 (beta bounded away from 0 and pi/2)."""
    rng = np.random.default_rng(seed)
    beta = rng.uniform(*beta_range, size)
    beta_p = rng.normal(0.0, 0.5, size)
    kappa_g = rng.uniform(0.3, 1.5, size)
    Omega_II = kappa_g / np.cos(beta)
    Omega_III = rng.normal(0.0, 0.5, size)
    Lp = rng.normal(0.0, 2.0, size)
    Lm = rng.normal(0.0, 2.0, size)
    return beta, beta_p, Omega_II, Omega_III, Lp, Lm
