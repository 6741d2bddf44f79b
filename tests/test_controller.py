"""The embeddable controller: the README's loop, its commands, and the simulator around it."""

import re
from pathlib import Path

import numpy as np
import pytest

from npfield_wb import Controller, InputError, NoPathError
from npfield_wb.bench.planning import PlanningBenchConfig
from npfield_wb.bench.planning_runs import run_mpc
from npfield_wb.control.arm_schedule import ArmSchedule
from npfield_wb.footprint import preset
from npfield_wb.maps.grid import OccupancyGrid
from npfield_wb.mpc.dynamics import DiffDrive, simulate
from npfield_wb.mpc.provider_factory import make_provider
from npfield_wb.sim.closed_loop import LoopConfig, run_closed_loop
from npfield_wb.sim.scenarios import Scenario, generated_scenario


def test_the_readme_loop_drives_to_the_goal():
    readme = (Path(__file__).parent.parent / "README.md").read_text()
    section = readme[readme.index("## Embed the controller") :]
    code = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    scope = {}
    exec(compile(code, "README.md", "exec"), scope)
    assert scope["command"].status == "reached"
    goal = scope["scenario"].goal
    assert np.linalg.norm(scope["state"][:2] - goal[:2]) <= 0.1


def test_commands_and_statuses(robot):
    scenario = generated_scenario(3)
    q = preset("folded")
    controller = Controller(
        scenario.grid, robot, make_provider("none", robot, scenario.grid, q[None])
    )
    with pytest.raises(InputError, match="set the arm"):
        controller.set_goal(scenario.goal, scenario.start)
    controller.set_arm(q)
    state = np.array([*scenario.start[:2], 0.0, scenario.start[2]])
    assert controller.step(state[[0, 1, 3]], 0.0, 0.0).status == "no_path"
    controller.set_goal(scenario.goal, scenario.start)
    command = controller.step(state[[0, 1, 3]], 0.0, 0.0)
    assert command.status == "ok" and command.horizon.shape == (31, 4)
    # cmd_vel: the speed at the end of the tick, and the turn rate of the control.
    assert command.v == pytest.approx(command.acceleration * 0.1)
    assert command.omega == command.control[1]
    np.testing.assert_array_equal(command.arm, q)
    with pytest.raises(InputError, match="puts ur5_shoulder_link into"):
        controller.set_arm(np.array([0.0, 0.0, 3.1, 0.0, 0.0, 0.0]))
    # At the goal: a zero command, `reached`.
    goal = scenario.goal
    done = controller.step(goal, 0.0, 1.0)
    assert done.status == "reached" and done.v == 0.0 and done.omega == 0.0
    # Before: an IndexError deep in the grid lookups, and a NaN-to-integer error.
    with pytest.raises(InputError, match=r"the pose: row 0 is \[nan"):
        controller.step([np.nan, 1.0, 0.0], 0.0, 1.1)
    with pytest.raises(InputError, match="must be \\(N, 3\\) rows"):
        controller.step([1.0, 1.0], 0.0, 1.1)
    with pytest.raises(InputError, match="the speed v and the time t must be finite"):
        controller.step(goal, np.nan, 1.1)
    # Before: a map from another origin was taken, its obstacles 3 m off where they are.
    moved = OccupancyGrid(scenario.grid.occupied, scenario.grid.resolution, (3.0, 3.0))
    with pytest.raises(InputError, match="a map update must keep the map's"):
        controller.update_map(moved, goal, 1.2)


@pytest.mark.parametrize(
    "change,needle",
    [
        ({"goal_relax_m": np.nan}, "goal_relax_m=nan"),  # before: a solver error at step()
        ({"lead_m": -1.0}, "lead_m=-1"),
        ({"progress_m": np.nan}, "progress_m=nan"),
        ({"max_recoveries": -1}, "max_recoveries must be an integer >= 0"),
    ],
)
def test_loop_settings_a_loop_cannot_run_with_are_refused(change, needle):
    with pytest.raises(InputError, match=needle):
        LoopConfig(**change)


def test_the_simulator_drives_the_controller_and_nothing_else(robot):
    # run_closed_loop is a plant around Controller: the same ticks by hand give the same run.
    scenario = generated_scenario(3)
    q = preset("folded")
    provider = make_provider("grid", robot, scenario.grid, q[None])
    run = run_closed_loop(
        scenario.grid, robot, provider, scenario.start, scenario.goal, ArmSchedule.constant(q)
    )
    controller = Controller(scenario.grid, robot, provider)
    controller.set_arm(ArmSchedule.constant(q))
    controller.set_goal(scenario.goal, scenario.start)
    state = np.array([*scenario.start[:2], 0.0, scenario.start[2]])
    driven = [state]
    for tick in range(len(run.times) - 1):
        command = controller.step(state[[0, 1, 3]], state[2], round(0.1 * tick, 9))
        state = simulate(DiffDrive(), state, command.control[None], 0.1)[-1]
        driven.append(state)
    assert run.success
    np.testing.assert_array_equal(np.array(driven), run.states)
    assert controller.step(state[[0, 1, 3]], state[2], run.times[-1]).status == "reached"


def test_the_se2_path_ends_within_the_loops_goal_tolerance_where_that_is_tighter(robot):
    grid = generated_scenario(3).grid
    provider = make_provider("none", robot, grid, preset("folded")[None])
    search = LoopConfig().global_path.hybrid_astar
    for metres, radians in ((0.03, 0.05), (0.3, 0.5)):
        loop = LoopConfig(goal_tolerance_m=metres, goal_tolerance_rad=radians)
        planned = Controller(grid, robot, provider, config=loop).planning.global_path.hybrid_astar
        assert planned.goal_tolerance_m == min(metres, search.goal_tolerance_m)
        assert planned.goal_tolerance_rad == min(radians, search.goal_tolerance_rad)


def test_a_goal_with_no_path_reports_the_time_spent_looking(robot):
    # Two rooms joined by a 0.3 m door the folded base fits at no heading, in a wall thick
    # enough that the relaxed problem already shows it (thin walls bound how far a footprint
    # can reach into them, and the search then spends its budget in the room).
    blocked = np.zeros((22, 36), dtype=bool)
    blocked[[0, -1], :] = blocked[:, [0, -1]] = True
    blocked[:, 15:21] = True
    blocked[9:12, 15:21] = False
    grid = OccupancyGrid(blocked, 0.1)
    q = preset("folded")
    controller = Controller(grid, robot, make_provider("none", robot, grid, q[None]))
    controller.set_arm(q)
    with pytest.raises(NoPathError, match="no global path") as caught:
        controller.set_goal(np.array([2.7, 1.1, 0.0]), np.array([0.9, 1.1, 0.0]))
    assert caught.value.planning_s > 0
    assert controller.global_time_s == pytest.approx(caught.value.planning_s, abs=1e-3)
    # The benchmark's record of such a run keeps that time.
    problem = Scenario(grid, np.array([0.9, 1.1, 0.0]), np.array([2.7, 1.1, 0.0]), "door")
    provider = make_provider("grid", robot, grid, q[None])
    record = run_mpc(
        provider,
        problem,
        robot,
        ArmSchedule.constant(q),
        PlanningBenchConfig(),
        False,
        global_planner="hybrid_astar",
    )
    assert record["outcome"] == "no_path" and record["global_time_s"] > 0
