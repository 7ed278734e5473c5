"""The house stays small and speaks one language: the runtime is the estimator core, every
exception says what went wrong and ends in Error, and library messages name no command-line
flags (the commands translate)."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

REPO = next(p for p in Path(__file__).resolve().parents if (p / "pyproject.toml").is_file())
FOLDERS = dict(re.findall(r'"(siwnet[\w.]*)" = "(\w+)"', (REPO / "pyproject.toml").read_text()))
PACKAGE_FOLDERS = sorted(folder for folder in FOLDERS.values() if folder not in ("models", "cameras"))
LIBRARY_FOLDERS = [folder for folder in PACKAGE_FOLDERS if folder != "commands"]
EXCEPTION_BASES = re.compile(r"(Error|Exception|Exit|Interrupt)$")
FLAG = re.compile(r"(?<![\w-])--[a-z][a-z-]+")


def sources(folders):
    return [(path, ast.parse(path.read_text())) for folder in folders for path in sorted((REPO / folder).glob("*.py"))]


def docstrings(tree: ast.AST) -> set[int]:
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)) and node.body:
            first = node.body[0]
            if isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant):
                found.add(id(first.value))
    return found


def test_the_runtime_is_the_core_of_at_most_15_modules():
    # 15: the wheel tracks' outputs (track_outputs.py) joined the estimator core.
    modules = sorted(path.name for path in (REPO / "runtime").glob("*.py"))
    assert len(modules) <= 15, modules
    assert {"estimator.py", "estimate.py", "session.py", "frames.py"} <= set(modules)


@pytest.mark.parametrize("path,tree", sources(PACKAGE_FOLDERS), ids=lambda value: getattr(value, "name", ""))
def test_every_exception_class_ends_in_error(path, tree):
    exceptions = {
        node.name
        for node in ast.walk(tree)
        if isinstance(node, ast.ClassDef) and any(EXCEPTION_BASES.search(ast.unparse(base)) for base in node.bases)
    }
    assert all(name.endswith("Error") for name in exceptions), sorted(exceptions)


@pytest.mark.parametrize("path,tree", sources(LIBRARY_FOLDERS), ids=lambda value: getattr(value, "name", ""))
def test_library_messages_name_no_flags(path, tree):
    skip = docstrings(tree)
    flagged = [
        f"line {node.lineno}: {node.value[:60]!r}"
        for node in ast.walk(tree)
        if isinstance(node, ast.Constant)
        and isinstance(node.value, str)
        and id(node) not in skip
        and FLAG.search(node.value)
    ]
    assert not flagged, f"{path.relative_to(REPO)}: a library takes values, the command names its flags: {flagged}"
