"""The catalogue of bad study files: one test per kind.

Every kind is refused by ``validate`` and by ``run`` alike: exit code 2,
each problem on a line that starts with the file and names the dotted path
and what is allowed, no traceback, no compute and no file written. The
list below is the catalogue the issue asks for; a new kind of bad input
found in the field gets a line here.
"""
from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from pipeline import cli
from pipeline.run import runner
from tests.pipeline.test_config_errors import overridden

ROOT = Path(__file__).resolve().parents[2]
BASE = ROOT / "studies" / "base" / "ko_miyatake_2006.yaml"

T1 = "{name: train_1, origin_m: 0.0, destination_m: 2180.0, departure_s: 0.0"
T2 = "{name: train_2, origin_m: 2180.0, destination_m: 0.0, departure_s: 90.0"
STATIONS = ("line:\n  stations: [{name: A, position_m: 0.0}, {name: B, position_m: 1200.0}, "
            "{name: C, position_m: 2180.0}]\n")


def trains(extra_1: str = "", extra_2: str = "") -> str:
    return f"trains:\n  - {overridden(T1, extra_1)}\n  - {overridden(T2, extra_2)}\n"


STORAGE = ("{position_m: 1000.0, capacity_MJ: 20.0, max_power_W: 2.0e+6, charge_above_V: 1600.0, "
           "discharge_below_V: 1450.0, droop_ohm: 0.05")


def storage(extra: str = "") -> str:
    """A study with one storage, ``extra`` keys overriding its own."""
    return f"feeding:\n  storages:\n    - {overridden(STORAGE, extra)}\n" + trains()


def sweep(**axes: str) -> str:
    """A sweep block: kind -> lines "path: values" (block style: a path's [ ] cannot be a flow key)."""
    return trains() + "sweep:\n" + "".join(f"  {kind}:\n" + "".join(f"    {line}\n" for line in lines.split("; "))
                                         for kind, lines in axes.items())


# kind -> (study text after ``base:``, fragments every message must hold, in order)
KINDS = {
    # wrong types
    "string for a number": (trains(", origin_m: west"), ["trains[0].origin_m", "valid number", "west"]),
    "list for a number": ("numerics: {time_step_s: [0.1]}\n" + trains(), ["numerics.time_step_s", "valid number"]),
    "mapping for a list": ("feeding: {substations: {position_m: 0.0}}\n" + trains(),
                           ["feeding.substations", "valid list"]),
    "string for a list of trains": ("trains: train_1\n", ["trains", "valid list"]),
    "number for a name": (trains(", name: 7"), ["trains[0].name", "valid string"]),
    "unknown method": ("optimizer: {method: newton}\n" + trains(), ["optimizer.method", "'lbfgsb'", "newton"]),
    "fractional iteration count": ("optimizer: {max_iterations: 10.5}\n" + trains(),
                                   ["optimizer.max_iterations", "integer", "10.5"]),
    # signs and ranges
    "negative departure": (trains(", departure_s: -1.0"), ["trains[0].departure_s", "greater than or equal to 0",
                                                           "-1.0"]),
    "zero time step": ("numerics: {time_step_s: 0.0}\n" + trains(), ["numerics.time_step_s", "greater than 0"]),
    "negative line resistance": ("feeding: {line_resistance_ohm_per_m: -4.0e-5}\n" + trains(),
                                 ["feeding.line_resistance_ohm_per_m", "greater than or equal to 0"]),
    "efficiency above one": (trains(", eta_motoring: 1.2"), ["trains[0].eta_motoring", "less than or equal to 1"]),
    "zero substation resistance": ("feeding: {substations: [{position_m: 0.0, emf_V: 1500.0, resistance_ohm: 0.0}]}\n"
                                   + trains(), ["feeding.substations[0].resistance_ohm", "greater than 0"]),
    "negative passenger load": (trains(", passenger_load_kg_per_car: -10.0"),
                                ["trains[0].passenger_load_kg_per_car", "greater than or equal to 0"]),
    "zero speed limit": ("line: {speed_limit_kmh: [{start_m: 0.0, value: 0.0}]}\n" + trains(),
                         ["line", "speed_limit_kmh values must be > 0"]),
    "brake blend out of range": ("numerics: {electric_brake_blend: 0.7}\n" + trains(),
                                 ["numerics.electric_brake_blend", "less than 0.5"]),
    # NaN and infinity anywhere
    "NaN position": (trains(", origin_m: .nan"), ["trains[0].origin_m", "finite number"]),
    "infinite departure": (trains(", departure_s: .inf"), ["trains[0].departure_s", "finite number"]),
    "minus infinite load": (trains(", passenger_load_kg_per_car: -.inf"),
                            ["trains[0].passenger_load_kg_per_car", "finite number"]),
    "NaN in a profile": ("line: {grade_permille: [{start_m: 0.0, value: .nan}]}\n" + trains(),
                         ["line.grade_permille[0].value", "finite number"]),
    "NaN in a sweep": (sweep(grid="trains[1].departure_s: [90.0, .nan]"),
                       ["trains[1].departure_s", "finite number"]),
    # unknown and missing keys
    "misspelt train key": (trains(", squeeze_strat_V: 1750.0"),
                           ["trains[0].squeeze_strat_V", "did you mean 'squeeze_start_V'?"]),
    "unknown top-level key": ("plots: true\n" + trains(), ["plots", "allowed: "]),
    "missing destination": ("trains:\n  - {name: t, origin_m: 0.0, departure_s: 0.0}\n",
                            ["trains[0].destination_m", "Field required"]),
    "no trains": ("numerics: {time_step_s: 0.1}\n", ["trains", "Field required"]),
    # malformed files
    "malformed YAML": ("trains: [{name: t, origin_m: 0.0\n", ["not valid YAML", "line "]),
    "a list, not a mapping": (None, ["mapping"]),
    "an empty file": ("", ["mapping", "NoneType"]),
    # sweeps
    "empty sweep axis": (sweep(grid="trains[1].departure_s: []"), ["sweep", "trains[1].departure_s"]),
    "sweep of a path that does not exist": (sweep(grid="trains[1].departure_time: [90.0]"),
                                           ["trains[1].departure_time", "did you mean 'departure_s'?"]),
    "sweep index out of range": (sweep(grid="trains[5].departure_s: [90.0]"), ["sweep", "trains[5]"]),
    "zip axes of unequal length": (sweep(zip="trains[1].departure_s: [90.0, 80.0]; "
                                             "feeding.line_resistance_ohm_per_m: [4.0e-5]"), ["sweep", "length"]),
    "range with a zero step": (sweep(grid="trains[1].departure_s: {start: 40.0, stop: 90.0, step: 0.0}"),
                               ["sweep", "step"]),
    "the same axis twice": (sweep(grid="trains[1].departure_s: [90.0]", zip="trains[1].departure_s: [80.0]"),
                            ["sweep", "trains[1].departure_s", "more than once"]),
    "a sweep of a million scenarios": (sweep(grid="trains[1].departure_s: {start: 0.0, stop: 100.0, step: 0.0001}"),
                                      ["sweep", "10000"]),
    "a key given twice": (trains() + "numerics: {time_step_s: 0.1}\nnumerics: {time_step_s: 0.2}\n",
                          ["not valid YAML", "line ", "'numerics' is given twice"]),
    # paths
    "base file that does not exist": ("", ["base: no such file: ", "no_such_base.yaml"]),
    "open data file that does not exist": ("open_data: {track: no_such_track.json}\n" + trains(),
                                           ["open_data.track: no such file: ", "no_such_track.json"]),
    # schedules and places
    "departure off the time grid": (trains(", departure_s: 0.05"), ["trains[0].departure_s", "time_step_s"]),
    "run time shorter than the minimum running time": (trains(", run_time_s: 5.0"),
                                                       ["trains[0]", "needs at least", "s"]),
    "destination far off the line": (trains(", destination_m: -1.0e9"), ["trains[0]"]),
    "stop off the route": (STATIONS + f"trains:\n  - {T1}, run_time_s: 200.0, "
                           "stops: [{position_m: 2500.0, run_time_s: 60.0}]}\n",
                           ["trains[0].stops[0]", "2500.0"]),
    "stop at an unknown station": (STATIONS + f"trains:\n  - {T1}, run_time_s: 200.0, "
                                   "stops: [{station: Bx, run_time_s: 60.0}]}\n",
                                   ["trains[0].stops[0].station", "did you mean 'B'?"]),
    "substation off the line": ("feeding: {substations: [{position_m: 90000.0, emf_V: 1500.0, "
                                "resistance_ohm: 0.05}]}\n" + trains(),
                                ["feeding.substations[0].position_m", "90000.0", "0.0 to 2180.0 m"]),
    "squeezing band reversed": (trains(", squeeze_start_V: 1850.0, squeeze_end_V: 1750.0"),
                                ["trains[0]", "squeeze_end_V must be > squeeze_start_V"]),
    "a line voltage that cannot carry any train": (
        "feeding: {substations: [{position_m: 0.0, emf_V: 800.0, resistance_ohm: 0.05}]}\n" + trains(),
        ["feeding.substations[0].emf_V", "800.0", "min_voltage_V"]),
    "duplicate train names": ("trains:\n  - " + T1 + "}\n  - " + overridden(T1, ", origin_m: 100.0") + "\n",
                              ["trains[1].name", "unique"]),
    "a study name that leaves results/": ("name: ../../escape\n" + trains(), ["name", "plain name"]),
    # wayside storages
    "storage SOC bounds reversed": (storage(", soc_min: 0.8, soc_max: 0.2"),
                                    ["feeding.storages[0]", "soc_max must be > soc_min", "0.2 <= 0.8"]),
    "storage initial SOC outside its bounds": (storage(", initial_soc: 0.95"),
                                               ["feeding.storages[0]", "initial_soc must be in", "0.95"]),
    "storage thresholds reversed": (storage(", charge_above_V: 1400.0"),
                                    ["feeding.storages[0]", "charge_above_V must be > discharge_below_V",
                                     "1400.0 <= 1450.0"]),
    "storage charging from the substations": (storage(", charge_above_V: 1490.0"),
                                              ["feeding.storages[0].charge_above_V", "1500.0", "1490.0"]),
    "storage taper narrower than one step": (storage(", capacity_MJ: 1.0, taper_soc: 0.05"),
                                             ["feeding.storages[0].taper_soc", "time_step_s", "0.05"]),
    "storage off the line": (storage(", position_m: 5000.0"),
                             ["feeding.storages[0].position_m", "5000.0", "0.0 to 2180.0 m"]),
    "zero storage capacity": (storage(", capacity_MJ: 0.0"),
                              ["feeding.storages[0].capacity_MJ", "greater than 0"]),
    "storage efficiency above one": (storage(", discharge_efficiency: 1.1"),
                                     ["feeding.storages[0].discharge_efficiency", "less than or equal to 1"]),
    "unknown storage control": (storage(", control: smart"),
                                ["feeding.storages[0].control", "'rule' or 'optimised'", "smart"]),
    "optimised storage with algorithm3": ("optimizer: {method: algorithm3}\n" + storage(", control: optimised"),
                                          ["feeding.storages[0].control", "lbfgsb or exact_cg", "algorithm3"]),
    "storage command fade wider than the band below the EMF": (
        storage(", control: optimised, command_fade_V: 200.0"),
        ["feeding.storages[0].command_fade_V", "highest substation emf_V - discharge_below_V = 50 V", "200.0"]),
    "misspelt storage key": (storage(", capacity_kWh: 5.0"),
                             ["feeding.storages[0].capacity_kWh", "did you mean 'capacity_MJ'?"]),
}


@pytest.fixture
def folder(tmp_path):
    (tmp_path / "base").mkdir()
    shutil.copy(BASE, tmp_path / "base" / BASE.name)
    return tmp_path


def _snapshot(folder: Path) -> dict:
    return {p.relative_to(folder): (p.read_bytes() if p.is_file() else None) for p in folder.rglob("*")}


def _write(folder: Path, kind: str) -> Path:
    body, _ = KINDS[kind]
    path = folder / "study.yaml"
    if body is None:
        path.write_text("- a list of trains\n")
    elif kind == "an empty file":
        path.write_text("")
    elif kind == "base file that does not exist":
        path.write_text("base: no_such_base.yaml\n" + trains())
    else:
        path.write_text(f"base: base/{BASE.name}\n" + body)
    return path


def test_the_catalogue_has_at_least_forty_kinds():
    assert len(KINDS) >= 40


@pytest.mark.parametrize("kind", sorted(KINDS))
def test_a_bad_study_is_refused_by_validate_and_run_before_compute(kind, folder, capsys, monkeypatch):
    path = _write(folder, kind)
    monkeypatch.chdir(folder)  # anything written relative to the working folder would land here
    computed = []
    monkeypatch.setattr(runner, "warm_up", lambda specs: computed.append(specs))
    monkeypatch.setattr(runner, "run_scenario", lambda spec: computed.append(spec))
    before = _snapshot(folder)
    for command in (["validate", str(path)],
                    ["run", str(path), "--executor", "serial", "--results-dir", str(folder / "results")]):
        assert cli.main(command) == 2, command
        captured = capsys.readouterr()
        assert captured.out == ""
        assert "Traceback" not in captured.err
        lines = captured.err.splitlines()
        assert lines and all(line.startswith(f"{path}") for line in lines), captured.err
        text = captured.err
        at = 0
        for fragment in KINDS[kind][1]:
            found = text.find(fragment, at)
            assert found >= 0, f"{fragment!r} not in (after {at}): {text}"
            at = found
    assert computed == []
    assert _snapshot(folder) == before
