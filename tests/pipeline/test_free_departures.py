"""Free departures in a study file: the window, its checks, and the case it builds.

Every refusal names the conflicting keys and the numbers, as the other
problems of a study do (test_config_errors.py).
"""
from __future__ import annotations

import re

import numpy as np
import pytest

from pipeline.model.case import FreeDeparture, FreeDwell, FreeRunTime, Headway
from pipeline.optimize import timetable
from pipeline.study import loading as study
from tests.pipeline import test_config_errors
from tests.pipeline.test_config_errors import problems_of, two_trains

write = test_config_errors.write  # the fixture: a study that takes the rest from the paper's base file

WINDOW = ", departure_s: {earliest_s: 0.0, latest_s: 130.0, start_s: 40.0}"
STATIONS = "line:\n  stations: [{name: A, position_m: 0.0}, {name: M, position_m: 1000.0}, " \
           "{name: B, position_m: 2180.0}]\n"


def case_of(path):
    return study.case_of(study.load(path).scenarios[0])


def test_a_window_builds_a_case_whose_departure_is_free(write):
    case = case_of(write(two_trains(extra_2=WINDOW)))
    assert case.free_departures == (FreeDeparture("train_2", 0.0, 130.0),)
    assert case.departures_s == {"train_1": 0.0, "train_2": 40.0}
    # One time axis for every departure the window allows: to its latest arrival.
    assert case.n_steps == case.step_of(130.0 + 130.0)


def test_a_window_without_a_start_starts_at_its_midpoint(write):
    case = case_of(write(two_trains(extra_2=", departure_s: {earliest_s: 20.0, latest_s: 100.0}")))
    assert case.departures_s["train_2"] == 60.0


def test_a_fixed_departure_leaves_the_case_as_it_was(write):
    case = case_of(write(two_trains(extra_2=", departure_s: 90.0")))
    assert case.free_departures == () and case.headways == ()
    assert case.n_steps == case.step_of(90.0 + 130.0)


def test_with_timetable_moves_the_whole_train_and_fixes_it(write):
    body = two_trains(extra_2=WINDOW + ", stops: [{station: M, run_time_s: 90.0, dwell_s: 20.0}]")
    case = case_of(write(body + STATIONS + "train_defaults: {run_time_s: 200.0}\n"))
    moved = case.with_timetable({"train_2": 55.0})
    assert moved.free_departures == ()
    before = [t for t in case.trains if t.name == "train_2"]
    after = [t for t in moved.trains if t.name == "train_2"]
    assert [t.departure_s - b.departure_s for t, b in zip(after, before)] == [15.0, 15.0]
    assert [t.present_until_s - b.present_until_s for t, b in zip(after, before)] == [15.0, 15.0]
    assert [t.run_time_s for t in after] == [b.run_time_s for b in before]
    assert moved.n_steps == case.n_steps
    assert [t.departure_s for t in moved.trains if t.name == "train_1"] == [0.0]
    with pytest.raises(KeyError, match="train_9"):
        case.with_timetable({"train_9": 1.0})


@pytest.mark.parametrize(("window", "problem"), [
    pytest.param("{earliest_s: 30.0, latest_s: 10.0}",
                 "trains[1].departure_s: latest_s must be >= earliest_s (got 10.0 < 30.0)", id="ends before it starts"),
    pytest.param("{earliest_s: 30.0, latest_s: 60.0, start_s: 70.0}",
                 "trains[1].departure_s: start_s must lie in [earliest_s, latest_s] = [30.0, 60.0] (got 70.0)",
                 id="starts outside"),
    pytest.param("{earliest_s: 0.0, latest_s: 130.05, start_s: 40.0}",
                 "trains[1].departure_s.latest_s: must be a multiple of numerics.time_step_s=0.1 (got 130.05)",
                 id="off the time grid"),
    pytest.param("{earliest_s: 0.0, latest_s: 0.1}",
                 "trains[1].departure_s.start_s: none starts the search at the window's midpoint 0.05 s, "
                 "not a multiple of numerics.time_step_s=0.1: give start_s", id="midpoint off the grid"),
    pytest.param("{earliest_s: 0.0, latest_s: 130.0, strat_s: 4.0}",
                 "trains[1].departure_s.strat_s: unknown key; did you mean 'start_s'?", id="a typo inside it"),
])
def test_a_window_that_cannot_hold_is_refused_by_its_key_with_the_numbers(write, window, problem):
    path = write(two_trains(extra_2=f", departure_s: {window}"))
    assert problems_of(path, "departure_s") == [f"{path}: {problem}"]


def test_a_bad_number_in_a_window_is_reported_once_with_its_key(write):
    path = write(two_trains(extra_2=", departure_s: {earliest_s: -1.0, latest_s: 130.0}"))
    problems = problems_of(path, "greater than or equal to 0")
    assert len(problems) == 1
    assert problems[0].startswith(f"{path}: trains[1].departure_s.earliest_s: ")


def test_a_fixed_arrival_on_a_train_whose_departure_is_free_is_refused(write):
    body = two_trains(extra_2=WINDOW + ", stops: [{station: M, arrival_s: 100.0}]")
    path = write(body + STATIONS)
    assert problems_of(path, "is fixed") == [
        f"{path}: trains[1].stops[0].arrival_s: 100 s is fixed, but trains[1].departure_s is free from 0 to 130 s "
        f"and moves the whole train with it: give this stop's run_time_s instead"]


def three_westbound(first: str, second: str, third: str) -> str:
    """Three trains from 0 m eastward (the same track), with these departures."""
    trains = [f"  - {{name: t{k}, origin_m: 0.0, destination_m: 2180.0, departure_s: {d}}}\n"
              for k, d in enumerate((first, second, third), start=1)]
    return "trains:\n" + "".join(trains)


def test_a_headway_the_windows_cannot_allow_is_refused_with_the_numbers(write):
    body = three_westbound("{earliest_s: 0.0, latest_s: 60.0}", "{earliest_s: 30.0, latest_s: 130.0}", "140.0")
    path = write(body + "timetable: {min_headway_s: 90.0}\n")
    assert problems_of(path, "min_headway_s") == [
        f"{path}: trains[2].departure_s: timetable.min_headway_s 90 s after trains[1] (on the same track, departing "
        f"at 90 s at the earliest) needs a departure at 180 s or later, but it departs by 140 s at the latest"]


def test_a_headway_the_windows_allow_builds_the_pairs_in_order(write):
    # t3 is given first in time, so it leads: the order is the departures', not the list's.
    body = three_westbound("{earliest_s: 100.0, latest_s: 200.0}", "300.0", "0.0")
    case = case_of(write(body + "timetable: {min_headway_s: 90.0}\n"))
    assert case.headways == (Headway("t3", "t1", 90.0), Headway("t1", "t2", 90.0))


def test_trains_the_other_way_are_on_another_track(write):
    path = write(two_trains(extra_2=", departure_s: 10.0") + "timetable: {min_headway_s: 90.0}\n")
    assert case_of(path).headways == ()


def test_a_fixed_timetable_that_breaks_the_headway_is_refused(write):
    path = write(three_westbound("0.0", "60.0", "200.0") + "timetable: {min_headway_s: 90.0}\n")
    assert problems_of(path, "min_headway_s") == [
        f"{path}: trains[1].departure_s: timetable.min_headway_s 90 s after trains[0] (on the same track, departing "
        f"at 0 s at the earliest) needs a departure at 90 s or later, but it departs by 60 s at the latest"]


def test_a_window_that_arrives_after_the_latest_arrival_is_refused(write):
    path = write(two_trains(extra_2=WINDOW) + "timetable: {latest_arrival_s: 240.0}\n")
    assert problems_of(path, "latest_arrival_s") == [
        f"{path}: trains[1].departure_s.latest_s: departing at 130 s, with run_time_s 130 s it arrives at 260 s, "
        f"after timetable.latest_arrival_s (240 s)"]


def test_a_passing_window_is_checked_at_the_latest_departure(write):
    # From 2180 m westward, 1000 m take at least 36 s at 100 km/h: a departure
    # at 130 s cannot pass 1180 m by 150 s, one at 40 s could.
    point = ", passing_points: [{position_m: 1180.0, latest_s: 150.0}]"
    path = write(two_trains(extra_2=WINDOW + point))
    problems = problems_of(path, re.escape("passing_points[0].latest_s"))
    assert problems == [f"{path}: trains[1].passing_points[0].latest_s: 150 s, but from its departure at 130 s "
                        f"the 1000 m to 1180 m take at least 36.0 s at the speed limits"]
    fixed = write(two_trains(extra_2=", departure_s: 40.0" + point), name="fixed.yaml")
    assert study.load(fixed).scenarios


DWELL = ", stops: [{station: M, run_time_s: 90.0, dwell_s: {min_s: 10.0, max_s: 40.0, start_s: 20.0}}]"


def test_a_dwell_window_builds_a_free_dwell_the_next_section_gives_time_to(write):
    """train_2: 200 s from 0 s, 90 s to M, a dwell free in [10, 40] s from
    20 s: the section after M runs 90 s. A 35 s dwell departs M 15 s later
    and runs 15 s less, both arrivals kept, the first section untouched."""
    case = case_of(write(two_trains(extra_2=", departure_s: 0.0" + DWELL) + STATIONS
                         + "train_defaults: {run_time_s: 200.0}\n"))
    assert case.free_dwells == (FreeDwell("train_2", 0, 10.0, 40.0),)
    assert case.timetable_s == {"train_2 dwell at stop 0": 20.0}
    moved = case.with_timetable({"train_2 dwell at stop 0": 35.0})
    assert moved.free_dwells == () and moved.timetable_s == {}
    first, second = [t for t in moved.trains if t.name == "train_2"]
    assert (first.departure_s, first.run_time_s, first.dwell_s) == (0.0, 90.0, 35.0)
    assert (second.departure_s, second.run_time_s, second.arrival_s) == (125.0, 75.0, 200.0)
    assert second.present_from_s == 125.0 and second.timetabled_departure_s == 110.0
    assert moved.dwell_of(case.free_dwells[0]) == 35.0


@pytest.mark.parametrize(("dwell", "problem"), [
    pytest.param("{min_s: 10.0, max_s: 120.0, start_s: 20.0}",
                 "trains[1].stops[0].dwell_s.max_s: a dwell of 120 s leaves the next section -10 s of running time "
                 "(90 s at its start 20 s): lower max_s below 110 s", id="no running time left"),
    pytest.param("{min_s: 40.0, max_s: 10.0}",
                 "trains[1].stops[0].dwell_s: max_s must be >= min_s (got 10.0 < 40.0)", id="ends before it starts"),
    pytest.param("{min_s: 10.0, max_s: 40.05, start_s: 20.0}",
                 "trains[1].stops[0].dwell_s.max_s: must be a multiple of numerics.time_step_s=0.1 (got 40.05)",
                 id="off the time grid"),
])
def test_a_dwell_window_that_cannot_hold_is_refused_by_its_key_with_the_numbers(write, dwell, problem):
    body = two_trains(extra_2=", departure_s: 0.0, stops: [{station: M, run_time_s: 90.0, dwell_s: " + dwell + "}]")
    path = write(body + STATIONS + "train_defaults: {run_time_s: 200.0}\n")
    assert problems_of(path, "dwell_s") == [f"{path}: {problem}"]


def test_a_longest_dwell_the_next_run_cannot_keep_is_refused(write):
    """[10, 80] s from 20 s leaves the 1000 m after M 90 s at the start but
    30 s at the longest, less than the train needs alone, flat out."""
    body = two_trains(extra_2=", departure_s: 0.0, stops: [{station: M, run_time_s: 90.0, "
                      "dwell_s: {min_s: 10.0, max_s: 80.0, start_s: 20.0}}]")
    path = write(body + STATIONS + "train_defaults: {run_time_s: 200.0}\n")
    problems = problems_of(path, "dwell_s")
    assert len(problems) == 1
    assert re.fullmatch(re.escape(f"{path}: trains[1].stops[0].dwell_s.max_s: at 80 s, trains[1] section 1: 1000 m "
                                  "from 1000 m scheduled in 30 s; alone, flat out, on any supply it needs at least ")
                        + r"\d+\.\d s", problems[0]), problems[0]



SPLIT = ", stops: [{station: M, run_time_s: {min_s: 80.0, max_s: 110.0, start_s: 90.0}, dwell_s: 20.0}]"


def test_a_run_time_window_builds_a_free_split_whose_journey_keeps_its_total(write):
    """train_2: 200 s from 0 s, 90 s to M (free in [80, 110] s), 20 s there:
    the section after M runs 90 s. At 100 s to M it arrives 10 s later,
    departs 10 s later and runs 10 s less: the dwell and both ends kept."""
    case = case_of(write(two_trains(extra_2=", departure_s: 0.0" + SPLIT) + STATIONS
                         + "train_defaults: {run_time_s: 200.0}\n"))
    assert case.free_run_times == (FreeRunTime("train_2", 0, 80.0, 110.0),)
    assert case.timetable_s == {"train_2 run time to stop 0": 90.0}
    moved = case.with_timetable({"train_2 run time to stop 0": 100.0})
    assert moved.free_run_times == () and moved.timetable_s == {}
    first, second = [t for t in moved.trains if t.name == "train_2"]
    assert (first.departure_s, first.run_time_s, first.arrival_s, first.dwell_s) == (0.0, 100.0, 100.0, 20.0)
    assert (second.departure_s, second.run_time_s, second.arrival_s) == (120.0, 80.0, 200.0)
    assert second.present_from_s == 120.0 and second.timetabled_departure_s == 110.0
    assert moved.run_time_of(case.free_run_times[0]) == 100.0


def test_a_free_split_and_a_free_dwell_at_one_stop_both_come_out_of_the_next_run(write):
    """At M both free: 100 s to M and 30 s there leave the next section
    200 - 130 = 70 s; the search moves them one at a time, so each alone
    keeps what the other set."""
    stop = ", stops: [{station: M, run_time_s: {min_s: 80.0, max_s: 110.0, start_s: 90.0}, " \
           "dwell_s: {min_s: 10.0, max_s: 30.0, start_s: 20.0}}]"
    case = case_of(write(two_trains(extra_2=", departure_s: 0.0" + stop) + STATIONS
                         + "train_defaults: {run_time_s: 200.0}\n"))
    moved = case.with_timetable({"train_2 run time to stop 0": 100.0, "train_2 dwell at stop 0": 30.0})
    first, second = [t for t in moved.trains if t.name == "train_2"]
    assert (first.arrival_s, first.dwell_s) == (100.0, 30.0)
    assert (second.departure_s, second.run_time_s, second.arrival_s) == (130.0, 70.0, 200.0)


@pytest.mark.parametrize(("stop", "problem"), [
    pytest.param("run_time_s: {min_s: 80.0, max_s: 190.0, start_s: 90.0}, dwell_s: 20.0",
                 "trains[1].stops[0].run_time_s.max_s: a running time of 190 s leaves the next section -10 s of "
                 "running time (90 s at its start 90 s): lower max_s below 180 s", id="no running time left"),
    pytest.param("run_time_s: {min_s: 80.0, max_s: 150.0, start_s: 90.0}, dwell_s: {min_s: 10.0, max_s: 60.0, "
                 "start_s: 20.0}",
                 "trains[1].stops[0].run_time_s.max_s and dwell_s.max_s: a running time of 150 s and a dwell of "
                 "60 s leave the next section -10 s of running time (90 s at their starts 90 and 20 s): together "
                 "they must take less than 90 s above their starts", id="none left by the two together"),
    pytest.param("run_time_s: {min_s: 100.0, max_s: 80.0}, dwell_s: 20.0",
                 "trains[1].stops[0].run_time_s: max_s must be >= min_s (got 80.0 < 100.0)",
                 id="ends before it starts"),
    pytest.param("run_time_s: {min_s: 80.0, max_s: 110.05, start_s: 90.0}, dwell_s: 20.0",
                 "trains[1].stops[0].run_time_s.max_s: must be a multiple of numerics.time_step_s=0.1 "
                 "(got 110.05)",
                 id="off the time grid"),
    pytest.param("run_time_s: {min_s: 0.0, max_s: 110.0, start_s: 90.0}, dwell_s: 20.0",
                 "trains[1].stops[0].run_time_s.min_s: Input should be greater than 0 (got 0.0)", id="no time at all"),
])
def test_a_run_time_window_that_cannot_hold_is_refused_by_its_key_with_the_numbers(write, stop, problem):
    path = write(two_trains(extra_2=", departure_s: 0.0, stops: [{station: M, " + stop + "}]") + STATIONS
                 + "train_defaults: {run_time_s: 200.0}\n")
    assert problems_of(path, "run_time_s") == [f"{path}: {problem}"]


@pytest.mark.parametrize(("window", "bound", "at", "where"), [
    pytest.param("{min_s: 30.0, max_s: 110.0, start_s: 90.0}", "min_s", 30, "trains[1]: 1180 m from 2180 m",
                 id="the run to the stop"),
    pytest.param("{min_s: 80.0, max_s: 150.0, start_s: 90.0}", "max_s", 150, "trains[1] section 1: 1000 m from 1000 m",
                 id="the run after it"),
])
def test_a_split_end_no_run_can_keep_is_refused(write, window, bound, at, where):
    """At its shortest a free running time is too short for its own run,
    at its longest for the run after the stop (flat out, alone)."""
    path = write(two_trains(extra_2=", departure_s: 0.0, stops: [{station: M, run_time_s: " + window
                            + ", dwell_s: 20.0}]") + STATIONS + "train_defaults: {run_time_s: 200.0}\n")
    problems = problems_of(path, "run_time_s")
    assert len(problems) == 1
    assert re.fullmatch(re.escape(f"{path}: trains[1].stops[0].run_time_s.{bound}: at {at} s, {where} scheduled "
                                  "in 30 s; alone, flat out, on any supply it needs at least ") + r"\d+\.\d s",
                        problems[0]), problems[0]


def services(first_departure: str, extra: str = "") -> str:
    """Two trains of a pattern A -> B, 60 s apart, whose first departure is
    ``first_departure``, and one train the other way at 100 s."""
    return ("trains:\n  - {name: back, origin_m: 2180.0, destination_m: 0.0, departure_s: 100.0}\n"
            "services:\n  - {name: out, stations: [A, B], first_departure_s: " + first_departure
            + ", headway_s: 60.0, count: 2, dwell_s: 0.0, section_run_times_s: [130.0]" + extra + "}\n"
            + STATIONS)


def test_a_pattern_with_a_free_first_departure_moves_all_its_trains_by_one_shift(write):
    """out's first departure free in [0, 40] s from 20 s: out_01 has that
    window, out_02 it shifted by the headway and moves with out_01; the
    case has one free departure, and moving it to 35 s moves out_02 to 95 s."""
    path = write(services("{earliest_s: 0.0, latest_s: 40.0, start_s: 20.0}"))
    loaded = study.load(path).scenarios[0]
    second = loaded.resolved["trains"][2]
    assert (second["name"], second["moves_with"]) == ("out_02", "out_01")
    assert second["departure_s"] == {"earliest_s": 60.0, "latest_s": 100.0, "start_s": 80.0}
    case = study.case_of(loaded)
    assert case.free_departures == (FreeDeparture("out_01", 0.0, 40.0, ("out_02",)),)
    assert case.timetable_s == {"out_01": 20.0}
    moved = case.with_timetable({"out_01": 35.0})
    assert moved.departures_s == {"back": 100.0, "out_01": 35.0, "out_02": 95.0}
    assert [t.timetabled_departure_s for t in moved.trains] == [100.0, 20.0, 80.0]


@pytest.mark.parametrize(("trains", "problem"), [
    pytest.param("[{name: a, departure_s: {earliest_s: 0.0, latest_s: 40.0}}, "
                 "{name: b, departure_s: {earliest_s: 60.0, latest_s: 100.0}, moves_with: c}]",
                 "trains[1].moves_with: 'c' is no other train of the scenario", id="no such train"),
    pytest.param("[{name: a, departure_s: 0.0}, {name: b, departure_s: {earliest_s: 60.0, latest_s: 100.0}, "
                 "moves_with: a}]",
                 "trains[1].moves_with: trains[0] (a) has a fixed departure: name a train whose departure is free "
                 "and moves alone", id="a fixed leader"),
    pytest.param("[{name: a, departure_s: {earliest_s: 0.0, latest_s: 40.0}}, {name: b, departure_s: 60.0, "
                 "moves_with: a}]",
                 "trains[1].departure_s: moves with trains[0] (a), so it needs a window, trains[0]'s shifted: "
                 "e.g. {earliest_s: 0 + offset, latest_s: 40 + offset}", id="a fixed follower"),
    pytest.param("[{name: a, departure_s: {earliest_s: 0.0, latest_s: 40.0}}, "
                 "{name: b, departure_s: {earliest_s: 60.0, latest_s: 110.0}, moves_with: a}]",
                 "trains[1].departure_s: moves with trains[0] (a), so its window must be trains[0]'s shifted by "
                 "one offset, but its earliest_s, latest_s and start are 60, 70, 65 s from trains[0]'s",
                 id="windows of other widths"),
])
def test_a_train_that_cannot_move_with_another_is_refused(write, trains, problem):
    body = "train_defaults: {origin_m: 0.0, destination_m: 2180.0}\ntrains: " + trains + "\n"
    path = write(body)
    assert problems_of(path, "trains\\[1\\]") == [f"{path}: {problem}"]


def test_a_headway_bounds_the_whole_pattern_by_its_nearest_train(write):
    """out_01 free in [0, 40] s from 20 s, out_02 60 s behind it, then a
    fixed train 'mid' from A at 110 s on the same track. A 30 s headway
    holds out_02 by 80 s, so the pattern's first train by 20 s; its
    window bounds it below, and the headway inside the pattern, which
    moves whole, bounds nothing."""
    body = services("{earliest_s: 0.0, latest_s: 40.0, start_s: 20.0}").replace(
        "trains:\n", "trains:\n  - {name: mid, origin_m: 0.0, destination_m: 2180.0, departure_s: 110.0}\n")
    path = write(body + "timetable: {min_headway_s: 30.0}\n")
    case = study.case_of(study.load(path).scenarios[0])
    low, high = timetable.feasible_steps(case, (("out_01", case.step_of(20.0)),), "out_01")
    assert (low, high) == (case.step_of(0.0), case.step_of(20.0))


def test_a_pattern_that_cannot_keep_a_headway_to_a_train_between_its_own_is_refused(write):
    """out_01 free in [0, 40] s, out_02 60 s behind it, a fixed train from A
    at 50 s between them and a 40 s headway: out_01 must leave by 10 s and
    out_02 follow at 90 s or later, so out_01 at 30 s or later. Each window
    alone could keep its headway; the pattern's one shift cannot."""
    body = services("{earliest_s: 0.0, latest_s: 40.0, start_s: 20.0}").replace(
        "trains:\n", "trains:\n  - {name: mid, origin_m: 0.0, destination_m: 2180.0, departure_s: 50.0}\n")
    path = write(body + "timetable: {min_headway_s: 40.0}\n")
    assert problems_of(path, "no departure") == [
        f"{path}: trains[2].departure_s: it and the trains that move with it (trains[3]) must depart by 10 s for "
        "trains[2] to leave trains[0] timetable.min_headway_s 40 s and at 30 s or later for trains[3] to follow "
        "trains[0] by it: no departure of its window does both"]


def test_a_pattern_hemmed_in_by_another_free_train_stays_where_it_is(write):
    """out_01 free in [0, 40] s, out_02 60 s behind it, 'mid' free in
    [0, 100] s from 50 s between them, a 20 s headway. With mid at 50 s the
    pattern's first train may depart in [10, 30] s; with mid moved to 100 s
    out_02 would have to leave at 120 s, out_01 at 60 s, past its window:
    the search leaves out_01 where it stands."""
    body = services("{earliest_s: 0.0, latest_s: 40.0, start_s: 20.0}").replace(
        "trains:\n", "trains:\n  - {name: mid, origin_m: 0.0, destination_m: 2180.0, "
        "departure_s: {earliest_s: 0.0, latest_s: 100.0, start_s: 50.0}}\n")
    case = case_of(write(body + "timetable: {min_headway_s: 20.0}\n"))
    here = ("out_01", case.step_of(20.0))
    assert timetable.feasible_steps(case, (("mid", case.step_of(50.0)), here), "out_01") == (
        case.step_of(10.0), case.step_of(30.0))
    assert timetable.feasible_steps(case, (("mid", case.step_of(100.0)), here), "out_01") == (here[1],) * 2


def test_any_timetable_the_windows_allow_keeps_each_journey_whole(write):
    """train_2 with two stops, each with a free running time and a free
    dwell, and its departure free: at any values in the windows every
    section departs where the one before it arrived plus its dwell, is in
    the circuit from its departure until the next one's, and the journey's
    end moves with the departure alone."""
    stops = (", stops: [{position_m: 1500.0, run_time_s: {min_s: 60.0, max_s: 80.0, start_s: 70.0}, "
             "dwell_s: {min_s: 10.0, max_s: 30.0, start_s: 20.0}}, "
             "{position_m: 800.0, run_time_s: {min_s: 60.0, max_s: 80.0, start_s: 70.0}, "
             "dwell_s: {min_s: 10.0, max_s: 30.0, start_s: 20.0}}]")
    case = case_of(write(two_trains(extra_2=", departure_s: {earliest_s: 0.0, latest_s: 40.0, start_s: 20.0}"
                                    + stops) + "train_defaults: {run_time_s: 260.0}\n"))
    names = list(case.timetable_s)
    assert len(names) == 5
    rng = np.random.default_rng(7)
    bounds = {f.train: (f.earliest_s, f.latest_s) for f in case.free_departures}
    bounds |= {f.name: (f.min_s, f.max_s) for f in case.reshaping}
    for _ in range(20):
        values = {name: float(rng.integers(bounds[name][0], bounds[name][1] + 1)) for name in names}
        parts = [t for t in case.with_timetable(values).trains if t.name == "train_2"]
        assert parts[0].departure_s == values["train_2"]
        assert parts[-1].arrival_s == values["train_2"] + 260.0
        for i, (before, after) in enumerate(zip(parts, parts[1:])):
            assert before.run_time_s == values[f"train_2 run time to stop {i}"]
            assert before.dwell_s == values[f"train_2 dwell at stop {i}"]
            assert after.departure_s == before.arrival_s + before.dwell_s == before.present_until_s
            assert after.present_from_s == after.departure_s
        assert all(t.run_time_s > 0.0 for t in parts)


def test_a_dwell_before_a_free_running_time_is_absorbed_further_on(write):
    """A free dwell at 1500 m, then a stop at 1000 m whose running time is
    free: the section between keeps its running time, so the last section,
    130 s at the starts, absorbs the dwell, and a dwell of 200 s leaves it
    -50 s."""
    stops = (", stops: [{position_m: 1500.0, run_time_s: 60.0, dwell_s: {min_s: 10.0, max_s: 200.0, start_s: 20.0}}, "
             "{position_m: 1000.0, run_time_s: {min_s: 80.0, max_s: 100.0, start_s: 90.0}}]")
    path = write(two_trains(extra_2=", departure_s: 0.0" + stops) + "train_defaults: {run_time_s: 300.0}\n")
    assert problems_of(path, "dwell_s") == [
        f"{path}: trains[1].stops[0].dwell_s.max_s: a dwell of 200 s leaves section 2 -50 s of running time "
        "(130 s at its start 20 s): lower max_s below 150 s"]
