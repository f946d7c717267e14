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


# --- the layout's size and documentation rules (issue 23, items 7 and 8) ----------------------

#: The longest module and function the layout allows, in code lines: docstrings are not
#: counted (the numpydoc sections of a module's functions should not force it apart).
MODULE_LINES, FUNCTION_LINES = 600, 80
#: The one function allowed longer: the compiled pattern-sum kernel, one loop nest that numba
#: compiles as a unit (split into called functions, its floating-point order, and so the
#: verdicts' bits, would be the compiler's to choose).
LONG_ALLOWED = {("mcal/analysis/attribution/_numba_terms.py", "terms")}


def _docstring_range(node) -> range:
    """The lines of a module's, class's or function's docstring (empty without one)."""
    first = node.body[0] if node.body else None
    if isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant):
        if isinstance(first.value.value, str):
            return range(first.lineno, first.end_lineno + 1)
    return range(0)


def _docstring_lines(fn: ast.FunctionDef) -> int:
    return len(_docstring_range(fn))


def _undocumented_fields(cls: ast.ClassDef) -> list[str]:
    """A record's public fields that neither its Attributes section nor an attribute
    docstring (the string right after the field, as the config schema's) describes."""
    doc = ast.get_docstring(cls) or ""
    if "Attributes\n" in doc or "Parameters\n" in doc:
        return []
    out = []
    for k, node in enumerate(cls.body):
        if not (isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name)):
            continue
        if node.target.id.startswith("_"):
            continue
        after = cls.body[k + 1] if k + 1 < len(cls.body) else None
        described = isinstance(after, ast.Expr) and isinstance(after.value, ast.Constant)
        if not (described and isinstance(after.value.value, str)):
            out.append(node.target.id)
    return out


def layout_report(package: Path) -> dict:
    """Modules over MODULE_LINES, functions over FUNCTION_LINES code lines, and public
    functions and classes whose docstring has no numpydoc Parameters section (those taking
    arguments) as (file, name) pairs."""
    long_modules, long_functions, undocumented = [], [], []
    for path in sorted(package.rglob("*.py")):
        rel = str(path.relative_to(package.parent))
        text = path.read_text(encoding="utf-8")
        tree = ast.parse(text)
        documented = ast.Module | ast.ClassDef | ast.FunctionDef | ast.AsyncFunctionDef
        docs = {n for node in ast.walk(tree) if isinstance(node, documented)
                for n in _docstring_range(node)}  # fmt: skip
        if len(text.splitlines()) - len(docs) > MODULE_LINES:
            long_modules.append(rel)
        for node in ast.walk(tree):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                n = node.end_lineno - node.lineno + 1 - _docstring_lines(node)
                if n > FUNCTION_LINES and (rel, node.name) not in LONG_ALLOWED:
                    long_functions.append((rel, node.name))
        for node in tree.body:
            if node.__class__.__name__ not in ("FunctionDef", "ClassDef"):
                continue
            if node.name.startswith("_"):
                continue
            if isinstance(node, ast.ClassDef):
                inits = [m for m in node.body if getattr(m, "name", "") == "__init__"]
                takes = bool(inits)
                if not inits and _undocumented_fields(node):
                    undocumented.append((rel, node.name))
                    continue
            else:
                args = node.args.args + node.args.kwonlyargs + node.args.posonlyargs
                takes = any(a.arg not in ("self", "cls") for a in args) or bool(
                    node.args.vararg or node.args.kwarg
                )
            doc = ast.get_docstring(node) or ""
            if takes and "Parameters\n" not in doc and "Attributes\n" not in doc:
                undocumented.append((rel, node.name))
    return {"modules": long_modules, "functions": long_functions, "undocumented": undocumented}


def test_modules_and_functions_are_short_and_public_ones_documented():
    """No module over 600 code lines, no function over 80 (but the compiled kernel), every
    public function or class that takes arguments has a numpydoc Parameters section, and
    every public record's fields are described (an Attributes section, or each field's
    attribute docstring)."""
    report = layout_report(PACKAGE)
    assert report == {"modules": [], "functions": [], "undocumented": []}, report


def test_the_layout_report_can_fail(tmp_path):
    """The report sees a long module, a long function and an undocumented public function,
    and passes a documented one and a private one."""
    pkg = tmp_path / "mcal"
    pkg.mkdir()
    body = "".join(f"    x{k} = {k}\n" for k in range(FUNCTION_LINES + 1))
    (pkg / "long.py").write_text("def f():\n" + body + "\n" * MODULE_LINES)
    (pkg / "doc.py").write_text(
        "def g(a):\n    '''G.'''\n\n\ndef h(a):\n    '''H.\n\n    Parameters\n    ----------\n"
        "    a : int\n    '''\n\n\ndef _p(a):\n    pass\n\n\n"
        "class R:\n    '''R.'''\n\n    x: int\n\n\n"
        "class S:\n    '''S.'''\n\n    x: int\n    '''The x.'''\n"
    )
    report = layout_report(pkg)
    assert report == {
        "modules": ["mcal/long.py"],
        "functions": [("mcal/long.py", "f")],
        "undocumented": [("mcal/doc.py", "g"), ("mcal/doc.py", "R")],
    }
