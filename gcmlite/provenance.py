"""Where results live and what made them: the data folder, the git revision, the processor.

Every room may import this module (it imports the standard library and torch only), so results files
record their provenance the same way wherever they are written.
"""
from __future__ import annotations

import platform
import subprocess
from pathlib import Path

import torch

__all__ = ["DATA", "ROOT", "git_revision", "cpu_name"]

#: The checkout gcmlite runs from, and its data folder (results files, floor plans, the VAE).
ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "data"


def cpu_name() -> str:
    """The processor, e.g. "AMD EPYC (x86_64, AVX2)": its model name, and the vector
    instructions torch's kernels use on it, on which the last bits of float results depend."""
    model = platform.processor() or "unknown processor"  # replaced by the model name on Linux
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{model} ({platform.machine()}, {torch.backends.cpu.get_cpu_capability()})"


def git_revision(root: Path | None = None) -> str:
    """The commit of the checkout gcmlite runs from (``git describe --always``; ``root``: of
    another checkout), with "-dirty" when its code differs from that commit ("unknown" outside
    git). Files under ``data/``, which runs and benchmarks write as they go, do not count: a run
    that follows another's results file is still a run of the committed code."""
    def git(*args: str) -> str:
        return subprocess.run(["git", *args], capture_output=True, text=True, check=True,
                              cwd=root or ROOT).stdout.strip()

    try:
        changed = git("status", "--porcelain", "--untracked-files=no", "--", ".", ":(exclude)data")
        return git("describe", "--always") + ("-dirty" if changed else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
