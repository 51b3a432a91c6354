"""Code size of the library and recipes: code lines (no docstrings, comments or blank lines) and
every function longer than ``--max-lines`` lines (its whole ``def``, docstring included).

    python benchmarks/code_size.py                      # torchrl_mtc/ and recipes/
    python benchmarks/code_size.py torchrl_mtc --max-lines 60
    python benchmarks/code_size.py recipes/mtc_sac.py torchrl_mtc/recipes   # a file (listed) and a folder
"""

from __future__ import annotations

import argparse
import ast
import io
import tokenize
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
_NOT_CODE = {tokenize.COMMENT, tokenize.NL, tokenize.NEWLINE, tokenize.INDENT, tokenize.DEDENT, tokenize.ENDMARKER}


def _docstring_lines(tree: ast.Module) -> set[int]:
    lines: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)) and node.body:
            first = node.body[0]
            if isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant) and isinstance(first.value.value, str):
                lines.update(range(first.lineno, first.end_lineno + 1))
    return lines


def measure(path: Path, max_lines: int) -> tuple[int, list[tuple[int, str]]]:
    """The code lines of ``path`` and its functions over ``max_lines`` lines."""
    source = path.read_text()
    tree = ast.parse(source)
    docstrings = _docstring_lines(tree)
    code: set[int] = set()
    for token in tokenize.generate_tokens(io.StringIO(source).readline):
        if token.type not in _NOT_CODE:
            code.update(line for line in range(token.start[0], token.end[0] + 1) if line not in docstrings)
    long = [
        (node.end_lineno - node.lineno + 1, f"{path.relative_to(ROOT)}:{node.lineno} {node.name}")
        for node in ast.walk(tree)
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and node.end_lineno - node.lineno + 1 > max_lines
    ]
    return len(code), long


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("paths", nargs="*", default=["torchrl_mtc", "recipes"], help="folders or files")
    parser.add_argument("--max-lines", type=int, default=80)
    args = parser.parse_args()
    total, long = 0, []
    for name in args.paths:
        given = ROOT / name
        for path in [given] if given.is_file() else sorted(given.rglob("*.py")):
            lines, functions = measure(path, args.max_lines)
            if given.is_file():
                print(f"{lines:6d}  {name}")
            total += lines
            long += functions
    print(f"code lines in {', '.join(args.paths)}: {total}")
    print(f"functions over {args.max_lines} lines: {len(long)}")
    for lines, where in sorted(long, reverse=True):
        print(f"  {lines:4d}  {where}")


if __name__ == "__main__":
    main()
