"""The schema's common ground: the strict base class and the number types its fields share."""
from __future__ import annotations

from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field

Positive = Annotated[float, Field(gt=0)]
NonNegative = Annotated[float, Field(ge=0)]
Share = Annotated[float, Field(gt=0, le=1)]


class Strict(BaseModel):
    """Base of every schema class: unknown keys are errors, values are
    frozen, and NaN or infinity is no number a study may give."""
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)
