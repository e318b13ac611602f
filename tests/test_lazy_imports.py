"""The package's lazy imports (`bistrip_jax/_lazy.py`) from many threads at once."""

import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor

# eight threads, each touching one contiguous share of `bistrip_jax.__all__` right after the
# import: without the lock of lazy imports 5 processes of 60, and 2 of 45, failed with
# `_DeadlockError` (two threads each holding one module's import lock and waiting for the
# other's; Python 3.11, 2 cores), so 32 processes show it with a probability of 0.7-0.9;
# with the lock, 60 of 60 passed
TOUCH = """
import threading
import bistrip_jax
names = sorted(bistrip_jax.__all__)
errors, barrier = [], threading.Barrier(8)
def work(k):
    barrier.wait()
    for n in names[k * len(names) // 8:(k + 1) * len(names) // 8]:
        try:
            getattr(bistrip_jax, n)
        except Exception as e:
            errors.append(f"{n}: {type(e).__name__}: {e}")
threads = [threading.Thread(target=work, args=(k,)) for k in range(8)]
[t.start() for t in threads]
[t.join() for t in threads]
print("\\n".join(errors) or "ok")
"""


def _touch_once(_):
    env = {**os.environ, "BISTRIP_JAX_CACHE": "off"}
    p = subprocess.run([sys.executable, "-c", TOUCH], capture_output=True, text=True, env=env, timeout=300)
    return p.returncode, p.stdout.strip(), p.stderr[-2000:]


def test_names_touched_first_from_eight_threads_at_once_all_resolve():
    with ThreadPoolExecutor(max_workers=3) as pool:
        results = list(pool.map(_touch_once, range(32)))
    failed = [r for r in results if r[0] != 0 or r[1] != "ok"]
    assert not failed, failed[:2]
