"""``casadi-calib check``: a problem's recordings opened and their topics checked, unsolved."""

from __future__ import annotations

import warnings

from casadi_calib.errors import CalibWarning, DataError, collecting
from casadi_calib.io import Recording
from casadi_calib.kinds import kind_named
from casadi_calib.pipeline import naming
from casadi_calib.problem_file.declarations import Topic
from casadi_calib.problem_file.spec import ProblemSpec


def check_data(spec: ProblemSpec) -> str:
    """Open every recording of ``spec``, check that its topics are there with a usable type,
    and read and cut them into samples as ``solve`` does (bad messages, missing joints, too
    few static windows are the same errors); :class:`DataError` naming the file, key and topic
    otherwise. Returns a one-line summary with the number of samples of each recording."""
    if not spec.bags:
        return "no recordings"
    expected = {
        key.name: key.type.types
        for key in kind_named(spec.kind).table_keys("data")
        if isinstance(key.type, Topic)
    }
    counts = []
    for key, paths in spec.bags.items():
        with Recording(paths) as rec:
            topics = rec.topics
        for role, topic in spec.topics.items():
            if role not in expected:
                continue
            if topic not in topics:
                raise DataError(
                    f"{spec.path}: data.{role}: topic {topic!r} is not in {rec.source} "
                    f"(data.{key}); it has {', '.join(sorted(topics))}"
                )
            if topics[topic] not in expected[role]:
                raise DataError(
                    f"{spec.path}: data.{role}: topic {topic} in {rec.source} has type "
                    f"{topics[topic]}, expected {' or '.join(expected[role])}"
                )
        counts.append(f"{len(paths)} bag{'s' if len(paths) > 1 else ''} in data.{key}")
    with naming(spec), collecting() as caught:
        samples = kind_named(spec.kind).samples(spec)
    for notice in caught:  # the package's other warnings (no compiler, ...) reach the host
        if not issubclass(notice.category, CalibWarning):
            warnings.warn(notice.message, notice.category, stacklevel=2)
    windows = [f"{len(s.windows)} {name} samples" for name, s in samples.items()]
    repaired = sum("stamps repaired" in n.message for n in caught)
    note = f" (stamps repaired on {repaired} topics: see solve)" if repaired else ""
    return ", ".join(counts) + ", topics found; " + ", ".join(windows) + note
