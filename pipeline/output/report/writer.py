"""report.md: which figures a study gets, and the text around them."""
from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from pipeline.output import findings, io, tables
from pipeline.output.report.breakdown import balance_lines, plot_energy_breakdown, plot_regeneration
from pipeline.output.report.methods import (
    method_gap_table,
    plot_control_difference,
    plot_paper_figure,
    plot_stopping_rule,
)
from pipeline.output.report.run_curves import plot_run_curves
from pipeline.output.report.shared import (
    best_scenario,
    describe_parameters,
    is_numeric_parameter,
    markdown_cell,
    markdown_table,
    parameter_columns,
    read_study_metadata,
    safe_name,
)
from pipeline.output.report.storage import plot_storage_soc, storage_energy_table
from pipeline.output.report.sweeps import plot_energy_against
from pipeline.output.report.whole_line import WholeLine, whole_line_lines, whole_line_rows, write_whole_line_figures

SUMMARY_COLUMNS = (
    "status", "method", "energy_MJ", "baseline_energy_MJ", "iterations",
    "terminal_position_error_m", "terminal_speed_error_mps", "wall_s",
)


def select_run_curve_scenarios(summary: pd.DataFrame, available: set[str],
                               max_count: int | None) -> list[str]:
    """Scenario ids to draw run curves for.

    All scenarios with trajectories when ``max_count`` is None or large
    enough; otherwise the lowest- and highest-energy ones and evenly spaced
    ones between, in order of energy, then failed ones if room is left.
    """
    rows = summary[summary["scenario_id"].isin(available)]
    if max_count is None or max_count >= len(rows):
        return list(rows["scenario_id"])
    if max_count <= 0:
        return []
    finite = np.isfinite(rows["energy_MJ"].to_numpy(dtype=float))
    ranked = list(rows[finite].sort_values("energy_MJ", kind="stable")["scenario_id"])
    if max_count >= len(ranked):
        return ranked + list(rows[~finite]["scenario_id"])[: max_count - len(ranked)]
    # Spacing (n-1)/(k-1) >= 1, so rounded positions are distinct and include both ends.
    picks = np.rint(np.linspace(0, len(ranked) - 1, max_count)).astype(int)
    return [ranked[i] for i in picks]


def summary_table(summary: pd.DataFrame, parameters: Sequence[str],
                  substations: pd.DataFrame) -> pd.DataFrame:
    """The report's per-scenario table: id, parameters, outcome and costs."""
    columns = ["scenario_id", *parameters, *(c for c in SUMMARY_COLUMNS if c in summary and c not in parameters)]
    table = summary[columns].copy()
    lowest = substations.groupby("scenario_id")["voltage_V"].min()
    table["min_substation_voltage_V"] = table["scenario_id"].map(lowest).astype(float)
    return table


def best_scenario_line(summary: pd.DataFrame, parameters: Sequence[str]) -> str:
    """The report's sentence naming the lowest-energy converged scenario."""
    best = best_scenario(summary)
    if best is None:
        return "No scenario converged, so none is named as the lowest-energy one."
    described = describe_parameters(best, parameters)
    line = f"Lowest-energy converged scenario: `{best['scenario_id']}`"
    line += f" ({described})" if described else ""
    line += f", {best['energy_MJ']:.3f} MJ"
    baseline = best.get("baseline_energy_MJ", float("nan"))
    if np.isfinite(baseline) and baseline > 0:
        saving = 100.0 * (1.0 - best["energy_MJ"] / baseline)
        line += f" (baseline {baseline:.3f} MJ, {saving:.1f} % less)"
    return line + "."


def status_counts_line(summary: pd.DataFrame) -> str:
    """'3 scenarios: 2 converged, 1 error.' (counts by status)"""
    counts = summary["status"].value_counts(sort=False)
    parts = ", ".join(f"{n} {status}" for status, n in counts.items())
    noun = "scenario" if len(summary) == 1 else "scenarios"
    return f"{len(summary)} {noun}: {parts}."


def failure_lines(summary: pd.DataFrame) -> list[str]:
    """One bullet per scenario that did not converge, with its message."""
    failed = summary[summary["status"] != "converged"]
    return [f"- `{row['scenario_id']}` ({row['status']}): "
            f"{markdown_cell(row.get('message', ''), 'message') or '(no message)'}"
            for _, row in failed.iterrows()]


def write_figures(study_dir: Path, summary: pd.DataFrame, trains: pd.DataFrame,
                  parameters: Sequence[str], max_run_curve_figures: int | None,
                  line: WholeLine | None = None, resolved: dict | None = None,
                  storages: pd.DataFrame | None = None,
                  iterations: pd.DataFrame | None = None) -> dict[str, list[Path]]:
    """Every figure of a study under ``study_dir/figures``, grouped for the
    report; the whole-line ones where ``line`` is given, the storages' SOC
    where ``storages`` has rows, Algorithm III's stopping rule where
    ``iterations`` has rows."""
    figures_dir = study_dir / "figures"
    written: dict[str, list[Path]] = {"energy": [], "breakdown": [], "methods": [], "whole_line": [],
                                      "run_curves": [], "storage": [], "algorithm3": []}
    if iterations is not None and not iterations.empty:
        path = figures_dir / "algorithm3_stopping_rule.png"
        plot_stopping_rule(iterations, summary, parameters, path=path)
        written["algorithm3"].append(path)
    if storages is not None and not storages.empty:
        path = figures_dir / "storage_soc.png"
        plot_storage_soc(storages, summary, parameters, path=path)
        written["storage"].append(path)
    for parameter in parameters:
        if is_numeric_parameter(summary[parameter]):
            path = figures_dir / f"energy_vs_{safe_name(parameter)}.png"
            plot_energy_against(summary, parameter, parameters=parameters, path=path)
            written["energy"].append(path)
    path = figures_dir / "energy_breakdown.png"
    plot_energy_breakdown(summary, parameters=parameters, path=path)
    written["breakdown"].append(path)
    path = figures_dir / "regeneration.png"
    plot_regeneration(summary, parameters=parameters, path=path)
    written["breakdown"].append(path)
    path = figures_dir / "control_difference.png"
    if plot_control_difference(summary, trains, parameters, path=path) is not None:
        written["methods"] = [path]
        path = figures_dir / "paper_figure_3.png"
        plot_paper_figure(summary, trains, parameters, resolved, path=path)
        written["methods"].insert(0, path)
    if line is not None:
        described = describe_parameters(line.scenario, parameters)
        title = f"{line.scenario['scenario_id']}" + (f": {described}" if described else "")
        written["whole_line"] = write_whole_line_figures(figures_dir, line, title)
    by_scenario = dict(tuple(trains.groupby("scenario_id", sort=False)))
    chosen = select_run_curve_scenarios(summary, set(by_scenario), max_run_curve_figures)
    rows = summary.set_index("scenario_id")
    for scenario_id in chosen:
        described = describe_parameters(rows.loc[scenario_id], parameters)
        path = figures_dir / f"run_curves_{safe_name(str(scenario_id))}.png"
        plot_run_curves(by_scenario[scenario_id], path=path,
                        title=f"{scenario_id}" + (f": {described}" if described else ""))
        written["run_curves"].append(path)
    return written


def reference_lines(metadata: dict, summary: pd.DataFrame, trains: pd.DataFrame) -> list[str]:
    """Sections setting the results beside a study's published reference."""
    reference = metadata.get("reference")
    if not reference:
        return []
    table = findings.reference_table(summary, reference)
    return ["## Against the reference", "", f"Reference: {reference['source']}.", "",
            markdown_table(table), "",
            "## The reference's findings, measured", "",
            *findings.findings_lines(summary, trains, reference, metadata.get("resolved", {})), ""]


def report_text(study: str, summary: pd.DataFrame, parameters: Sequence[str],
                substations: pd.DataFrame, figures: dict[str, list[Path]], study_dir: Path,
                extra: Sequence[str] = (), line: WholeLine | None = None,
                storages: pd.DataFrame | None = None) -> str:
    """The whole of report.md; ``extra`` lines go after the summary table,
    the storages' section (where ``storages`` has rows) after the energy
    breakdown, the whole-line section (where ``line`` is given) before the
    run curves."""
    def embed(path: Path) -> str:
        return f"![{path.stem}]({path.relative_to(study_dir).as_posix()})"

    def figure_section(key: str, heading: str) -> list[str]:
        return [heading, "", *(embed(p) + "\n" for p in figures.get(key, []))] if figures.get(key) else []

    lines = [f"# runcurve study report: {study}", "",
             f"Study: **{study}**", "",
             status_counts_line(summary), "",
             best_scenario_line(summary, parameters), "",
             "## Scenarios", "",
             markdown_table(summary_table(summary, parameters, substations)), "", *extra]
    failures = failure_lines(summary)
    if failures:
        lines += ["## Scenarios that did not converge", "", *failures, ""]
    gaps = method_gap_table(summary, parameters)
    if len(gaps):
        lines += ["## Methods against the best converged run of each case", "", markdown_table(gaps), ""]
        lines += [embed(p) + "\n" for p in figures.get("methods", [])]
    lines += figure_section("algorithm3", "## Algorithm III's stopping rule (g)")
    lines += figure_section("energy", "## Energy against the swept parameters")
    if figures.get("breakdown"):
        lines += ["## Energy breakdown", "", *balance_lines(summary), "",
                  *(embed(p) + "\n" for p in figures["breakdown"])]
    if storages is not None and not storages.empty:
        lines += ["## Wayside storages", "",
                  "Energy each storage took in from the line and gave out to it [MJ], and its state of charge:",
                  "", markdown_table(storage_energy_table(storages, summary, parameters)), "",
                  *(embed(p) + "\n" for p in figures.get("storage", []))]
    if line is not None:
        lines += whole_line_lines(line, parameters, [embed(p) for p in figures.get("whole_line", [])])
    lines += figure_section("run_curves", "## Run curves")
    return "\n".join(lines).rstrip("\n") + "\n"


def write_report(study_dir: str | Path, *, max_run_curve_figures: int | None = None) -> Path:
    """Figures under ``study_dir/figures`` and ``study_dir/report.md`` for one study.

    Parameters
    ----------
    study_dir : str or Path
        A study's result folder holding ``summary.parquet``,
        ``trains.parquet`` and ``substations.parquet``; with
        ``sections.parquet``, the report also has a whole-line section for
        the best scenario (:func:`whole_line_rows`).
    max_run_curve_figures : int, optional
        Draw run curves for at most this many scenarios: the lowest- and
        highest-energy ones and evenly spaced ones between. All by default.

    Returns
    -------
    Path
        The path of ``report.md``.
    """
    study_dir = Path(study_dir)
    metadata = read_study_metadata(study_dir / tables.SUMMARY.file)
    summary = pd.read_parquet(study_dir / tables.SUMMARY.file)
    # A study whose every scenario failed or was infeasible has no run tables.
    trains = tables.TRAINS.read(study_dir)
    substations = tables.SUBSTATIONS.read(study_dir)
    storages = tables.STORAGES.read(study_dir)
    line = whole_line_rows(summary, trains, substations, tables.SECTIONS.read(study_dir))
    parameters = parameter_columns(summary, metadata.get("parameters"))
    study = str(metadata.get("study") or study_dir.name)
    figures = write_figures(study_dir, summary, trains, parameters, max_run_curve_figures, line,
                            metadata.get("resolved", {}), storages, tables.ITERATIONS.read(study_dir))
    report_path = study_dir / "report.md"
    io.write_text(report_path, report_text(study, summary, parameters, substations, figures,
                                               study_dir, reference_lines(metadata, summary, trains), line,
                                               storages))
    return report_path
