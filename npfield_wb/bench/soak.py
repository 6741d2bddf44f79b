"""`npfield-wb bench soak`: closed-loop runs with injected faults, every step checked.

Each run drives one problem (generated maps, then crops of real maps where a folder of them
is given) with one fault class (`sim.faults`), cycling through the classes. A run counts:
the commands sent (none may be NaN or infinite), the exact whole-body clearance of the motion
it drove on the map as it was at each step (`Run.motion_clearance_m`: no touch allowed, but
for those of an obstacle that appeared inside braking distance, which count as `unavoidable`
when the robot was braking at the time), each injected fault and whether it was answered (a
fallback for a failed solve, NaN parameters or an overrun; a replan or a stop for an
obstacle), and whether the goal was reached.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from npfield_wb.bench.records import append_record, check_settings, read_records
from npfield_wb.bench.run_keys import checkpoint_bytes, checkpoint_digest
from npfield_wb.control.arm_schedule import ArmSchedule
from npfield_wb.errors import InputError, NoPathError
from npfield_wb.footprint import preset
from npfield_wb.footprint.robot import WholeBodyRobot
from npfield_wb.mpc.provider_factory import make_provider
from npfield_wb.mpc.safety_filter import SafetyFilterConfig
from npfield_wb.mpc.solver import MPCConfig
from npfield_wb.sim.closed_loop import LoopConfig, run_closed_loop
from npfield_wb.sim.faults import FAULT_CLASSES, FaultConfig, Faults
from npfield_wb.sim.scenarios import Scenario


@dataclass(frozen=True)
class SoakConfig:
    """Settings of the soak benchmark.

    Attributes:
        runs: closed-loop runs, cycling through the fault classes on each problem in turn
            (None: every class on every problem; with the defaults and the three MovingAI
            maps, 70 runs and about 20,000 steps).
        first_seed: seed of the first generated problem.
        problems: generated problems (the real maps' crops come after them).
        maps: real maps to crop problems from (beside the generated ones).
        potential: `npfield` or `grid`.
        time_limit_s: simulated seconds per run.
        carried: the arm preset carried; `arm_change` switches it to `changed` at the
            fault's time, unannounced.
        changed: see `carried`.
        compile: compile the solver's functions to C (`MPCConfig.compile`).
    """

    runs: int | None = None
    first_seed: int = 300
    problems: int = 7
    maps: tuple[str, ...] = ()
    potential: str = "npfield"
    time_limit_s: float = 40.0
    carried: str = "folded"
    changed: str = "side"
    compile: bool = True

    def __post_init__(self):
        if (self.runs is not None and self.runs < 1) or self.problems < 1:
            raise InputError("the soak needs at least one run and one problem")
        if self.potential not in ("npfield", "grid"):
            raise InputError(f"the soak's potential is npfield or grid, not '{self.potential}'")

    @classmethod
    def quick(cls, **changes) -> SoakConfig:
        """About 1,000 steps, for CI."""
        return cls(**{"problems": 1, "time_limit_s": 25.0, **changes})


def soak_problems(config: SoakConfig, robot: WholeBodyRobot) -> list[Scenario]:
    """The generated problems, then the crops of `config.maps` (as the planning benchmark
    makes them), start and goal clear for both arms."""
    from npfield_wb.bench.planning import PlanningBenchConfig, benchmark_problems

    planning = PlanningBenchConfig(
        scenarios=config.problems,
        first_seed=config.first_seed,
        maps=config.maps,
        arm_cases=(config.carried, config.changed),
    )
    return benchmark_problems(planning, robot)


def run_soak(
    config: SoakConfig,
    folder: str | Path,
    model=None,
    progress: Callable[[int], None] | None = None,
) -> dict:
    """Every run not yet recorded in `folder` (records resume), then the summary."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    # A run's key is its index, so every setting but the count shapes its record.
    settings = {k: v for k, v in asdict(config).items() if k != "runs"}
    check_settings(folder, {**settings, "model_sha256": checkpoint_digest(checkpoint_bytes(model))})
    done = read_records(folder)
    robot = WholeBodyRobot()
    problems = soak_problems(config, robot)
    carried, changed = preset(config.carried), preset(config.changed)
    npfield = None
    if config.potential == "npfield":
        from npfield_wb.potential.npfield import NPField

        npfield = NPField(model)
    runs = config.runs if config.runs is not None else len(FAULT_CLASSES) * len(problems)
    keys = [f"{k}" for k in range(runs)]
    if progress:
        progress(sum(k in done for k in keys))
    for k, key in enumerate(keys):
        if key in done:
            continue
        kind = FAULT_CLASSES[k % len(FAULT_CLASSES)]
        problem = problems[(k // len(FAULT_CLASSES)) % len(problems)]
        record = soak_run(robot, problem, kind, k, config, carried, changed, npfield)
        append_record(folder, {"key": key, **record})
        done[key] = record
        if progress:
            progress(1)
    summary = summarise([done[k] for k in keys])
    summary["config"] = asdict(config)
    return summary


def soak_run(robot, problem, kind, seed, config, carried, changed, npfield) -> dict:
    """One run with fault class `kind`; its record."""
    faults = Faults(FaultConfig(kind=kind, seed=seed))
    planned = ArmSchedule.constant(carried)
    schedule = planned
    if kind == "arm_change":
        at = faults.config.arm_change_at_s
        schedule = ArmSchedule(np.array([0.0, at]), np.stack([carried, changed]))
        faults.log.append({"step": round(at / MPCConfig().dt), "fault": "arm_change"})
    configurations = np.stack([carried, changed])
    provider = make_provider(config.potential, robot, problem.grid, configurations, npfield)
    record = {"problem": problem.name, "fault": kind, "seed": seed}
    try:
        run = run_closed_loop(
            problem.grid,
            robot,
            provider,
            problem.start,
            problem.goal,
            schedule,
            MPCConfig(compile=config.compile),
            LoopConfig(time_limit_s=config.time_limit_s, safety_filter=_filter_for(faults.config)),
            planned_schedule=planned if kind == "arm_change" else None,
            faults=faults,
        )
    except NoPathError as error:
        return record | {"steps": 0, "no_path": str(error), "reached": False, "injected": 0}
    return record | judge(run, faults)


def _filter_for(fault: FaultConfig) -> SafetyFilterConfig:
    """The safety filter a robot with this fault's localisation would be configured with:
    under pose noise, its error bound (three standard deviations, and the most the drift
    grows between fixes)."""
    if fault.kind != "pose_noise":
        return SafetyFilterConfig()
    return SafetyFilterConfig(
        pose_error_m=3 * fault.noise_m + fault.drift_m_per_s * fault.fix_period_s,
        pose_error_rad=3 * fault.noise_rad,
    )


def judge(run, faults: Faults) -> dict:
    """The record of a run that met `faults`: its steps, commands, touches and answers."""
    steps = len(run.step_ms)
    commands = run.controls[:steps]
    nan_commands = int(np.sum(~np.all(np.isfinite(commands), axis=1)))
    injected = faults.log
    failing = [e["step"] for e in injected if e["fault"] in ("solver", "provider_nan", "overrun")]
    unanswered = sum(1 for s in failing if s < steps and not run.fallbacks[s])
    touch_steps = np.flatnonzero(run.motion_clearance_m < 0)
    unavoidable_steps = [s for s in touch_steps if run.contact_unavoidable[s]]
    avoidable = [s for s in touch_steps if not run.contact_unavoidable[s]]
    braking = _braking_at_first_touch(run, unavoidable_steps, steps)
    obstacles = [e for e in injected if e["fault"].startswith("obstacle")]
    return {
        "steps": steps,
        "reached": bool(run.success),
        "outcome": run.outcome,
        "injected": len([e for e in injected if e["fault"] != "pose_noise"])
        + (1 if any(e["fault"] == "pose_noise" for e in injected) else 0),
        "injected_steps": len(failing),
        "unanswered": int(unanswered),
        "nan_commands": nan_commands,
        "touch": bool(len(avoidable)),
        "unavoidable": bool(len(unavoidable_steps)),
        "braking_at_unavoidable": bool(braking),
        "min_clearance_m": float(run.contact_m.min()) if len(run.contact_m) else None,
        "obstacles": obstacles,
        "map_updates": run.map_updates,
        "replans": int(run.replans),
        "fallbacks": int(run.solver_failures),
        "safety_stops": int(run.safety_stops),
        "arm_holds": int(run.arm_holds),
    }


def _braking_at_first_touch(run, unavoidable_steps, steps: int) -> bool:
    """Whether, at the first step of each unavoidable contact, the robot was braking: the
    safety filter's braking, a fallback, a deceleration, or standing."""
    firsts = [
        s for s in unavoidable_steps if s < steps and (s == 0 or s - 1 not in unavoidable_steps)
    ]
    for s in firsts:
        v, a = run.states[s, 2], run.controls[s, 0]
        if not (run.brakes[s] or run.fallbacks[s] or abs(v) < 0.05 or a * v < 0):
            return False
    return True


def summarise(records: list[dict]) -> dict:
    """The soak's figures (the keys the issue names, then detail by fault class)."""
    by_fault: dict[str, dict] = {}
    for r in records:
        entry = by_fault.setdefault(
            r["fault"],
            {
                "runs": 0,
                "reached": 0,
                "touches": 0,
                "unavoidable": 0,
                "unanswered": 0,
                "injected_steps": 0,
                "no_path": 0,
            },
        )
        entry["runs"] += 1
        entry["reached"] += int(r["reached"])
        entry["touches"] += int(r.get("touch", False))
        entry["unavoidable"] += int(r.get("unavoidable", False))
        entry["unanswered"] += int(r.get("unanswered", 0))
        entry["injected_steps"] += int(r.get("injected_steps", 0))
        entry["no_path"] += int("no_path" in r)
    return {
        "steps": int(sum(r["steps"] for r in records)),
        "runs": len(records),
        "faults": {
            kind: int(sum(r.get("injected", 0) for r in records if r["fault"] == kind))
            for kind in by_fault
        },
        "nan_commands": int(sum(r.get("nan_commands", 0) for r in records)),
        "touches": int(sum(r.get("touch", False) for r in records)),
        "unavoidable": int(sum(r.get("unavoidable", False) for r in records)),
        "reached_by_fault": {kind: e["reached"] / e["runs"] for kind, e in by_fault.items()},
        "by_fault": by_fault,
        "unanswered": int(sum(r.get("unanswered", 0) for r in records)),
        "braking_at_unavoidable": all(r.get("braking_at_unavoidable", True) for r in records),
    }
