"""Check the built book: every chapter page exists, shows its figures, says how long it takes
to run, and holds no error; the API reference page documents the core.

Run by `make test` after the book build: python tests/check_book_html.py _build/html
"""
import json
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main(html_dir: str) -> None:
    html = Path(html_dir)
    problems = []
    for nb_path in sorted((ROOT / "book" / "chapters").glob("*.ipynb")):
        page = html / "book" / "chapters" / f"{nb_path.stem}.html"
        if not page.exists():
            problems.append(f"{page} was not built")
            continue
        text = page.read_text()
        source = "".join("".join(c["source"]) for c in json.loads(nb_path.read_text())["cells"])
        expected = len(re.findall(r"plt\.show\(\)", source))
        images = len(re.findall(r"<img ", text))
        if images < expected:
            problems.append(f"{page.name}: {images} figures shown, but the notebook draws {expected}")
        if "Running this page takes about" not in text:
            problems.append(f"{page.name}: the page does not say how long it takes to run")
        if "Traceback (most recent call last)" in text:
            problems.append(f"{page.name}: an error traceback is in the page")
    api = html / "book" / "api.html"
    documented = ("gcmlite.GCM.forward", "gcmlite.GraphState", "gcmlite.core.priors.TemporalPrior",
                  "gcmlite.core.learned.LearnedPrior", "gcmlite.core.fused.shifted_graph_conv")
    if not api.exists():
        problems.append(f"{api} was not built")
    else:
        text = api.read_text()
        problems += [f"api.html: {name} is not documented" for name in documented if f'id="{name}"' not in text]
    if problems:
        sys.exit("book check failed:\n  " + "\n  ".join(problems))
    print(f"book check: every chapter page built, with its figures and running time; the API reference documents the core")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "_build/html")
