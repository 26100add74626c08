"""What a timetable must keep where its departures are free: the block, and the checks of its bounds."""
from __future__ import annotations

from pydantic import Field

from pipeline.config.base import NonNegative, Strict
from pipeline.config.trains import Train


class Timetable(Strict):
    """Bounds a timetable keeps, fixed or free (pipeline.optimize.timetable
    holds them while it moves free departures)."""
    min_headway_s: NonNegative | None = Field(None, description=(
        "Least time between the departures of two following trains on the same track: the same direction "
        "from the same origin_m, in the order of their given (or initial) departures; none for no bound [s]."))
    latest_arrival_s: NonNegative | None = Field(None, description=(
        "No train arrives at its destination later than this, at any departure its window allows; none "
        "for no bound [s]."))


def departure_range_s(train: Train) -> tuple[float, float]:
    """The earliest and latest departure of a train: its window's, or its fixed departure twice. [s]"""
    window = train.departure_window
    return (window.earliest_s, window.latest_s) if window is not None else (train.departure_s,) * 2


def following_pairs(trains: list[Train]) -> list[tuple[int, int]]:
    """(leader, follower) indices of consecutive trains on the same track:
    grouped by direction and origin, each group in the order of its initial
    departures (ties by their order in the list)."""
    tracks: dict[tuple[bool, float], list[int]] = {}
    for j, train in enumerate(trains):
        tracks.setdefault((train.destination_m > train.origin_m, train.origin_m), []).append(j)
    pairs = []
    for members in tracks.values():
        members.sort(key=lambda j: (trains[j].initial_departure_s, j))
        pairs += list(zip(members, members[1:]))
    return pairs


def headway_problems(trains: list[Train], min_headway_s: float) -> list[str]:
    """Following trains whose windows cannot keep ``min_headway_s`` apart.

    Along each track the earliest departure a train can take is its
    window's start or its leader's earliest plus the headway, whichever is
    later; the chain cannot hold where that passes the window's end.
    """
    earliest = {j: departure_range_s(t)[0] for j, t in enumerate(trains)}
    problems = []
    for leader, follower in following_pairs(trains):
        low, high = departure_range_s(trains[follower])
        needed = earliest[leader] + min_headway_s
        if needed > high + 1e-9:
            problems.append(
                f"trains[{follower}].departure_s: timetable.min_headway_s {min_headway_s:g} s after "
                f"trains[{leader}] (on the same track, departing at {earliest[leader]:g} s at the earliest) needs "
                f"a departure at {needed:g} s or later, but it departs by {high:g} s at the latest")
        earliest[follower] = max(low, needed)
    return problems


def moving_headway_problems(trains: list[Train], min_headway_s: float) -> list[str]:
    """Trains that move together (moves_with) whose one shift cannot keep
    ``min_headway_s`` to every neighbour outside them on the same track: a
    neighbour before one of them bounds the group's departure below, one
    after another above, each member at its own offset (a free neighbour
    at its most accommodating end). headway_problems checks each train's
    window alone, which two bounds through different members can pass."""
    index = {t.name: j for j, t in enumerate(trains)}
    members: dict[int, list[int]] = {}
    for j, train in enumerate(trains):
        if train.moves_with is not None and train.moves_with in index:
            members.setdefault(index[train.moves_with], []).append(j)
    problems = []
    for leader, followers in members.items():
        group = {leader, *followers}
        offset = {m: trains[m].initial_departure_s - trains[leader].initial_departure_s for m in group}
        low, high = departure_range_s(trains[leader])
        why_low = why_high = None
        for a, b in following_pairs(trains):
            if a in group and b not in group:  # b follows a member: the group by b's latest less the headway
                bound = departure_range_s(trains[b])[1] - min_headway_s - offset[a]
                if bound < high:
                    high, why_high = bound, (b, a)
            if b in group and a not in group:  # a member follows a: the group from a's earliest plus it
                bound = departure_range_s(trains[a])[0] + min_headway_s - offset[b]
                if bound > low:
                    low, why_low = bound, (a, b)
        if low > high + 1e-9:
            reasons = [f"by {high:g} s for trains[{m}] to leave trains[{other}] timetable.min_headway_s "
                       f"{min_headway_s:g} s" for other, m in [why_high] if why_high]
            reasons += [f"at {low:g} s or later for trains[{m}] to follow trains[{other}] by it"
                        for other, m in [why_low] if why_low]
            problems.append(f"trains[{leader}].departure_s: it and the trains that move with it "
                            f"({', '.join(f'trains[{m}]' for m in sorted(followers))}) must depart "
                            f"{' and '.join(reasons)}: no departure of its window does both")
    return problems


def arrival_problems(trains: list[Train], latest_arrival_s: float) -> list[str]:
    """Trains that would arrive after ``latest_arrival_s`` at the latest departure their window allows."""
    problems = []
    for j, train in enumerate(trains):
        latest = departure_range_s(train)[1]
        if latest + train.run_time_s > latest_arrival_s + 1e-9:
            what = "departure_s.latest_s" if train.departure_window is not None else "departure_s"
            problems.append(f"trains[{j}].{what}: departing at {latest:g} s, with run_time_s {train.run_time_s:g} s "
                            f"it arrives at {latest + train.run_time_s:g} s, after timetable.latest_arrival_s "
                            f"({latest_arrival_s:g} s)")
    return problems


def fixed_arrival_problems(trains: list[Train]) -> list[str]:
    """Stops with a fixed arrival time on a train whose departure is free:
    the free departure moves the whole train, which a fixed time cannot."""
    problems = []
    for j, train in enumerate(trains):
        window = train.departure_window
        if window is None:
            continue
        problems += [f"trains[{j}].stops[{i}].arrival_s: {stop.arrival_s:g} s is fixed, but trains[{j}].departure_s "
                     f"is free from {window.earliest_s:g} to {window.latest_s:g} s and moves the whole train with "
                     f"it: give this stop's run_time_s instead"
                     for i, stop in enumerate(train.stops) if stop.arrival_s is not None]
    return problems


def moves_with_problems(trains: list[Train]) -> list[str]:
    """Trains whose moves_with names no train, a train that does not move
    alone, or a train whose window is not this one's shifted by one offset
    (the two could not move by the same shift through both windows)."""
    index = {t.name: j for j, t in enumerate(trains)}
    problems = []
    for j, train in enumerate(trains):
        if train.moves_with is None:
            continue
        where = f"trains[{j}].moves_with"
        k = index.get(train.moves_with)
        if k is None or k == j:
            problems.append(f"{where}: {train.moves_with!r} is no other train of the scenario")
            continue
        leader = trains[k]
        if leader.departure_window is None or leader.moves_with is not None:
            problems.append(f"{where}: trains[{k}] ({leader.name}) "
                            + ("has a fixed departure" if leader.departure_window is None
                               else f"moves with {leader.moves_with!r} itself")
                            + ": name a train whose departure is free and moves alone")
            continue
        own, theirs = train.departure_window, leader.departure_window
        if own is None:
            problems.append(f"trains[{j}].departure_s: moves with trains[{k}] ({leader.name}), so it needs a window, "
                            f"trains[{k}]'s shifted: e.g. {{earliest_s: {theirs.earliest_s:g} + offset, latest_s: "
                            f"{theirs.latest_s:g} + offset}}")
            continue
        offsets = [a - b for a, b in ((own.earliest_s, theirs.earliest_s), (own.latest_s, theirs.latest_s),
                                      (own.initial_s, theirs.initial_s))]
        if max(offsets) - min(offsets) > 1e-9:
            problems.append(f"trains[{j}].departure_s: moves with trains[{k}] ({leader.name}), so its window must be "
                            f"trains[{k}]'s shifted by one offset, but its earliest_s, latest_s and start are "
                            f"{', '.join(f'{d:g}' for d in offsets)} s from trains[{k}]'s")
    return problems


def timetable_problems(trains: list[Train], timetable: Timetable) -> list[str]:
    """Every bound of ``timetable`` and every free departure that cannot hold, one line each."""
    problems = fixed_arrival_problems(trains) + moves_with_problems(trains)
    if timetable.min_headway_s is not None:
        problems += headway_problems(trains, timetable.min_headway_s)
        problems += moving_headway_problems(trains, timetable.min_headway_s)
    if timetable.latest_arrival_s is not None:
        problems += arrival_problems(trains, timetable.latest_arrival_s)
    return problems
