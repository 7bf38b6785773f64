"""io/requests: what each request asks of its topic (``request_key``: requests with the same
key share one pass over the topic's messages), and a TF lookup's defaults."""

from __future__ import annotations

from casadi_calib.io.requests import (
    JointTopic,
    PoseTopic,
    TfLookup,
    WrenchTopic,
    request_key,
)


def test_each_request_kind_has_its_key() -> None:
    assert request_key(PoseTopic("/tool")) == ("PoseTopic",)
    assert request_key(WrenchTopic("/ft")) == ("WrenchTopic",)
    assert request_key(JointTopic("/joints")) == ("JointTopic", None)
    assert request_key(JointTopic("/joints", ["j2", "j1"])) == ("JointTopic", ("j2", "j1"))
    assert request_key(TfLookup("tool", "world")) == ("TF",)
    assert request_key(TfLookup("ee", "base", ("/tf",), 0.1)) == ("TF",)


def test_a_tf_lookup_reads_both_tf_topics_without_a_gap_limit() -> None:
    lookup = TfLookup("tool", "world")
    assert (lookup.topics, lookup.max_gap_s) == (("/tf", "/tf_static"), None)
