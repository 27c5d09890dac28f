"""The package's layer contract (docs/design.md §1): imports go downwards only, none inside functions.

The import graph is read from the source with `ast` (nothing is imported), so a violation names the
file, the line and the two layers.
"""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "jaxbed"

LAYERS = (  # highest first: a module imports from its own layer or lower ones only
    ("cli", "__main__", "bench"),
    ("calibration", "driver", "plot"),
    ("scenarios", "plots", "metrics", "bed", "build", "scene_reference"),
    ("system", "rollout", "diagnostics", "estimate", "scene", "scene_schema", "io", "xdmf", "stability_limits"),
    ("step",),
    ("config", "params", "state"),
    ("contacts",),
    ("ibm",),
    ("fluid", "particles"),
    ("lattice", "units", "reference"),
)
LEVEL = {unit: len(LAYERS) - i for i, layer in enumerate(LAYERS) for unit in layer}


def _modules(package: Path = PACKAGE) -> dict[str, Path]:
    out = {}
    for path in package.rglob("*.py"):
        parts = path.relative_to(package.parent).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        out[name] = path
    return out


def _imports(name: str, path: Path, modules) -> list[tuple[str, int, bool]]:
    """(imported jaxbed module, line, inside a function) for every internal import of one module."""
    package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    found = []

    def visit(node, in_function):
        for child in ast.iter_child_nodes(node):
            nested = in_function or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda))
            if isinstance(child, ast.ImportFrom) and (child.level or (child.module or "").startswith("jaxbed")):
                base = child.module or ""
                if child.level:
                    parts = package.split(".")[: len(package.split(".")) - child.level + 1]
                    base = ".".join(parts + ([base] if base else []))
                for alias in child.names:  # `from . import x` names a module; `from .m import f` a member
                    target = f"{base}.{alias.name}" if f"{base}.{alias.name}" in modules else base
                    found.append((target, child.lineno, in_function))
            elif isinstance(child, ast.Import):
                found.extend((a.name, child.lineno, in_function) for a in child.names if a.name.startswith("jaxbed"))
            visit(child, nested)

    visit(ast.parse(path.read_text(encoding="utf-8")), False)
    return found


def _unit(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "jaxbed"


def test_every_module_has_a_layer():
    units = {_unit(m) for m in _modules()} - {"jaxbed"}
    assert units <= set(LEVEL), f"modules without a layer in LAYERS: {sorted(units - set(LEVEL))}"


def _violations(package: Path = PACKAGE) -> list[str]:
    modules = _modules(package)
    problems = []
    for name, path in sorted(modules.items()):
        for target, line, in_function in _imports(name, path, modules):
            where = f"{path.relative_to(package.parent)}:{line}"
            if in_function:
                problems.append(f"{where}: import of {target} inside a function (import at module top)")
            a, b = _unit(name), _unit(target)
            if a != "jaxbed" and b != "jaxbed" and a != b and LEVEL[b] > LEVEL[a]:
                problems.append(f"{where}: {a} (layer {LEVEL[a]}) imports {target} (layer {LEVEL[b]}), a higher layer")
    return problems


def _cycles(package: Path = PACKAGE) -> list[str]:
    """Import cycles between modules, also within a subpackage (a package's __init__ re-exporting its
    own modules is not one)."""
    modules = _modules(package)
    graph = {a: {t for t, _, _ in _imports(a, path, modules) if t in modules and t != a
                 and not (modules[t].name == "__init__.py" and a.startswith(t + "."))}
             for a, path in modules.items()}
    state, stack, cycles = {}, [], []

    def visit(node):
        state[node] = "open"
        stack.append(node)
        for nxt in sorted(graph[node]):
            if state.get(nxt) == "open":
                cycles.append(" → ".join([*stack[stack.index(nxt):], nxt]))
            elif nxt not in state:
                visit(nxt)
        stack.pop()
        state[node] = "done"

    for node in sorted(graph):
        if node not in state:
            visit(node)
    return cycles


def test_imports_go_downwards_and_sit_at_module_top():
    problems = _violations()
    assert not problems, "\n".join(problems)


def test_no_import_cycles_between_modules():
    cycles = _cycles()
    assert not cycles, "import cycles:\n" + "\n".join(cycles)


def test_the_contract_sees_a_violation(tmp_path):
    """The checks are not vacuous: a lower layer importing the step lazily is reported twice, and a
    cycle between two modules once."""
    package = tmp_path / "jaxbed"
    (package / "particles").mkdir(parents=True)
    (package / "__init__.py").write_text("")
    (package / "step.py").write_text("from .particles.rigid import Y\nX = 1\n")
    (package / "particles" / "__init__.py").write_text("")
    (package / "particles" / "rigid.py").write_text("Y = 2\n\n\ndef f():\n    from ..step import X\n    return X\n")
    problems = _violations(package)
    assert len(problems) == 2, problems
    assert "particles/rigid.py:5: import of jaxbed.step inside a function" in problems[0]
    assert "particles (layer 2) imports jaxbed.step (layer 6), a higher layer" in problems[1]
    assert _cycles(package) == ["jaxbed.particles.rigid → jaxbed.step → jaxbed.particles.rigid"]
