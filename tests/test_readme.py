"""The README's Python example runs as written (in a scratch directory that holds the cases)."""
import os
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def readme_python_example():
    """The indented code block under the README's '## Python' heading."""
    text = (ROOT / "README.md").read_text()
    section = text.split("\n## Python\n", 1)[1].split("\n## ", 1)[0]
    block = re.search(r"\n((?:    .*\n|\n)+)", section).group(1)
    return "\n".join(line[4:] for line in block.splitlines()).strip() + "\n"


def test_the_example_is_found():
    code = readme_python_example()
    assert code.startswith("import taichi_mps as tm") and "tm.run(" in code and "sim.step()" in code


@pytest.mark.slow
def test_readme_python_example_runs(tmp_path, capsys):
    (tmp_path / "cases").symlink_to(ROOT / "cases")
    cwd = os.getcwd()
    os.chdir(tmp_path)
    try:
        scope = {}
        exec(compile(readme_python_example(), "README.md", "exec"), scope)
    finally:
        os.chdir(cwd)
    # it printed the first impact at P1, a positive pressure, and stepped a solver to 0.1 s
    printed = capsys.readouterr().out.strip().splitlines()[-1]
    assert float(printed) > 0
    assert scope["sim"].t >= 0.1 and scope["p"].shape[0] == scope["x"].shape[0]
    assert (tmp_path / "runs" / "T0.4" / "summary.json").is_file()
