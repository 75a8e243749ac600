"""Project rule: every test function carries a docstring saying the behaviour it pins."""

from __future__ import annotations

import ast
from pathlib import Path

TESTS = Path(__file__).resolve().parent


def test_every_test_function_has_a_docstring() -> None:
    """Each ``test_*`` function under tests/ has a non-empty docstring."""
    missing = []
    for path in sorted(TESTS.rglob("test_*.py")):
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            is_test = isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef) and (
                node.name.startswith("test_")
            )
            if is_test and not (ast.get_docstring(node) or "").strip():
                missing.append(f"{path.relative_to(TESTS.parent)}:{node.lineno} {node.name}")
    assert not missing, "tests without a docstring:\n" + "\n".join(missing)
