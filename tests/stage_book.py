"""Stage the book for a build from notebooks nbval has already executed (used by `make test`).

    python tests/stage_book.py EXECUTED STAGE

EXECUTED holds the chapters as nbval ran them (``pytest --nbval-lax --executed-into EXECUTED``,
see book/chapters/conftest.py). STAGE gets a copy of the book's sources (_config.yml, _toc.yml,
book/) with those executed chapters in place of the stored ones, and execution turned off, so
that ``jupyter-book build STAGE`` renders the outputs nbval produced instead of running every
chapter a second time. It refuses a chapter that is missing, whose cells differ from the stored
chapter's, or that has a code cell nbval did not run. Each staged chapter gets, under its
title, how long its cells took to run under nbval (book/chapters/conftest.py records it).
"""
import shutil
import sys
from pathlib import Path

import nbformat
import yaml

ROOT = Path(__file__).resolve().parents[1]


def stage(executed: Path, target: Path) -> None:
    problems = []
    chapters = sorted((ROOT / "book" / "chapters").glob("*.ipynb"))
    for stored in chapters:
        ran = executed / stored.name
        if not ran.exists():
            problems.append(f"{stored.name}: not in {executed} (did nbval run it?)")
            continue
        a, b = nbformat.read(stored, as_version=4), nbformat.read(ran, as_version=4)
        if [(c.cell_type, c.source) for c in a.cells] != [(c.cell_type, c.source) for c in b.cells]:
            problems.append(f"{stored.name}: its cells differ from those nbval ran")
        code = [cell for cell in b.cells if cell.cell_type == "code"]
        unrun = [k for k, cell in enumerate(code) if cell.execution_count is None]
        if unrun:
            problems.append(f"{stored.name}: code cells {unrun} were not run")
    if problems:
        sys.exit("cannot stage the book:\n  " + "\n  ".join(problems))

    if target.exists():
        shutil.rmtree(target)
    shutil.copytree(ROOT / "book", target / "book", ignore=shutil.ignore_patterns(
        "*.ipynb", "conftest.py", "__pycache__", ".ipynb_checkpoints", "_build"))
    for stored in chapters:
        nb = nbformat.read(executed / stored.name, as_version=4)
        add_running_time(nb)
        nbformat.write(nb, target / "book" / "chapters" / stored.name)
    shutil.copy(ROOT / "_toc.yml", target / "_toc.yml")
    config = yaml.safe_load((ROOT / "_config.yml").read_text())
    config["execute"]["execute_notebooks"] = "off"  # the outputs are nbval's
    (target / "_config.yml").write_text(yaml.safe_dump(config, sort_keys=False))
    print(f"staged the book in {target}: {len(chapters)} chapters with the outputs nbval executed")


def running_time(seconds: float) -> str:
    """'40 seconds', '3 minutes' (to the nearest half minute past one minute)."""
    if seconds < 90:
        n = max(1, round(seconds))
        return "1 second" if n == 1 else f"{n} seconds"
    minutes = round(seconds / 30) / 2
    return f"{minutes:g} minutes"


def add_running_time(nb) -> None:
    """Put how long the chapter's cells took under its title (the first markdown line)."""
    info = nb.metadata.get("gcmlite")
    if not info:
        raise ValueError("the executed chapter has no running time (metadata 'gcmlite'); run it under "
                         "pytest --nbval-lax --executed-into")
    first = next(c for c in nb.cells if c.cell_type == "markdown")
    title, _, rest = first.source.partition("\n")
    note = (f"*Running this page takes about {running_time(info['seconds'])} at the {info['scale']} scale "
            f"(measured when this book was built, one core, {info['cpu']}).*")
    first.source = f"{title}\n\n{note}\n{rest}"


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    stage(Path(sys.argv[1]), Path(sys.argv[2]))
