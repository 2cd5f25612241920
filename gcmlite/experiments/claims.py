"""The paper's claims for an experiment, each with our result, a verdict computed from the
results files, and the most likely cause of a difference.

    python -m gcmlite.experiments.claims              # data/claims/<experiment>.json, every experiment
    python -m gcmlite.experiments.claims cartpole     # one

The chapters compute the same tables with the same functions, and tests/test_claims.py checks
that the files in data/claims are what the results files in data/ give today, so the book's
"What reproduced" page, which gathers the files, cannot fall behind the chapters. A verdict is
"holds", "fails", or "open" while a run it needs is missing.
"""
from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np

from ..provenance import DATA
from .floors import gap_closed, load_floors
from .runner import load_runs
from .summaries import curve, stability, steps_to_reach
from .sweeps import CARTPOLE

NAMES = {"gcm": "GCM", "gcml": "GCML", "mlp": "MLP", "lstm": "LSTM", "gru": "GRU", "gtrxl": "GTrXL", "dnc": "DNC"}


def _two(x: float) -> str:
    return f"{round(x, 2) + 0.0:.2f}"  # + 0.0: no "-0.00"


def run_summary(results: list[dict], floor: float, ceiling: float, reach: float = 195.0) -> dict:
    """Over one model's seeds: how many reach ``reach``, the median steps to it, the worst
    seed's share of iterations that stay solved (:func:`stability`), and the share of the
    memory gap the mean of the last ten iterations closes."""
    steps = [steps_to_reach(r, reach) for r in results]
    held = [stability(r, reach) for r, s in zip(results, steps) if math.isfinite(s)]
    final = [float(np.mean(curve(r)[1][-10:])) for r in results]
    return {"reached": sum(map(math.isfinite, steps)), "seeds": len(results),
            "median_steps": float(np.median(steps)) if steps else math.nan,
            "worst_stability": min(held) if held else math.nan,
            "final": float(np.mean(final)) if final else math.nan,
            "gap": gap_closed(float(np.mean(final)), floor, ceiling) if final else math.nan}


def cartpole_claims(data: str | Path = DATA) -> dict:
    """Stateless CartPole at book scale (seeds 0-2 of data/cartpole), against the floor and
    ceiling of data/floors/cartpole.json."""
    book = CARTPOLE["book"]
    runs = load_runs(Path(data) / "cartpole")
    players = load_floors("cartpole", data)["players"]
    floor, ceiling = players["memoryless"]["mean"], players["perfect"]["mean"]
    main = {m: [r for r in runs.get(m, []) if r["config"]["seed"] in book["seeds"]] for m in book["models"]}
    table = {m: run_summary(rs, floor, ceiling) for m, rs in main.items() if rs}
    complete = [m for m in table if table[m]["seeds"] == len(book["seeds"])]
    missing = [m for m in book["models"] if m not in complete]
    reliable = [m for m in complete if table[m]["reached"] == len(book["seeds"])]
    legacy = load_runs(Path(data) / "cartpole_harness" / "legacy")
    legacy_reached = {m: run_summary(legacy[m], floor, ceiling)["reached"] for m in ("gcm", "lstm") if m in legacy}
    harness = (f"the harness: under the first one (no normalisation of inputs or returns, as in the paper's "
               f"RLlib settings) GCM reached 195 on {legacy_reached.get('gcm', '?')} of 3 seeds and the LSTM "
               f"on {legacy_reached.get('lstm', '?')} (data/cartpole_harness/legacy)")

    def verdict(ok: bool) -> str:
        return "holds" if ok else "fails"

    if "gcm" in complete and any(m != "gcm" for m in reliable):
        only_gcm = "fails"  # another model solves every seed: no missing run can save it
    else:
        only_gcm = "open" if missing else verdict(reliable == ["gcm"])
    gcm, mlp, lstm = (table.get(m, {}) for m in ("gcm", "mlp", "lstm"))
    claims = [
        {"claim": "memory matters: the MLP is the lower bound",
         "ours": f"the MLP closes {_two(mlp['gap'])} of the memory gap, GCM {_two(gcm['gap'])}",
         "verdict": verdict(gcm["gap"] > mlp["gap"] + 0.5),
         "cause": "the MLP sees no velocity, the task's missing half"},
        {"claim": "only GCM reliably reaches 195",
         "ours": "every seed reaches 195: " + ", ".join(NAMES[m] for m in reliable)
                 + (f" (not yet run: {', '.join(NAMES[m] for m in missing)})" if missing else ""),
         "verdict": only_gcm, "cause": harness},
        {"claim": "the LSTM does not reliably reach 195",
         "ours": f"LSTM: {lstm['reached']} of {lstm['seeds']} seeds",
         "verdict": verdict(lstm["reached"] < lstm["seeds"]), "cause": harness},
        {"claim": "the LSTM works nearly as well as GCM",
         "ours": f"gap closed: LSTM {_two(lstm['gap'])}, GCM {_two(gcm['gap'])}",
         "verdict": verdict(abs(lstm["gap"] - gcm["gap"]) < 0.1),
         "cause": "a temporal prior suits the task, and a general memory finds one"},
    ]
    return {"experiment": "cartpole", "title": "Experiment 1: stateless CartPole", "chapter": "07_stateless_cartpole",
            "floor": floor, "ceiling": ceiling, "models": table, "claims": claims}


CLAIMS = {"cartpole": cartpole_claims}


def load_claims(experiment: str, data: str | Path = DATA) -> dict:
    """data/claims/<experiment>.json, written by ``python -m gcmlite.experiments.claims``."""
    path = Path(data) / "claims" / f"{experiment}.json"
    if not path.exists():
        raise FileNotFoundError(f"no claims at {path}; run `python -m gcmlite.experiments.claims {experiment}`")
    return json.loads(path.read_text())


def as_json(claims: dict) -> dict:
    """The claims as their file holds them (NaN and infinity as null, floats rounded)."""
    def clean(x):
        if isinstance(x, dict):
            return {k: clean(v) for k, v in x.items()}
        if isinstance(x, list):
            return [clean(v) for v in x]
        if isinstance(x, float):
            return round(x, 6) if math.isfinite(x) else None
        return x
    return clean(claims)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description="Write the paper's claims, checked against our results.")
    parser.add_argument("experiments", nargs="*", help=f"any of {', '.join(CLAIMS)} (default: every one)")
    parser.add_argument("--data", default=str(DATA))
    args = parser.parse_args(argv)
    unknown = sorted(set(args.experiments) - set(CLAIMS))
    if unknown:
        parser.error(f"unknown experiments {unknown}; choose from {list(CLAIMS)}")
    out = Path(args.data) / "claims"
    out.mkdir(parents=True, exist_ok=True)
    for name in args.experiments or CLAIMS:
        claims = as_json(CLAIMS[name](args.data))
        (out / f"{name}.json").write_text(json.dumps(claims, indent=1) + "\n")
        print(f"{name}: {out / (name + '.json')}")
        for c in claims["claims"]:
            print(f"  {c['verdict']:5s}  {c['claim']}")


if __name__ == "__main__":
    main()
