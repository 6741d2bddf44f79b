"""The package's layering: what imports what."""

import subprocess
import sys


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
        "from npfield_wb.mpc.controller import MPC, MPCConfig\n"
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
