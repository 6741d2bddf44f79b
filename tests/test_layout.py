"""The package's layering: what imports what."""

import ast
import subprocess
import sys
from pathlib import Path


def _modules_after(imports: str) -> set[str]:
    code = f"import sys\n{imports}\nprint('\\n'.join(sorted(sys.modules)))"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    return set(result.stdout.split())


def test_planning_with_the_grid_potential_does_not_import_torch():
    # Everything a grid-potential `plan` needs, up to a run on disk and its pictures, and one
    # solved MPC step with the grid provider.
    loaded = _modules_after(
        "import numpy as np\n"
        "import npfield_wb.sim.closed_loop, npfield_wb.planning.global_path\n"
        "import npfield_wb.viz.run_outputs, npfield_wb.cli.plan\n"
        "from npfield_wb.footprint import WholeBodyRobot, preset\n"
        "from npfield_wb.mpc.solver import MPC, MPCConfig\n"
        "from npfield_wb.mpc.provider_factory import make_provider\n"
        "from npfield_wb.sim.scenarios import generated_scenario\n"
        "s = generated_scenario(3)\n"
        "q = preset('folded')\n"
        "provider = make_provider('grid', WholeBodyRobot(), s.grid, q[None])\n"
        "mpc = MPC(provider, MPCConfig())\n"
        "params = provider.step_parameters(s.grid, s.start, np.tile(q, (30, 1)))\n"
        "state = np.array([s.start[0], s.start[1], 0.0, s.start[2]])\n"
        "assert mpc.solve(state, np.tile(state, (31, 1)), params).success"
    )
    assert "npfield_wb.mpc.grid_provider" in loaded and "npfield_wb.sim.closed_loop" in loaded
    assert "torch" not in loaded


def test_the_learned_field_does_import_torch():
    # The check above can fail: the NPField provider's module does load torch.
    assert "torch" in _modules_after("import npfield_wb.mpc.npfield_provider")


def test_a_command_builds_only_its_own_group():
    loaded = _modules_after(
        "from npfield_wb.cli import build_parser\n"
        "build_parser(['footprint', '--pose', 'side']).parse_args(['footprint'])"
    )
    assert "npfield_wb.bench.planning" not in loaded and "torch" not in loaded


# The layers of docs/architecture.md, top first: a module imports only from its own layer and
# the layers above it. The package's `__init__` (its public names) and `__main__` stand apart.
LAYERS = (
    "<helpers>",
    "footprint",
    "maps",
    "potential",
    "learning",
    "planning",
    "mpc",
    "control",
    "sim",
    "viz",
    "ros",
    "bench",
    "demo",
    "cli",
)
PACKAGE = Path(__file__).parent.parent / "npfield_wb"


def _imports() -> dict[str, set[str]]:
    """Every module of the package and the package modules it imports, anywhere in it (a
    function's import counts as well)."""
    graph = {}
    for file in PACKAGE.rglob("*.py"):
        parts = file.relative_to(PACKAGE.parent).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        found = set()
        for node in ast.walk(ast.parse(file.read_text())):
            if isinstance(node, ast.Import):
                found.update(a.name for a in node.names)
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                found.add(node.module)
        graph[name] = {m for m in found if m.startswith("npfield_wb.") and m != name}
    return graph


def _layer(module: str) -> str | None:
    parts = module.split(".")
    if len(parts) == 1 or parts[1] in ("__main__",):
        return None
    if (PACKAGE / parts[1]).is_dir():
        return parts[1]
    return "demo" if parts[1] == "demo" else "<helpers>"


def test_no_module_imports_from_a_layer_below_its_own():
    graph = _imports()
    assert "npfield_wb.potential.checkpoint" in graph and len(graph) > 100
    upward = [
        f"{module} imports {target}"
        for module, targets in graph.items()
        for target in targets
        if _layer(module) is not None
        and _layer(target) is not None
        and LAYERS.index(_layer(target)) > LAYERS.index(_layer(module))
    ]
    assert not upward, upward


def test_no_import_cycles():
    graph = _imports()
    cycles = []
    # Tarjan's strongly connected components: a component of two or more modules is a cycle.
    index, low, stack, on_stack = {}, {}, [], set()

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                cycles.append(sorted(component))

    for v in list(graph):
        if v not in index:
            visit(v)
    assert not cycles, cycles
