"""Shared helper of the benchmarks: replace one section of bench/RESULTS.md."""

from __future__ import annotations

import os
import platform
import subprocess
from pathlib import Path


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
