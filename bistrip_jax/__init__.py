"""bistrip_jax: a differentiable JAX solver for folded elastic strips.

Built on the rod model of Dias & Audoly, "A non-linear rod model for folded elastic
strips" (equation names below are the paper's ``\\label``s).

Importing the package turns on ``jax_enable_x64``: every solve runs in float64, and entry
points check that it is still on.
"""

from ._config import check_x64, enable_x64

enable_x64()

from . import model  # noqa: E402
