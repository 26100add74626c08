"""The study schema: the single source of truth for keys, units and defaults.

A study file holds one scenario's configuration plus an optional ``sweep``
that varies any of its values (:mod:`pipeline.study.sweep`). Every scenario is
validated before any compute starts; all problems are collected and reported
as ``file: dotted.path: message (got value)``.

The schema is split by what it holds, each module importing only those
before it here: ``base`` (the strict base class, number types), ``trains``,
``feeding``, ``line``, ``numerics`` (time step, baseline driver, optimiser),
``timetable`` (headway and latest arrival, the checks of free departures),
``scenario`` (one scenario and its cross-block checks), ``errors`` (problems
as the user wrote them), ``study_blocks`` (calibration, services,
references), ``validation``
(scenarios validated, train defaults merged). Every name is importable from
``pipeline.config`` itself.
"""

from pipeline.config.base import (  # noqa: F401
    NonNegative,
    Positive,
    Share,
    Strict,
)
from pipeline.config.errors import (  # noqa: F401
    StudyError,
    describe_errors,
    locate,
)
from pipeline.config.feeding import (  # noqa: F401
    Feeding,
    Inverter,
    Storage,
    Substation,
)
from pipeline.config.line import (  # noqa: F401
    ROECKL_SMALLEST_RADIUS_M,
    Curve,
    Line,
    ProfilePoint,
    Station,
    Tunnel,
    roeckl_permille,
)
from pipeline.config.numerics import (  # noqa: F401
    BaselineDriver,
    Numerics,
    Optimizer,
)
from pipeline.config.scenario import (  # noqa: F401
    Scenario,
    Section,
    least_time_s,
    passing_problems,
    passing_section,
    route_problems,
    sections,
    substation_problems,
)
from pipeline.config.study_blocks import (  # noqa: F401
    Calibration,
    CalibrationCase,
    CalibrationParameter,
    Reference,
    Service,
    expand_services,
)
from pipeline.config.timetable import (  # noqa: F401
    Timetable,
    departure_range_s,
    following_pairs,
    timetable_problems,
)
from pipeline.config.trains import (  # noqa: F401
    Car,
    DavisResistance,
    DepartureWindow,
    DwellWindow,
    ForceTable,
    JnrEmuResistance,
    ParametricBrake,
    ParametricTraction,
    PassingPoint,
    PowerLimited,
    RunTimeWindow,
    Stop,
    Train,
    TunnelResistance,
)
from pipeline.config.validation import (  # noqa: F401
    apply_train_defaults,
    deep_merge,
    schedule_problems,
    validate_scenario,
)
