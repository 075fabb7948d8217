"""Comparing two recordings key by key (the regression test of ``vmrt replay --check``).

For every compared key the messages of both files are paired in order, the i-th
recorded with the (i + shift)-th fresh one; a pair differs when any field not ignored
differs: numbers beyond ``|a - b| <= atol + rtol * |b|`` (arrays elementwise, NaN equal
to NaN), strings, bools, bytes and shapes exactly.

The shift (at most ``max_shift`` either way, smallest first) absorbs where the two
recordings start: a recorder joining a session a moment after the publishers misses a
different number of each key's first messages, so the recorded outputs are a window of
what the plugin sent. A key is reproduced when no pair differs and at most
``max_shift`` messages on either side are left unpaired (at the start or end).

Beside the verdict, every key reports how close its pairs are: the largest ``|a - b|`` of
each numeric field over all pairs (``KeyDiff.max_abs``, list indices folded: ``points``,
not ``points[3]``), within the tolerance or not, to state a tolerance from a measurement.
"""

from __future__ import annotations

import dataclasses
import re
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from vmrt.messages import Message

#: never compared by default: the session clock and counters. A message's own
#: ``WALL_TIME`` fields (how long a node spent, not what it gave: they differ on every run)
#: are never compared either, whatever ``ignore`` says.
DEFAULT_IGNORE = ("stamp", "seq")
_INDEX = re.compile(r"\[\d+\]")


@dataclass
class KeyDiff:
    key: str
    expected: int  # messages in the reference
    actual: int  # messages in the fresh run
    differing: int = 0  # paired messages with at least one difference
    shift: int = 0  # fresh index - recorded index of the pairs
    unpaired_expected: int = 0
    unpaired_actual: int = 0
    max_shift: int = 0
    examples: list[str] = field(default_factory=list)  # "#i field.path: a != b"
    fields: dict[str, int] = field(default_factory=dict)  # field path -> differing pairs
    max_abs: dict[str, float] = field(default_factory=dict)  # numeric field path -> largest |a - b| of the pairs

    @property
    def largest(self) -> tuple[str, float]:
        """(field, |a - b|) of the largest numeric difference over the pairs; ("", 0.0) if none."""
        if not self.max_abs:
            return "", 0.0
        k = max(self.max_abs, key=lambda f: self.max_abs[f])
        return k, self.max_abs[k]

    @property
    def ok(self) -> bool:
        return (self.differing == 0 and self.expected > 0 and self.unpaired_expected <= self.max_shift
                and self.unpaired_actual <= self.max_shift)


def diff_values(a: Any, b: Any, path: str, *, atol: float, rtol: float, ignore: set[str], out: list[tuple[str, str]],
                spread: dict[str, float] | None = None) -> None:
    """Append ``(field path, description)`` for every difference between ``a`` and ``b``;
    with ``spread``, also keep there the largest ``|a - b|`` of each numeric field (equal
    values, infinities and NaN included, count as 0; NaN against a number as inf)."""
    if isinstance(a, Message) and isinstance(b, Message):
        if type(a) is not type(b):
            out.append((path or "<type>", f"{a.TYPE} != {b.TYPE}"))
            return
        wall = type(a).WALL_TIME
        for f in dataclasses.fields(a):
            if f.name in ignore or f.name in wall:
                continue
            diff_values(getattr(a, f.name), getattr(b, f.name), f"{path}.{f.name}" if path else f.name,
                        atol=atol, rtol=rtol, ignore=ignore, out=out, spread=spread)
        return
    if isinstance(a, (bytes, bytearray)) or isinstance(b, (bytes, bytearray)):
        if bytes(a) != bytes(b):
            out.append((path, f"{len(a)} bytes != {len(b)} bytes" if len(a) != len(b) else "bytes differ"))
        return
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b), key=str):
            if k not in a or k not in b:
                out.append((f"{path}.{k}", "missing on one side"))
            else:
                diff_values(a[k], b[k], f"{path}.{k}", atol=atol, rtol=rtol, ignore=set(), out=out, spread=spread)
        return
    numeric = (int, float, np.ndarray, np.generic)
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)) and not all(
            isinstance(x, numeric) and not isinstance(x, bool) for x in list(a) + list(b)):
        if len(a) != len(b):
            out.append((path, f"length {len(a)} != {len(b)}"))
            return
        for i, (x, y) in enumerate(zip(a, b)):
            diff_values(x, y, f"{path}[{i}]", atol=atol, rtol=rtol, ignore=set(), out=out, spread=spread)
        return
    if isinstance(a, (bool, str, type(None))) or isinstance(b, (bool, str, type(None))):
        if a != b:
            out.append((path, f"{a!r} != {b!r}"))
        return
    try:
        xa, xb = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    except (TypeError, ValueError):
        if a != b:
            out.append((path, f"{a!r} != {b!r}"))
        return
    if xa.shape != xb.shape:
        out.append((path, f"shape {xa.shape} != {xb.shape}"))
        return
    if spread is not None and xa.size:
        with np.errstate(invalid="ignore"):  # inf - inf
            d = np.where((xa == xb) | (np.isnan(xa) & np.isnan(xb)), 0.0, np.abs(xa - xb))
        d = float(np.max(np.where(np.isnan(d), np.inf, d)))
        k = _INDEX.sub("", path)
        spread[k] = max(spread.get(k, 0.0), d)
    close = np.isclose(xa, xb, atol=atol, rtol=rtol, equal_nan=True)
    if not bool(np.all(close)):
        err = float(np.nanmax(np.abs(xa - xb)[~close])) if xa.ndim else abs(float(xa) - float(xb))
        out.append((path, f"{a!r} != {b!r}" if xa.size == 1 else f"{int((~close).sum())} of {xa.size} "
                                                                 f"elements differ (max {err:.3g})"))


def _differs(x: Message, y: Message, atol: float, rtol: float, ign: set[str]) -> bool:
    out: list[tuple[str, str]] = []
    diff_values(x, y, "", atol=atol, rtol=rtol, ignore=ign, out=out)
    return bool(out)


def best_shift(e: list[Message], a: list[Message], *, max_shift: int, atol: float, rtol: float, ign: set[str],
               probe: int = 20) -> int:
    """The shift (fresh - recorded index) with the fewest differing plus unpaired messages
    (differences estimated on the first ``probe`` pairs; ties: the smaller shift)."""
    best, best_score = 0, None
    for s in sorted(range(-max_shift, max_shift + 1), key=abs):
        idx = [i for i in range(len(e)) if 0 <= i + s < len(a)]
        if not idx:
            continue
        n_diff = sum(_differs(e[i], a[i + s], atol, rtol, ign) for i in idx[:probe])
        score = (n_diff / min(len(idx), probe) * len(idx) + len(e) + len(a) - 2 * len(idx), abs(s))
        if best_score is None or score < best_score:
            best, best_score = s, score
    return best


def compare_streams(expected: dict[str, list[Message]], actual: dict[str, list[Message]], *, atol: float = 1e-6,
                    rtol: float = 1e-6, ignore: tuple[str, ...] | list[str] = DEFAULT_IGNORE,
                    max_shift: int = 5, max_examples: int = 5) -> list[KeyDiff]:
    """Per key of ``expected``: counts and field-level differences against ``actual``."""
    ign = set(ignore)
    report = []
    for key in sorted(expected):
        e, a = expected[key], actual.get(key, [])
        s = best_shift(e, a, max_shift=max_shift, atol=atol, rtol=rtol, ign=ign)
        idx = [i for i in range(len(e)) if 0 <= i + s < len(a)]
        d = KeyDiff(key, len(e), len(a), shift=s, unpaired_expected=len(e) - len(idx),
                    unpaired_actual=len(a) - len(idx), max_shift=max_shift)
        for i in idx:
            x, y = e[i], a[i + s]
            diffs: list[tuple[str, str]] = []
            diff_values(x, y, "", atol=atol, rtol=rtol, ignore=ign, out=diffs, spread=d.max_abs)
            if diffs:
                d.differing += 1
                for p, _ in diffs:
                    d.fields[p] = d.fields.get(p, 0) + 1
                if len(d.examples) < max_examples:
                    d.examples.append(f"#{i} " + "; ".join(f"{p}: {s}" for p, s in diffs[:3]))
        report.append(d)
    return report
