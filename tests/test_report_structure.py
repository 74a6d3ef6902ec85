"""The report's code stays small: every function of orchestrator/report/ is at most 60 lines
(a section computes, draws and writes in separate functions)."""
import ast
from pathlib import Path

import pytest

REPORT = Path(__file__).resolve().parent.parent / "orchestrator" / "report"
LIMIT = 60


def functions(path):
    tree = ast.parse(path.read_text(), filename=str(path))
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            yield node.name, node.lineno, node.end_lineno - node.lineno + 1


@pytest.mark.parametrize("path", sorted(REPORT.glob("*.py")), ids=lambda p: p.name)
def test_no_function_of_the_report_is_over_60_lines(path):
    long = [f"{path.name}:{line} {name}() has {n} lines" for name, line, n in functions(path) if n > LIMIT]
    assert not long, "; ".join(long) + f" (at most {LIMIT}: split compute, figure and text)"


def test_the_walk_sees_the_sections():
    """The check above reads real code: every section module and its section() are found."""
    from orchestrator.report import SECTIONS
    for _, _, module, _ in SECTIONS:
        names = {name for name, _, _ in functions(REPORT / f"{module}.py")}
        assert "section" in names, module
