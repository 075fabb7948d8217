"""The localization plugin's reply: the confidence of the answer in LocalizeReply.confidence,
on the wire like every other field (version 2 of the message)."""

from __future__ import annotations

import msgpack
import pytest

from vmrt import codec
from vmrt import messages as m
from vmrt.errors import DecodeError
from vmrt.memory.localization import LocalizationResult, PairResult
from vmrt_plugins.localization import reply_from_result


def _result(key_id, confidence, pairs):
    return LocalizationResult(
        key_id=key_id, rule="single_candidate" if key_id is not None else "not_localized",
        direction_set="forward" if key_id is not None else None,
        candidates=(key_id,) if key_id is not None else (), pairs=pairs, constant_plane_distances=None,
        path_costs=None, shortlist=None, target=None, mode="retrieval",
        timings_ms={"extract": 1.0, "retrieve": 1.0, "verify": 1.0, "decide": 1.0, "total": 4.0},
        confidence=confidence)


def test_the_reply_carries_the_confidence_and_it_round_trips():
    pairs = [PairResult(3, 120, 1, 0.4, (0.0, 0.0, 0.4), 0.01, 150, None, 0.93),
             PairResult(4, 40, -1, 0.9, (0.0, 0.0, -0.9), 0.02, 90, None, float("nan"))]
    rep = reply_from_result(_result(3, 0.93, pairs))
    assert rep.ok and rep.key_image == 3 and rep.confidence == pytest.approx(0.93)
    assert "confidence 0.93" in rep.text
    assert rep.candidates[0]["confidence"] == pytest.approx(0.93) and rep.candidates[1]["confidence"] is None
    assert rep.candidates[0]["chosen"] and not rep.candidates[1]["chosen"]
    assert all("localization_confidence" not in c for c in rep.candidates)
    back = codec.decode(*codec.encode(rep))
    assert back == rep and back.confidence == pytest.approx(0.93)


def test_not_localized_says_why_and_keeps_the_best_confidence():
    weak = reply_from_result(_result(None, 0.21, [PairResult(5, 12, 1, 0.3, (0, 0, 0.3), 0.0, 40, None, 0.21)]))
    assert not weak.ok and weak.key_image is None and weak.confidence == pytest.approx(0.21)
    assert "confident enough" in weak.text
    none = reply_from_result(_result(None, 0.0, [PairResult(5, 4)]), mu=8)
    assert not none.ok and none.confidence == 0.0 and "mu = 8" in none.text


def test_a_confidence_outside_0_1_or_a_version_1_header_does_not_decode():
    header, payload = codec.encode(m.LocalizeReply(ok=True, key_image=1, confidence=0.5))
    kind, version, values = msgpack.unpackb(header, raw=False, strict_map_key=False)
    assert (kind, version) == ("vmrt.LocalizeReply", 2)
    values[-1] = 1.5
    with pytest.raises(DecodeError, match="confidence"):
        codec.decode(msgpack.packb([kind, version, values], use_bin_type=True), payload)
    # a sender of version 1 (no confidence) is refused by name, not misread
    with pytest.raises(DecodeError, match="version 1"):
        codec.decode(msgpack.packb([kind, 1, values[:-1]], use_bin_type=True), payload)
