"""Stage the book for a build from notebooks nbval has already executed (used by `make test`).

    python tests/stage_book.py EXECUTED STAGE

EXECUTED holds the chapters as nbval ran them (``pytest --nbval-lax --executed-into EXECUTED``,
see book/chapters/conftest.py). STAGE gets a copy of the book's sources (_config.yml, _toc.yml,
book/) with those executed chapters in place of the stored ones, and execution turned off, so
that ``jupyter-book build STAGE`` renders the outputs nbval produced instead of running every
chapter a second time. It refuses a chapter that is missing, whose cells differ from the stored
chapter's, or that has a code cell nbval did not run.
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
        shutil.copy(executed / stored.name, target / "book" / "chapters" / stored.name)
    shutil.copy(ROOT / "_toc.yml", target / "_toc.yml")
    config = yaml.safe_load((ROOT / "_config.yml").read_text())
    config["execute"]["execute_notebooks"] = "off"  # the outputs are nbval's
    (target / "_config.yml").write_text(yaml.safe_dump(config, sort_keys=False))
    print(f"staged the book in {target}: {len(chapters)} chapters with the outputs nbval executed")


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    stage(Path(sys.argv[1]), Path(sys.argv[2]))
