"""What the chapters read from results files: curves, a run's final return, confidence bands
over seeds, steps to reach a return, and how well a solved run holds it."""
from __future__ import annotations

import math
import warnings

import numpy as np


def curve(result: dict, key: str = "return_100") -> tuple[np.ndarray, np.ndarray]:
    """(env steps, metric) of one run, NaN where the metric is not defined yet."""
    m = result["metrics"]
    steps = np.array([row["env_steps"] for row in m], dtype=float)
    values = np.array([np.nan if row[key] is None else row[key] for row in m], dtype=float)
    return steps, values


#: A run's final return is the mean of its metric over this many last iterations.
FINAL_ITERATIONS = 10


def final_return(result: dict, key: str = "return_100") -> float:
    """The mean of the metric over the run's last FINAL_ITERATIONS iterations."""
    return float(np.mean(curve(result, key)[1][-FINAL_ITERATIONS:]))


# Two-sided 90% Student t quantiles t_{0.95, dof} for small samples (dof = seeds - 1).
T_95 = {1: 6.314, 2: 2.920, 3: 2.353, 4: 2.132, 5: 2.015, 6: 1.943, 7: 1.895, 8: 1.860, 9: 1.833}


def confidence_band(results: list[dict], key: str = "return_100"):
    """Mean over seeds and its 90% confidence interval (Student t), per iteration.

    Returns (steps, mean, low, high); with one seed the band is the curve itself."""
    curves = [curve(r, key) for r in results]
    n = min(len(s) for s, _ in curves)
    steps = curves[0][0][:n]
    values = np.stack([v[:n] for _, v in curves])  # (seeds, iterations)
    with warnings.catch_warnings():  # iterations before any episode ended are NaN for every seed
        warnings.simplefilter("ignore", RuntimeWarning)
        mean = np.nanmean(values, axis=0)
        if len(results) < 2:
            return steps, mean, mean, mean
        half = T_95[len(results) - 1] * np.nanstd(values, axis=0, ddof=1) / math.sqrt(len(results))
    return steps, mean, mean - half, mean + half


def steps_to_reach(result: dict, threshold: float = 195.0, key: str = "return_100") -> float:
    """Environment steps until the metric first reaches the threshold (inf if never)."""
    steps, values = curve(result, key)
    hit = np.nonzero(values >= threshold)[0]
    return float(steps[hit[0]]) if len(hit) else math.inf


def stability(result: dict, reach: float = 195.0, hold: float = 190.0, key: str = "return_100") -> float:
    """After a run first reaches ``reach``, the share of its remaining iterations (that one
    included) whose metric is at least ``hold``; NaN if it never reaches ``reach``."""
    _, values = curve(result, key)
    hit = np.nonzero(values >= reach)[0]
    if not len(hit):
        return math.nan
    return float(np.mean(values[hit[0]:] >= hold))
