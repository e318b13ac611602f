"""The commit and the machine of a benchmark record (``commit``, ``machine``), read by
``benchmarks/performance_page.py``.  Imported by the benchmark scripts, which run as
``python benchmarks/<name>.py`` (this folder is then on ``sys.path``)."""

import json
import os
import platform
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def commit() -> str:
    """Short hash of ``HEAD``, with ``+dirty`` when ``bistrip_jax/`` has uncommitted changes."""
    def git(*args):
        return subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True).stdout.strip()

    head = git("rev-parse", "--short", "HEAD") or "unknown"
    return head + ("+dirty" if git("status", "--porcelain", "--", "bistrip_jax") else "")


def machine() -> str:
    """``<cores> cores, <CPU model>, <system> <arch>`` (the CPU model from ``/proc/cpuinfo``)."""
    model = ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{os.cpu_count()} cores, {model or platform.processor() or 'unknown CPU'}, {platform.system()} {platform.machine()}"


def provenance() -> dict:
    """``{"commit": ..., "machine": ...}`` for a results file."""
    return {"commit": commit(), "machine": machine()}


def write_record(path, rec: dict, **dumps_kwargs) -> Path:
    """Add :func:`provenance` to the record `rec` (in place) and write it as indented JSON
    to `path` (its folder created); `dumps_kwargs` go to `json.dumps`. Returns the path."""
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    rec.update(provenance())
    out.write_text(json.dumps(rec, indent=2, **dumps_kwargs) + "\n")
    return out
