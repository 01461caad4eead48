"""The package's layers import one way only (docs/architecture.md, `f1tenth_h2h.devtools.import_graph`).

An import from a lower layer into a higher one, at module level or hidden inside a
function, fails here, so the agents <-> envs <-> policies cycle cannot come back.
"""
from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import pytest

from f1tenth_h2h.devtools import import_graph
from f1tenth_h2h.devtools.import_graph import LAYER_OF, LAYERS, Import, module_imports, package_imports, units, violations

HEAVY = ("torch", "stable_baselines3", "sb3_contrib", "pettingzoo", "ray")
"""Third-party packages no low layer may import at module level."""
LIGHT_UNITS = ("track", "sim", "observations", "scenarios")


def test_every_unit_of_the_package_has_a_layer():
    assert sorted(set(units()) - set(LAYER_OF)) == []
    assert len(LAYER_OF) == sum(len(layer) for layer in LAYERS), "a unit is listed in two layers"


def test_no_import_goes_up_the_layers():
    bad = violations(package_imports())
    assert bad == [], "imports against LAYERS:\n" + "\n".join(f"{i.module}:{i.line} -> {i.target}" for i in bad)


def test_no_two_units_import_each_other():
    pairs = {(i.source_unit, i.target_unit) for i in package_imports()}
    assert sorted(p for p in pairs if p[::-1] in pairs) == []


@pytest.mark.parametrize("unit", sorted(u for u in LAYER_OF if not u.startswith("_")))
def test_importing_a_unit_alone_loads_only_its_layer_and_below(unit):
    """In a fresh interpreter: what ``import f1tenth_h2h.<unit>`` really loads (lazy names included)."""
    code = textwrap.dedent(f"""
        import json, sys
        import f1tenth_h2h.{unit}
        print(json.dumps(sorted(m for m in sys.modules if m.startswith("f1tenth_h2h."))))
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    loaded = json.loads(out.stdout.strip().splitlines()[-1])
    above = [m for m in loaded if LAYER_OF[m.split(".")[1]] > LAYER_OF[unit]]
    assert above == [], f"import f1tenth_h2h.{unit} loaded higher layers: {above}"


def test_low_layers_import_no_heavy_third_party_package_at_module_level():
    import ast
    from pathlib import Path

    found = []
    for unit in LIGHT_UNITS:
        root = import_graph.ROOT / unit
        for path in sorted(root.rglob("*.py")) if root.is_dir() else [Path(f"{root}.py")]:
            for node in ast.parse(path.read_text()).body:
                names = [a.name for a in node.names] if isinstance(node, ast.Import) else \
                    [node.module or ""] if isinstance(node, ast.ImportFrom) else []
                found += [f"{path.name}: {n}" for n in names if n.split(".")[0] in HEAVY]
    assert found == []


def test_the_checker_finds_an_upward_import_inside_a_function(tmp_path):
    """The check can fail: a sim module reaching into envs, three ways of writing it."""
    path = tmp_path / "fake.py"
    path.write_text(textwrap.dedent("""
        from f1tenth_h2h.errors import SimulationError

        def f():
            from f1tenth_h2h.envs.core import HeadToHeadWorlds
            from f1tenth_h2h import envs
            from ..agents import base
    """))
    found = module_imports(path, module="f1tenth_h2h.sim.fake")
    assert [(i.target, i.in_function, i.upward) for i in found] == [
        ("f1tenth_h2h.errors", False, False),
        ("f1tenth_h2h.envs.core", True, True),
        ("f1tenth_h2h.envs", True, True),
        ("f1tenth_h2h.agents", True, True),
    ]
    assert violations(found) == found[1:]
    assert Import("f1tenth_h2h.agents.x", 1, "f1tenth_h2h.observations", False).upward is False


def test_the_graph_command_prints_the_layers_and_no_upward_import(capsys):
    assert import_graph.main(["--strict"]) == 0
    out = capsys.readouterr().out
    assert "0 upward imports" in out and "pairs of units importing each other: none" in out
    base = import_graph.LAYERS[0]  # the table starts with the base layer's units, by name
    assert [line.split()[1] for line in out.splitlines()[1:1 + len(base)]] == sorted(base)
