"""Planning benchmark: Theta* + MPC (NPField, exact grid) against OMPL's sampling planners.

Every planner meets the same problems (generated maps with narrow passages, and crops of real
maps when given) and the same robot: each problem is run for the folded, outstretched and side
arm and for one arm schedule. The sampling planners search SE(2) with the exact whole-body
signed distance (Coal, from the labels code) as their validity check; a schedule is checked
with every configuration it contains, since a geometric path has no time. Success, collisions
and safety distance come from that same exact distance along each result, densely resampled.

OMPL's Python package has no SBL: its bidirectional tree planner LBKPIECE1 stands in, under its
own name. RRT followed by OMPL's `PathSimplifier` (shortcutting and smoothing) stands in for
RRT+GRIPS.
"""

from __future__ import annotations

import zlib
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from npfield_wb.bench.planning_report import (
    summarise,
    summarise_arm_cases,
    summarise_stowing,
    write_report,
)
from npfield_wb.bench.planning_runs import (
    STOWING,
    evaluate_result,
    run_mpc,
    run_se2_search,
    timeless_configurations,
)
from npfield_wb.bench.records import append_record, check_settings, read_records
from npfield_wb.bench.run_keys import (
    checkpoint_bytes,
    checkpoint_digest,
    load_checkpoint,
    make_records,
)
from npfield_wb.bench.sampling_planners import (
    REEDS_SHEPP_PLANNERS,
    SE2_PLANNERS,
    ExactChecker,
    run_sampling,
)
from npfield_wb.control.arm_schedule import ArmSchedule
from npfield_wb.errors import InputError, NPFieldError
from npfield_wb.footprint.arm_poses import preset, sample_arm_configurations
from npfield_wb.footprint.robot import WholeBodyRobot
from npfield_wb.maps.grid import OccupancyGrid
from npfield_wb.maps.load import load_map
from npfield_wb.mpc.grid_provider import GridPotentialProvider, GridProviderConfig
from npfield_wb.mpc.provider_factory import make_provider
from npfield_wb.potential.config import PotentialConfig
from npfield_wb.potential.npfield import NPField
from npfield_wb.potential.whole_body_distance import WholeBodyDistance
from npfield_wb.sim.scenarios import Scenario, generated_scenario, scenario_on_map

THETA_MPC_PLANNERS = ("npfield_mpc", "grid_mpc")
"""The MPC stacks on Theta*'s path (the paper's configuration)."""
SE2_MPC_PLANNERS = ("npfield_mpc_se2", "grid_mpc_se2")
"""The MPC stacks on the SE(2) planner's path, tracked as a timed path."""
MPC_PLANNERS = THETA_MPC_PLANNERS + SE2_MPC_PLANNERS
SE2_SEARCH = ("hybrid_astar",)
"""The SE(2) planner alone: its plan, followed exactly."""
SAMPLING_PLANNERS = SE2_PLANNERS + REEDS_SHEPP_PLANNERS
PLANNERS = MPC_PLANNERS + SE2_SEARCH + SAMPLING_PLANNERS
SOLVABILITY = "solvability"
"""The record of the long SE(2) search that decides whether a problem is solvable."""
STOW_CASES = ("outstretched_stow", "side_stow", "random_stow")
"""The carried pose with stowing allowed (`planning.arm_modes`): run by `STOW_ROWS` only, and
summarised apart (`summary["stowing"]`)."""
DEFAULT_ARM_CASES = ("folded", "outstretched", "side", "schedule", "sweep", *STOW_CASES)
ARM_CASES = (*DEFAULT_ARM_CASES, "random")
"""`random`: a random valid configuration per problem (`arm_schedule`), not run by default."""
SWEEP_TIMES_S = (0.0, 8.0, 16.0, 24.0)
"""The `sweep` arm case: folded, side, outstretched, folded at these times, moving
continuously between them (an arm trajectory) while the base drives."""
TIMINGS = frozenset({"time_s", "global_time_s", "step_s_p95", "prepare_s", "table_build_s"})
"""A planning record's wall-clock figures: all else is the same wherever a run is made
(`bench.records.differing_runs`)."""
STOW_ROWS = SE2_SEARCH + SE2_MPC_PLANNERS
"""The rows that can stow the arm: the SE(2) planner, alone and under the MPC stacks."""
# Grid-potential variants, each run without the safety filter: the row and its provider.
GRID_ABLATIONS = {
    "integral": (
        "grid_mpc_integral",
        GridProviderConfig(potential=PotentialConfig(aggregation="integral")),
    ),
    "w2_1": ("grid_mpc_w2_1", GridProviderConfig(potential=PotentialConfig(w2=1.0))),
    "resolution": ("grid_mpc_2cm", GridProviderConfig(resolution=0.02)),
}
ABLATIONS = (*GRID_ABLATIONS, "unfiltered")
_OPTIMISING = ("rrtstar", "informed_rrtstar")


@dataclass(frozen=True)
class PlanningBenchConfig:
    """What the benchmark runs.

    Attributes:
        scenarios: generated problems (seeds `first_seed, ...`).
        first_seed: seed of the first generated problem.
        maps: real map files to crop problems from (MovingAI `.map`, map_server `.yaml`).
        crops_per_map: problems cropped from each real map.
        arm_cases: `folded`, `outstretched`, `side`, `schedule` (folded, then side from 4 s),
            `sweep` (the arm moving while the base drives: `SWEEP_TIMES_S`; the rows
            without time, the SE(2) planner alone and OMPL's, plan for its swept footprint,
            `planning.swept_arm`), `random` (a random valid configuration per problem),
            and `outstretched_stow`,
            `side_stow`, `random_stow` (that carried pose, stowing allowed; the rows of
            `STOW_ROWS` only).
        planners: names from `PLANNERS`.
        sampling_checks: validity checks the optimising planners (RRT*, Informed RRT*)
            spend; the others stop at their first solution or at this limit (16,000 checks
            take about 2 s here). None: no such limit (then `sampling_time_s` must be set).
        sampling_time_s: wall-clock seconds, an optional second limit of the sampling
            planners (whichever is spent first ends the run).
        se2_expansions: expansions of the SE(2) search (the planner row and the global
            planner of the `_se2` MPC rows, each plan of a run): the solvability search's
            budget, so a row misses no path the "solvable" column counts for want of
            expansions.
        se2_budget_s: wall-clock seconds, an optional second limit of the SE(2) search.
        solvable_expansions: a problem no kinematically feasible row solves gets one SE(2)
            search of this many expansions; it is solvable when that finds a path.
        solvable_time_s: wall-clock seconds, an optional second limit of that search.
        time_limit_s: simulated seconds of an MPC run.
        speed: MPC reference speed, m/s.
        ablation: None, or variants run beside the rest: `integral` (grid MPC, potential
            summed over the footprint), `w2_1` (grid MPC, w2 = 1) or `resolution` (grid MPC
            on 2 cm tables, beside the 10 cm one, `grid_mpc_unfiltered`), all without the
            safety filter so that the potential alone keeps the robot clear; `unfiltered`
            (both MPC stacks without the safety filter). A 2 cm NPField would need its own
            model, trained on 256 x 256 windows, so the resolution ablation is the grid MPC's.
    """

    scenarios: int = 20
    first_seed: int = 0
    maps: tuple[str, ...] = ()
    crops_per_map: int = 1
    arm_cases: tuple[str, ...] = DEFAULT_ARM_CASES
    planners: tuple[str, ...] = PLANNERS
    sampling_checks: int | None = 16_000
    sampling_time_s: float | None = None
    se2_expansions: int = 100_000
    se2_budget_s: float | None = None
    solvable_expansions: int = 100_000
    solvable_time_s: float | None = None
    time_limit_s: float = 40.0
    speed: float = 0.6
    ablation: str | None = None

    def __post_init__(self):
        for name in self.planners:
            if name not in PLANNERS:
                raise InputError(f"unknown planner '{name}' (known: {', '.join(PLANNERS)})")
        for case in self.arm_cases:
            if case not in ARM_CASES:
                raise InputError(f"unknown arm case '{case}' (known: {', '.join(ARM_CASES)})")
        if self.ablation is not None and self.ablation not in ABLATIONS:
            raise InputError(f"unknown ablation '{self.ablation}' (known: {', '.join(ABLATIONS)})")
        if self.scenarios < 0 or self.crops_per_map < 0:
            raise InputError("scenarios and crops_per_map must be >= 0")
        if not self.planners or not self.arm_cases:
            raise InputError("the benchmark needs at least one planner and one arm case")
        if self.sampling_checks is None and self.sampling_time_s is None:
            raise InputError("the sampling planners need sampling_checks or sampling_time_s")
        for name in ("sampling_checks", "sampling_time_s", "se2_budget_s", "solvable_time_s"):
            value = getattr(self, name)
            if value is not None and not value > 0:
                raise InputError(f"{name} must be positive, got {value}")
        if self.se2_expansions <= 0 or self.solvable_expansions <= 0:
            raise InputError("se2_expansions and solvable_expansions must be positive")

    @classmethod
    def quick(cls, **changes) -> PlanningBenchConfig:
        """A few problems and short budgets, for CI: 2 generated problems, folded and
        scheduled arms, 4,000 sampling checks, 6,000 SE(2) expansions, 30 s runs."""
        settings = {
            "scenarios": 2,
            "arm_cases": ("folded", "schedule"),
            "sampling_checks": 4_000,
            "se2_expansions": 6_000,
            "solvable_expansions": 6_000,
            "time_limit_s": 30.0,
        }
        return cls(**{**settings, **changes})

    def jobs(self, problems: list[Scenario]) -> list[tuple[int, str, str]]:
        """`(problem index, arm case, planner)` of every run, in the table's order."""
        return [
            (k, case, planner)
            for k in range(len(problems))
            for case in self.arm_cases
            for planner in self.all_planners
            if case not in STOW_CASES or planner in STOW_ROWS
        ]

    @property
    def all_planners(self) -> tuple[str, ...]:
        if self.ablation is None:
            return self.planners
        if self.ablation == "unfiltered":
            mpc = [p for p in self.planners if p in THETA_MPC_PLANNERS]
            return self.planners + tuple(f"{p}_unfiltered" for p in mpc)
        row = GRID_ABLATIONS[self.ablation][0]
        if self.ablation == "resolution":
            # Its reference is the 10 cm grid MPC without the filter, not the filtered one.
            return self.planners + ("grid_mpc_unfiltered", row)
        return self.planners + (row,)


def arm_schedule(
    case: str, problem: Scenario | None = None, robot: WholeBodyRobot | None = None
) -> ArmSchedule:
    """The arm of an arm case (a stowing case's: its carried pose). `random` (which needs the
    problem and the robot): the first of the configurations drawn with the problem name's
    CRC-32 as seed whose whole-body distance at the start and at the goal is at least
    0.1 m."""
    case = case.removesuffix("_stow")
    if case == "schedule":
        return ArmSchedule(np.array([0.0, 4.0]), np.array([preset("folded"), preset("side")]))
    if case == "sweep":
        arms = [preset(name) for name in ("folded", "side", "outstretched", "folded")]
        return ArmSchedule(np.array(SWEEP_TIMES_S), np.stack(arms), interpolate=True)
    if case == "random":
        if problem is None or robot is None:
            raise InputError("the random arm case needs its problem and the robot")
        return ArmSchedule.constant(_random_arm(problem, robot))
    return ArmSchedule.constant(preset(case))


_RANDOM_ARMS: dict[str, np.ndarray] = {}


def _random_arm(problem: Scenario, robot: WholeBodyRobot) -> np.ndarray:
    if problem.name not in _RANDOM_ARMS:
        rng = np.random.default_rng(zlib.crc32(problem.name.encode()))
        exact = WholeBodyDistance(robot, problem.grid)
        ends = np.stack([problem.start, problem.goal])
        for q in sample_arm_configurations(robot, 200, rng):
            if exact.distance(ends, q).distance.min() >= 0.1:
                _RANDOM_ARMS[problem.name] = q
                break
        else:
            raise NPFieldError(f"{problem.name}: no random arm configuration fits start and goal")
    return _RANDOM_ARMS[problem.name]


def benchmark_problems(
    config: PlanningBenchConfig, robot: WholeBodyRobot | None = None
) -> list[Scenario]:
    """Generated problems, then crops of the real maps (14 m windows at 0.1 m).

    With `robot`, start and goal are collision-free for every arm pose of the arm cases.
    """
    footprints = []
    if robot is not None:
        fixed = [c for c in config.arm_cases if c.removesuffix("_stow") != "random"]
        arms = np.vstack([arm_schedule(case).configurations for case in fixed])
        footprints = [robot.footprint(q) for q in np.unique(arms, axis=0)]
    problems = [
        generated_scenario(config.first_seed + k, footprints=footprints)
        for k in range(config.scenarios)
    ]
    for path in config.maps:
        full = load_map(path)
        # crc32, not hash(): str hashes change with every process, and crops must not.
        rng = np.random.default_rng(zlib.crc32(Path(path).name.encode()))
        made, tries = 0, 0
        while made < config.crops_per_map and tries < 50:
            tries += 1
            x0, y0, x1, y1 = full.extent
            centre = rng.uniform([x0 + 7, y0 + 7], [max(x1 - 7, x0 + 7), max(y1 - 7, y0 + 7)])
            crop = full.window(centre, 140, 0.10)
            crop = OccupancyGrid(crop.blocked, 0.10, crop.origin, name=f"{Path(path).stem}")
            try:
                name = f"{Path(path).stem}#{made}"
                problems.append(scenario_on_map(crop, made, name=name, footprints=footprints))
            except NPFieldError:
                continue
            made += 1
    return problems


def run_benchmark(
    config: PlanningBenchConfig,
    folder: str | Path,
    model: str | Path | None = None,
    progress: Callable[..., None] | None = None,
    compile_solver: bool = True,
    ray: str | None = None,
) -> dict:
    """Run every (problem, arm case, planner) not yet recorded in `folder`; summarise all.

    Each run is a function of the config and its key (`PlanningRuns.run`): budgets are
    counted (expansions, validity checks, solver iterations) and torch uses one thread, so a
    run's record does not depend on the machine's load or on the process that made it, apart
    from its timings (and Coal's distances, which vary at its 1e-10 m tolerance with what
    the process measured before: `bench.records.differing_runs` compares to 1e-6).

    `ray`: run them as Ray tasks (`local`, `auto` or `ray://host:port`, see
    `cluster.ray_session`); the records come back to this process, which writes them, so a
    folder resumes across local and Ray runs. `progress(count, total)` is told the number
    of jobs first, then each finished one."""
    if any(p in SAMPLING_PLANNERS for p in config.planners):
        try:
            import ompl  # noqa: F401
        except ImportError:
            raise NPFieldError(
                "OMPL is not installed: pip install 'npfield-wb[bench]' (or ompl>=2.0.1)"
            ) from None
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    shared = RunsSetup(config, checkpoint_bytes(model), compile_solver)
    chosen = {"scenarios", "first_seed", "maps", "crops_per_map", "arm_cases", "planners"}
    chosen.add("ablation")  # its variants are rows of their own
    settings = {k: v for k, v in asdict(config).items() if k not in chosen}
    settings |= {"model_sha256": checkpoint_digest(shared.model), "compile": compile_solver}
    check_settings(folder, settings)  # the others choose which runs are made
    done = read_records(folder)
    robot = WholeBodyRobot()
    problems = benchmark_problems(config, robot)
    if not problems:
        raise InputError(
            f"no problems to run: {config.scenarios} generated and {len(config.maps)} map "
            f"files x {config.crops_per_map} crops (a map may also hold no crop with a clear "
            "start and goal)"
        )
    # Made here, the runs share this process's robot and problems.
    runner = PlanningRuns(shared, robot, problems) if ray is None else None
    keys = [f"{problems[k].name}/{case}/{planner}" for k, case, planner in config.jobs(problems)]
    if progress:
        progress(sum(key in done for key in keys), len(keys))
    for record in make_records(shared, [key for key in keys if key not in done], ray, runner):
        append_record(folder, record)
        done[record["key"]] = record
        if progress:
            progress(1)
    records = [done[key] for key in keys]
    solvable = _solvable_pairs(config, problems, records, done, folder, shared, ray, runner)
    summary = summarise([r for r in records if r["arm_case"] not in STOW_CASES], solvable)
    summary["arm_cases"] = summarise_arm_cases(records)
    summary["stowing"] = summarise_stowing(
        [r for r in records if r["arm_case"] in STOW_CASES], solvable
    )
    summary["config"] = asdict(config)
    summary["problems"] = len(problems) * len([c for c in config.arm_cases if c not in STOW_CASES])
    main = {(p.name, c) for p in problems for c in config.arm_cases if c not in STOW_CASES}
    summary["solvable"] = len(solvable & main)
    summary["problem_names"] = [p.name for p in problems]
    summary["files"] = write_report(summary, records, problems, folder)
    return summary


@dataclass(frozen=True)
class RunsSetup:
    """What every run of a planning benchmark shares, sent once to each worker: the config,
    the checkpoint's bytes (`bench.run_keys.checkpoint_bytes`) and whether the solver is
    compiled."""

    config: PlanningBenchConfig
    model: bytes | None
    compile_solver: bool

    def runner(self) -> PlanningRuns:
        return PlanningRuns(self)


class PlanningRuns:
    """The runs of one benchmark, by key (`problem/arm case/planner`): the robot and the
    problems are made once per process (or given, by a driver that has them), the model when
    a run first needs it."""

    def __init__(
        self,
        setup: RunsSetup,
        robot: WholeBodyRobot | None = None,
        problems: list[Scenario] | None = None,
    ):
        self.config = setup.config
        self.compile_solver = setup.compile_solver
        self._model = setup.model
        self.robot = robot or WholeBodyRobot()
        if problems is None:
            problems = benchmark_problems(self.config, self.robot)
        self.problems = {p.name: (k, p) for k, p in enumerate(problems)}
        self._npfield = None

    @property
    def npfield(self) -> NPField:
        if self._npfield is None:
            self._npfield = load_checkpoint(self._model)
        return self._npfield

    def run(self, key: str) -> dict:
        """The record of one run (see `run_benchmark`)."""
        name, case, planner = key.rsplit("/", 2)
        k, problem = self.problems[name]
        config, robot = self.config, self.robot
        schedule = arm_schedule(case, problem, robot)
        stow = case in STOW_CASES
        if planner == SOLVABILITY:
            result = run_se2_search(
                problem,
                robot,
                schedule,
                config.solvable_time_s,
                max_expansions=config.solvable_expansions,
            )
        elif planner in SAMPLING_PLANNERS:
            checker = ExactChecker(robot, problem.grid, timeless_configurations(robot, schedule))
            result = run_sampling(
                planner, problem, checker, config.sampling_time_s, k, config.sampling_checks
            )
        elif planner in SE2_SEARCH:
            result = run_se2_search(
                problem, robot, schedule, config.se2_budget_s, stow, config.se2_expansions
            )
        else:
            result = self._run_mpc(problem, case, planner, schedule, stow)
        record = {
            "key": key,
            "problem": problem.name,
            "arm_case": case,
            "planner": planner,
            **evaluate_result(result, problem, robot, schedule),
        }
        if case.removesuffix("_stow") == "random":
            record["q"] = np.round(schedule.configurations[0], 6).tolist()
        return record

    def _run_mpc(self, problem, case, planner, schedule, stow) -> dict:
        """The MPC rows: the main two, their unfiltered twins, or a grid-potential ablation."""
        robot = self.robot
        base = planner.removesuffix("_unfiltered").removesuffix("_se2")
        if base == "npfield_mpc":
            provider = make_provider("npfield", robot, problem.grid, None, self.npfield)
        elif base == "grid_mpc":
            arms = schedule.provider_configurations
            if stow:
                arms = np.vstack([arms, STOWING.stow])
            provider = make_provider("grid", robot, problem.grid, arms)
        else:
            variant = dict(GRID_ABLATIONS.values())[planner]
            provider = GridPotentialProvider(robot, problem.grid, schedule.configurations, variant)
        global_planner = "hybrid_astar" if planner in SE2_MPC_PLANNERS else "theta_star"
        return run_mpc(
            provider,
            problem,
            robot,
            schedule,
            self.config,
            self.compile_solver,
            planner in MPC_PLANNERS,
            global_planner,
            stow,
        )


def _solvable_pairs(
    config, problems, records, done, folder, setup, ray, runner
) -> set[tuple[str, str]]:
    """`(problem, arm case)` pairs some kinematically feasible planner solves: a row that is
    not holonomic succeeded, or a long SE(2) search (`solvable_expansions`) finds a path."""
    solved = {
        (r["problem"], r["arm_case"])
        for r in records
        if r["success"] and r["planner"] not in SE2_PLANNERS
    }
    # A stowing case asks whether its carried pose, and the stowed (folded) one, can pass.
    cases = [c for c in config.arm_cases if c not in STOW_CASES]
    for case in config.arm_cases:
        if case in STOW_CASES:
            cases += [case.removesuffix("_stow"), "folded"]
    pairs = [(problem.name, case) for problem in problems for case in dict.fromkeys(cases)]
    keys = [f"{name}/{case}/{SOLVABILITY}" for name, case in pairs]
    missing = [key for pair, key in zip(pairs, keys, strict=True) if pair not in solved]
    for record in make_records(setup, [key for key in missing if key not in done], ray, runner):
        append_record(folder, record)
        done[record["key"]] = record
    return {
        pair
        for pair, key in zip(pairs, keys, strict=True)
        if pair in solved or done[key]["success"]
    }
