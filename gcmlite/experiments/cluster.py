"""Running a sweep on a Ray cluster, and what a sweep at the paper's scale costs.

Each run is a Ray task with the CPUs its config asks for (``threads``). The task trains in a
scratch folder of its worker and returns the two files' bytes; the driver writes them where
:func:`run_all` would, so the workers need no shared disk and an interrupted sweep resumes
the same way. Every machine of the cluster runs the same checkout: the files record the
driver's revision. Ray is imported only when a sweep starts (``pip install .[ray]``).
"""
from __future__ import annotations

import json
import math
import os
import socket
import tempfile
import time
from collections import deque
from dataclasses import asdict
from pathlib import Path

from ..provenance import DATA, ROOT, git_revision
from ..rl import PPOConfig, train
from .sweeps import EXPERIMENTS, label

#: Where each run's log goes by default: LOGS/<folder name>/<subdir>/<label>_seed<k>.log.
LOGS = ROOT / "_build" / "logs"
POLL = 1.0  # seconds between the driver's looks at the cluster
RATE_WINDOW = 30.0  # seconds over which the display measures environment steps per second


class SweepFailed(RuntimeError):
    """Runs of a sweep raised; ``failed`` maps each one's results path to its error."""

    def __init__(self, failed: dict[Path, str], total: int, logs: Path):
        self.failed = failed
        super().__init__(f"{len(failed)} of {total} runs failed (logs in {logs}): "
                         + "; ".join(f"{path}: {error}" for path, error in failed.items()))


def _ray():
    try:
        import ray
    except ImportError as error:
        raise ImportError("running a sweep on Ray needs ray: pip install '.[ray]' or "
                          "pip install -r requirements-ray.txt") from error
    return ray


def run_ray(runs: dict[str, PPOConfig], folder: str | Path, address: str | None = None, skip_existing: bool = True,
            logs: str | Path | None = None) -> list[Path]:
    """Run configurations as Ray tasks; ``runs`` maps each run's results file in ``folder``
    (its :func:`run_path` there, e.g. "z16/gcm_spatial_seed0.json") to its config. The files
    are those :func:`run_all` writes; with ``skip_existing``, runs whose file exists are skipped.

    ``address``: the cluster's (None: that of ``ray start`` on this machine, or else a new local
    Ray; a Ray this process has joined already is used as it is). A run that raises is logged
    and the others go on; once all have ended, :class:`SweepFailed` names those that raised.
    ``logs``: the folder of the per-run logs (default ``LOGS/<folder name>``)."""
    ray = _ray()
    folder = Path(folder)
    logs = Path(logs) if logs else LOGS / folder.name
    revision = git_revision()  # the driver's, read once, as run_all does
    todo = {name: c for name, c in runs.items() if not (skip_existing and (folder / name).exists())}
    if not todo:  # a finished sweep: nothing to start a cluster for
        return [folder / name for name in runs]
    connect = not ray.is_initialized()
    if connect:
        ray.init(address=address)
    try:
        failed = _sweep(ray, todo, folder, logs, revision)
    finally:
        if connect:
            ray.shutdown()
    if failed:
        raise SweepFailed(failed, len(todo), logs)
    return [folder / name for name in runs]


def _sweep(ray, todo: dict[str, PPOConfig], folder: Path, logs: Path, revision: str) -> dict[Path, str]:
    """Send every run, then write each one's files as it ends and show the sweep's progress;
    returns the runs that raised, with their errors."""
    from tqdm.auto import tqdm

    tally = ray.remote(num_cpus=0)(Tally).remote()
    task = ray.remote(train_task)
    pending = {}
    for name, config in todo.items():
        log = (logs / name).with_suffix(".log")
        log.parent.mkdir(parents=True, exist_ok=True)
        log.write_text(f"{name}: {config.total_steps} steps, seed {config.seed}, revision {revision}\n")
        pending[task.options(num_cpus=config.threads).remote(config, name, revision, tally)] = name
    failed, ended, samples = {}, set(), deque()
    with tqdm(total=len(todo), unit="run") as bar:
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1, timeout=POLL)
            steps, lines = ray.get(tally.drain.remote())  # a task's reports all arrive before its result
            for name, new in lines.items():
                with open((logs / name).with_suffix(".log"), "a") as log:
                    log.writelines(line + "\n" for line in new)
            for ref in ready:
                name = pending.pop(ref)
                path, log = folder / name, (logs / name).with_suffix(".log")
                ended.add(name)
                try:
                    result, weights = ray.get(ref)
                except Exception as error:  # the run's own exception, or the loss of its worker
                    cause = getattr(error, "cause", None) or error
                    failed[path] = f"{type(cause).__name__}: {cause}"
                    with open(log, "a") as f:
                        f.write(f"failed:\n{error}\n")
                    bar.write(f"failed {path}: {failed[path]} (log: {log})")
                else:
                    _write(path.with_suffix(".pt"), weights)  # the JSON last: it marks the run done
                    _write(path, result)
                    seconds = json.loads(result)["metrics"][-1]["seconds"]
                    bar.write(f"wrote {path} ({seconds:.0f} s)")
                bar.update(1)
            now, total = time.monotonic(), sum(steps.values())
            samples.append((now, total))
            while now - samples[0][0] > RATE_WINDOW:
                samples.popleft()
            rate = (total - samples[0][1]) / (now - samples[0][0]) if now > samples[0][0] else 0.0
            bar.set_postfix_str(f"running {len(set(steps) - ended)}, failed {len(failed)}, {rate:,.0f} steps/s")
    return failed


def _write(path: Path, data: bytes):
    """Write a file whole or not at all (an interrupted write leaves no file of the name)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    part = path.with_name(path.name + ".part")
    part.write_bytes(data)
    os.replace(part, path)


class Tally:
    """The sweep's progress, kept by a Ray actor: tasks report to it, the driver drains it."""

    def __init__(self):
        self.steps: dict[str, int] = {}
        self.lines: dict[str, list[str]] = {}

    def report(self, name: str, line: str, steps: int | None = None):
        """A line for a run's log, and the env steps it has taken (None: as before)."""
        self.steps[name] = self.steps.get(name, 0) if steps is None else steps
        self.lines.setdefault(name, []).append(line)

    def drain(self) -> tuple[dict[str, int], dict[str, list[str]]]:
        """(env steps of every run that has started, log lines since the last drain)."""
        lines, self.lines = self.lines, {}
        return dict(self.steps), lines


def train_task(config: PPOConfig, name: str, revision: str, tally) -> tuple[bytes, bytes]:
    """One run, in a Ray worker: trains into a scratch folder and returns the JSON's and the
    weights' bytes, for the driver to write."""
    ray = _ray()
    tally.report.remote(name, f"started on {socket.gethostname()} (pid {os.getpid()})", 0)

    iterations = math.ceil(config.total_steps / (config.num_envs * config.num_steps))

    def report(row: dict) -> None:  # each iteration's env steps and return, to the driver
        ret = "-" if row["return_100"] is None else f"{row['return_100']:.1f}"
        tally.report.remote(name, f"iteration {row['iteration'] + 1}/{iterations}: {row['env_steps']} env steps, "
                                  f"return_100 {ret}, {row['seconds']:.0f} s", row["env_steps"])

    try:
        with tempfile.TemporaryDirectory() as scratch:
            out = Path(scratch) / Path(name).name
            train(config, out=out, revision=revision, on_iteration=report)
            return out.read_bytes(), out.with_suffix(".pt").read_bytes()
    finally:  # waited for, so the driver has every line of the run before its result
        ray.get(tally.report.remote(name, "ended"))


def estimate(experiment: str, data: str | Path = DATA) -> dict:
    """What the paper-scale sweep of an experiment costs, from the speed of its book-scale runs
    in ``data``/<experiment>: each paper run takes the mean core-seconds per env step of the
    book runs of its label and folder, else of its label, else of the whole experiment.

    Returns runs, steps (the env steps of a run; a set), files (book-scale files read),
    unmeasured (paper runs whose label has no book-scale file) and core_hours."""
    cost: dict[tuple[str, str], list[float]] = {}  # (label, subdir) -> [core-seconds, env steps]
    files = 0
    for path in sorted(Path(data, experiment).rglob("*.json")):
        result = json.loads(path.read_text())
        if "metrics" not in result or result["config"]["extra"].get("scale") != "book":
            continue
        last = result["metrics"][-1]
        c = cost.setdefault(_label(result["config"]), [0.0, 0])
        c[0] += last["seconds"] * result["config"].get("threads", 1)
        c[1] += last["env_steps"]
        files += 1
    if not files:
        raise ValueError(f"no book-scale results files in {Path(data, experiment)} to measure speed from")

    def per_step(match) -> float | None:
        costs = [c for key, c in cost.items() if match(key)]
        return sum(c[0] for c in costs) / sum(c[1] for c in costs) if costs else None

    runs = EXPERIMENTS[experiment]("paper")
    core_seconds, unmeasured = 0.0, 0
    for config in runs:
        run = _label(asdict(config))
        by_label = per_step(lambda key: key[0] == run[0])
        unmeasured += by_label is None
        core_seconds += config.total_steps * (per_step(lambda key: key == run) or by_label
                                              or per_step(lambda key: True))
    return {"runs": len(runs), "steps": {c.total_steps for c in runs}, "files": files, "unmeasured": unmeasured,
            "core_hours": core_seconds / 3600}


def _label(config: dict) -> tuple[str, str]:
    """(label, folder) of a run's config, as the runner names its file."""
    return label(config), config["extra"].get("subdir", "")


def estimate_table(experiments: list[str] | None = None, data: str | Path = DATA) -> str:
    """The estimates of :func:`estimate` as a Markdown table (the README's)."""
    rows = ["| experiment | runs | env steps per run | book-scale files measured | runs of an unmeasured model "
            "| core-hours | days on 2 cores |", "| --- | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for name in experiments or sorted(EXPERIMENTS):
        if not any(Path(data, name).rglob("*.json")):  # nothing to measure a speed from yet
            runs = EXPERIMENTS[name]("paper")
            steps = ", ".join(f"{s:,}" for s in sorted({c.total_steps for c in runs}))
            rows.append(f"| {name} | {len(runs)} | {steps} | 0 | {len(runs)} | not measured yet | |")
            continue
        e = estimate(name, data)
        steps = ", ".join(f"{s:,}" for s in sorted(e["steps"]))
        rows.append(f"| {name} | {e['runs']} | {steps} | {e['files']} | {e['unmeasured']} | {e['core_hours']:,.0f} "
                    f"| {e['core_hours'] / 48:,.1f} |")
    return "\n".join(rows)
