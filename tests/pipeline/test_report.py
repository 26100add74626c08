"""report.py on small synthetic study folders (figures, report.md, failed rows) and on real smoke runs."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure

from pipeline import cli
from pipeline.output import report

PARAMETER = "trains[1].departure_s"
RUN_TIME_S = 100.0
TRAINS = {"A": 0.0}  # train B departs at the swept time
STUDIES = Path(__file__).resolve().parents[2] / "studies"


def summary_row(scenario_id: str, departure_s: float, energy_MJ: float, status: str = "converged") -> dict:
    """One summary row; energy terms scale with energy_MJ, NaN for an 'error' row."""
    scale = np.nan if status == "error" else energy_MJ
    return {
        "scenario_id": scenario_id, PARAMETER: departure_s, "status": status,
        "message": "" if status == "converged" else f"{status}: line search | stalled",
        "method": "lbfgsb", "energy_MJ": scale, "baseline_energy_MJ": 1.2 * scale,
        "substation_loss_MJ": 0.05 * scale, "line_loss_MJ": 0.08 * scale,
        "traction_energy_MJ": 0.9 * scale, "aux_energy_MJ": 0.02 * scale,
        "regen_delivered_MJ": 0.1 * scale, "regen_squeezed_MJ": 0.03 * scale,
        "mechanical_brake_MJ": 0.04 * scale, "traction_work_MJ": 0.8 * scale,
        "brake_work_MJ": 0.2 * scale, "resistance_work_MJ": 0.1 * scale,
        "grade_work_MJ": 0.0, "kinetic_energy_change_MJ": 0.0,
        "iterations": 12, "function_evaluations": 30, "gradient_evaluations": 30,
        "stop_reason": "gradient", "terminal_position_error_m": 0.012,
        "terminal_speed_error_mps": 3.4e-4, "max_voltage_change_V": 0.5,
        "flagged_steps": 0, "wall_s": 1.234,
    }


def trains_rows(scenario_id: str, departure_s: float, n_steps: int = 40) -> pd.DataFrame:
    """Two trains on a common time grid that runs past both arrivals."""
    t_s = np.linspace(0.0, departure_s + RUN_TIME_S + 20.0, n_steps)
    frames = []
    for name, departs_s in {**TRAINS, "B": departure_s}.items():
        tau = np.clip((t_s - departs_s) / RUN_TIME_S, 0.0, 1.0)
        v_mps = 20.0 * np.sin(np.pi * tau)
        frames.append(pd.DataFrame({
            # B stops half way: its second half is its section 1.
            "scenario_id": scenario_id, "train": name, "section": ((tau >= 0.5) & (name == "B")).astype(int),
            "time_s": t_s, "position_m": 2000.0 * tau,
            "distance_m": 2000.0 * tau, "speed_mps": v_mps, "u": np.cos(np.pi * tau),
            "voltage_V": 1500.0 - 100.0 * np.cos(np.pi * tau),
            "current_A": 2000.0 * np.cos(np.pi * tau), "power_W": 3e6 * np.cos(np.pi * tau),
            "tractive_force_N": 1e5 * np.clip(np.cos(np.pi * tau), 0, None),
            "electric_brake_force_N": 1e5 * np.clip(-np.cos(np.pi * tau), 0, None),
            "mechanical_brake_force_N": 0.0, "run_time_s": RUN_TIME_S, "departure_s": departs_s,
        }))
    return pd.concat(frames, ignore_index=True)


DT_S = 5.0  # the substations' time step
EMF_V = 1600.0


def substations_rows(scenario_id: str, scale: float = 1.0, n_steps: int = 40) -> pd.DataFrame:
    """Substation k draws (1 + k) * scale * 1000 A, 3000 A at step 10, from a 1600 V source:
    at scale 1, 336 MJ (4.8 MW peak) and 672 MJ (9.6 MW peak) over 40 steps of 5 s."""
    t_s = DT_S * np.arange(n_steps)
    current_A = np.where(np.arange(n_steps) == 10, 3000.0, 1000.0)
    return pd.concat([pd.DataFrame({"scenario_id": scenario_id, "substation": k, "time_s": t_s,
                                    "position_m": 2000.0 * k, "voltage_V": 1600.0 - 10.0 * k,
                                    "current_A": (1 + k) * scale * current_A,
                                    "power_W": EMF_V * (1 + k) * scale * current_A}) for k in (0, 1)],
                     ignore_index=True)


# Per train and section at scale 1: traction, aux, regen delivered, regen squeezed [MJ].
SECTION_ENERGIES = {("A", 0): (10.0, 0.5, 2.0, 0.25), ("B", 0): (6.0, 0.25, 1.0, 0.5),
                    ("B", 1): (5.0, 0.25, 1.5, 0.125)}


def sections_rows(scenario_id: str, scale: float = 1.0) -> pd.DataFrame:
    return pd.DataFrame([{"scenario_id": scenario_id, "train": train, "section": section,
                          "origin_m": 1000.0 * section, "destination_m": 1000.0 * (section + 1),
                          "departure_s": 0.0, "run_time_s": RUN_TIME_S, "traction_energy_MJ": scale * traction,
                          "aux_energy_MJ": scale * aux, "regen_delivered_MJ": scale * delivered,
                          "regen_squeezed_MJ": scale * squeezed, "mechanical_brake_MJ": 0.0}
                         for (train, section), (traction, aux, delivered, squeezed) in SECTION_ENERGIES.items()])


# Lowest energy is 'notconv', which did not converge, so 'best' must be named instead.
SCENARIOS = [("best", 30.0, 50.0, "converged"), ("worse", 60.0, 55.0, "converged"),
             ("notconv", 90.0, 40.0, "stalled"), ("failed", 120.0, np.nan, "error")]


def scale(scenario: tuple) -> float:
    """A scenario's substation and section energies relative to 'best' (1)."""
    return scenario[2] / 50.0


def tables() -> tuple[pd.DataFrame, pd.DataFrame, pd.DataFrame]:
    summary = pd.DataFrame([summary_row(*s) for s in SCENARIOS])
    ran = [s for s in SCENARIOS if s[3] != "error"]  # a failed run leaves no trajectory
    trains = pd.concat([trains_rows(s[0], s[1]) for s in ran], ignore_index=True)
    substations = pd.concat([substations_rows(s[0], scale(s)) for s in ran], ignore_index=True)
    return summary, trains, substations


def sections_table() -> pd.DataFrame:
    return pd.concat([sections_rows(s[0], scale(s)) for s in SCENARIOS if s[3] != "error"], ignore_index=True)


def write_study(study_dir, *, metadata: dict | None = None, sections: bool = True):
    """Write the tables (sections.parquet unless ``sections`` is False); with
    ``metadata``, attach it to the summary under b'runcurve'."""
    study_dir.mkdir(parents=True, exist_ok=True)
    summary, trains, substations = tables()
    if metadata is None:
        summary.to_parquet(study_dir / "summary.parquet")
    else:
        table = pa.Table.from_pandas(summary)
        table = table.replace_schema_metadata(
            {**(table.schema.metadata or {}), b"runcurve": json.dumps(metadata).encode()})
        pq.write_table(table, study_dir / "summary.parquet")
    trains.to_parquet(study_dir / "trains.parquet")
    substations.to_parquet(study_dir / "substations.parquet")
    if sections:
        sections_table().to_parquet(study_dir / "sections.parquet")
    return study_dir


def section_lines(text: str, heading: str) -> list[str]:
    """The lines of report.md under ``heading``, up to the next '## ' heading."""
    lines = text.splitlines()
    start = lines.index(heading) + 1
    end = next((i for i in range(start, len(lines)) if lines[i].startswith("## ")), len(lines))
    return lines[start:end]


def assert_png(path):
    assert path.is_file(), path
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", path


def test_write_report_names_the_best_converged_scenario_and_writes_figures(tmp_path):
    study_dir = write_study(tmp_path / "departures",
                            metadata={"study": "departure sweep", "parameters": [PARAMETER]})
    path = report.write_report(study_dir)

    assert path == study_dir / "report.md"
    text = path.read_text(encoding="utf-8")
    assert "departure sweep" in text
    (best_line,) = [line for line in text.splitlines() if line.startswith("Lowest-energy")]
    assert "`best`" in best_line and f"{PARAMETER}=30" in best_line and "50.000 MJ" in best_line
    figures = study_dir / "figures"
    for name in ["best", "worse", "notconv"]:
        assert_png(figures / f"run_curves_{name}.png")
        assert f"](figures/run_curves_{name}.png)" in text
    assert not (figures / "run_curves_failed.png").exists()
    assert_png(figures / "energy_vs_trains_1_departure_s.png")
    assert_png(figures / "energy_breakdown.png")
    assert [p.name for p in study_dir.iterdir() if p.name.endswith(".tmp")] == []


def test_report_lists_the_error_row_and_its_table_is_well_formed(tmp_path):
    text = report.write_report(write_study(tmp_path / "study")).read_text(encoding="utf-8")

    assert "# runcurve study report: study" in text  # name from the folder without metadata
    assert "`failed` (error)" in text
    rows = [line for line in section_lines(text, "## Scenarios") if line.startswith("| ")]
    assert len(rows) == 2 + len(SCENARIOS)  # header, rule, one per scenario
    # '|' in a message is escaped, so every row has the header's cell count.
    assert {line.replace("\\|", "").count("|") for line in rows} == {rows[0].count("|")}
    (failed_row,) = [line for line in rows if line.startswith("| failed |")]
    assert "nan" not in failed_row.lower()


def test_parameters_fall_back_to_dotted_column_names(tmp_path):
    summary, _, _ = tables()
    assert report.parameter_columns(summary) == [PARAMETER]
    assert report.parameter_columns(summary, ["method"]) == ["method"]


def test_max_run_curve_figures_keeps_lowest_and_highest_energy(tmp_path):
    study_dir = write_study(tmp_path / "study")
    report.write_report(study_dir, max_run_curve_figures=2)

    drawn = sorted(p.name for p in (study_dir / "figures").glob("run_curves_*.png"))
    assert drawn == ["run_curves_notconv.png", "run_curves_worse.png"]


def test_select_run_curve_scenarios_spreads_over_energy():
    summary = pd.DataFrame({"scenario_id": list("abcdefg"),
                            "energy_MJ": [7.0, 1.0, 6.0, 2.0, 5.0, 3.0, np.nan]})
    available = set("abcdefg")
    assert report.select_run_curve_scenarios(summary, available, 3) == ["b", "f", "a"]
    assert report.select_run_curve_scenarios(summary, available, None) == list("abcdefg")
    assert report.select_run_curve_scenarios(summary, available, 0) == []


def test_plot_run_curves_has_four_panels_and_a_line_per_train_over_the_run(tmp_path):
    _, trains, _ = tables()
    one = trains[trains["scenario_id"] == "best"]
    path = tmp_path / "nested" / "run.png"
    figure = report.plot_run_curves(one, title="best", path=path)

    assert isinstance(figure, Figure)
    assert len(figure.axes) == 4
    for ax in figure.axes:
        assert [line.get_label() for line in ax.get_lines() if not line.get_label().startswith("_")] \
            == ["A", "B"]
        tau = np.concatenate([line.get_xdata() for line in ax.get_lines()[:2]])
        assert tau.min() >= 0.0 and tau.max() <= 1.0
    assert_png(path)


def test_plot_run_curves_rejects_several_scenarios():
    _, trains, _ = tables()
    with pytest.raises(ValueError, match="one scenario's rows.*'best'"):
        report.plot_run_curves(trains)


def test_plot_energy_against_draws_a_line_per_other_swept_value():
    summary, _, _ = tables()
    both = pd.concat([summary, summary.assign(**{"optimizer.method": "cg"})], ignore_index=True)
    both["optimizer.method"] = both["optimizer.method"].fillna("lbfgsb")
    figure = report.plot_energy_against(both, PARAMETER)

    assert isinstance(figure, Figure)
    (ax,) = figure.axes
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert labels[:2] == ["optimizer.method=cg", "optimizer.method=lbfgsb"]
    # Per group: energy, baseline, filled and hollow markers; the error row is left out.
    assert len(ax.get_lines()) == 2 * 4
    hollow = [line for line in ax.get_lines() if line.get_markerfacecolor() == "none"]
    assert [len(line.get_xdata()) for line in hollow] == [1, 1]


def sides(ax) -> tuple[list, list]:
    """The energy breakdown's bar containers: the sources' (left of each
    scenario's tick) and the sinks' (right), less the squeezed hatch over the
    mechanical brake, which is part of it."""
    bars = [c for c in ax.containers if c.get_label() != report.SQUEEZED_LABEL]
    left = [c for c in bars if c[0].get_x() + c[0].get_width() / 2 < 0.0]
    return left, [c for c in bars if c not in left]


def side_totals(containers) -> np.ndarray:
    """Each scenario's stack height: the sum of its segments [MJ]."""
    return np.sum([[bar.get_height() for bar in bars] for bars in containers], axis=0)


def test_plot_energy_breakdown_pairs_sources_with_sinks_and_prints_a_mismatch(tmp_path):
    summary, _, _ = tables()
    figure = report.plot_energy_breakdown(summary, path=tmp_path / "breakdown.png")

    (ax,) = figure.axes
    left, right = sides(ax)
    assert [c.get_label() for c in left] == ["regeneration delivered to the line"]  # no drawn_MJ column
    assert {c.get_label() for c in right} <= set(report.SINK_COLORS)
    assert all(len(bars) == len(SCENARIOS) for bars in ax.containers)
    labels = [t.get_text() for t in ax.get_xticklabels()]
    assert labels == ["30", "60", "90 [stalled]", "120 [error]"]
    # The synthetic terms do not balance: sources 0.1 s, sinks 0.55 s (s = energy_MJ).
    energy = summary["energy_MJ"].to_numpy()
    np.testing.assert_allclose(side_totals(left), np.nan_to_num(0.1 * energy))
    np.testing.assert_allclose(side_totals(right), np.nan_to_num(0.55 * energy))
    np.testing.assert_allclose(report.flow_mismatch_MJ(summary), np.nan_to_num(-0.45 * energy))
    printed = [text.get_text() for text in ax.texts]
    assert printed[0] == "28\nΔ = -22.5" and len(printed) == 3  # not on the failed row's empty bars
    assert ax.get_ylim()[1] > max(side_totals(right))
    assert_png(tmp_path / "breakdown.png")


def test_plot_energy_breakdown_thins_labels_for_many_scenarios(tmp_path):
    summary, _, _ = tables()
    many = pd.concat([summary] * 40, ignore_index=True)  # 160 scenarios
    # Saving draws the figure, so a layout that cannot fit would warn (an error here).
    (ax,) = report.plot_energy_breakdown(many, path=tmp_path / "many.png").axes
    assert 0 < len(ax.get_xticklabels()) <= report.MAX_TICK_LABELS
    assert_png(tmp_path / "many.png")


def best_rows() -> tuple[pd.DataFrame, pd.DataFrame, pd.DataFrame]:
    """Scenario 'best''s trains, substations and sections."""
    _, trains, substations = tables()
    sections = sections_table()
    return tuple(table[table["scenario_id"] == "best"] for table in (trains, substations, sections))


def test_plot_train_graph_has_a_line_collection_per_train_coloured_by_power(tmp_path):
    trains, substations, _ = best_rows()
    path = tmp_path / "graph.png"
    figure = report.plot_train_graph(trains, substations, title="best", path=path)

    assert isinstance(figure, Figure)
    ax, colorbar = figure.axes
    assert "MW" in colorbar.get_ylabel()
    collections = [c for c in ax.collections if isinstance(c, LineCollection)]
    assert [c.get_label() for c in collections] == ["A", "B"]
    for collection, departs_s in zip(collections, [0.0, 30.0]):
        t_s = trains.loc[trains["train"] == collection.get_label(), "time_s"]
        running = ((t_s >= departs_s) & (t_s <= departs_s + RUN_TIME_S)).sum()
        segments = collection.get_segments()
        assert len(segments) == running - 1  # from departure to arrival only
        assert min(s[:, 0].min() for s in segments) >= departs_s / 60.0  # minutes
        power_MW = collection.get_array()
        assert power_MW.max() <= 3.0 and power_MW[0] > 0 > power_MW[-1]
        first, last = collection.to_rgba(power_MW[[0, -1]])
        assert first[0] > first[2] and last[2] > last[0]  # motoring red, regenerating blue
    assert collections[0].norm.vcenter == 0.0 and collections[0].norm.halfrange == pytest.approx(3.0)
    assert sorted(line.get_ydata()[0] for line in ax.get_lines()) == [0.0, 2.0]  # substations [km]
    assert_png(path)

    (ax, _) = report.plot_train_graph(trains).axes
    assert len(ax.get_lines()) == 0 and len(ax.collections) == 2


def test_plot_substation_power_draws_a_line_per_substation(tmp_path):
    _, substations, _ = best_rows()
    figure = report.plot_substation_power(substations, path=tmp_path / "power.png")

    (ax,) = figure.axes
    assert [line.get_label() for line in ax.get_lines()] == ["0 at 0.00 km", "1 at 2.00 km"]
    assert [line.get_ydata().max() for line in ax.get_lines()] == pytest.approx([4.8, 9.6])  # MW
    assert ax.get_lines()[0].get_xdata().max() == pytest.approx(39 * DT_S / 60.0)  # min
    assert_png(tmp_path / "power.png")


def test_plot_energy_by_train_and_section_stacks_up_and_regen_down(tmp_path):
    _, _, sections = best_rows()
    figure = report.plot_energy_by_train_and_section(sections, path=tmp_path / "energy.png")

    by_train, by_section = figure.axes
    for ax, labels, traction, aux, regen in [(by_train, ["A", "B"], [10.0, 11.0], [0.5, 0.5], [2.0, 2.5]),
                                             (by_section, ["0", "1"], [16.0, 5.0], [0.75, 0.25], [3.0, 1.5])]:
        assert [t.get_text() for t in ax.get_xticklabels()] == labels
        assert len(ax.containers) == 3
        up, auxiliary, down = ([bar.get_height() for bar in bars] for bars in ax.containers)
        assert up == pytest.approx(traction) and auxiliary == pytest.approx(aux)
        assert down == pytest.approx([-r for r in regen])
        assert [bar.get_y() for bar in ax.containers[1]] == pytest.approx(traction)  # stacked on traction
    assert_png(tmp_path / "energy.png")


WHOLE_LINE = "## Whole line (best scenario)"
WHOLE_LINE_FIGURES = ["whole_line_train_graph", "whole_line_substation_power",
                      "whole_line_energy_by_train_and_section"]


def test_write_report_adds_the_whole_line_of_the_best_converged_scenario(tmp_path):
    study_dir = write_study(tmp_path / "study", metadata={"study": "line", "parameters": [PARAMETER]})
    text = report.write_report(study_dir).read_text(encoding="utf-8")

    section = section_lines(text, WHOLE_LINE)
    assert section[1].startswith(f"Scenario `best` ({PARAMETER}=30), the lowest-energy converged one:")
    assert "2 trains, 3 sections, 2 substations" in section[1]
    for name in WHOLE_LINE_FIGURES:
        assert_png(study_dir / "figures" / f"{name}.png")
        assert f"![{name}](figures/{name}.png)" in section
    rows = [line for line in section if line.startswith("| ")]
    # 'best' has scale 1 (the lower-energy 'notconv' did not converge): sums by hand.
    assert rows[:4] == [
        "| train | sections | traction_energy_MJ | aux_energy_MJ | regen_delivered_MJ | regen_squeezed_MJ |",
        "| --- | --- | --- | --- | --- | --- |",
        "| A | 1 | 10.000 | 0.500 | 2.000 | 0.250 |",
        "| B | 2 | 11.000 | 0.500 | 2.500 | 0.625 |",
    ]
    # sum(power_W) * 5 s: 1600 V * (39 * 1000 A + 3000 A) * 5 s = 336 MJ, twice that for substation 1.
    assert rows[4:] == [
        "| substation | position_m | energy_drawn_MJ | peak_power_MW |",
        "| --- | --- | --- | --- |",
        "| 0 | 0.0 | 336.000 | 4.800 |",
        "| 1 | 2000.0 | 672.000 | 9.600 |",
    ]
    assert "Drawn in all: 1008.000 MJ (energy_MJ of the summary: 50.000 MJ)." in section
    # Before the run curves, after the breakdown.
    assert text.index("## Energy breakdown") < text.index(WHOLE_LINE) < text.index("## Run curves")


def test_a_timetable_the_search_moved_is_tabled_and_drawn_beside_the_given_one(tmp_path):
    """Train B's second section of the best scenario run 34 s later than
    timetabled: the whole-line section tables every section's timetabled
    and run departure, shift, arrival and dwell, and the train graph draws
    that section where the timetable had it, dotted. A study whose sections
    all run as timetabled gets neither."""
    study_dir = write_study(tmp_path / "study", metadata={"study": "line", "parameters": [PARAMETER]})
    sections = sections_table().assign(timetabled_departure_s=lambda t: t["departure_s"], dwell_s=0.0)
    moved = (sections["scenario_id"] == "best") & (sections["train"] == "B") & (sections["section"] == 1)
    sections.loc[moved, "departure_s"] += 34.0
    sections.to_parquet(study_dir / "sections.parquet")
    text = report.write_report(study_dir).read_text(encoding="utf-8")

    section = section_lines(text, WHOLE_LINE)
    assert any(line.startswith("The timetable as run: 1 train(s) depart or arrive at other times")
               for line in section)
    assert (f"| B | 1 | 1 | 2 | 0 | 34 | 34 | {RUN_TIME_S:g} | "
            f"{34 + RUN_TIME_S:g} | 0 |") in section
    best = sections[sections["scenario_id"] == "best"]
    figure = report.plot_train_graph(trains_rows("best", 30.0), sections=best)
    dotted = [line for line in figure.axes[0].lines if line.get_linestyle() == ":"]
    assert len(dotted) == 1
    np.testing.assert_allclose(dotted[0].get_xdata(), np.array([0.0, RUN_TIME_S]) * report.S_TO_MIN)
    np.testing.assert_allclose(dotted[0].get_ydata(), [1.0, 2.0])
    assert report.moved_sections(sections[sections["scenario_id"] == "worse"]).empty
    assert "The timetable as run" not in "\n".join(section_lines(
        report.write_report(write_study(tmp_path / "fixed")).read_text(encoding="utf-8"), WHOLE_LINE))


def test_a_running_time_the_search_moved_tables_both_sections_it_changed():
    """Train B's first section 10 s longer and its second departing 10 s
    later and 10 s shorter (a free split, the dwell and the journey's end
    kept): both are moved, the first by its arrival alone, and the dotted
    line of the first runs for its timetabled time."""
    sections = sections_table().assign(timetabled_departure_s=lambda t: t["departure_s"],
                                       timetabled_run_time_s=lambda t: t["run_time_s"], dwell_s=0.0)
    best = sections[sections["scenario_id"] == "best"].copy()
    first, second = [(best["train"] == "B") & (best["section"] == i) for i in (0, 1)]
    best.loc[first, "run_time_s"] += 10.0
    best.loc[second, "departure_s"] += 10.0
    best.loc[second, "run_time_s"] -= 10.0
    moved = report.moved_sections(best)
    assert list(zip(moved["train"], moved["section"])) == [("B", 0), ("B", 1)]
    table = report.timetable_table(moved)
    assert table["shift_s"].tolist() == [0.0, 10.0]
    assert (table["arrival_s"] - table["timetabled_arrival_s"]).tolist() == [10.0, 0.0]
    figure = report.plot_train_graph(trains_rows("best", 30.0), sections=best)
    dotted = [line for line in figure.axes[0].lines if line.get_linestyle() == ":"]
    start = float(best.loc[first, "departure_s"].iloc[0])
    np.testing.assert_allclose(dotted[0].get_xdata(), np.array([start, start + RUN_TIME_S]) * report.S_TO_MIN)


def test_write_report_without_sections_has_no_whole_line(tmp_path):
    study_dir = write_study(tmp_path / "study", sections=False)
    text = report.write_report(study_dir).read_text(encoding="utf-8")

    assert "## Whole line" not in text and "## Run curves" in text
    assert not list((study_dir / "figures").glob("whole_line_*.png"))


def test_whole_line_falls_back_to_the_lowest_finite_energy_without_a_converged_scenario():
    summary, trains, substations = tables()
    assert report.whole_line_scenario(summary)["scenario_id"] == "best"
    stalled = summary.assign(status="stalled")
    line = report.whole_line_rows(stalled, trains, substations, sections_table())
    assert line.scenario["scenario_id"] == "notconv"
    assert set(line.sections["scenario_id"]) == set(line.trains["scenario_id"]) == {"notconv"}
    assert report.train_energy_table(line.sections)["traction_energy_MJ"].tolist() == pytest.approx([8.0, 8.8])
    lines = report.whole_line_lines(line, [], [])
    assert lines[2].startswith("Scenario `notconv`, the lowest-energy one (stalled; none converged): 2 trains")
    assert report.whole_line_scenario(summary.assign(energy_MJ=np.nan)) is None
    # Nothing to show: no sections rows, or none for the chosen scenario.
    assert report.whole_line_rows(summary, trains, substations, sections_table().iloc[:0]) is None
    only_worse = sections_table().query("scenario_id == 'worse'")
    assert report.whole_line_rows(summary, trains, substations, only_worse) is None


def test_regeneration_splits_what_reached_the_line_by_where_it_went(tmp_path):
    """Bars: to other trains and the line (delivered less what the inverters
    and storages took), stored, returned, inverter loss, squeezed; together,
    all the electric brake made."""
    summary = pd.DataFrame({"scenario_id": ["a", "b", "c"], "status": ["converged"] * 3,
                            "regen_delivered_MJ": [50.0, 50.0, 60.0], "regen_squeezed_MJ": [30.0, 5.0, 2.0],
                            "returned_to_grid_MJ": [0.0, 19.0, 0.0], "inverter_loss_MJ": [0.0, 1.0, 0.0],
                            "storage_charged_MJ": [0.0, 0.0, 25.0]})
    terms = report.regeneration_terms(summary)
    assert list(terms) == [label for _, label in report.REGENERATION_TERMS]
    np.testing.assert_allclose(terms["to other trains and line losses"], [50.0, 30.0, 35.0])
    np.testing.assert_allclose(terms["stored (storages charged)"], [0.0, 0.0, 25.0])
    np.testing.assert_allclose(sum(terms.values()), [80.0, 55.0, 62.0])  # delivered + squeezed
    (ax,) = report.plot_regeneration(summary, path=tmp_path / "regeneration.png").axes
    assert len(ax.containers) == 5
    assert_png(tmp_path / "regeneration.png")


def two_methods() -> tuple[pd.DataFrame, pd.DataFrame]:
    """Two cases (t = 30, 60 s), each run by lbfgsb and by algorithm3, which
    ends 2 % higher with its control 0.1 above lbfgsb's everywhere."""
    rows, frames = [], []
    for departure in (30.0, 60.0):
        for method, energy, shift in (("lbfgsb", 100.0, 0.0), ("algorithm3", 102.0, 0.1)):
            scenario = f"{method}_{departure:g}"
            rows.append({**summary_row(scenario, departure, energy), "method": method,
                         "status": "converged" if method == "lbfgsb" else "max_iterations"})
            run = trains_rows(scenario, departure)
            frames.append(run.assign(u=run["u"] + shift))
    return pd.DataFrame(rows), pd.concat(frames, ignore_index=True)


def test_methods_are_set_against_the_best_converged_run_of_each_case(tmp_path):
    summary, trains = two_methods()
    parameters = [PARAMETER, "method"]
    gaps = report.method_gap_table(summary, parameters)
    assert list(gaps["method"]) == ["lbfgsb", "algorithm3"] * 2
    np.testing.assert_allclose(gaps["gap_to_best_percent"], [0.0, 2.0, 0.0, 2.0])
    figure = report.plot_control_difference(summary, trains, parameters, path=tmp_path / "difference.png")
    assert len(figure.axes) == 2 * 2  # trains x cases
    for ax in figure.axes:
        (line,) = [drawn for drawn in ax.get_lines() if drawn.get_label().startswith("algorithm3")]
        np.testing.assert_allclose(line.get_ydata(), 0.1, atol=1e-12)
    assert_png(tmp_path / "difference.png")
    # Without a swept method, or with one method per case (a smoke run), there is nothing to compare.
    assert report.plot_control_difference(summary, trains, [PARAMETER]) is None
    assert report.method_gap_table(summary, [PARAMETER]).empty
    one_each = summary.iloc[[0, 3]]  # lbfgsb at 30 s, algorithm3 at 60 s
    assert report.plot_control_difference(one_each, trains, parameters) is None
    assert report.method_gap_table(one_each, parameters).empty


def test_the_paper_figure_sets_the_best_run_solid_and_algorithm_iii_dashed_with_the_band(tmp_path):
    summary, trains = two_methods()
    resolved = {sid: {"trains": [{"squeeze_start_V": 1750.0, "squeeze_end_V": 1850.0}]}
                for sid in summary["scenario_id"]}
    figure = report.plot_paper_figure(summary, trains, [PARAMETER, "method"], resolved,
                                      path=tmp_path / "figure_3.png")
    axes = figure.axes
    assert len(axes) == 3 * 2  # speed, control, voltage x the two cases
    for ax in axes:
        styles = sorted(line.get_linestyle() for line in ax.get_lines())
        assert styles == ["-", "-", "--", "--"]  # two trains, best solid, Algorithm III dashed
    # Tau is over the whole horizon: every curve spans [0, 1) of it.
    assert max(max(line.get_xdata()) for line in axes[0].get_lines()) < 1.0
    voltage_axes = [ax for ax in axes if ax.get_ylabel().startswith("pantograph") or ax.patches]
    assert any(p.get_label() == "squeezing band" for ax in voltage_axes for p in ax.patches)
    assert_png(tmp_path / "figure_3.png")
    assert report.plot_paper_figure(summary, trains, [PARAMETER]) is None


def storage_rows() -> tuple[pd.DataFrame, pd.DataFrame]:
    """Two scenarios with one storage each over 4 steps of 0.5 s."""
    summary = pd.DataFrame({"scenario_id": ["a", "b"], "status": ["converged"] * 2,
                            "feeding.storages[0].position_m": [500.0, 1500.0]})
    rows = []
    for scenario_id, position, soc in (("a", 500.0, [0.5, 0.6, 0.7, 0.6]), ("b", 1500.0, [0.5, 0.5, 0.4, 0.45])):
        for k, value in enumerate(soc):
            rows.append({"scenario_id": scenario_id, "storage": 0, "time_s": 0.5 * k, "position_m": position,
                         "soc": value, "energy_in_MJ": 1.0 if k in (0, 1) and scenario_id == "a" else 0.0,
                         "energy_out_MJ": 0.5 if k == 2 else 0.0})
    return summary, report.tables.STORAGES.frame(rows)


def test_storage_energy_table_sums_each_storage_in_and_out(tmp_path):
    summary, storages = storage_rows()
    storages = storages.iloc[::-1]  # the table follows the summary's order, whatever the rows'
    table = report.storage_energy_table(storages, summary, ["feeding.storages[0].position_m"])
    assert list(table["scenario"]) == ["500", "1500"]
    np.testing.assert_allclose(table["energy_in_MJ"], [2.0, 0.0])
    np.testing.assert_allclose(table["energy_out_MJ"], [0.5, 0.5])
    np.testing.assert_allclose(table["soc_low"], [0.5, 0.4])
    np.testing.assert_allclose(table["soc_high"], [0.7, 0.5])
    figure = report.plot_storage_soc(storages, summary, ["feeding.storages[0].position_m"],
                                     path=tmp_path / "soc.png")
    (ax,) = figure.axes
    assert len(ax.get_lines()) == 2
    np.testing.assert_allclose(ax.get_lines()[1].get_ydata(), [0.5, 0.5, 0.4, 0.45])
    assert_png(tmp_path / "soc.png")


# Each a shipped study whose smoke run has a term the others lack: the paper's
# two trains, inverters, storages, a journey downhill with auxiliary power.
REAL_STUDIES = ("paper_cases", "reversible_substation", "storage_joint", "journey_stgallen_wil")


@pytest.fixture(scope="module")
def real_runs(tmp_path_factory) -> dict[str, Path]:
    """The smoke run of each of REAL_STUDIES: name -> its result folder."""
    out = tmp_path_factory.mktemp("real")
    for name in REAL_STUDIES:
        assert cli.main(["run", str(STUDIES / f"{name}.yaml"), "--smoke", "--executor", "serial",
                         "--results-dir", str(out)]) == 0
    return {name: out / f"{name}_smoke" for name in REAL_STUDIES}


@pytest.mark.parametrize("name", REAL_STUDIES)
def test_the_energy_flow_of_a_real_run_balances_as_plotted(real_runs, name, tmp_path):
    summary = pd.read_parquet(real_runs[name] / "summary.parquet")
    (ax,) = report.plot_energy_breakdown(summary, path=tmp_path / "breakdown.png").axes

    left, right = sides(ax)
    sources, sinks = side_totals(left), side_totals(right)
    # What was plotted: both sides the same height, to the circuit solve's tolerance.
    np.testing.assert_allclose(sources, sinks, rtol=1e-9, atol=1e-6)
    assert sources.min() > summary["drawn_MJ"].min() > 0
    assert not [text.get_text() for text in ax.texts if "Δ" in text.get_text()]
    assert ax.get_ylim()[0] <= 0.0 and ax.get_ylim()[1] > max(sources.max(), sinks.max())
    # Each term where its column puts it.
    drawn = {c.get_label(): np.array([bar.get_height() for bar in c]) for c in left + right}
    np.testing.assert_allclose(drawn["drawn from the substations"], summary["drawn_MJ"])
    np.testing.assert_allclose(drawn["regeneration delivered to the line"],
                               drawn["traction work → regenerated into the line"])
    if name == "reversible_substation":
        assert drawn["returned to the grid (inverters)"].max() > 1.0
    if name == "storage_joint":
        assert drawn["discharged by the storages"].max() > 1.0 and drawn["charged into the storages"].max() > 1.0
    if name == "journey_stgallen_wil":
        assert drawn["potential energy released (downhill)"].max() > 100.0
        assert drawn["auxiliary"].max() > 100.0
    assert_png(tmp_path / "breakdown.png")


def test_the_report_says_how_well_a_real_run_balances(real_runs):
    text = report.write_report(real_runs["paper_cases"], max_run_curve_figures=1).read_text(encoding="utf-8")
    (caption,) = [line for line in section_lines(text, "## Energy breakdown") if line.startswith("Where")]
    assert "The two sides balance in every scenario" in caption


def voltage_line(ax, label: str):
    (line,) = [line for line in ax.get_lines() if line.get_label() == label]
    return np.asarray(line.get_xdata(), dtype=float), np.asarray(line.get_ydata(), dtype=float)


def test_the_run_curves_draw_a_trains_voltage_only_while_it_runs():
    """A's rows run 20 s past its arrival; the step starting at the arrival
    is its first at a stand, so its voltage (and u and current) stop before."""
    trains, _, _ = best_rows()
    figure = report.plot_run_curves(trains)
    speed_ax, control_ax, voltage_ax, current_ax = figure.axes
    assert voltage_ax.get_ylabel().startswith("pantograph voltage [V]\n(running")
    tau, voltage = voltage_line(voltage_ax, "A")
    assert tau.max() == pytest.approx(1.0)  # the arrival is on the grid
    assert np.isnan(voltage[tau >= 1.0]).all() and np.isfinite(voltage[tau < 1.0]).all()
    for ax in (control_ax, current_ax):
        assert np.isnan(voltage_line(ax, "A")[1][tau >= 1.0]).all()
    assert np.isfinite(voltage_line(speed_ax, "A")[1]).all()  # at rest at the arrival: a state, drawn
    # B's two sections are two lines in B's colour, named once.
    lines = [line for line in voltage_ax.get_lines() if line.get_color() == voltage_ax.get_lines()[1].get_color()]
    assert [line.get_label() for line in lines] == ["B", "_nolegend_"]


def test_the_paper_figure_masks_each_trains_voltage_outside_its_run():
    summary, trains = two_methods()
    figure = report.plot_paper_figure(summary, trains, [PARAMETER, "method"])
    voltage_ax = figure.axes[4]  # row 3, first case (t = 30 s): axes are row-major
    assert voltage_ax.get_ylabel().startswith("pantograph voltage")
    rows = trains[trains["scenario_id"] == "lbfgsb_30"]
    horizon = rows["time_s"].max() + report.time_step_s(rows["time_s"])
    for name, departs_s in (("A", 0.0), ("B", 30.0)):
        tau, voltage = voltage_line(voltage_ax, f"{name}, lbfgsb")
        time_s = tau * horizon
        running = (time_s >= departs_s - 1e-9) & (time_s < departs_s + RUN_TIME_S - 1e-9)
        assert running.sum() > 10 and (~running).sum() > 0
        assert np.isfinite(voltage[running]).all() and np.isnan(voltage[~running]).all()
    speed = voltage_line(figure.axes[0], "B, lbfgsb")[1]
    assert np.isfinite(speed).all()  # speed and u over the whole horizon, as the paper draws them


def test_a_train_coasting_on_an_idle_line_has_no_drawn_voltage():
    """Step 0: B motors, so the line's voltage at A is set; step 1: no train
    draws, A coasts (its voltage undetermined, here at the squeeze end);
    step 2: A brakes, all squeezed, on the idle line: held at the squeeze end."""
    rows = pd.DataFrame({"train": ["A", "B"] * 3, "time_s": np.repeat([0.0, 1.0, 2.0], 2),
                         "departure_s": 0.0, "run_time_s": 10.0,
                         "u": [1e-5, 1.0, -1e-5, 0.0, -1.0, 0.0],
                         "power_W": [0.0, 2e6, -1e-9, 0.0, -1e-7, 0.0],
                         "voltage_V": [1400.0, 1300.0, 1850.0, 1500.0, 1850.0, 1500.0]})
    np.testing.assert_array_equal(report.idle_line(rows), [False, False, True, True, True, True])
    drawn = report.drawn_voltage(rows)
    np.testing.assert_array_equal(drawn.isna(), [False, False, True, True, False, True])
    assert drawn.iloc[4] == 1850.0


def test_algorithm_iii_stopping_rule_is_drawn_against_the_outer_iteration_per_scenario(tmp_path):
    summary, _ = two_methods()
    ran = summary.loc[summary["method"] == "algorithm3", "scenario_id"]
    iterations = pd.concat([pd.DataFrame({"scenario_id": sid, "iteration": np.arange(1, 6),
                                          "objective_MJ": 300.0 - np.arange(5.0) - n,
                                          "max_voltage_change_V": 10.0 ** -np.arange(5.0)})
                            for n, sid in enumerate(ran)], ignore_index=True)
    figure = report.plot_stopping_rule(iterations, summary, [PARAMETER, "method"], path=tmp_path / "rule.png")
    voltages, objective = figure.axes
    assert voltages.get_yscale() == "log"
    for ax, column in ((voltages, "max_voltage_change_V"), (objective, "objective_MJ")):
        lines = ax.get_lines()
        assert len(lines) == len(ran)
        for line, sid in zip(lines, ran):
            assert line.get_label().startswith(PARAMETER)
            np.testing.assert_allclose(line.get_ydata(), iterations.loc[iterations["scenario_id"] == sid, column])
    assert_png(tmp_path / "rule.png")
    assert report.plot_stopping_rule(iterations.iloc[:0], summary, [PARAMETER, "method"]) is None
