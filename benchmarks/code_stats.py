"""Size and hygiene of the package sources, measured with an AST pass; prints a table or one JSON object.

    python benchmarks/code_stats.py [--json] [--root .]

Reads every ``*.py`` under ``hybrid_tio/``, ``learned/``, ``factors/`` and ``eval/`` and reports:
the number of functions and methods (nested ones included), the median function length (lines from
``def`` to the last line of the body, decorators excluded), the functions longer than 60 and 80 lines
(the ones over 60 in ``factors/`` listed by name), the share of public functions without a docstring,
the share of public functions with incomplete type hints (any parameter other than ``self``/``cls``, or
the return, unannotated) and the share of source lines longer than 120 characters.
A function is public when its own name does not start with ``_`` (methods of private classes and functions
nested in other functions included, as the issue's figures count them).
"""
from __future__ import annotations

import argparse
import ast
import json
import statistics
from dataclasses import dataclass
from pathlib import Path

PACKAGE_DIRS = ("hybrid_tio", "learned", "factors", "eval")
LONG_LINE_CHARS = 120
LISTED_DIR = "factors"
FunctionNode = ast.FunctionDef | ast.AsyncFunctionDef


@dataclass(frozen=True)
class FunctionInfo:
    """One function or method: where it is, how long it is and how well it is documented."""

    path: str
    qualname: str
    lineno: int
    length: int
    public: bool
    has_docstring: bool
    fully_typed: bool


def _fully_typed(fn: FunctionNode, is_method: bool) -> bool:
    """True when the return and every parameter except a method's first (``self``/``cls``) are annotated."""
    args = fn.args
    positional = [*args.posonlyargs, *args.args]
    if is_method and positional and positional[0].arg in ("self", "cls"):
        positional = positional[1:]
    params = [*positional, *args.kwonlyargs, *(a for a in (args.vararg, args.kwarg) if a is not None)]
    return fn.returns is not None and all(p.annotation is not None for p in params)


def _functions(tree: ast.AST, path: str) -> list[FunctionInfo]:
    """Every function in ``tree``, walked with its enclosing names so the qualname is known."""
    found: list[FunctionInfo] = []

    def visit(node: ast.AST, prefix: str, in_class: bool) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.ClassDef):
                visit(child, f"{prefix}{child.name}.", True)
            elif isinstance(child, FunctionNode):
                found.append(FunctionInfo(
                    path=path, qualname=prefix + child.name, lineno=child.lineno,
                    length=child.end_lineno - child.lineno + 1, public=not child.name.startswith("_"),
                    has_docstring=ast.get_docstring(child) is not None,
                    fully_typed=_fully_typed(child, in_class)))
                visit(child, f"{prefix}{child.name}.", False)
            else:
                visit(child, prefix, in_class)

    visit(tree, "", False)
    return found


def _percent(part: int, whole: int) -> float:
    """``part`` as a percentage of ``whole``, rounded to 0.1 (0 when ``whole`` is 0)."""
    return round(100.0 * part / whole, 1) if whole else 0.0


def measure(root: Path) -> dict:
    """The statistics of the package sources under ``root`` (a checkout), as a JSON-ready dict."""
    functions: list[FunctionInfo] = []
    n_lines = n_long = 0
    for pkg in PACKAGE_DIRS:
        for file in sorted((root / pkg).rglob("*.py")):
            source = file.read_text(encoding="utf-8")
            rel = file.relative_to(root).as_posix()
            functions += _functions(ast.parse(source, filename=rel), rel)
            lines = source.splitlines()
            n_lines += len(lines)
            n_long += sum(len(line) > LONG_LINE_CHARS for line in lines)
    public = [f for f in functions if f.public]
    lengths = [f.length for f in functions]
    listed = sorted((f for f in functions if f.length > 60 and f.path.startswith(LISTED_DIR + "/")),
                    key=lambda f: -f.length)
    return {
        "source_dirs": list(PACKAGE_DIRS),
        "n_functions": len(functions),
        "n_public_functions": len(public),
        "median_function_lines": statistics.median(lengths) if lengths else 0,
        "n_functions_over_60_lines": sum(n > 60 for n in lengths),
        "n_functions_over_80_lines": sum(n > 80 for n in lengths),
        "functions_over_80_lines": [f"{f.path}::{f.qualname} ({f.length})"
                                    for f in sorted(functions, key=lambda f: -f.length) if f.length > 80],
        f"{LISTED_DIR}_functions_over_60_lines": [f"{f.path}::{f.qualname} ({f.length})" for f in listed],
        "pct_public_without_docstring": _percent(sum(not f.has_docstring for f in public), len(public)),
        "pct_public_incomplete_type_hints": _percent(sum(not f.fully_typed for f in public), len(public)),
        "n_source_lines": n_lines,
        f"pct_lines_over_{LONG_LINE_CHARS}_chars": _percent(n_long, n_lines),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    parser.add_argument("--root", type=Path, default=Path(__file__).resolve().parents[1],
                        help="checkout to measure (default: this one)")
    args = parser.parse_args()
    stats = measure(args.root)
    if args.json:
        print(json.dumps(stats, indent=2))
        return
    for key, value in stats.items():
        if isinstance(value, list):
            print(f"{key}:")
            for item in value:
                print(f"  {item}")
        else:
            print(f"{key}: {value}")


if __name__ == "__main__":
    main()
