"""Wall time of a warm jitted call, shared by the benchmark scripts (which run as
``python benchmarks/<name>.py``, so this folder is on ``sys.path``)."""

import time

import jax


def best_time(f, args, repeats: int) -> float:
    """The shortest of `repeats` timed calls `f(*args)` (seconds, results waited for),
    after one untimed call that compiles or loads it."""
    jax.block_until_ready(f(*args))
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(f(*args))
        times.append(time.perf_counter() - t0)
    return min(times)
