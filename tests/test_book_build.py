"""The book is built from the outputs nbval executed: the plugin that keeps them
(book/chapters/conftest.py) and the staging that refuses what it must not render (tests/stage_book.py)."""
import importlib.util
import shutil
import subprocess
import sys
from pathlib import Path

import nbformat
import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
CHAPTERS = sorted((ROOT / "book" / "chapters").glob("*.ipynb"))
_spec = importlib.util.spec_from_file_location("stage_book", ROOT / "tests" / "stage_book.py")
stage_book = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(stage_book)


def as_if_executed(folder: Path) -> Path:
    """The stored chapters with every code cell marked as run (no outputs), in folder."""
    folder.mkdir()
    for path in CHAPTERS:
        nb = nbformat.read(path, as_version=4)
        for k, cell in enumerate(c for c in nb.cells if c.cell_type == "code"):
            cell.execution_count = k + 1
        nb.metadata["gcmlite"] = {"seconds": 200.0, "cpu": "a test CPU", "scale": "quick"}
        nbformat.write(nb, folder / path.name)
    return folder


def test_staging_copies_the_executed_chapters_and_turns_execution_off(tmp_path):
    executed = as_if_executed(tmp_path / "executed")
    stage_book.stage(executed, tmp_path / "stage")
    config = yaml.safe_load((tmp_path / "stage" / "_config.yml").read_text())
    assert config["execute"]["execute_notebooks"] == "off"
    assert (tmp_path / "stage" / "_toc.yml").read_text() == (ROOT / "_toc.yml").read_text()
    assert (tmp_path / "stage" / "book" / "intro.md").exists()
    assert not (tmp_path / "stage" / "book" / "chapters" / "conftest.py").exists()
    for path in CHAPTERS:
        staged = nbformat.read(tmp_path / "stage" / "book" / "chapters" / path.name, as_version=4)
        ran = nbformat.read(executed / path.name, as_version=4)
        # the executed chapter, with its running time under its title
        title = ran.cells[0].source.split("\n")[0]
        note = "*Running this page takes about 3.5 minutes at the quick scale (measured when this book was built, "
        assert staged.cells[0].source.startswith(f"{title}\n\n{note}")
        assert staged.cells[1:] == ran.cells[1:]


def test_running_times_read_as_a_reader_would_say_them():
    assert [stage_book.running_time(s) for s in (0.2, 40, 89, 95, 200, 615)] == [
        "1 second", "40 seconds", "89 seconds", "1.5 minutes", "3.5 minutes", "10 minutes"]


def test_staging_refuses_a_chapter_without_its_running_time(tmp_path):
    executed = as_if_executed(tmp_path / "executed")
    nb = nbformat.read(executed / CHAPTERS[3].name, as_version=4)
    del nb.metadata["gcmlite"]
    nbformat.write(nb, executed / CHAPTERS[3].name)
    with pytest.raises(ValueError, match="no running time"):
        stage_book.stage(executed, tmp_path / "stage")


def test_staging_refuses_a_missing_chapter(tmp_path):
    executed = as_if_executed(tmp_path / "executed")
    (executed / CHAPTERS[0].name).unlink()
    with pytest.raises(SystemExit, match=f"{CHAPTERS[0].name}: not in"):
        stage_book.stage(executed, tmp_path / "stage")


def test_staging_refuses_a_chapter_whose_cells_changed(tmp_path):
    executed = as_if_executed(tmp_path / "executed")
    nb = nbformat.read(executed / CHAPTERS[1].name, as_version=4)
    nb.cells[-1].source += "\n# edited after the run"
    nbformat.write(nb, executed / CHAPTERS[1].name)
    with pytest.raises(SystemExit, match="cells differ"):
        stage_book.stage(executed, tmp_path / "stage")


def test_staging_refuses_a_chapter_with_unrun_cells(tmp_path):
    executed = as_if_executed(tmp_path / "executed")
    nb = nbformat.read(executed / CHAPTERS[2].name, as_version=4)
    next(c for c in nb.cells if c.cell_type == "code").execution_count = None
    nbformat.write(nb, executed / CHAPTERS[2].name)
    with pytest.raises(SystemExit, match=r"code cells \[0\] were not run"):
        stage_book.stage(executed, tmp_path / "stage")


def test_nbval_keeps_the_outputs_it_executed(tmp_path):
    nb = nbformat.v4.new_notebook(cells=[
        nbformat.v4.new_markdown_cell("# a page"),
        nbformat.v4.new_code_cell("print('hello')"),
        nbformat.v4.new_code_cell("6 * 7"),
        nbformat.v4.new_code_cell("raise ValueError('a failing check')"),
    ])
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    nbformat.write(nb, tmp_path / "page.ipynb")
    shutil.copy(ROOT / "book" / "chapters" / "conftest.py", tmp_path / "conftest.py")
    run = subprocess.run([sys.executable, "-m", "pytest", "--nbval-lax", "-p", "no:cacheprovider", "-q",
                          "--executed-into", str(tmp_path / "out"), "page.ipynb"],
                         cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert run.returncode == 1 and "1 failed, 2 passed" in run.stdout, run.stdout + run.stderr
    kept = nbformat.read(tmp_path / "out" / "page.ipynb", as_version=4)
    nbformat.validate(kept)
    hello, answer, failing = kept.cells[1:]
    assert hello.outputs[0].output_type == "stream" and hello.outputs[0].text == "hello\n"
    assert answer.outputs[0].output_type == "execute_result" and answer.outputs[0].data["text/plain"] == "42"
    assert answer.outputs[0].execution_count == answer.execution_count == 2
    assert failing.outputs[0].output_type == "error" and failing.outputs[0].ename == "ValueError"
    assert [c.source for c in kept.cells] == [c.source for c in nb.cells]
    info = kept.metadata["gcmlite"]
    assert info["scale"] == "quick" and info["cpu"] and 0 < info["seconds"] < 300
