"""The type of JSON data as the records write it (result.json, --json): no ``Any``.

``Json`` is what :func:`json.dumps` takes after :func:`casadi_calib.outputs.json_data.plain`;
read-only containers (``Mapping``, ``Sequence``) so that a ``dict[str, float]`` is one.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TypeAlias

Json: TypeAlias = bool | int | float | str | Sequence["Json"] | Mapping[str, "Json"] | None
JsonObject: TypeAlias = dict[str, Json]
