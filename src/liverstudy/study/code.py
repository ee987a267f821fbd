"""Which library source each step's output depends on: the step module and everything it imports.

The closure follows every ``import`` and ``from ... import`` of the ``liverstudy`` package
(module level and inside functions), so a change anywhere a step reaches reruns that step
and nothing else.
"""
from __future__ import annotations

import ast
import functools
import hashlib
from pathlib import Path

from .. import __version__

PACKAGE = "liverstudy"
PACKAGE_DIR = Path(__file__).resolve().parents[1]


def _file_of(module: str) -> Path | None:
    parts = module.split(".")[1:]
    if not parts:
        return PACKAGE_DIR / "__init__.py"
    rel = Path(*parts)
    for f in (PACKAGE_DIR / rel.with_suffix(".py"), PACKAGE_DIR / rel / "__init__.py"):
        if f.is_file():
            return f
    return None


def _module_of(path: Path) -> str:
    rel = path.relative_to(PACKAGE_DIR).with_suffix("")
    parts = [PACKAGE, *rel.parts]
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path) -> set[str]:
    """liverstudy modules that ``path`` imports (a name imported from a package counts if it is a module)."""
    module = _module_of(path)
    package = module if path.name == "__init__.py" else module.rsplit(".", 1)[0]
    out = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names if a.name.split(".")[0] == PACKAGE}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.rsplit(".", node.level - 1)[0] if node.level > 1 else package
                base = f"{base}.{node.module}" if node.module else base
            elif node.module and node.module.split(".")[0] == PACKAGE:
                base = node.module
            else:
                continue
            out.add(base)
            out |= {f"{base}.{a.name}" for a in node.names if _file_of(f"{base}.{a.name}")}
    return out


@functools.lru_cache(maxsize=None)
def module_closure(module: str) -> tuple[Path, ...]:
    """Source files of ``module`` and of every liverstudy module it imports, directly or not."""
    seen: set[Path] = set()
    todo = [module]
    while todo:
        name = todo.pop()
        parts = name.split(".")
        for i in range(1, len(parts) + 1):      # importing a.b.c imports a and a.b too
            f = _file_of(".".join(parts[:i]))
            if f is not None and f not in seen:
                seen.add(f)
                todo.extend(_imports(f))
    return tuple(sorted(seen))


@functools.lru_cache(maxsize=None)
def code_version(module: str) -> str:
    """Package version plus a hash of the source files ``module`` depends on."""
    h = hashlib.sha256()
    for f in module_closure(module):
        h.update(f.relative_to(PACKAGE_DIR).as_posix().encode())
        h.update(f.read_bytes())
    return f"{__version__}+{h.hexdigest()[:12]}"
