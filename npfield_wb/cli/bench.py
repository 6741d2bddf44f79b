"""`npfield-wb bench ...`: the benchmarks; each writes JSON."""

from __future__ import annotations

import sys
from pathlib import Path

from npfield_wb.cli.common import (
    Parser,
    add_json,
    add_ray,
    config_changes,
    config_from_args,
    config_option,
    emit,
    floats,
    names,
    parameter_option,
    write_result,
)
from npfield_wb.errors import NPFieldError

NAME = "bench"
HELP = "measure performance; writes JSON"


def add(sub) -> None:
    from npfield_wb.bench.footprint_timing import bench_footprint
    from npfield_wb.bench.global_timing import bench_global
    from npfield_wb.bench.label_timing import bench_labels
    from npfield_wb.bench.model_timing import bench_model
    from npfield_wb.bench.mpc_study import MPCStudyConfig
    from npfield_wb.bench.planning import ABLATIONS, PlanningBenchConfig
    from npfield_wb.bench.scene_timing import bench_scene
    from npfield_wb.bench.table_timing import bench_tables

    p = sub.add_parser(NAME, help=HELP)
    bench = p.add_subparsers(dest="bench", required=True, parser_class=Parser)
    f = bench.add_parser("footprint", help="footprint polygon + image for new arm configurations")
    parameter_option(f, bench_footprint, "samples", text="random valid arm configurations")
    parameter_option(f, bench_footprint, "seed", text="seed of the configurations")
    parameter_option(f, bench_footprint, "resolution", text="metres per image cell")
    parameter_option(f, bench_footprint, "size", text="image cells per side")
    _add_output(f)
    f.set_defaults(run=_run_bench_footprint)
    lab = bench.add_parser("labels", help="grid and exact labels per second, and their agreement")
    parameter_option(lab, bench_labels, "poses_per_arm", text="poses per map and arm")
    parameter_option(lab, bench_labels, "seed", text="seed of maps, arms and poses")
    parameter_option(
        lab, bench_labels, "dataset_workers", "--workers", text="processes for the dataset figure"
    )
    _add_output(lab)
    lab.set_defaults(run=_run_bench_labels)
    tab = bench.add_parser("tables", help="grid MPC pose table + spline build, 10 cm and 2 cm")
    parameter_option(tab, bench_tables, "resolutions", text="comma-separated, metres")
    parameter_option(tab, bench_tables, "size_m", "--size", text="map side, metres")
    _add_output(tab)
    tab.set_defaults(run=_run_bench_tables)
    mod = bench.add_parser("model", help="encoder and exported NPFunction timings")
    mod.add_argument("--model", type=Path, help="checkpoint (default: the shipped model)")
    parameter_option(mod, bench_model, "repeats", text="timed calls per figure")
    mod.add_argument("--no-compile", action="store_true", help="skip the compiled (C) timings")
    _add_output(mod)
    mod.set_defaults(run=_run_bench_model)
    mpc = bench.add_parser(
        "mpc", help="closed-loop MPC on generated scenarios: step timings and outcomes"
    )
    for name, flag in (
        ("scenarios", None),
        ("first_seed", None),
        ("arms", None),
        ("providers", None),
        ("mismatch", "--no-mismatch"),
        ("time_limit_s", "--time-limit"),
        ("max_iter", None),
    ):
        config_option(mpc, MPCStudyConfig, name, flag)
    mpc.add_argument("--model", type=Path, help="checkpoint (default: the shipped model)")
    mpc.add_argument("--no-compile", action="store_true", help="NPField solver in the VM")
    mpc.add_argument("--out", type=Path, default=Path("out/bench_mpc"), help="run folder")
    add_ray(mpc, "run")
    add_json(mpc)
    mpc.set_defaults(run=_run_bench_mpc)
    plan = bench.add_parser(
        "planning",
        help="global planners + MPC (NPField, grid), the SE(2) planner alone, OMPL's planners",
    )
    config_option(plan, PlanningBenchConfig, "scenarios")
    config_option(plan, PlanningBenchConfig, "first_seed")
    plan.add_argument(
        "--maps",
        type=Path,
        help="folder of real maps to crop problems from (default: ../shared/maps if present)",
    )
    config_option(plan, PlanningBenchConfig, "crops_per_map")
    config_option(plan, PlanningBenchConfig, "sampling_checks")
    config_option(plan, PlanningBenchConfig, "sampling_time_s", "--sampling-time")
    config_option(plan, PlanningBenchConfig, "se2_expansions")
    config_option(plan, PlanningBenchConfig, "se2_budget_s", "--se2-budget")
    config_option(plan, PlanningBenchConfig, "solvable_expansions")
    config_option(plan, PlanningBenchConfig, "planners", text="comma-separated rows to run")
    config_option(plan, PlanningBenchConfig, "arm_cases", text="comma-separated arm cases")
    plan.add_argument(
        "--ablation",
        choices=ABLATIONS,
        help="variants beside the rest: integral, w2_1 or resolution (grid MPC on 2 cm "
        "tables, beside the 10 cm one), all without the safety filter; unfiltered (both MPC "
        "stacks without the safety filter)",
    )
    plan.add_argument("--quick", action="store_true", help="a few problems, for CI (< 2 min)")
    plan.add_argument("--model", type=Path, help="checkpoint (default: the shipped model)")
    plan.add_argument("--no-compile", action="store_true", help="NPField solver in the VM")
    plan.add_argument("--out", type=Path, default=Path("out/bench_planning"), help="run folder")
    add_ray(plan, "run")
    add_json(plan)
    plan.set_defaults(run=_run_bench_planning)
    from npfield_wb.bench.soak import SoakConfig

    soak = bench.add_parser(
        "soak", help="closed-loop runs with injected faults: NaN commands, touches, answers"
    )
    config_option(soak, SoakConfig, "runs")
    config_option(soak, SoakConfig, "first_seed")
    config_option(soak, SoakConfig, "problems", text="distinct generated problems")
    config_option(soak, SoakConfig, "potential", text="npfield | grid")
    config_option(soak, SoakConfig, "time_limit_s", "--time-limit")
    soak.add_argument(
        "--maps",
        type=Path,
        help="folder of real maps to crop problems from (default: ../shared/maps if present)",
    )
    soak.add_argument(
        "--quick", action="store_true", help="about 1,000 steps on generated maps, for CI"
    )
    soak.add_argument("--model", type=Path, help="checkpoint (default: the shipped model)")
    soak.add_argument("--no-compile", action="store_true", help="the solver in CasADi's VM")
    soak.add_argument("--out", type=Path, default=Path("out/bench_soak"), help="run folder")
    add_json(soak)
    soak.set_defaults(run=_run_bench_soak)
    glob = bench.add_parser("global", help="SE(2) global planner: pose tables and search")
    parameter_option(glob, bench_global, "scenarios", text="generated problems")
    parameter_option(glob, bench_global, "first_seed", text="seed of the first problem")
    parameter_option(glob, bench_global, "arms", text="comma-separated arm presets")
    parameter_option(glob, bench_global, "budget_s", "--budget", text="seconds per search")
    glob.add_argument(
        "--stow", action="store_true", help="carry each arm with stowing (folded) allowed"
    )
    _add_output(glob)
    glob.set_defaults(run=_run_bench_global)
    scene = bench.add_parser("scene", help="Meshcat scene build time for a large map")
    parameter_option(scene, bench_scene, "size_m", "--size", text="map side, metres")
    _add_output(scene)
    scene.set_defaults(run=_run_bench_scene)


def _add_output(parser) -> None:
    parser.add_argument("--out", type=Path, help="also write the JSON to this file")
    add_json(parser)


def _run_bench_footprint(args) -> None:
    from tqdm import tqdm

    from npfield_wb.bench.footprint_timing import bench_footprint
    from npfield_wb.footprint import WholeBodyRobot

    if args.samples <= 0:
        raise NPFieldError("--samples must be positive")
    robot = WholeBodyRobot()
    with tqdm(total=args.samples, desc="footprints", file=sys.stderr, disable=None) as bar:
        result = bench_footprint(
            robot, args.samples, args.seed, args.resolution, args.size, progress=bar.update
        )
    write_result(result, args.out)
    emit(
        result,
        args.json,
        f"footprint + image: median {result['footprint_ms_median']:.3f} ms, "
        f"p95 {result['footprint_ms_p95']:.3f} ms over {args.samples} configurations",
    )


def _run_bench_labels(args) -> None:
    from tqdm import tqdm

    from npfield_wb.bench.label_timing import bench_labels
    from npfield_wb.footprint import WholeBodyRobot

    if args.poses_per_arm <= 0 or args.workers <= 0:
        raise NPFieldError("--poses-per-arm and --workers must be positive")
    robot = WholeBodyRobot()
    with tqdm(total=12, desc="map x arm", file=sys.stderr, disable=None) as bar:
        result = bench_labels(robot, args.poses_per_arm, 3, args.seed, args.workers, bar.update)
    write_result(result, args.out)
    emit(
        result,
        args.json,
        f"grid {result['grid_labels_per_s']:.0f}/s, exact {result['exact_labels_per_s']:.0f}/s, "
        f"agreement {result['agreement_separated']:.4f}, "
        f"dataset {result['dataset_samples_per_s']:.0f} samples/s",
    )


def _run_bench_tables(args) -> None:
    from tqdm import tqdm

    from npfield_wb.bench.table_timing import ARMS, bench_tables
    from npfield_wb.footprint import WholeBodyRobot

    resolutions = tuple(float(v) for v in floats(args.resolutions, "--resolutions"))
    with tqdm(
        total=len(resolutions) * len(ARMS), desc="tables", file=sys.stderr, disable=None
    ) as bar:
        result = bench_tables(WholeBodyRobot(), resolutions, args.size, progress=bar.update)
    write_result(result, args.out)
    emit(
        result,
        args.json,
        "; ".join(
            f"{res} m: {r['cells'] / 1e6:.1f} M values, table {r['table_s']:.2f} s, "
            f"spline {r['spline_s']:.2f} s per arm"
            for res, r in result["by_resolution"].items()
        ),
    )


def _run_bench_model(args) -> None:
    from npfield_wb.bench.model_timing import bench_model
    from npfield_wb.potential.npfield import NPField

    if args.repeats <= 0:
        raise NPFieldError("--repeats must be positive")
    result = bench_model(NPField(args.model), args.repeats, compiled=not args.no_compile)
    write_result(result, args.out)
    emit(
        result,
        args.json,
        f"encode {result['encode_ms']:.2f} ms, NPFunction {result['npfunction_us']:.1f} us, "
        f"with gradient {result['npfunction_grad_us']:.1f} us",
    )


def _run_bench_mpc(args) -> None:
    from tqdm import tqdm

    from npfield_wb.bench.mpc_study import MPCStudyConfig, run_study

    config = config_from_args(args, MPCStudyConfig, compile=not args.no_compile)
    _check_model(args.model, "npfield" in config.providers, "the npfield provider")
    # Runs already in --out are kept: an interrupted study resumes.
    with tqdm(total=len(config.jobs()), desc="runs", file=sys.stderr, disable=None) as bar:
        result = run_study(config, args.out, args.model, bar.update, ray=args.ray)
    write_result(result, args.out / "summary.json")
    lines = []
    for name, entry in result["providers"].items():
        lines.append(
            f"{name}: success {entry['success_rate']:.2f}, collisions {entry['collisions']}, "
            f"step median {entry['step_ms_median']:.1f} ms, p95 {entry['step_ms_p95']:.1f} ms"
        )
    emit(result, args.json, "\n".join(lines))


def _check_model(model: Path | None, used: bool, user: str) -> None:
    """Refuse `--model` where nothing runs the model, and a file that is not a checkpoint
    before any run (named as the user gave it, not as a worker's copy)."""
    if model is None:
        return
    if not used:
        raise NPFieldError(f"--model goes with {user}; nothing here runs the model")
    from npfield_wb.potential.checkpoint import read_checkpoint

    read_checkpoint(model)


def _real_maps(folder: Path | None) -> tuple[str, ...]:
    if folder is None:
        # The workspace's real maps sit beside the checkout; a user's machine has none.
        default = Path("..") / "shared" / "maps"
        folder = default if default.is_dir() else None
    if folder is None:
        return ()
    if not folder.is_dir():
        raise NPFieldError(f"{folder}: no such maps folder")
    files = sorted(folder.rglob("*.map")) + sorted(folder.rglob("*.yaml"))
    return tuple(str(f) for f in files)


def _run_bench_soak(args) -> None:
    from tqdm import tqdm

    from npfield_wb.bench.soak import SoakConfig, run_soak

    compile_solver = not args.no_compile
    if args.quick:
        config = SoakConfig.quick(**config_changes(args, SoakConfig), compile=compile_solver)
    else:
        config = config_from_args(
            args, SoakConfig, maps=_real_maps(args.maps), compile=compile_solver
        )
    _check_model(args.model, config.potential == "npfield", "--potential npfield")
    # Runs already in --out are kept: an interrupted soak resumes.
    with tqdm(total=config.runs, desc="soak runs", file=sys.stderr, disable=None) as bar:
        result = run_soak(config, args.out, args.model, bar.update)
    write_result(result, args.out / "summary.json")
    reached = ", ".join(f"{k} {v:.2f}" for k, v in result["reached_by_fault"].items())
    emit(
        result,
        args.json,
        f"{result['steps']} steps in {result['runs']} runs: {result['nan_commands']} NaN "
        f"commands, {result['touches']} touches, {result['unavoidable']} unavoidable, "
        f"{result['unanswered']} unanswered faults; reached by fault: {reached}",
    )


def _run_bench_planning(args) -> None:
    from tqdm import tqdm

    from npfield_wb.bench.planning import PlanningBenchConfig, run_benchmark

    if args.quick:
        config = PlanningBenchConfig.quick(
            **config_changes(args, PlanningBenchConfig), ablation=args.ablation
        )
    else:
        config = config_from_args(
            args, PlanningBenchConfig, maps=_real_maps(args.maps), ablation=args.ablation
        )
    npfield_rows = any(p.startswith("npfield") for p in config.all_planners)
    _check_model(args.model, npfield_rows, "an npfield_mpc row")
    with tqdm(desc="planning runs", file=sys.stderr, disable=None) as bar:

        def progress(done: int, total: int | None = None) -> None:
            if total is not None:
                bar.total = total
            bar.update(done)

        result = run_benchmark(
            config, args.out, args.model, progress, not args.no_compile, ray=args.ray
        )
    write_result(result, args.out / "summary.json")
    lines = []
    if result["problems"]:
        lines.append(f"{result['solvable']} of {result['problems']} problems solvable")
    for name, e in result["planners"].items():
        solvable = e["success_rate_solvable"]
        solvable = "-" if solvable is None else f"{solvable:.2f}"
        lines.append(
            f"{name}: success {e['success_rate']:.2f} ({solvable} of the solvable), "
            f"collisions {e['collisions']}"
        )
    for case, rows in result.get("stowing", {}).items():
        for name, e in rows.items():
            lines.append(
                f"{case} {name}: {e['reached']} of {e['needs_stow']} that need stowing reached, "
                f"collisions {e['collisions']}"
            )
    lines.append(f"table: {result['files']['table']}")
    emit(result, args.json, "\n".join(lines))


def _run_bench_scene(args) -> None:
    from npfield_wb.bench.scene_timing import bench_scene
    from npfield_wb.footprint import WholeBodyRobot

    if not args.size > 0:
        raise NPFieldError("--size must be positive")
    result = bench_scene(WholeBodyRobot(), args.size)
    write_result(result, args.out)
    emit(
        result,
        args.json,
        f"{args.size:g} m map ({result['obstacle_boxes']} boxes): scene built in "
        f"{result['scene_build_s']:.2f} s, robot posed in {result['pose_update_s'] * 1e3:.0f} ms",
    )


def _run_bench_global(args) -> None:
    from tqdm import tqdm

    from npfield_wb.bench.global_timing import bench_global
    from npfield_wb.footprint import WholeBodyRobot

    arms = names(args.arms, "--arms")
    if args.scenarios <= 0 or not args.budget > 0:
        raise NPFieldError("--scenarios and --budget must be positive")
    with tqdm(total=args.scenarios * len(arms), desc="plans", file=sys.stderr, disable=None) as bar:
        result = bench_global(
            WholeBodyRobot(),
            args.scenarios,
            args.first_seed,
            arms,
            args.budget,
            None,
            bar.update,
            stow=args.stow,
        )
    write_result(result, args.out)
    emit(
        result,
        args.json,
        f"{result['found']} of {result['problems']} found; search median "
        f"{result['search_s_median']:.2f} s, p95 {result['search_s_p95']:.2f} s, "
        f"{result['expansions_per_s'] or 0:,.0f} expansions/s; "
        f"pose table median {result['table_s_median']:.2f} s per arm",
    )
