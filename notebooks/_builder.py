"""Shared builder of the generated notebooks (``_make_NN.py``): collect markdown and code
cells, then execute them with the ``python3`` kernel (storing the outputs) and write the
``.ipynb``.  ``--no-execute`` writes the cells without outputs."""

import sys
from pathlib import Path

import nbformat
from nbformat.v4 import new_code_cell, new_markdown_cell, new_notebook

HERE = Path(__file__).resolve().parent


class Notebook:
    def __init__(self, filename: str):
        self.target = HERE / filename
        self.cells = []

    def md(self, text: str) -> None:
        self.cells.append(new_markdown_cell(text.strip()))

    def code(self, text: str) -> None:
        self.cells.append(new_code_cell(text.strip()))

    def build(self, argv=None, timeout: int = 600) -> None:
        argv = sys.argv[1:] if argv is None else argv
        nb = new_notebook(cells=self.cells, metadata={
            "kernelspec": {"name": "python3", "display_name": "Python 3", "language": "python"}})
        if "--no-execute" not in argv:
            from nbclient import NotebookClient

            NotebookClient(nb, timeout=timeout, kernel_name="python3",
                           resources={"metadata": {"path": str(HERE)}}).execute()
        nbformat.validate(nb)
        nbformat.write(nb, self.target)
        print(f"wrote {self.target}")
