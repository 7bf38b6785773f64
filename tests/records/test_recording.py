"""records/recording.py and frames.py: samples, time offsets, noise, sampling and correlation
records against their result.json data written out by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from casadi_calib.engine.correlation import SampleCorrelation
from casadi_calib.records.frames import FramePair, ZeroPoseFrame
from casadi_calib.records.recording import (
    CorrelationRecord,
    NoiseRecord,
    OffsetSegment,
    SamplesInfo,
    SamplingRecord,
    TimeOffsetRecord,
)


def test_samples_time_offset_noise_and_frames() -> None:
    assert SamplesInfo(3, "3 windows", ("too short",)).to_json() == {
        "count": 3, "summary": "3 windows", "rejected": ["too short"]}
    assert TimeOffsetRecord(-0.004, True).to_json() == {
        "value": -0.004, "unit": "s", "estimated": True,
        "meaning": "mocap stamps minus joint stamps"}
    noise = NoiseRecord("data", {}, {"base": {"dof": 12.0}})
    assert noise.to_json() == {"source": "data", "given": {}, "estimated": {"base": {"dof": 12.0}},
                               "units": "m, rad (poses); rad (joints); N (forces); per message"}
    assert FramePair("{b}", "{a}").to_json() == {"parent": "{b}", "child": "{a}"}
    assert ZeroPoseFrame("the zero pose", "base", "seg").to_json() == {
        "meaning": "the zero pose", "vicon_subject": "base", "vicon_segment": "seg"}


def _sampling() -> SamplingRecord:
    return SamplingRecord("motion", 12, {"joints": 100, "tool": 50}, 0.002, 0.0005, "estimated",
                          [OffsetSegment(0.0, 9.0, 0.0021, None)], "12 samples")


def test_sampling_adds_the_refined_clock_and_the_correlation_when_found() -> None:
    """rho = (1, 0.5, 0.25) at 10 ms: g = 1 + 2 (0.5 + 0.25) = 2.5, sqrt(g) = 1.5811,
    kappa = 1 + 2 (0.25 + 0.0625) = 1.625, 2 lags over 20 ms."""
    record = _sampling()
    base = {"mode": "motion", "samples": 12, "messages_per_source": {"joints": 100, "tool": 50},
            "time_offset_s": 0.002, "time_offset_std_s": 0.0005,
            "time_offset_source": "estimated",
            "time_offset_segments": [{"start_s": 0.0, "stop_s": 9.0, "offset_s": 0.0021,
                                      "std_s": None}],
            "summary": "12 samples"}
    assert record.to_json() == base and list(record.to_json()) == list(base)
    record.time_offset_from_speeds_s, record.time_offset_from_speeds_std_s = 0.002, 0.0005
    record.time_offset_s, record.time_offset_std_s = 0.0025, 0.0002
    record.time_offset_method = "fit"
    found = SampleCorrelation(np.array([1.0, 0.5, 0.25]), 0.01)
    record.correlation = CorrelationRecord(found, 1.3, "residuals")
    c = record.correlation
    assert (c.inefficiency_g, c.kappa, c.lags) == (2.5, 1.625, 2)
    assert c.sigma_factor == round(math.sqrt(2.5), 4) and c.window_s == pytest.approx(0.02)
    got = record.to_json()
    assert list(got)[len(base):] == ["time_offset_from_speeds_s", "time_offset_from_speeds_std_s",
                                     "time_offset_method", "correlation"]
    assert (got["time_offset_s"], got["time_offset_std_s"]) == (0.0025, 0.0002)
    assert (got["time_offset_from_speeds_s"], got["time_offset_from_speeds_std_s"],
            got["time_offset_method"]) == (0.002, 0.0005, "fit")
    assert got["correlation"] == {
        "inefficiency_g": 2.5, "sigma_factor": 1.5811, "kappa": 1.625, "lags": 2,
        "window_s": 0.02, "period_s": 0.01, "rho": [0.5, 0.25], "saturated": False,
        "noise_scale": 1.3, "source": "residuals"}
