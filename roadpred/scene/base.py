"""The base of every scene-file section, and the checks several sections share."""

from __future__ import annotations

from typing import Annotated

from pydantic import BaseModel, Field

from roadpred.config import Section
from roadpred.errors import PATH_NAME_PATTERN, PATH_NAME_RULE

#: a name that becomes a file or folder name (roadpred.errors.check_path_name's rule)
PathName = Annotated[str, Field(min_length=1, max_length=100, pattern=rf"^{PATH_NAME_PATTERN}$",
                                description=PATH_NAME_RULE)]


class SceneSection(Section):
    """A table of a scene or mix file (:class:`roadpred.config.Section`)."""


PositiveLength = Annotated[float, Field(gt=0.0)]


def check_ordered(section: BaseModel, *pairs: tuple[str, str]) -> None:
    """Raise a ValueError naming the first ``(low key, high key)`` pair whose high value is below its low."""
    for lo, hi in pairs:
        if getattr(section, hi) < getattr(section, lo):
            raise ValueError(f"{hi} = {getattr(section, hi):g} must be >= {lo} = {getattr(section, lo):g}")
