"""Calibration: fit physically uncertain parameters to published energies.

A study's ``calibration`` block names the parameters to fit (dotted paths, as
in sweeps, each with its physical range and a difference step), the cases to
fit (each a set of path values and its published optimal energy), cases to
predict, and candidate parameters whose sensitivity is only tabled.

The fit is scipy's bounded least squares (trf) on the relative residuals
J / J_target - 1, every J a full optimisation. Its Jacobian is by central
differences with the parameters' own, physically sized steps: the optimiser's
optimum scatters by ~0.15 % with its stopping point, so an infinitesimal
step would measure that scatter, not the slope. Every optimisation is run
once per distinct scenario (keyed by scenario id) and in batches on the
executor. After the fit on all cases, each case is refitted without it and
predicted (leave-one-out) when the others still determine the parameters.
"""
from __future__ import annotations

import copy
import time
from collections.abc import Callable, Sequence
from concurrent.futures import Executor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import scipy.optimize
from pydantic import ValidationError

from pipeline import config
from pipeline.output import io
from pipeline.run import runner
from pipeline.study import loading, sweep

# Least-squares stopping tests, on parameters in units of their steps: a step
# below 1 % of the parameters' size, or a cost that fell by less than 1 %,
# ends the fit (finer is below the optimiser's scatter).
X_TOLERANCE = 1e-2
COST_TOLERANCE = 1e-2
SMOKE_EVALUATIONS = 2  # one least-squares step per fit: the machinery, not the numbers


@dataclass(frozen=True)
class Fit:
    """One least-squares fit: the cases it used and where it ended."""
    label: str
    cases: tuple[int, ...]      # indices into the fit cases
    values: np.ndarray          # (n_parameters,) fitted values, in the parameters' units
    at_bound: tuple[bool, ...]  # a value on its physical range's end: the fit wanted beyond it
    residual_evaluations: int
    message: str


@dataclass(frozen=True)
class Outcome:
    fits: list[Fit]             # the fit on all cases first, then leave-one-out
    rows: list[dict]            # one per case and fit, with role fitted / predicted
    sensitivity: pd.DataFrame   # dJ/dp of every parameter and candidate on every fit case
    jacobian: pd.DataFrame      # dJ/dp of the fitted parameters at the fit
    optimisations: int
    wall_s: float


def read(path: str | Path) -> tuple[str, dict, config.Calibration]:
    raw = loading.read_study(path)
    name = loading.study_name(raw, path)
    raw.pop("name", None)
    raw.pop("description", None)
    block = raw.pop("calibration", None)
    if block is None:
        raise config.StudyError([f"{path}: calibration: missing (this is not a calibration study)"])
    try:
        settings = config.Calibration.model_validate(block)
    except ValidationError as error:
        raise config.StudyError([f"{path}: calibration: {line}"
                                 for line in config.describe_errors(error, config.Calibration)]) from None
    return name, raw, settings


def is_calibration(path: str | Path) -> bool:
    return "calibration" in loading.read_study(path)


class Energies:
    """The optimal-run summary row of a case with some paths set, each
    distinct scenario optimised once, a batch at a time on ``executor``."""

    def __init__(self, raw: dict, name: str, cases: Sequence[config.CalibrationCase], executor: Executor):
        self.raw, self.name, self.cases, self.executor = raw, name, list(cases), executor
        self.rows: dict[str, dict] = {}

    def spec(self, case: int, values: dict) -> sweep.ScenarioSpec:
        swept = copy.deepcopy(self.raw)
        settings = {**self.cases[case].set, **values}
        for path, value in settings.items():
            sweep.set_path(swept, sweep.parse_path(path), value, path)
        return loading.spec_of(self.name, settings, swept)

    def run(self, points: list[tuple[int, dict]]) -> list[dict]:
        """The row of each (case index, path values) point."""
        specs = [self.spec(case, values) for case, values in points]
        todo = list({s.scenario_id: s for s in specs if s.scenario_id not in self.rows}.values())
        for spec, (row, _) in zip(todo, self.executor.map(runner.run_scenario, todo)):
            self.rows[spec.scenario_id] = row
        return [self.rows[s.scenario_id] for s in specs]


def start_value(raw: dict, path: str) -> float:
    """The value at ``path`` of the study's scenario (train defaults merged);
    under '[*]', every element must hold the same."""
    found = {float(v) for v in _values_at(config.apply_train_defaults(raw), sweep.parse_path(path))}
    if len(found) != 1:
        raise config.StudyError([f"calibration: {path}: needs one value to start from (got {sorted(found)})"])
    return found.pop()


def _values_at(node: object, parts: list) -> list:
    if not parts:
        return [node]
    head, rest = parts[0], parts[1:]
    if head == "*":
        return [v for item in node for v in _values_at(item, rest)]
    return _values_at(node[head], rest)


def difference_points(parameter: config.CalibrationParameter, at: float) -> tuple[float, float]:
    """The two values of a central difference of ``step`` about ``at``,
    clipped into the physical range (one-sided at its ends)."""
    return max(parameter.lower, at - parameter.step), min(parameter.upper, at + parameter.step)


def slopes(energies: Energies, cases: Sequence[int], base: dict,
           parameters: Sequence[config.CalibrationParameter]) -> np.ndarray:
    """(len(cases), len(parameters)) dJ/dp [MJ per parameter unit] about the
    values ``base`` (path -> value; a parameter not in it starts at the study's)."""
    points, spans = [], []
    for parameter in parameters:
        at = base.get(parameter.path, start_value(energies.raw, parameter.path))
        low, high = difference_points(parameter, at)
        spans.append(high - low)
        points += [(case, {**base, parameter.path: value}) for value in (low, high) for case in cases]
    energy = np.array([row["energy_MJ"] for row in energies.run(points)]).reshape(len(parameters), 2, len(cases))
    return ((energy[:, 1] - energy[:, 0]) / np.array(spans)[:, None]).T


def fit(energy: Callable[[np.ndarray, Sequence[int]], np.ndarray],
        slope: Callable[[np.ndarray, Sequence[int]], np.ndarray],
        parameters: Sequence[config.CalibrationParameter], targets_MJ: np.ndarray, cases: Sequence[int],
        start: np.ndarray, max_evaluations: int, label: str) -> Fit:
    """Bounded least squares of J_i(p) / target_i - 1 over ``cases``.

    Parameters
    ----------
    energy : callable
        ``energy(p, cases)``: (len(cases),) optimal J at parameter values p [MJ].
    slope : callable
        ``slope(p, cases)``: (len(cases), len(p)) dJ/dp [MJ per parameter unit].
    parameters : sequence of config.CalibrationParameter
        Their ranges bound the fit; their steps scale it.
    targets_MJ : ndarray
        (n_cases,) published J of every case, indexed by ``cases`` [MJ].
    start : ndarray
        (n_parameters,) values to start from, inside the ranges.
    """
    cases = list(cases)
    steps = np.array([p.step for p in parameters])
    lower = np.array([p.lower for p in parameters])
    upper = np.array([p.upper for p in parameters])
    targets = targets_MJ[cases]
    # Fitted in units of the steps, so the stopping tests weigh a kilogram
    # and an efficiency alike: by what moves J.
    result = scipy.optimize.least_squares(
        lambda z: energy(z * steps, cases) / targets - 1.0, start / steps,
        jac=lambda z: slope(z * steps, cases) * steps / targets[:, None],
        bounds=(lower / steps, upper / steps), method="trf", xtol=X_TOLERANCE, ftol=COST_TOLERANCE,
        max_nfev=max_evaluations)
    values = result.x * steps
    # trf keeps strictly inside the bounds: within 1 % of a step is on the end.
    on_bound = (values - lower < 1e-2 * steps) | (upper - values < 1e-2 * steps)
    return Fit(label, tuple(cases), values, tuple(bool(b) for b in on_bound), int(result.nfev),
               str(result.message))


def run(path: str | Path, out_dir: Path, executor: Executor, smoke: bool = False) -> Outcome:
    """Sensitivities at the start, the fit on all cases, leave-one-out, the
    predictions; writes calibration.parquet, sensitivity.parquet and
    calibration.yaml. ``smoke``: the study's smoke overrides, one residual
    evaluation per fit and no candidates."""
    started = time.perf_counter()
    name, raw, settings = read(path)
    if smoke:
        raw = loading.smoke_form(raw)
        settings = settings.model_copy(update={"max_evaluations": SMOKE_EVALUATIONS, "candidates": []})
    energies = Energies(raw, name, [*settings.fit, *settings.predict], executor)
    paths = [p.path for p in settings.parameters]
    targets = np.array([c.target_energy_MJ for c in settings.fit])
    everything = list(range(len(settings.fit)))

    def values(p: np.ndarray) -> dict:
        # To 12 digits, so that x / step * step lands on the same scenario id.
        return dict(zip(paths, (float(f"{v:.12g}") for v in p)))

    def energy(p: np.ndarray, cases: Sequence[int]) -> np.ndarray:
        return np.array([r["energy_MJ"] for r in energies.run([(c, values(p)) for c in cases])])

    def slope(p: np.ndarray, cases: Sequence[int]) -> np.ndarray:
        return slopes(energies, cases, values(p), settings.parameters)

    start = np.array([start_value(raw, p) for p in paths])
    sensitivity = _sensitivity_table(energies, settings, everything, start)
    fits = [fit(energy, slope, settings.parameters, targets, everything, start,
                settings.max_evaluations, "all")]
    for left_out in everything:
        others = [c for c in everything if c != left_out]
        if len(others) >= len(paths):
            # From the full fit: its slopes there are already computed.
            fits.append(fit(energy, slope, settings.parameters, targets, others, fits[0].values,
                            settings.max_evaluations, f"without {_label(settings.fit[left_out])}"))
    rows = []
    for one in fits:
        shown = everything if one.label == "all" else [*one.cases, *(set(everything) - set(one.cases))]
        roles = ["fitted" if c in one.cases else "predicted" for c in shown]
        if one.label == "all":
            shown += list(range(len(settings.fit), len(energies.cases)))
            roles += ["predicted"] * len(settings.predict)
        for case, role, row in zip(shown, roles, energies.run([(c, values(one.values)) for c in shown])):
            target = energies.cases[case].target_energy_MJ
            rows.append({"fit": one.label, "role": role, "case": _label(energies.cases[case]),
                         **row, **values(one.values), "target_energy_MJ": target,
                         "residual_percent": 100.0 * (row["energy_MJ"] / target - 1.0)})
    jacobian = pd.DataFrame(slope(fits[0].values, everything), columns=paths,
                            index=[_label(settings.fit[c]) for c in everything])
    outcome = Outcome(fits, rows, sensitivity, jacobian, len(energies.rows), time.perf_counter() - started)
    _write(out_dir, name, path, settings, outcome)
    return outcome


def _label(case: config.CalibrationCase) -> str:
    return ", ".join(f"{k}={v}" for k, v in case.set.items())


def _sensitivity_table(energies: Energies, settings: config.Calibration, cases: list[int],
                       start: np.ndarray) -> pd.DataFrame:
    """dJ/dp of every fitted parameter and candidate about the start, and
    the J change per step in percent (what a fit can use against the scatter)."""
    base = dict(zip([p.path for p in settings.parameters], (float(v) for v in start)))
    everyone = [*settings.parameters, *settings.candidates]
    slope = slopes(energies, cases, base, everyone)
    at_start = [r["energy_MJ"] for r in energies.run([(c, base) for c in cases])]
    rows = []
    for k, parameter in enumerate(everyone):
        at = base.get(parameter.path, start_value(energies.raw, parameter.path))
        low, high = difference_points(parameter, at)
        for i, case in enumerate(cases):
            rows.append({"parameter": parameter.path, "fitted": k < len(settings.parameters),
                         "case": _label(energies.cases[case]), "value": at, "low": low, "high": high,
                         "lower": parameter.lower, "upper": parameter.upper,
                         "energy_MJ": at_start[i], "dJ_dp_MJ_per_unit": slope[i, k],
                         "percent_per_step": 100.0 * slope[i, k] * parameter.step / at_start[i]})
    return pd.DataFrame(rows)


def _write(out_dir: Path, name: str, path: str | Path, settings: config.Calibration, outcome: Outcome) -> None:
    record = io.provenance(name, {}, source=str(path), calibration=settings.model_dump(),
                           fits=[_fit_record(f, settings) for f in outcome.fits],
                           jacobian_MJ_per_unit={c: outcome.jacobian[c].tolist() for c in outcome.jacobian},
                           jacobian_cases=list(outcome.jacobian.index))
    io.write_table(pd.DataFrame(outcome.rows), Path(out_dir) / "calibration.parquet", record)
    io.write_table(outcome.sensitivity, Path(out_dir) / "sensitivity.parquet", record)
    io.write_yaml(Path(out_dir) / "calibration.yaml", {
        "fits": [_fit_record(f, settings) for f in outcome.fits],
        "jacobian_MJ_per_unit": {"cases": list(outcome.jacobian.index),
                                 **{c: [round(float(v), 6) for v in outcome.jacobian[c]]
                                    for c in outcome.jacobian}},
        "optimisations": outcome.optimisations, "wall_s": round(outcome.wall_s, 1),
        "git_revision": io.git_revision(),
        "cases": [{"fit": r["fit"], "role": r["role"], "case": r["case"], "status": r["status"],
                   "energy_MJ": round(float(r["energy_MJ"]), 3), "target_energy_MJ": r["target_energy_MJ"],
                   "residual_percent": round(float(r["residual_percent"]), 2)} for r in outcome.rows],
    })


def _fit_record(one: Fit, settings: config.Calibration) -> dict:
    return {"fit": one.label, "cases": [_label(settings.fit[c]) for c in one.cases],
            "values": {p.path: float(v) for p, v in zip(settings.parameters, one.values)},
            "ranges": {p.path: [p.lower, p.upper] for p in settings.parameters},
            "at_bound": {p.path: b for p, b in zip(settings.parameters, one.at_bound)},
            "residual_evaluations": one.residual_evaluations, "message": one.message}


def write_report(out_dir: Path) -> Path:
    """report.md: the sensitivity table, each fit's values, the residuals of
    every case under every fit, and the Jacobian at the fit on all cases."""
    table = pd.read_parquet(Path(out_dir) / "calibration.parquet")
    sensitivity = pd.read_parquet(Path(out_dir) / "sensitivity.parquet")
    record = io.read_record(Path(out_dir) / "calibration.parquet")
    lines = [f"# Calibration: {record['study']}", "",
             "Bounded least squares of the fit cases' J / J_target - 1, each J a full optimisation; "
             "slopes by central differences with the parameters' steps (one-sided at a range's end).", "",
             "## Sensitivity at the start", "",
             "| parameter | fitted | case | value | difference over | range | dJ/dp [MJ/unit] | % per step |",
             "| --- " * 8 + "|"]
    for _, r in sensitivity.iterrows():
        lines.append(f"| `{r['parameter']}` | {'yes' if r['fitted'] else 'no'} | {r['case']} | {r['value']:g} "
                     f"| {r['low']:g} to {r['high']:g} | {r['lower']:g} to {r['upper']:g} "
                     f"| {r['dJ_dp_MJ_per_unit']:.4g} | {r['percent_per_step']:+.2f} |")
    paths = [p["path"] for p in record["calibration"]["parameters"]]  # the study's order
    lines += ["", "## Fits", "", "| fit | " + " | ".join(f"`{p}`" for p in paths)
              + " | on a range's end | residual evaluations |", "| --- " * (len(paths) + 3) + "|"]
    for one in record["fits"]:
        ends = [p for p in paths if one["at_bound"][p]]
        lines.append(f"| {one['fit']} | " + " | ".join(f"{one['values'][p]:.5g}" for p in paths)
                     + f" | {', '.join(ends) or 'none'} | {one['residual_evaluations']} |")
    lines += ["", "## Cases", "", "| fit | role | case | status | energy_MJ | target_energy_MJ | residual % |",
              "| --- " * 7 + "|"]
    for _, r in table.iterrows():
        lines.append(f"| {r['fit']} | {r['role']} | {r['case']} | {r['status']} | {r['energy_MJ']:.2f} "
                     f"| {r['target_energy_MJ']:.1f} | {r['residual_percent']:+.2f} |")
    jacobian = record["jacobian_MJ_per_unit"]
    lines += ["", "## Jacobian dJ/dp at the fit on all cases [MJ per unit]", "",
              "| case | " + " | ".join(f"`{p}`" for p in paths) + " |", "| --- " * (len(paths) + 1) + "|"]
    for i, case in enumerate(record["jacobian_cases"]):
        lines.append(f"| {case} | " + " | ".join(f"{jacobian[p][i]:.4g}" for p in paths) + " |")
    path = Path(out_dir) / "report.md"
    io.write_text(path, "\n".join(lines) + "\n")
    return path
