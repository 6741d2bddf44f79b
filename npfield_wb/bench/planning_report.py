"""The planning benchmark's summary: per-row figures, the markdown table and the plots."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from npfield_wb.bench.sampling_planners import SE2_PLANNERS
from npfield_wb.sim.scenarios import Scenario


def _stat(values: list[float], fn) -> float | None:
    values = [v for v in values if v is not None]
    return float(fn(values)) if values else None


def summarise(records: list[dict], solvable: set[tuple[str, str]] | None = None) -> dict:
    """`{"planners": {NAME: {...}}}` over each planner's records.

    Per planner: `problems`, `success_rate` (over all its problems) and
    `success_rate_solvable` (over the solvable `(problem, arm case)` pairs), `collisions` (over
    all runs, reached or not), `holonomic`, `outcomes` (counts), `global_time_s_median` and
    `_p95`, and the means and medians of time, length, smoothness, AOL, safety, cusps and
    turns in place (per run) over its solved problems.
    """
    solvable = solvable if solvable is not None else set()
    planners = {}
    for name in dict.fromkeys(r["planner"] for r in records):
        mine = [r for r in records if r["planner"] == name]
        solved = [r for r in mine if r["success"]]
        in_solvable = [r for r in mine if (r["problem"], r["arm_case"]) in solvable]
        outcomes: dict[str, int] = {}
        for r in mine:
            outcome = r.get("outcome", "reached" if r["success"] else "no_path")
            outcomes[outcome] = outcomes.get(outcome, 0) + 1
        global_times = [r.get("global_time_s") for r in mine]
        entry = {
            "problems": len(mine),
            "success_rate": len(solved) / len(mine),
            "success_rate_solvable": (
                sum(r["success"] for r in in_solvable) / len(in_solvable) if in_solvable else None
            ),
            "collisions": sum(bool(r["collision"]) for r in mine),
            "holonomic": name in SE2_PLANNERS,
            "outcomes": outcomes,
            "global_time_s_median": _stat(global_times, np.median),
            "global_time_s_p95": _stat(global_times, lambda v: np.percentile(v, 95)),
        }
        for metric, key in (
            ("time_s", "time_s"),
            ("length_m", "path_length_m"),
            ("smoothness", "smoothness"),
            ("aol", "aol"),
            ("safety_m", "safety_m"),
            ("cusps", "cusps"),
            ("turns_in_place", "turns_in_place"),
        ):
            values = [r.get(key) for r in solved]
            entry[f"{metric}_mean"] = _stat(values, np.mean)
            entry[f"{metric}_median"] = _stat(values, np.median)
        planners[name] = entry
    return {"planners": planners}


def summarise_arm_cases(records: list[dict]) -> dict:
    """`{case: {planner: {...}}}`: per arm case and row, `runs`, `success`, `collisions` (the
    continuous check's, over all runs), the MPC's step time (median over the runs of their
    median and of their 95th percentile, ms) and what the potential provider did (summed
    over the runs: tables built and their seconds, NPField's start-up encoding)."""
    out: dict[str, dict] = {}
    for case in dict.fromkeys(r["arm_case"] for r in records):
        for name in dict.fromkeys(r["planner"] for r in records if r["arm_case"] == case):
            mine = [r for r in records if r["arm_case"] == case and r["planner"] == name]
            steps = [r.get("time_s") for r in mine if r.get("step_s_p95") is not None]
            p95 = [r.get("step_s_p95") for r in mine]
            entry = {
                "runs": len(mine),
                "success": sum(bool(r["success"]) for r in mine),
                "collisions": sum(bool(r["collision"]) for r in mine),
                "step_ms_median": _stat([1e3 * v for v in steps if v is not None], np.median),
                "step_ms_p95": _stat([1e3 * v for v in p95 if v is not None], np.median),
            }
            totals: dict[str, float] = {}
            for r in mine:
                for key, value in r.get("provider", {}).items():
                    totals[key] = totals.get(key, 0) + value
            entry.update(totals)
            out.setdefault(case, {})[name] = entry
    return out


def summarise_stowing(records: list[dict], solvable: set[tuple[str, str]]) -> dict:
    """Per stowing arm case (`<carried>_stow`) and row: `runs`; `needs_stow`, the problems
    whose carried pose has no path (not solvable) while the folded one has; `reached` of
    those (a success: goal reached, no touch); `reached_all` over all its runs;
    `collisions` over all runs; `reconfigured_unneeded`, runs that reconfigured where the
    carried pose is solvable; and the reconfigurations' count and duration (median over the
    runs that made any)."""
    out: dict[str, dict] = {}
    for case in dict.fromkeys(r["arm_case"] for r in records):
        carried = case.removesuffix("_stow")
        for name in dict.fromkeys(r["planner"] for r in records if r["arm_case"] == case):
            mine = [r for r in records if r["arm_case"] == case and r["planner"] == name]
            needs = [
                r
                for r in mine
                if (r["problem"], carried) not in solvable and (r["problem"], "folded") in solvable
            ]
            made = [r for r in mine if r.get("reconfigurations")]
            out.setdefault(case, {})[name] = {
                "runs": len(mine),
                "needs_stow": len(needs),
                "reached": sum(bool(r["success"]) for r in needs),
                "reached_all": sum(bool(r["success"]) for r in mine),
                "collisions": sum(bool(r["collision"]) for r in mine),
                "reconfigured_unneeded": sum(
                    bool(r.get("reconfigurations"))
                    for r in mine
                    if (r["problem"], carried) in solvable
                ),
                "reconfigurations_median": _stat([r["reconfigurations"] for r in made], np.median),
                "reconfiguration_s_median": _stat(
                    [r.get("reconfiguration_s") for r in made], np.median
                ),
            }
    return out


def stowing_table(stowing: dict) -> str:
    """The stowing cases as a markdown table."""
    head = (
        "| arm case | planner | runs | carried has no path, folded has | of those reached | "
        "reached (all runs) | collisions | reconfigured where not needed | reconfigurations "
        "(median) | their duration (s, median) |\n|---|---|---|---|---|---|---|---|---|---|\n"
    )
    rows = []
    for case, rows_of in stowing.items():
        for name, e in rows_of.items():
            count, dur = e["reconfigurations_median"], e["reconfiguration_s_median"]
            rows.append(
                f"| {case} | {name} | {e['runs']} | {e['needs_stow']} | {e['reached']} | "
                f"{e['reached_all']} | {e['collisions']} | {e['reconfigured_unneeded']} | "
                f"{'-' if count is None else f'{count:.0f}'} | "
                f"{'-' if dur is None else f'{dur:.1f}'} |"
            )
    return head + "\n".join(rows) + "\n"


def markdown_table(summary: dict) -> str:
    """Planner x metric, each as mean / median over solved problems."""
    head = (
        "| planner | holonomic | success | success (solvable) | collisions | global time (s) "
        "median / p95 | time (s) | length (m) | smoothness | AOL | safety (m) | cusps | "
        "turns in place |\n"
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|\n"
    )
    rows = []
    for name, e in summary["planners"].items():

        def pair(metric, fmt, e=e):
            mean, median = e[f"{metric}_mean"], e[f"{metric}_median"]
            return "-" if mean is None else f"{mean:{fmt}} / {median:{fmt}}"

        solvable = e.get("success_rate_solvable")
        solvable = "-" if solvable is None else f"{solvable:.2f}"
        g_med, g_p95 = e.get("global_time_s_median"), e.get("global_time_s_p95")
        global_time = "-" if g_med is None else f"{g_med:.3f} / {g_p95:.3f}"
        rows.append(
            f"| {name} | {'yes' if e.get('holonomic') else 'no'} | {e['success_rate']:.2f} | "
            f"{solvable} | {e['collisions']} | {global_time} | {pair('time_s', '.3f')} | "
            f"{pair('length_m', '.2f')} | {pair('smoothness', '.3f')} | {pair('aol', '.3f')} | "
            f"{pair('safety_m', '.3f')} | {pair('cusps', '.1f')} | "
            f"{pair('turns_in_place', '.1f')} |"
        )
    return head + "\n".join(rows) + "\n"


def arm_case_table(cases: dict) -> str:
    """Markdown table of `summarise_arm_cases`: success, touches, step times and the
    provider's work per arm case and row."""
    lines = [
        "| arm case | planner | success | collisions | step ms median / p95 | "
        "tables built (s) | NPField start-up (s) |",
        "|---|---|---|---|---|---|---|",
    ]

    def ms(value):
        return "-" if value is None else f"{value:.1f}"

    for case, rows in cases.items():
        for name, e in rows.items():
            tables = (
                f"{e['tables_built']} ({e['table_build_s']:.1f})" if "tables_built" in e else "-"
            )
            startup = f"{e['prepare_s']:.2f}" if "prepare_s" in e else "-"
            lines.append(
                f"| {case} | {name} | {e['success']} / {e['runs']} | {e['collisions']} | "
                f"{ms(e['step_ms_median'])} / {ms(e['step_ms_p95'])} | {tables} | {startup} |"
            )
    return "\n".join(lines) + "\n"


def write_report(summary: dict, records: list[dict], problems: list[Scenario], folder) -> dict:
    """`table.md`, `summary.json`-ready dict, and plots (paths on the first problems, safety
    distribution) in `folder`; returns the files written."""
    from npfield_wb.viz.figures import plot_planner_paths, plot_safety_distribution

    folder = Path(folder)
    table = markdown_table(summary)
    if summary.get("stowing"):
        table += "\nStowing allowed (the SE(2) rows only):\n\n" + stowing_table(summary["stowing"])
    if summary.get("arm_cases"):
        table += "\nPer arm case:\n\n" + arm_case_table(summary["arm_cases"])
    (folder / "table.md").write_text(table)
    files = {"table": str(folder / "table.md")}
    by_name = {p.name: p for p in problems}
    shown = list(dict.fromkeys(r["problem"] for r in records))[:3]
    for k, name in enumerate(shown):
        case = next(r["arm_case"] for r in records if r["problem"] == name)
        paths = {
            r["planner"]: r.get("path", [])
            for r in records
            if r["problem"] == name and r["arm_case"] == case
        }
        p = by_name[name]
        files[f"paths_{k}"] = str(
            plot_planner_paths(
                p.grid, paths, p.start, p.goal, folder / f"paths_{k}.png", f"{name}, {case} arm"
            )
        )
    safety = {}
    for r in records:
        if r.get("safety_m") is not None:
            safety.setdefault(r["planner"], []).append(r["safety_m"])
    files["safety"] = str(plot_safety_distribution(safety, folder / "safety.png"))
    return files
