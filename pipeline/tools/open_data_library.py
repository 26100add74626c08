"""Writes studies/open_data_library.yaml: every TTOBench track with a train that suits it.

``python -m pipeline.tools.open_data_library``. One scenario per track of
data/ttobench: the track and a train of the library (TRAIN_FOR_TRACK), one
train each way over the whole track, stopping DWELL_S at each of its stops,
both leaving at 0 s so that they meet. TTOBench has no feeding network, so
one is assumed (studies/base/open_data_dc.yaml: a 1500 V DC line with a
substation every SUBSTATION_SPACING_M; the Beijing metro's 750 V line of
studies/base/yizhuang_line.yaml for its track). Each section's schedule is
SLACK over its minimum running time (baseline.minimum_running_time_s: alone,
flat out, on the scenario's supply), rounded up to the control interval.
The file is committed like any study; this module only writes it again.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import yaml

from pipeline import config
from pipeline.importers import ttobench
from pipeline.model import baseline
from pipeline.model.case import case_model
from pipeline.study import loading

ROOT = Path(__file__).resolve().parents[2]
TARGET = ROOT / "studies" / "open_data_library.yaml"
LIBRARY = ROOT / "data" / "ttobench"
# By top speed and kind of service: the intercity VIRM (140 km/h) for the
# 140 km/h reference tracks; the FLIRT (160 km/h, the one train with tunnel
# resistance) for the reference track with tunnels and the regional
# Fribourg-Bern; the KISS (160 km/h, 6 MW) for the Swiss S-Bahn tracks and the
# 200 km/h Swedish one; the Beijing subway train for its own metro line.
TRAIN_FOR_TRACK = {
    "00_reference": "NL_Intercity_VIRM6",
    "00_reference_with_tunnels": "CH_Stadler_FLIRT_TPF",
    "00_var_gradient_minus_10": "NL_Intercity_VIRM6",
    "00_var_gradient_minus_5": "NL_Intercity_VIRM6",
    "00_var_gradient_minusplus_6": "NL_Intercity_VIRM6",
    "00_var_gradient_plus_10": "NL_Intercity_VIRM6",
    "00_var_gradient_plus_5": "NL_Intercity_VIRM6",
    "00_var_speed_limit_100": "NL_Intercity_VIRM6",
    "00_var_speed_limit_110": "NL_Intercity_VIRM6",
    "00_var_speed_limit_120": "NL_Intercity_VIRM6",
    "00_var_speed_limit_wind": "NL_Intercity_VIRM6",
    "CH_Fribourg_Bern": "CH_Stadler_FLIRT_TPF",
    "CH_StGallen_Wil": "CH_Stadler_KISS_SBB",
    "CH_Stadelhofen_Altstetten": "CH_Stadler_KISS_SBB",
    "CN_Songjiazhuang_Yizhuang": "CN_Beijing_Subway",
    "SE_Vasteras_Kolback": "CH_Stadler_KISS_SBB",
}
METRO_BASE = {"CN_Songjiazhuang_Yizhuang": "base/yizhuang_line.yaml"}
MAINLINE_BASE = "base/open_data_dc.yaml"
SUBSTATION_SPACING_M = 4000.0
DWELL_S = 30.0
SLACK = 0.10
TIME_STEP_S = 0.5
CONTROL_INTERVAL_S = 2.0
MAX_ITERATIONS = 20000


def substations(length_m: float, emf_V: float, resistance_ohm: float) -> list[dict]:
    """One at each end and every SUBSTATION_SPACING_M or less between, evenly spaced."""
    count = math.ceil(length_m / SUBSTATION_SPACING_M)
    return [{"position_m": round(length_m * k / count, 1), "emf_V": emf_V, "resistance_ohm": resistance_ohm}
            for k in range(count + 1)]


def journeys(stations: list[dict]) -> list[dict]:
    """The two trains, end to end each way, stopping at every station between (times to be set)."""
    def one(name: str, calls: list[dict]) -> dict:
        return {"name": name, "origin_m": calls[0]["position_m"], "destination_m": calls[-1]["position_m"],
                "departure_s": 0.0, "stops": [{"station": s["name"], "dwell_s": DWELL_S} for s in calls[1:-1]]}
    return [one("up", stations), one("down", stations[::-1])]


def scheduled(trains: list[dict], base: dict, track: str, train: str, feeding: dict) -> list[dict]:
    """``trains`` with each section's time SLACK over its least, on the control-interval grid."""
    generous = [dict(t, stops=[dict(s, run_time_s=3600.0) for s in t["stops"]],
                     run_time_s=3600.0 * (len(t["stops"]) + 1) + DWELL_S * len(t["stops"])) for t in trains]
    raw = config.deep_merge(base, {"open_data": {"track": track, "train": train}, "feeding": feeding,
                                   "trains": generous, "numerics": {"time_step_s": TIME_STEP_S}})
    raw = ttobench.apply_open_data(raw, TARGET)
    case = case_model(config.validate_scenario(config.apply_train_defaults(raw)))
    least = np.array([baseline.minimum_running_time_s(case, j) for j in range(len(case.trains))])
    section_s = CONTROL_INTERVAL_S * np.ceil(least * (1.0 + SLACK) / CONTROL_INTERVAL_S)
    result, j = [], 0
    for t in trains:
        sections = section_s[j:j + len(t["stops"]) + 1]
        j += len(sections)
        stops = [dict(s, run_time_s=float(run)) for s, run in zip(t["stops"], sections)]
        result.append(dict(t, stops=stops, run_time_s=float(sections.sum() + DWELL_S * len(stops))))
    return result


def build() -> dict:
    tracks, trains_files, feedings, defaults, timetables = [], [], [], [], []
    for track_id, train_id in TRAIN_FOR_TRACK.items():
        track_file = LIBRARY / "tracks" / f"{track_id}.json"
        base = loading.read_study(ROOT / "studies" / METRO_BASE.get(track_id, MAINLINE_BASE))
        line = ttobench.track_to_line(track_file)
        supply = base["feeding"]
        if track_id not in METRO_BASE:
            first = supply["substations"][0]
            supply = dict(supply, substations=substations(line.length_m, first["emf_V"], first["resistance_ohm"]))
        track = f"../data/ttobench/tracks/{track_id}.json"
        train = f"../data/ttobench/trains/{train_id}.json"
        tracks.append(track)
        trains_files.append(train)
        feedings.append(supply)
        defaults.append(base["train_defaults"])
        timetables.append(scheduled(journeys(line.line["stations"]), base, track, train, supply))
    return {
        "name": "open_data_library",
        "description": f"Every TTOBench track (data/ttobench) with a train of the library that suits it, one "
                       f"train each way over the whole track, both leaving at 0 s, {DWELL_S:g} s at each stop, "
                       f"each section {SLACK:.0%} over its minimum running time; an assumed feeding "
                       f"(studies/base/open_data_dc.yaml, a substation every {SUBSTATION_SPACING_M / 1000:g} km, "
                       "or the Yizhuang metro's for its track). Every scenario should converge below the "
                       "baseline driver.",
        "open_data": {"track": tracks[0], "train": trains_files[0]},
        "feeding": feedings[0],
        "trains": timetables[0],
        "numerics": {"time_step_s": TIME_STEP_S},
        "optimizer": {"method": "lbfgsb", "control_interval_s": CONTROL_INTERVAL_S,
                      "max_iterations": MAX_ITERATIONS},
        "sweep": {"zip": {"open_data.track": tracks, "open_data.train": trains_files, "feeding": feedings,
                          "train_defaults": defaults, "trains": timetables}},
    }


def main() -> None:
    header = ("# yaml-language-server: $schema=./schema.json\n"
              "# Generated by `python -m pipeline.tools.open_data_library`; edit that, not this file.\n")
    TARGET.write_text(header + yaml.safe_dump(build(), sort_keys=False, width=120))
    print(f"wrote {TARGET} with {len(TRAIN_FOR_TRACK)} scenarios")


if __name__ == "__main__":
    main()
