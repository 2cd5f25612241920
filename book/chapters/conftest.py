"""nbval, once: keep the outputs it executes, so that the book can be built from them.

`make test` runs every chapter under nbval with ``--executed-into DIR``; this plugin writes
each chapter, with the outputs its cells gave under nbval, to DIR/<chapter>.ipynb. The book
is then built from those files without executing anything again (``tests/stage_book.py``),
so CI runs each chapter once, not once for nbval and once more for the book. It also times
every cell, and records the chapter's total in the notebook's metadata (``gcmlite``: seconds,
processor, scale), which the staged book prints at the top of the chapter.
"""
import copy
import os
import time
from pathlib import Path

import nbformat
import pytest


def pytest_addoption(parser):
    parser.addoption("--executed-into", default=None, metavar="DIR",
                     help="write each notebook, with the outputs nbval executed, into DIR")


def pytest_configure(config):
    folder = config.getoption("executed_into")
    if folder:
        config.pluginmanager.register(KeepOutputs(Path(folder)), "keep-nbval-outputs")


class KeepOutputs:
    def __init__(self, folder: Path):
        self.folder = folder
        self.notebooks = {}  # notebook path -> {code cell number: outputs}
        self.seconds = {}  # notebook path -> seconds its cells took

    @pytest.hookimpl(hookwrapper=True)
    def pytest_runtest_call(self, item):
        start = time.perf_counter()
        yield  # the cell runs (and may fail); its outputs are kept either way
        outputs = getattr(item, "test_outputs", None)
        if outputs is None:
            return  # not an nbval cell, or it was skipped
        path = str(item.fspath)
        self.notebooks.setdefault(path, {})[item.cell_num] = outputs
        self.seconds[path] = self.seconds.get(path, 0.0) + time.perf_counter() - start

    def pytest_sessionfinish(self, session):
        self.folder.mkdir(parents=True, exist_ok=True)
        for path, cells in self.notebooks.items():
            nb = nbformat.read(path, as_version=4)
            count = 0
            for number, cell in enumerate(c for c in nb.cells if c.cell_type == "code"):
                if number not in cells:
                    continue  # not run: left without outputs, as stored
                count += 1  # the kernel runs the cells in order, once each
                cell.execution_count = count
                cell.outputs = [nbformat.from_dict(copy.deepcopy(dict(o))) for o in cells[number]]
                for output in cell.outputs:
                    if output.output_type == "execute_result":
                        output.execution_count = count
            from gcmlite.provenance import cpu_name

            nb.metadata["gcmlite"] = {"seconds": round(self.seconds.get(path, 0.0), 1), "cpu": cpu_name(),
                                      "scale": os.environ.get("GCMLITE_SCALE", "quick")}
            nbformat.write(nb, self.folder / Path(path).name)
