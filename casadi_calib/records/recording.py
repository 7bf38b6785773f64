"""What a solve records of each recording: its samples, their noise, how they were cut
(sampling, clock offset) and the samples' correlation in time; each with its result.json data
(``to_json``)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from casadi_calib.engine.correlation import SampleCorrelation
from casadi_calib.records.json_types import JsonObject

NOISE_UNITS = "m, rad (poses); rad (joints); N (forces); per message"


@dataclass(frozen=True)
class SamplesInfo:
    """result.json's ``samples`` of one recording: the samples found, the window search's
    summary, and why each dropped candidate was dropped."""

    count: int
    summary: str
    rejected: tuple[str, ...]

    def to_json(self) -> JsonObject:
        return {"count": self.count, "summary": self.summary, "rejected": list(self.rejected)}


@dataclass(frozen=True)
class TimeOffsetRecord:
    """result.json's ``time_offsets`` of one recording: the mocap-minus-joints time offset its
    samples were cut with (s), and whether it was estimated (else the file gave it)."""

    value_s: float
    estimated: bool

    def to_json(self) -> JsonObject:
        return {"value": self.value_s, "unit": "s", "estimated": self.estimated,
                "meaning": "mocap stamps minus joint stamps"}


@dataclass(frozen=True)
class NoiseRecord:
    """result.json's ``noise`` of one recording: where the samples' weights came from
    (``"problem file"`` or ``"data"``), the sigmas the file gave (m, rad, N by key) and the
    noise estimated from the recording per stream (per message: m, rad, rad, N)."""

    source: str
    given: Mapping[str, float]
    estimated: Mapping[str, Mapping[str, object]]
    """Per stream the noise estimate's summary (:meth:`casadi_calib.io.noise.NoiseEstimate.
    summary`: per-message sigmas, messages, effective samples, correlation, dof)."""

    def to_json(self) -> dict[str, object]:
        return {"source": self.source, "given": dict(self.given),
                "estimated": dict(self.estimated), "units": NOISE_UNITS}


@dataclass(frozen=True)
class OffsetSegment:
    """The clock offset of one part of a recording (s from its first joint message; None: the
    part determines no offset) and its 1-sigma (s)."""

    start_s: float
    stop_s: float
    offset_s: float | None
    std_s: float | None

    def to_json(self) -> JsonObject:
        return {"start_s": self.start_s, "stop_s": self.stop_s, "offset_s": self.offset_s,
                "std_s": self.std_s}


@dataclass(frozen=True)
class CorrelationRecord:
    """The samples' correlation in time as the solve found it (:class:`~casadi_calib.engine.
    correlation.SampleCorrelation`), the factor its per-message covariances were scaled by
    (``noise_scale``) and where it was found."""

    found: SampleCorrelation
    noise_scale: float
    source: str

    @property
    def inefficiency_g(self) -> float:
        """``g = 1 + 2 sum_k rho_k`` as result.json writes it (4 decimals)."""
        return round(self.found.inefficiency, 4)

    @property
    def sigma_factor(self) -> float:
        """``sqrt(g)``, the 1-sigma's factor (4 decimals)."""
        return round(float(np.sqrt(max(self.found.inefficiency, 0.0))), 4)

    @property
    def kappa(self) -> float:
        return round(self.found.kappa, 4)

    @property
    def lags(self) -> int:
        return int(self.found.rho.size - 1)

    @property
    def window_s(self) -> float:
        return round(self.found.window_s, 6)

    def to_json(self) -> JsonObject:
        summary: JsonObject = self.found.summary()
        return {**summary, "noise_scale": self.noise_scale, "source": self.source}


@dataclass
class SamplingRecord:
    """result.json's ``sampling`` of one recording: the sampling mode (``static``, ``motion``,
    ``messages``), the samples, the messages per source, the clock offset (s) with its 1-sigma
    (None: not estimated, or not determined) and where it came from, per part of the recording
    its own offset, the window search's summary; when the offset was refined by the fit, the
    speeds' correlation's offset and 1-sigma beside it and how it was found; for motion samples
    their correlation in time. Filled as the solve goes (the clock refined, the correlation
    found)."""

    mode: str
    samples: int
    messages_per_source: dict[str, int]
    time_offset_s: float
    time_offset_std_s: float | None
    time_offset_source: str
    time_offset_segments: list[OffsetSegment]
    summary: str
    time_offset_from_speeds_s: float | None = None
    time_offset_from_speeds_std_s: float | None = None
    time_offset_method: str | None = None
    correlation: CorrelationRecord | None = field(default=None)

    def to_json(self) -> JsonObject:
        out: JsonObject = {
            "mode": self.mode, "samples": self.samples,
            "messages_per_source": dict(self.messages_per_source),
            "time_offset_s": self.time_offset_s, "time_offset_std_s": self.time_offset_std_s,
            "time_offset_source": self.time_offset_source,
            "time_offset_segments": [s.to_json() for s in self.time_offset_segments],
            "summary": self.summary,
        }
        if self.time_offset_method is not None:
            out["time_offset_from_speeds_s"] = self.time_offset_from_speeds_s
            out["time_offset_from_speeds_std_s"] = self.time_offset_from_speeds_std_s
            out["time_offset_method"] = self.time_offset_method
        if self.correlation is not None:
            out["correlation"] = self.correlation.to_json()
        return out
