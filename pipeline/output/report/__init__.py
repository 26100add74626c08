"""Figures and report.md from a study's result folder.

A study folder ``results/<study>/`` holds ``summary.parquet`` (one row per
scenario), ``trains.parquet`` (one row per scenario, train and time step),
``substations.parquet`` and ``sections.parquet`` (one row per scenario, train
and section of its route). Every ``plot_*`` function takes one of those tables,
returns its ``Figure`` and, given ``path``, also saves it as a PNG.

Figures are built from ``matplotlib.figure.Figure`` rather than pyplot, so no
figure is registered globally: nothing leaks between calls and nothing has to
be closed.

The package's modules, by what they hold:

- ``shared``: unit factors and tolerances, the swept parameters and their
  labels, ``save_figure``, ``best_scenario``, markdown tables;
- ``run_curves``: ``plot_run_curves`` and which steps of a train's voltage
  the figures draw (``drawn_voltage``);
- ``methods``: where the method is swept, ``method_gap_table``,
  ``plot_control_difference``, ``plot_paper_figure`` (Figure 3) and
  ``plot_stopping_rule`` (Algorithm III's step (g));
- ``sweeps``: ``plot_energy_against`` a swept parameter;
- ``breakdown``: ``energy_flows`` and ``plot_energy_breakdown`` (sources
  against sinks), ``plot_regeneration``;
- ``whole_line``: the best scenario's train graph, substation power, energy
  by train and section, and the report's section on them;
- ``storage``: the wayside storages' SOC and energy table;
- ``writer``: which figures a study gets (``write_figures``), the text of
  report.md (``report_text``) and ``write_report``;
- this module: every public name above, reached as ``report.<name>``.
"""
import matplotlib

matplotlib.use("Agg")  # before any figure module is imported

from pipeline.output import findings, io, tables  # noqa: E402, F401  (report.tables and the like, as before)
from pipeline.output.report.breakdown import (  # noqa: E402
    BALANCE_TOLERANCE_MJ,
    MAX_TOTAL_LABELS,
    REGENERATION_COLOR,
    REGENERATION_TERMS,
    SINK_COLORS,
    SOURCE_COLORS,
    SQUEEZED_LABEL,
    balance_lines,
    energy_flows,
    flow_mismatch_MJ,
    plot_energy_breakdown,
    plot_regeneration,
    plot_scenario_bars,
    regeneration_terms,
)
from pipeline.output.report.methods import (  # noqa: E402
    best_run,
    method_gap_table,
    method_groups,
    plot_control_difference,
    plot_paper_figure,
    plot_stopping_rule,
    squeezing_band_V,
)
from pipeline.output.report.run_curves import (  # noqa: E402
    COAST_U,
    IDLE_POWER_W,
    RUN_CURVE_PANELS,
    drawn_voltage,
    idle_line,
    normalised_time,
    plot_run_curves,
    running_steps,
)
from pipeline.output.report.shared import (  # noqa: E402
    COLUMN_FORMATS,
    DPI,
    FLOAT_FORMAT,
    J_TO_MJ,
    LABEL_CHARACTERS,
    M_TO_KM,
    MAX_TICK_LABELS,
    MPS_TO_KMH,
    S_TO_MIN,
    TAU_TOLERANCE,
    TIME_TOLERANCE_S,
    W_TO_MW,
    best_scenario,
    describe_parameters,
    format_value,
    is_numeric_parameter,
    markdown_cell,
    markdown_table,
    parameter_columns,
    read_study_metadata,
    safe_name,
    save_figure,
    scenario_labels,
    time_step_s,
)
from pipeline.output.report.storage import (  # noqa: E402
    plot_storage_soc,
    storage_energy_table,
)
from pipeline.output.report.sweeps import (  # noqa: E402
    grouping_columns,
    plot_energy_against,
)
from pipeline.output.report.whole_line import (  # noqa: E402
    POWER_CMAP,
    TRAIN_ENERGY_COLUMNS,
    WholeLine,
    moved_sections,
    plot_energy_by_train_and_section,
    plot_substation_power,
    plot_train_graph,
    power_norm,
    running_rows,
    stacked_energy_bars,
    substation_energy_table,
    timetable_table,
    train_energy_table,
    whole_line_lines,
    whole_line_rows,
    whole_line_scenario,
    write_whole_line_figures,
)
from pipeline.output.report.writer import (  # noqa: E402
    SUMMARY_COLUMNS,
    best_scenario_line,
    failure_lines,
    reference_lines,
    report_text,
    select_run_curve_scenarios,
    status_counts_line,
    summary_table,
    write_figures,
    write_report,
)

__all__ = [
    "DPI",
    "MPS_TO_KMH",
    "W_TO_MW",
    "J_TO_MJ",
    "S_TO_MIN",
    "M_TO_KM",
    "TIME_TOLERANCE_S",
    "TAU_TOLERANCE",
    "MAX_TICK_LABELS",
    "COLUMN_FORMATS",
    "FLOAT_FORMAT",
    "read_study_metadata",
    "parameter_columns",
    "is_numeric_parameter",
    "LABEL_CHARACTERS",
    "format_value",
    "scenario_labels",
    "describe_parameters",
    "safe_name",
    "save_figure",
    "markdown_cell",
    "markdown_table",
    "best_scenario",
    "time_step_s",
    "IDLE_POWER_W",
    "COAST_U",
    "normalised_time",
    "running_steps",
    "idle_line",
    "drawn_voltage",
    "RUN_CURVE_PANELS",
    "plot_run_curves",
    "method_groups",
    "best_run",
    "method_gap_table",
    "plot_control_difference",
    "plot_stopping_rule",
    "squeezing_band_V",
    "plot_paper_figure",
    "grouping_columns",
    "plot_energy_against",
    "BALANCE_TOLERANCE_MJ",
    "MAX_TOTAL_LABELS",
    "REGENERATION_COLOR",
    "SOURCE_COLORS",
    "SINK_COLORS",
    "SQUEEZED_LABEL",
    "REGENERATION_TERMS",
    "energy_flows",
    "flow_mismatch_MJ",
    "regeneration_terms",
    "plot_scenario_bars",
    "plot_energy_breakdown",
    "plot_regeneration",
    "balance_lines",
    "POWER_CMAP",
    "TRAIN_ENERGY_COLUMNS",
    "running_rows",
    "power_norm",
    "plot_train_graph",
    "plot_substation_power",
    "stacked_energy_bars",
    "plot_energy_by_train_and_section",
    "WholeLine",
    "whole_line_scenario",
    "whole_line_rows",
    "train_energy_table",
    "timetable_table",
    "moved_sections",
    "substation_energy_table",
    "write_whole_line_figures",
    "whole_line_lines",
    "plot_storage_soc",
    "storage_energy_table",
    "SUMMARY_COLUMNS",
    "select_run_curve_scenarios",
    "summary_table",
    "best_scenario_line",
    "status_counts_line",
    "failure_lines",
    "write_figures",
    "reference_lines",
    "report_text",
    "write_report",
]
