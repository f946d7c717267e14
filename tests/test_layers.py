"""The layout's rules that import-linter does not check (docs/development.md, "Layers"): an
import of mcal's own modules inside a function is allowed only for an optional heavy
dependency (the report extra, numba), each with a comment saying so, and at most 25 remain;
the workflow of one command does not load another's heavy dependencies."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "mcal"
LIMIT = 25


def _imports_in_functions(tree: ast.AST) -> list[ast.ImportFrom | ast.Import]:
    """The import statements inside any function of a module (nested ones once)."""
    seen: dict[int, ast.ImportFrom | ast.Import] = {}
    for fn in ast.walk(tree):
        if isinstance(fn, ast.FunctionDef | ast.AsyncFunctionDef):
            for node in ast.walk(fn):
                if isinstance(node, ast.ImportFrom | ast.Import):
                    seen[id(node)] = node
    return list(seen.values())


def in_function_imports() -> list[tuple[str, int, str, str]]:
    """(file, line, module, the comment on that line or the one above) of every import of an
    mcal module inside a function."""
    out = []
    for path in sorted(PACKAGE.rglob("*.py")):
        lines = path.read_text(encoding="utf-8").splitlines()
        for node in _imports_in_functions(ast.parse("\n".join(lines))):
            if isinstance(node, ast.ImportFrom):
                module = "." * node.level + (node.module or "")
                if not (node.level > 0 or module.startswith("mcal")):
                    continue
            elif any(a.name.startswith("mcal") for a in node.names):
                module = node.names[0].name
            else:
                continue
            here, above = lines[node.lineno - 1], lines[node.lineno - 2].strip()
            comment = here.split("#", 1)[1] if "#" in here else ""
            if not comment and above.startswith("#"):
                comment = above.lstrip("# ")
            out.append((str(path.relative_to(PACKAGE.parent)), node.lineno, module, comment))
    return out


def test_in_function_imports_are_few_and_each_says_why():
    found = in_function_imports()
    assert len(found) <= LIMIT, f"{len(found)} in-function imports of mcal modules: {found}"
    why = ("optional heavy dependency", "WeasyPrint", "numba")
    unexplained = [f for f in found if not any(w in f[3] for w in why)]
    assert not unexplained, unexplained


def test_the_counter_sees_an_import_inside_a_function(tmp_path, monkeypatch):
    """The count can fail: a module with one unexplained in-function import is found."""
    pkg = tmp_path / "mcal"
    pkg.mkdir()
    (pkg / "m.py").write_text("def f():\n    from .errors import McalError\n    return 1\n")
    monkeypatch.setattr(sys.modules[__name__], "PACKAGE", pkg)
    assert [(m, c) for _, _, m, c in in_function_imports()] == [(".errors", "")]


def test_a_run_does_not_load_the_other_commands_workflows():
    """mcal.workflow's facade loads a command's module on first use: a run imports neither
    the attribution's nor the calibration's workflow (nor their emcee and scipy.stats)."""
    code = (
        "import sys, mcal\n"
        "from tests.conftest import base_config\n"
        "mcal.run(base_config(monte_carlo={'samples': 500}))\n"
        "print(sorted(m for m in ('mcal.workflow.attribution', 'mcal.workflow.calibration', "
        "'emcee', 'scipy.stats') if m in sys.modules))\n"
    )
    root = PACKAGE.parent
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=root)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "[]", r.stdout
