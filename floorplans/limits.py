"""The bounds every input is held to, and the bounded field types that enforce them.

One absurd number must not be able to exhaust the service (a target at 1e308 m once made a clearance grid
grow without end), so every length, count and string that reaches the planner or the database has a limit,
and text is normalised the same way everywhere. The floor-plan format and the service's request schemas
use these types; the README lists the limits.
"""

from __future__ import annotations

import unicodedata
from typing import Annotated

from pydantic import AfterValidator, Field, StringConstraints

#: |x| and |y| of anything on a plan (obstacle centres, wall ends, destinations, spots, chair poses), in the
#: plan's units — metres; a building a kilometre across is far larger than any care home.
MAX_COORDINATE = 1_000.0
#: Largest side of a plan's bounding box, in its units: the routing grid's size follows from it.
MAX_EXTENT = 500.0
#: Smallest and largest obstacle radius / wall thickness (1 mm, 100 m).
MIN_SIZE = 1e-3
MAX_SIZE = 100.0
#: Headings (radians) are normalised where they are compared; beyond this they are typos.
MAX_ANGLE = 100.0
#: Per plan.
MAX_OBSTACLES = 10_000
MAX_WALLS = 10_000
MAX_DESTINATIONS = 1_000
MAX_SPOTS_PER_DESTINATION = 100
MAX_SPOTS = 2_000
#: Chair geometry, in the plan's units (the paper's examples use a 5-unit wheelbase) and rad/s.
WHEELBASE_RANGE = (0.05, 10.0)
WHEEL_RADIUS_RANGE = (0.01, 5.0)
ETA_RANGE = (0.01, 10.0)
MAX_WHEEL_SPEED = 100.0  # rad/s: a 0.17 m wheel at 100 rad/s is 17 m/s, far past any wheelchair
#: Controller parameters (dimensionless α, β in m², χ in m).
GAIN_RANGE = (1e-9, 1e6)
#: Text, in characters (after NFC normalisation).
MAX_NAME = 100  # chair, destination, routine names
MAX_LABEL = 200  # obstacle and wall labels, plan names, routine labels
MAX_REASON = 500  # stop, skip and cancel reasons
#: A string quoted back in an error message is cut to this many characters.
MAX_EXCERPT = 80
#: Ids are SQL BIGINT: a path or body id beyond this cannot name anything.
MAX_ID = 2**63 - 1


def clean_text(value: str) -> str:
    """``value`` in Unicode NFC, refused when it holds a control character or a lone surrogate.

    NFC so that "café" typed on two keyboards (precomposed é, or e + combining accent) is one name; control
    characters (NUL, escapes, line breaks) and surrogates (not text at all, and not storable as UTF-8) are
    refused rather than stripped, so nothing is stored that the user did not see.
    """
    for position, char in enumerate(value):
        category = unicodedata.category(char)
        if category == "Cs":
            raise ValueError(f"holds a lone surrogate U+{ord(char):04X} at position {position}, which is not text")
        if category == "Cc":
            raise ValueError(f"holds the control character U+{ord(char):04X} at position {position}")
    return unicodedata.normalize("NFC", value)


def excerpt(value: object, limit: int = MAX_EXCERPT) -> str:
    """``repr`` of ``value`` cut to about ``limit`` characters, for error messages."""
    text = repr(value)
    return text if len(text) <= limit else f"{text[: limit - 1]}… ({len(text)} characters)"


Name = Annotated[str, StringConstraints(max_length=MAX_NAME), AfterValidator(clean_text)]
Label = Annotated[str, StringConstraints(max_length=MAX_LABEL), AfterValidator(clean_text)]
Reason = Annotated[str, StringConstraints(max_length=MAX_REASON), AfterValidator(clean_text)]

Coordinate = Annotated[float, Field(ge=-MAX_COORDINATE, le=MAX_COORDINATE, allow_inf_nan=False)]
Angle = Annotated[float, Field(ge=-MAX_ANGLE, le=MAX_ANGLE, allow_inf_nan=False)]
Size = Annotated[float, Field(ge=MIN_SIZE, le=MAX_SIZE, allow_inf_nan=False)]
Gain = Annotated[float, Field(ge=GAIN_RANGE[0], le=GAIN_RANGE[1], allow_inf_nan=False)]
Id = Annotated[int, Field(ge=1, le=MAX_ID)]
