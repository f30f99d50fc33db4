"""Issue 37's structure bar, kept: no function in ttjax/sysid/ is longer than 80 lines, and none keeps
`nonlocal` state (the search is explicit rounds over a small state object, docs/sysid.md)."""

import ast
from pathlib import Path

import ttjax.sysid

MAX_FUNCTION_LINES = 80
PACKAGE = Path(ttjax.sysid.__file__).parent


def _functions(tree):
    return [n for n in ast.walk(tree) if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda))]


def test_sysid_functions_short_and_without_nonlocal_state():
    files = sorted(PACKAGE.glob("*.py"))
    assert len(files) >= 10, f"ttjax.sysid sources not found under {PACKAGE}"
    long, nonlocal_ = [], []
    for path in files:
        tree = ast.parse(path.read_text(), filename=str(path))
        for fn in _functions(tree):
            lines = fn.end_lineno - fn.lineno + 1
            if lines > MAX_FUNCTION_LINES:
                long.append(f"{path.name}:{fn.lineno} {getattr(fn, 'name', 'lambda')} ({lines} lines)")
        nonlocal_ += [f"{path.name}:{n.lineno}" for n in ast.walk(tree) if isinstance(n, ast.Nonlocal)]
    assert not long, f"functions over {MAX_FUNCTION_LINES} lines: {long}"
    assert not nonlocal_, f"nonlocal state at {nonlocal_}"
