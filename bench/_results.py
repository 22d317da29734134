"""Shared helper of the benchmarks: replace one section of bench/RESULTS.md."""

from __future__ import annotations

import os
import platform
import subprocess
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # pragma: no cover
    import numpy as np


def cpu_model() -> str:
    """The CPU model name from /proc/cpuinfo (the platform's processor string elsewhere)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def load_average() -> float:
    """One-minute load average (NaN where unavailable)."""
    try:
        return os.getloadavg()[0]
    except (AttributeError, OSError):
        return float("nan")


def machine_line() -> str:
    """Date, CPU model, core count and load average, for the head of a results section."""
    date = subprocess.run(["date", "-u"], capture_output=True, text=True).stdout.strip()
    load = ", ".join(f"{x:.2f}" for x in os.getloadavg())
    return f"{date}; {cpu_model()}, {os.cpu_count()} cores; load average {load}"


def write_section(path: Path, head: str, body: str) -> None:
    """Replace (or append) the section starting with ``head`` (a ``## `` line) in ``path``."""
    text = path.read_text() if path.exists() else "# Benchmark results\n"
    section = f"{head}\n\n{body.rstrip()}\n"
    if head in text:
        start = text.index(head)
        nxt = text.find("\n## ", start + len(head))
        text = text[:start] + section + (text[nxt:] if nxt != -1 else "")
    else:
        text = text.rstrip() + "\n\n" + section
    path.write_text(text)


def ranks(x: np.ndarray) -> np.ndarray:
    """Ranks 1..n of a 1-D array; ties get their average rank."""
    import numpy as np

    order = np.argsort(x, kind="stable")
    out = np.empty(len(x))
    out[order] = np.arange(1, len(x) + 1)
    for v in np.unique(x):
        tie = x == v
        if tie.sum() > 1:
            out[tie] = out[tie].mean()
    return out


def spearman(a: list[float], b: list[float]) -> float:
    """Spearman's ρ (Pearson correlation of average ranks); NaN when either side is constant."""
    import numpy as np

    ra, rb = ranks(np.asarray(a, float)), ranks(np.asarray(b, float))
    if ra.std() == 0 or rb.std() == 0:
        return float("nan")
    return float(np.corrcoef(ra, rb)[0, 1])


def spearman_p_exact(a: list[float], b: list[float]) -> float:
    """Two-sided exact permutation p-value of Spearman's ρ (all n! orders of ``b``; n ≤ 9), NaN if undefined."""
    import itertools
    import math

    n = len(a)
    if n > 9:
        raise ValueError(f"exact p needs n <= 9, got {n}")
    rho = spearman(a, b)
    if math.isnan(rho):
        return float("nan")
    hits = total = 0
    for perm in itertools.permutations(b):
        r = spearman(a, list(perm))
        total += 1
        hits += (not math.isnan(r)) and abs(r) >= abs(rho) - 1e-12
    return hits / total


def read_jsonl(path: Path) -> list[dict]:
    """The records of a JSON-lines file (none if it does not exist); a torn last line is ignored."""
    import json

    if not path.exists():
        return []
    out = []
    for line in path.read_text().splitlines():
        if line.strip():
            try:
                out.append(json.loads(line))
            except json.JSONDecodeError:
                continue
    return out
