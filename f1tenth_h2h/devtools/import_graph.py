"""The package's import graph between its layers, and the imports that break the layering.

Run ``python -m f1tenth_h2h.devtools.import_graph`` to print, per unit (a subpackage or a
top-level module), which other units it imports at module level and inside functions, then
every import that goes against `LAYERS`. ``--strict`` exits 1 when there is any.

The graph is read from the source (the AST), so it sees imports hidden inside functions
as well as those that run at import time.
"""
from __future__ import annotations

import argparse
import ast
import sys
from dataclasses import dataclass
from pathlib import Path

PACKAGE = "f1tenth_h2h"
ROOT = Path(__file__).resolve().parents[1]

LAYERS: tuple[tuple[str, ...], ...] = (
    ("_lazy", "errors", "limits", "atomic", "workers", "fingerprints", "config_args"),
    ("track",),
    ("sim",),
    ("observations",),
    ("scenarios",),
    ("policies",),
    ("agents",),
    ("envs",),
    ("evaluation",),
    ("training",),
    ("cli", "devtools"),
)
"""Units from the bottom up: a unit may import its own layer's units and those below it,
never one above (units of one layer may import each other)."""

LAYER_OF = {unit: i for i, layer in enumerate(LAYERS) for unit in layer}


@dataclass(frozen=True)
class Import:
    """One import statement of a package module naming another unit."""

    module: str  # the importing module, e.g. "f1tenth_h2h.envs.core"
    line: int
    target: str  # the imported module, e.g. "f1tenth_h2h.sim.simulator"
    in_function: bool  # inside a def (runs on call) rather than at module level

    @property
    def source_unit(self) -> str:
        return unit_of(self.module)

    @property
    def target_unit(self) -> str:
        return unit_of(self.target)

    @property
    def upward(self) -> bool:
        """True when the import goes to a higher layer than its module's own."""
        return LAYER_OF[self.target_unit] > LAYER_OF[self.source_unit]


def unit_of(module: str) -> str:
    """The unit of a dotted package module: ``f1tenth_h2h.envs.core`` -> ``envs``."""
    parts = module.split(".")
    if parts[0] != PACKAGE or len(parts) < 2:
        raise ValueError(f"module: expected a {PACKAGE}.<unit> module name, got {module!r}")
    return parts[1]


def module_name(path: Path) -> str:
    """The dotted name of a package source file."""
    rel = path.relative_to(ROOT.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _targets(node: ast.AST, module: str, is_package: bool) -> list[str]:
    """The package modules named by one import statement (relative ones resolved)."""
    if isinstance(node, ast.Import):
        return [a.name for a in node.names if a.name.split(".")[0] == PACKAGE]
    assert isinstance(node, ast.ImportFrom)
    base = node.module or ""
    if node.level:
        anchor = module.split(".") if is_package else module.split(".")[:-1]
        anchor = anchor[: len(anchor) - (node.level - 1)]
        base = ".".join(anchor + ([base] if base else []))
    if base.split(".")[0] != PACKAGE:
        return []
    if base == PACKAGE:  # from f1tenth_h2h import errors (a unit) or __version__ (the root's own)
        return [f"{PACKAGE}.{a.name}" for a in node.names if a.name in LAYER_OF]
    return [base]


def module_imports(path: Path, module: str | None = None) -> list[Import]:
    """Every import of another package unit in the file at ``path``, with where it sits.

    ``module`` is the file's dotted name (default: from its place in the package).
    """
    module = module or module_name(path)
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    found: list[Import] = []

    def visit(node: ast.AST, in_function: bool) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.Import, ast.ImportFrom)):
                for target in _targets(child, module, path.name == "__init__.py"):
                    if len(target.split(".")) > 1 and unit_of(target) != unit_of(module):
                        found.append(Import(module, child.lineno, target, in_function))
            visit(child, in_function or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)))

    if len(module.split(".")) > 1:
        visit(tree, False)
    return found


def package_imports(root: Path = ROOT) -> list[Import]:
    """The cross-unit imports of every module of the package."""
    out: list[Import] = []
    for path in sorted(root.rglob("*.py")):
        out += module_imports(path)
    return out


def units(root: Path = ROOT) -> list[str]:
    """Every unit of the package: its subpackages and top-level modules."""
    names = [p.stem for p in root.glob("*.py") if p.stem != "__init__"]
    names += [p.name for p in root.iterdir() if (p / "__init__.py").is_file()]
    return sorted(names)


def violations(imports: list[Import]) -> list[Import]:
    """The imports that go up the layers."""
    return [i for i in imports if i.upward]


def render(imports: list[Import]) -> str:
    """The graph as text: per unit (bottom layer first) its top-level and function-level targets."""
    lines = ["layer  unit          imports at module level | inside functions"]
    for unit in sorted({i.source_unit for i in imports} | set(LAYER_OF), key=lambda u: (LAYER_OF.get(u, 99), u)):
        top = sorted({i.target_unit for i in imports if i.source_unit == unit and not i.in_function},
                     key=lambda u: (LAYER_OF.get(u, 99), u))
        inner = sorted({i.target_unit for i in imports if i.source_unit == unit and i.in_function} - set(top),
                       key=lambda u: (LAYER_OF.get(u, 99), u))
        lines.append(f"{LAYER_OF.get(unit, '?'):>5}  {unit:<12}  {', '.join(top) or '-'} | {', '.join(inner) or '-'}")
    pairs = {(i.source_unit, i.target_unit) for i in imports}
    cycles = sorted({tuple(sorted(p)) for p in pairs if p[::-1] in pairs})
    n_fn = sum(i.in_function for i in imports)
    lines.append(f"\n{len(imports)} cross-unit imports, {n_fn} of them inside functions")
    bad = violations(imports)
    lines.append(f"{len(cycles)} pairs of units importing each other: "
                 + (", ".join(f"{a} <-> {b}" for a, b in cycles) or "none"))
    lines.append(f"{len(bad)} upward imports (against LAYERS)")
    for i in bad:
        where = "function" if i.in_function else "module"
        lines.append(f"  {i.module}:{i.line} ({where} level) -> {i.target}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--strict", action="store_true", help="exit 1 if any import goes up the layers")
    args = parser.parse_args(argv)
    missing = sorted(set(units()) - set(LAYER_OF))
    if missing:
        print(f"units without a layer in LAYERS: {missing}", file=sys.stderr)
        return 1
    imports = package_imports()
    print(render(imports))
    return 1 if args.strict and violations(imports) else 0


if __name__ == "__main__":
    sys.exit(main())
