"""The baseline driver's tuning, where it cannot keep the timetable: the message says why."""
from __future__ import annotations

import dataclasses
import re
from pathlib import Path

from pipeline.model import baseline
from pipeline.study import loading as study

ROOT = Path(__file__).resolve().parents[2]


def paper_case():
    spec = study.load(ROOT / "studies" / "paper_cases.yaml").scenarios[0]
    return spec.case


def test_a_stop_missed_on_a_schedule_it_can_keep_is_not_called_late():
    """A section 130 s long that flat out takes less, its tuned driver 2.79 m
    short: the message says where it ended and what to raise, not that it
    is late."""
    message = baseline._missed_stop(paper_case(), 0, 2.79, 0.0)
    assert re.fullmatch(r"train_1 section 0: 130 s scheduled, \d+\.\d s at the least, but the tuned driver ends "
                        r"2\.79 m from its stop at 0\.00 m/s, outside optimizer\.position_tolerance_m \(0\.5\) or "
                        r"speed_tolerance_mps \(0\.05\): raise baseline_driver\.tuning_passes \(the other trains' "
                        r"set points move its stop\) or lower numerics\.time_step_s", message), message


def test_a_section_scheduled_below_its_least_time_is_late():
    case = paper_case()
    short = dataclasses.replace(case.trains[1], run_time_s=60.0, present_until_s=case.trains[1].departure_s + 60.0)
    tuned = baseline.tune(dataclasses.replace(case, trains=(case.trains[0], short)))
    assert tuned.status == "infeasible"
    assert re.search(r"train_2 section 0: 60 s scheduled, \d+\.\d s at the least, late even holding the speed "
                     r"limit to the braking point", tuned.message), tuned.message
