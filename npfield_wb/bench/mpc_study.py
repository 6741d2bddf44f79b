"""Closed-loop MPC benchmark: step timings and outcomes on generated scenarios, both providers.

Every (scenario, provider, arm) run is appended to the output folder's records as soon as it
ends (`bench.records`), so an interrupted study resumes where it stopped and loses nothing.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from npfield_wb.bench.planning import arm_schedule
from npfield_wb.bench.records import append_record, check_settings, read_records
from npfield_wb.bench.run_keys import (
    checkpoint_bytes,
    checkpoint_digest,
    load_checkpoint,
    make_records,
)
from npfield_wb.errors import InputError, NoPathError
from npfield_wb.footprint.arm_poses import ARM_PRESETS
from npfield_wb.footprint.robot import WholeBodyRobot
from npfield_wb.mpc.provider_factory import make_provider
from npfield_wb.mpc.solver import MPCConfig
from npfield_wb.planning.global_path import GlobalPathConfig
from npfield_wb.sim.closed_loop import LoopConfig, run_closed_loop
from npfield_wb.sim.scenarios import generated_scenario

TIMINGS = frozenset(
    {
        "build_s",
        "step_ms",
        "solve_ms",
        "encode_ms",
        "step_ms_median",
        "step_ms_p95",
        "solve_ms_median",
        "encode_ms_median",
        "global_time_s",
        "provider_prepare_s",
        "provider_table_build_s",
    }
)
"""A study record's wall-clock figures: all else is the same wherever a run is made
(`bench.records.differing_runs`); its `time_s` is simulated time."""


@dataclass(frozen=True)
class MPCStudyConfig:
    """What the study runs.

    Attributes:
        scenarios: generated scenarios, seeds `first_seed, first_seed + 1, ...`.
        first_seed: seed of the first scenario.
        arms: arm presets, each run with the footprint it has, and `sweep` (the arm moving
            while the base drives, `bench.planning.SWEEP_TIMES_S`).
        providers: potentials compared (`npfield`, `grid`).
        mismatch: also drive each scenario outstretched while each provider is told the arm
            is folded.
        time_limit_s: simulated seconds per run.
        speed: reference speed, m/s.
        compile: compile the NPField solver (cached on disk).
        max_iter: SQP iterations per control step (1: real-time iteration).
    """

    scenarios: int = 20
    first_seed: int = 0
    arms: tuple[str, ...] = ("folded", "outstretched", "side")
    providers: tuple[str, ...] = ("npfield", "grid")
    mismatch: bool = True
    time_limit_s: float = 40.0
    speed: float = 0.6
    compile: bool = True
    max_iter: int = 2

    def __post_init__(self):
        if self.scenarios <= 0 or not self.arms or not self.providers:
            raise InputError("the study needs at least one scenario, arm and provider")
        for arm in self.arms:
            if arm not in (*ARM_PRESETS, "sweep"):
                known = ", ".join((*ARM_PRESETS, "sweep"))
                raise InputError(f"unknown arm pose '{arm}' (known: {known})")
        for name in self.providers:
            if name not in ("npfield", "grid"):
                raise InputError(f"the study compares npfield and grid, not '{name}'")

    def jobs(self) -> list[tuple[int, str, str, str]]:
        """`(seed, provider, arm driven, arm planned)` of every run."""
        out = []
        for k in range(self.scenarios):
            seed = self.first_seed + k
            for provider in self.providers:
                out += [(seed, provider, arm, arm) for arm in self.arms]
                if self.mismatch:
                    out.append((seed, provider, "outstretched", "folded"))
        return out


_NO_PATH = {
    "success": False,
    "collision": False,
    "min_clearance_m": None,
    "solver_failures": 0,
    "time_s": 0.0,
    "step_ms": [],
    "solve_ms": [],
    "encode_ms": [],
}


def _key(job) -> str:
    return "/".join(map(str, job))


def run_study(
    config: MPCStudyConfig,
    folder: Path,
    model: str | Path | None = None,
    progress: Callable[[int], None] | None = None,
    ray: str | None = None,
) -> dict:
    """Run every job not yet in `folder`, then summarise all of them (see `summarise`).

    `ray`: run them as Ray tasks (`bench.run_keys`); the records come back here and are
    written as they arrive, so a folder resumes across local and Ray runs."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    setup = StudySetup(config, checkpoint_bytes(model))
    # The others choose which runs are made; these shape each run's record.
    shaping = ("time_limit_s", "speed", "compile", "max_iter")
    settings = {name: getattr(config, name) for name in shaping}
    check_settings(folder, {**settings, "model_sha256": checkpoint_digest(setup.model)})
    done = read_records(folder)
    jobs = config.jobs()
    if progress:
        progress(sum(_key(j) in done for j in jobs))
    todo = [_key(job) for job in jobs if _key(job) not in done]
    for record in make_records(setup, todo, ray):
        append_record(folder, record)
        done[record["key"]] = record
        if progress:
            progress(1)
    wanted = {_key(j) for j in jobs}
    summary = summarise([r for k, r in done.items() if k in wanted])
    summary["config"] = asdict(config)
    return summary


@dataclass(frozen=True)
class StudySetup:
    """What every run of a study shares, sent once to each worker: the config and the
    checkpoint's bytes (`bench.run_keys.checkpoint_bytes`)."""

    config: MPCStudyConfig
    model: bytes | None

    def runner(self) -> StudyRuns:
        return StudyRuns(self)


class StudyRuns:
    """The study's runs by key (`seed/provider/arm/planned arm`): the robot and the model are
    made once, each scenario when its first run needs it."""

    def __init__(self, setup: StudySetup):
        config = self.config = setup.config
        self.robot = WholeBodyRobot()
        self.npfield = load_checkpoint(setup.model) if "npfield" in config.providers else None
        self.mpc_config = MPCConfig(compile=config.compile, max_iter=config.max_iter)
        # The paper's global planner: this study compares local planners (potentials) on it.
        self.loop = LoopConfig(
            speed=config.speed,
            time_limit_s=config.time_limit_s,
            global_path=GlobalPathConfig(planner="theta_star"),
        )
        # Start and goal must be collision-free for every arm pose the study drives.
        jobs = config.jobs()
        arms = sorted({job[2] for job in jobs} | {job[3] for job in jobs})
        qs = np.unique(np.vstack([arm_schedule(arm).configurations for arm in arms]), axis=0)
        self.footprints = [self.robot.footprint(q) for q in qs]
        self._scenarios: dict[int, object] = {}

    def run(self, key: str) -> dict:
        """The record of one run (see `run_study`)."""
        seed, name, arm, planned_arm = key.split("/")
        seed = int(seed)
        if seed not in self._scenarios:
            self._scenarios = {seed: generated_scenario(seed, footprints=self.footprints)}
        scenario = self._scenarios[seed]
        driven, planned = arm_schedule(arm), arm_schedule(planned_arm)
        configurations = planned.provider_configurations
        provider = make_provider(name, self.robot, scenario.grid, configurations, self.npfield)
        record = {"key": key, "seed": seed, "provider": name, "arm": arm}
        record |= {"planned_arm": planned_arm, "build_s": getattr(provider, "build_s", 0.0)}
        try:
            run = run_closed_loop(
                scenario.grid,
                self.robot,
                provider,
                scenario.start,
                scenario.goal,
                driven,
                self.mpc_config,
                self.loop,
                planned_schedule=None if driven.moving else planned,
            )
        except NoPathError as error:
            # The footprint fits no passage to the goal: the planner declines, it does not drive.
            return record | {
                **_NO_PATH,
                "no_global_path": str(error),
                "global_time_s": error.planning_s,
            }
        return record | {
            **run.metrics(),
            "no_global_path": None,
            "step_ms": np.round(run.step_ms, 4).tolist(),
            "solve_ms": np.round(run.solve_ms, 4).tolist(),
            "encode_ms": np.round(run.encode_ms, 4).tolist(),
        }


def _timings(records: list[dict]) -> dict:
    out = {}
    for name in ("step_ms", "solve_ms", "encode_ms"):
        values = np.concatenate([r[name] for r in records]) if records else np.empty(0)
        out[f"{name}_median"] = float(np.median(values)) if len(values) else None
        if name == "step_ms":
            out["step_ms_p95"] = float(np.percentile(values, 95)) if len(values) else None
    return out


def _outcomes(records: list[dict]) -> dict:
    solved = [r for r in records if r["success"] and not r["collision"]]
    clearances = [r["min_clearance_m"] for r in records if r["min_clearance_m"] is not None]
    return {
        "runs": len(records),
        "success_rate": sum(r["success"] for r in records) / len(records) if records else None,
        # Reached the goal and never touched an obstacle on the way.
        "collision_free_success_rate": (
            sum(r["success"] and not r["collision"] for r in records) / len(records)
            if records
            else None
        ),
        "collisions": sum(r["collision"] for r in records),
        "solver_failures": sum(r["solver_failures"] for r in records),
        # Runs the global planner declined: the footprint fits no passage to the goal.
        "no_global_path": sum(bool(r.get("no_global_path")) for r in records),
        "min_clearance_m": min(clearances) if clearances else None,
        "time_s_mean": float(np.mean([r["time_s"] for r in solved])) if solved else None,
        "path_length_m_mean": (
            float(np.mean([r["path_length_m"] for r in solved])) if solved else None
        ),
        "smoothness_mean": float(np.mean([r["smoothness"] for r in solved])) if solved else None,
    }


def _per_arm(records: list[dict]) -> dict:
    """Outcomes, step timings and the provider's work (summed: tables built and their
    seconds, NPField's start-up encoding) of one arm's runs."""
    out = {**_outcomes(records), **_timings(records)}
    for r in records:
        for key in [k for k in r if k.startswith("provider_")]:
            out[key] = out.get(key, 0) + r[key]
    return out


def summarise(records: list[dict]) -> dict:
    """Per provider: step timings over all steps, outcomes per arm and for the mismatch runs.

    The top-level timing keys are NPField's (the grid provider's are under `grid`).
    """
    result: dict = {"providers": {}}
    for name in sorted({r["provider"] for r in records}):
        mine = [r for r in records if r["provider"] == name]
        matched = [r for r in mine if r["arm"] == r["planned_arm"]]
        mismatched = [r for r in mine if r["arm"] != r["planned_arm"]]
        entry = {**_timings(matched), **_outcomes(matched)}
        entry["arms"] = {
            arm: _per_arm([r for r in matched if r["arm"] == arm])
            for arm in sorted({r["arm"] for r in matched})
        }
        if mismatched:
            entry["planned_folded_driven_outstretched"] = _outcomes(mismatched)
        entry["build_s_median"] = float(np.median([r["build_s"] for r in mine]))
        result["providers"][name] = entry
    if "npfield" in result["providers"]:
        for key in ("step_ms_median", "step_ms_p95", "solve_ms_median", "encode_ms_median"):
            result[key] = result["providers"]["npfield"][key]
    if "grid" in result["providers"]:
        result["grid"] = {
            k: result["providers"]["grid"][k]
            for k in ("step_ms_median", "step_ms_p95", "solve_ms_median", "encode_ms_median")
        }
    return result
