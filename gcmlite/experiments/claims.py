"""The paper's claims for an experiment, each with our result, a verdict computed from the
results files, and the most likely cause of a difference.

    python -m gcmlite.experiments.claims              # data/claims/<experiment>.json, every experiment
    python -m gcmlite.experiments.claims cartpole     # one

Where the paper orders models ("the spatial prior performs best"), a pair is read by the
strict test: model a ends *clearly above* model b when a's worst seed ends above b's best
(:func:`clearly_above`, on each run's final return). A claim about several pairs holds when
every pair does, fails when one pair with its seeds does not, and is open while a pair lacks
its seeds (:func:`pairs_verdict`).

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
from .floors import gap_closed, load_floors, memoryless_floor
from .runner import load_runs
from .summaries import final_return, stability, steps_to_reach
from .sweeps import CARTPOLE, CONCENTRATION, NAVIGATION, PLACES

NAMES = {"gcm": "GCM", "gcml": "GCML", "mlp": "MLP", "lstm": "LSTM", "gru": "GRU", "gtrxl": "GTrXL", "dnc": "DNC"}


def _two(x: float) -> str:
    return f"{round(x, 2) + 0.0:.2f}"  # + 0.0: no "-0.00"


def run_summary(results: list[dict], floor: float, ceiling: float, reach: float = 195.0) -> dict:
    """Over one model's seeds: how many reach ``reach``, the median steps to it, the worst
    seed's share of iterations that stay solved (:func:`stability`), and the share of the
    memory gap the mean of the last ten iterations closes."""
    steps = [steps_to_reach(r, reach) for r in results]
    held = [stability(r, reach) for r, s in zip(results, steps) if math.isfinite(s)]
    final = [final_return(r) for r in results]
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
    normalised = load_runs(Path(data) / "cartpole_harness" / "normalised").get("lstm", [])
    if len(normalised) == len(book["seeds"]):
        harness += (f"; that harness with normalisation added takes the LSTM there on "
                    f"{run_summary(normalised, floor, ceiling)['reached']} of 3 (data/cartpole_harness/normalised)")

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


def clearly_above(a: list[float], b: list[float]) -> bool:
    """The strict test: a's worst seed ends above b's best."""
    return min(a) > max(b)


def compare(a: list[float], b: list[float]) -> str:
    """The strict test both ways: "above" (a's worst seed ends above b's best), "below" (a's
    best ends below b's worst), else "overlaps"."""
    return "above" if clearly_above(a, b) else "below" if clearly_above(b, a) else "overlaps"


def pairs_verdict(finals: dict[str, list[float]], pairs, seeds: int) -> str:
    """Does each a of ``pairs`` end clearly above its b? "fails" once a pair whose models both
    have ``seeds`` seeds says no, "open" while a pair lacks them and none says no, else "holds"."""
    known = [clearly_above(finals[a], finals[b]) for a, b in pairs
             if len(finals.get(a, [])) >= seeds and len(finals.get(b, [])) >= seeds]
    if not all(known):
        return "fails"
    return "holds" if len(known) == len(pairs) else "open"


def _negated(verdict: str) -> str:
    return {"holds": "fails", "fails": "holds", "open": "open"}[verdict]


def _over_sizes(by_size: dict[int, str]) -> str:
    """A claim made for every size: it fails where one size fails, holds where all hold."""
    verdicts = set(by_size.values())
    return "fails" if "fails" in verdicts else "holds" if verdicts == {"holds"} else "open"


#: The paper's navigation claims (its Figures 5 and 6 and their discussion): each a claim, the
#: pairs (a, b) in which a must end clearly above b, and whether the claim is the negation
#: (the dense prior is *not* clearly above the empty one).
NAVIGATION_PRIORS = ("gcm_empty", "gcm_dense", "gcm_temporal", "gcm_learned", "gcm_flatlocal", "gcm_flatglobal")
NAVIGATION_CLAIMS = (
    ("the spatial prior performs best", [("gcm_spatial", p) for p in NAVIGATION_PRIORS], False),
    ("the dense prior does about as badly as the empty one", [("gcm_dense", "gcm_empty")], True),
    ("two graph layers beat one: GCM above FlatGlobal", [("gcm_spatial", "gcm_flatglobal")], False),
    ("GCM with the human prior beats the learned prior", [("gcm_spatial", "gcm_learned")], False),
    ("GCM beats the other memory models", [("gcm_spatial", m) for m in ("mlp", "lstm", "gtrxl")], False),
)


def _pairs_table(folder: Path, plan: dict[int, tuple[str, ...]], seeds: int, players: dict[int, dict],
                 subdir: str, paper_claims, size_name: str) -> tuple[dict, list[dict]]:
    """Per size (the folder ``subdir.format(size)``): each model's final returns and share of the
    gap between the size's floor and ceiling (``players[size]``), and the paper's claims."""
    finals, table = {}, {}
    plan = dict(sorted(plan.items()))
    for z, labels in plan.items():
        runs = load_runs(folder / subdir.format(z))
        finals[z] = {m: [final_return(r) for r in runs[m]] for m in labels if m in runs}
        floor = memoryless_floor(players[z]["memoryless"]["mean"], finals[z].get("mlp", []))
        ceiling = players[z]["perfect"]["mean"]
        table[z] = {"floor": floor, "ceiling": ceiling, "models": {
            m: {"seeds": len(v), "final": float(np.mean(v)), "gap": gap_closed(float(np.mean(v)), floor, ceiling)}
            for m, v in finals[z].items()}}
    claims = []
    for claim, pairs, negate in paper_claims:
        by_size = {}
        for z, labels in plan.items():
            asked = [(a, b) for a, b in pairs if a in labels and b in labels]
            if asked:
                v = pairs_verdict(finals[z], asked, seeds)
                by_size[z] = _negated(v) if negate else v
        if not by_size:
            continue
        missing = sorted({m for z in by_size for pair in pairs for m in pair
                          if m in plan[z] and len(finals[z].get(m, [])) < seeds})
        # the pairs with their seeds that decide against the claim
        against = [f"{size_name} = {z}: {a} ({np.mean(finals[z][a]):.2f}) "
                   + ("clearly above" if negate else "not clearly above") + f" {b} ({np.mean(finals[z][b]):.2f})"
                   for z, labels in plan.items() for a, b in pairs if a in labels and b in labels
                   and min(len(finals[z].get(a, [])), len(finals[z].get(b, []))) >= seeds
                   and clearly_above(finals[z][a], finals[z][b]) == negate]
        claims.append({"claim": claim, "by_size": {str(z): v for z, v in by_size.items()},
                       "ours": "; ".join(f"{size_name} = {z}: {v}" for z, v in by_size.items()),
                       "verdict": _over_sizes(by_size), "missing": missing, "against": against})
    return table, claims


def _causes(claims: list[dict], cause: str) -> list[dict]:
    """Each claim's most likely cause: ``cause`` where the runs decide it, else the missing runs."""
    for c in claims:
        missing, against = c.pop("missing"), c.pop("against", [])
        if c["verdict"] == "open":
            c["cause"] = f"runs with fewer than three seeds: {', '.join(missing)}"
        elif c["verdict"] == "fails" and against:  # what decides it (the first pairs), then why
            more = f"; and {len(against) - 3} more pairs" if len(against) > 3 else ""
            c["cause"] = "; ".join(against[:3]) + more + f". {cause[0].upper()}{cause[1:]}"
        else:
            c["cause"] = cause
    return claims


def navigation_claims(data: str | Path = DATA) -> dict:
    """Navigation in the paper's world at book scale (data/navigation, the first harness), read
    by the strict test at each size, against the floors of data/floors/navigation.json."""
    book = NAVIGATION["book"]
    players = load_floors("navigation", data)["navigation"]["players"]
    plan = {z: book["models"] for z in book["sizes"]}
    table, claims = _pairs_table(Path(data) / "navigation", plan, len(book["seeds"]), {z: players for z in plan},
                                 "z{}", NAVIGATION_CLAIMS, "|z|")
    best = max((m["gap"], name, z) for z, t in table.items() for name, m in t["models"].items()
               if name.startswith("gcm_"))
    share = players["memoryless"]["mean"] / players["perfect"]["mean"]
    _causes(claims, f"a walker without memory already scores {share:.0%} of what perfect memory scores in our world, "
                    f"and no GCM closes more than {best[0]:.0%} of the rest ({best[1]}, |z| = {best[2]}): the models "
                    "differ in how well they learn to walk more than in what they remember (Chapter 9's probe finds "
                    "no memory of places in their beliefs)")
    return {"experiment": "navigation", "title": "Experiment 3: navigation, the paper's world (first harness)",
            "chapter": "09_navigation", "floor": players["memoryless"]["mean"], "ceiling": players["perfect"]["mean"],
            "sizes": {str(z): t for z, t in table.items()}, "claims": claims}


def places_claims(data: str | Path = DATA) -> dict:
    """Navigation in the places world at book scale (data/places: today's harness with the
    paper's navigation batch and return, sweeps.PLACES_SWEEP), read by the strict test at each
    size, against the floors of data/floors/navigation.json."""
    book = PLACES["book"]
    players = load_floors("navigation", data)["places"]["players"]
    table, claims = _pairs_table(Path(data) / "places", book["runs"], len(book["seeds"]),
                                 {z: players for z in book["runs"]}, "z{}", NAVIGATION_CLAIMS, "|z|")
    gaps = [(v["gap"], m, z) for z, t in table.items() for m, v in t["models"].items()]
    best = max((g for g in gaps if g[1].startswith("gcm_")), default=None)
    other = max((g for g in gaps if not g[1].startswith("gcm_")), default=None)
    found = "; ".join(f"the best {kind}, {g[1]} at |z| = {g[2]}, closes {g[0]:.0%} of the memory gap"
                      for kind, g in (("GCM", best), ("other model", other)) if g)
    spatial = table.get(32, {}).get("models", {}).get("gcm_spatial")
    if spatial:
        found += (f"; the paper's spatial GCM closes {spatial['gap']:.0%}: its prior links what was seen around where "
                  "the agent stands, while a step asks what lies ahead (Chapter 9's detectors)")
    steps = book["total_steps"]
    budget = f"{steps / 1e6:g}M" if steps >= 1_000_000 else f"{steps // 1000}k"
    _causes(claims, f"at {budget} steps {found}")
    return {"experiment": "places", "title": "Experiment 3 in a world where memory pays: places",
            "chapter": "09_navigation", "floor": players["memoryless"]["mean"], "ceiling": players["perfect"]["mean"],
            "sizes": {str(z): t for z, t in table.items()}, "claims": claims}


#: The paper's concentration claims (its Figure 4 and its discussion), as NAVIGATION_CLAIMS.
#: "gcm_identity" is the paper's GCM: the temporal and identity priors, sum aggregation.
CONCENTRATION_CLAIMS = (
    ("GCM with the identity prior beats every other model",
     [("gcm_identity", m) for m in ("gcm_temporal", "mlp", "lstm", "gtrxl", "gcml")], False),
    ("the identity prior helps: GCM above GCM with the temporal prior alone", [("gcm_identity", "gcm_temporal")], False),
    ("the gap to the LSTM widens from CartPole: GCM above the LSTM", [("gcm_identity", "lstm")], False),
    ("memory matters: every memory above the MLP",
     [(m, "mlp") for m in ("gcm_identity", "gcm_temporal", "lstm", "gtrxl", "gcml")], False),
)


def concentration_claims(data: str | Path = DATA, folder: str = "concentration") -> dict:
    """The concentration game at book scale (``data/<folder>/n<cards>``; data/concentration is
    today's harness, data/concentration_legacy the first one), read by the strict test at each
    number of cards, against the floors of data/floors/concentration.json."""
    book = CONCENTRATION["book"]
    floors = load_floors("concentration", data)
    plan = {n: book["models"] for n in book["cards"]}
    table, claims = _pairs_table(Path(data) / folder, plan, len(book["seeds"]),
                                 {n: floors[f"n{n}"]["players"] for n in plan}, "n{}", CONCENTRATION_CLAIMS, "n")
    gaps = [(v["gap"], m, n) for n, t in table.items() for m, v in t["models"].items()]
    best = max((g for g in gaps if g[1].startswith("gcm_")), default=None)
    paper = max((g for g in gaps if g[1] == "gcm_identity"), default=None)
    found = "; ".join(f"{what}, {g[1]} at n = {g[2]}, closes {g[0]:.0%} of the memory gap"
                      for what, g in (("the paper's GCM at its best", paper), ("the best GCM", best)) if g)
    legacy = folder.endswith("legacy")
    saturation = ("; with sum aggregation the identity prior's growing neighbourhoods saturate the first layer "
                  "(Chapter 8)") if legacy else ""  # measured on the first harness's agents
    _causes(claims, f"at {book['total_steps'] // 1000}k steps {found}{saturation}{_emptied(data, folder)}")
    harness = "the first harness" if legacy else "today's harness"
    return {"experiment": "concentration", "title": f"Experiment 2: the concentration game ({harness})",
            "chapter": "08_concentration", "folder": folder,
            "sizes": {str(n): t for n, t in table.items()}, "claims": claims}


def _emptied(data, folder: str) -> str:
    """What the agents of ``folder`` keep of their return with their memory emptied before every
    step (data/behaviour/concentration.json, Chapter 8), as a clause; "" if they were not played."""
    path = Path(data) / "behaviour" / "concentration.json"
    if not path.exists():
        return ""
    kept = {}
    for key, v in json.loads(path.read_text())["agents"].items():
        where, run = key.rsplit("/", 1)
        if where.rsplit("/", 1)[0] == folder and v["memory"]["return"] > 0:
            model = run.split("_seed")[0]
            group = "GCM" if model.startswith("gcm_") else NAMES.get(model, model)
            kept.setdefault(group, []).append(v["forget"]["return"] / v["memory"]["return"])
    parts = [(g, f"{min(k):.0%} to {max(k):.0%}") for g, k in sorted(kept.items()) if g != "MLP"]
    if not parts:
        return ""
    (first, share), rest = parts[0], parts[1:]
    return (f"; with their memory emptied before every step, {first}s keep {share} of their return"
            + "".join(f", {g}s {share}" for g, share in rest))


CLAIMS = {"cartpole": cartpole_claims, "concentration": concentration_claims, "navigation": navigation_claims,
          "places": places_claims}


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
