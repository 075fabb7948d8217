"""Localization plugin: Algorithm 2 against a visual memory, as a Zenoh queryable.

Service ``localization/localize`` (LocalizeRequest -> LocalizeReply): the request's image,
or, when it carries none, the latest camera frame, is localized against the memory
(``params.memory``, a folder written by ``vmrt memory build``), with the request's ``target``
for the branch rule. With ``source: features`` the frame is the latest ``perception/features``
(one extraction per frame for the whole session: the perception node's points and
descriptors), with ``source: image`` the latest ``camera/top/image`` (features extracted
here). An image of another size than the memory's key images is rescaled to the memory's
camera with its ``K`` when the aspect ratio matches, refused (``ok=False``, rule ``error``)
otherwise; so are features of another image size (descriptors do not rescale). The reply
carries the chosen key image, the rule that decided, its confidence (``confidence``, also in
``text``), and one diagnostics dict per compared key image (matches, direction, distance,
confidence, whether it was one of the two candidates); "not localized" is ``ok=False``.
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from vmrt import messages as m
from vmrt.memory.localization import LocalizerParams
from vmrt.plugin import Input, Service, plugin
from vmrt_plugins.memory_params import MemoryParams, PlannerParams

_LOC = LocalizerParams()


class Params(MemoryParams, PlannerParams):
    """Algorithm 2's settings (defaults: vmrt.memory.LocalizerParams); the planner and eq. (1)
    weights serve its different-branch rule."""

    mode: Literal["retrieval", "exhaustive"] = Field(_LOC.mode, description="exhaustive: the paper's, every key "
                                                     "image; retrieval: a shortlist first")
    shortlist: int = Field(_LOC.shortlist, ge=1, le=10000, description="key images verified in retrieval mode")
    mu: int = Field(_LOC.mu, ge=3, le=10000, description="more than mu matches are needed (paper: mu > 8)")
    lazy: bool = Field(_LOC.lazy, description="compute homographies only as far as the decision needs "
                       "(same result); false: all of them, as the paper does")
    acceptance: bool = Field(_LOC.acceptance, description="the acceptance test and the decision's safeguards; "
                             "false (with mode exhaustive, lazy false): Algorithm 2 as written")
    min_confidence: float = Field(_LOC.min_confidence, ge=0.0, le=1.0,
                                  description="a key image is accepted from this confidence on")
    max_candidates: int = Field(10, ge=0, le=10000, description="pair diagnostics returned per reply")
    source: Literal["image", "features"] = Field("image", description="the current frame: camera images "
                                                 "(features extracted here) or the perception node's features")


def reply_from_result(r, max_candidates: int = 10, mu: int = _LOC.mu) -> m.LocalizeReply:
    """A LocalizeReply from a vmrt.memory LocalizationResult (its confidence in ``confidence``)."""
    cands = []
    for p in r.pairs[:max_candidates]:
        cands.append({
            "key_image": p.key_id, "matches": p.n_matches, "direction": p.direction,
            "distance": None if p.distance != p.distance else p.distance,
            "confidence": None if p.confidence != p.confidence else round(p.confidence, 4),
            "candidate": p.key_id in r.candidates,
            "chosen": p.key_id == r.key_id,
            "constant_plane_distance": (r.constant_plane_distances or {}).get(p.key_id),
            "path_cost": (r.path_costs or {}).get(p.key_id),
        })
    if r.localized:
        text = f"key image {r.key_id} ({r.rule}, {r.direction_set} set, confidence {r.confidence:.2f})"
    elif any(p.n_matches > mu for p in r.pairs):
        text = f"not localized: no key image confident enough (best confidence {r.confidence:.2f})"
    else:
        text = f"not localized: no key image with more than mu = {mu} matches"
    if r.rescaled_from is not None:
        text += f"; image rescaled from {r.rescaled_from[0]} x {r.rescaled_from[1]} to the memory's camera"
    return m.LocalizeReply(ok=r.localized, key_image=r.key_id, rule=r.rule, candidates=cands,
                           elapsed_s=r.timings_ms["total"] / 1000.0, text=text,
                           confidence=min(max(float(r.confidence), 0.0), 1.0))


@plugin(name="localization",
        inputs={"image": Input("camera/top/image", m.Image, queue=1, required=False, doc="source: image"),
                "features": Input("perception/features", m.Features, queue=1, required=False,
                                  doc="source: features (the perception node's)")},
        services={"localize": Service("localization/localize", m.LocalizeRequest, m.LocalizeReply)},
        params=Params)
def run(node, params: Params) -> None:
    """Localize an image against the visual memory (Algorithm 2) on request."""
    from vmrt.errors import VmrtError
    from vmrt.memory import Localizer, load_memory
    from vmrt.memory.storage import load_retrieval_index

    mem = load_memory(params.memory, load_images=False)
    loc = Localizer(mem, LocalizerParams(mode=params.mode, shortlist=params.shortlist, mu=params.mu,
                                         lazy=params.lazy, acceptance=params.acceptance,
                                         min_confidence=params.min_confidence, planner=params.planner,
                                         cost=params.cost()),
                    index=load_retrieval_index(params.memory, mem))
    node.log.info("localization: memory %s, %d key images, mode %s", params.memory, len(mem), params.mode)
    latest: dict[str, m.Message] = {}
    for ev in node.events():
        if ev.kind == "input":
            latest[ev.name] = ev.value
        elif ev.kind == "request":
            req: m.LocalizeRequest = ev.value
            frame = req.image if req.image is not None else latest.get(params.source)
            if frame is None:
                ev.reply(m.LocalizeReply(ok=False, rule="no_image", text=f"no image in the request and no "
                                         f"{params.source} received on {node.keys[params.source]}"))
                continue
            try:
                if isinstance(frame, m.Features):
                    r = loc.localize(features=_vision_features(frame, mem.feature_method), target=req.target,
                                     K=_known_K(frame.K))
                else:
                    r = loc.localize(frame.array(), target=req.target, K=_known_K(frame.K))
            except VmrtError as e:
                ev.reply(m.LocalizeReply(ok=False, rule="error", text=str(e)))
                continue
            ev.reply(reply_from_result(r, params.max_candidates, params.mu))


def _known_K(K):
    """A message's 3x3 intrinsics, or None when it carries none (all zeros)."""
    import numpy as np

    K = np.asarray(K, dtype=float).reshape(3, 3)
    return K if K[0, 0] > 0 and K[1, 1] > 0 and K[2, 2] != 0 else None


def _vision_features(f: m.Features, method: str):
    """A vmrt.Features message as the vision core's Features (the memory's method only)."""
    from vmrt.errors import VmrtError
    from vmrt.vision import Features

    if f.method != method:
        raise VmrtError(f"perception/features are {f.method!r}, the memory's key images {method!r}: set the "
                        f"perception node's method to {method!r}")
    return Features(f.points.astype("float32"), f.descriptors, f.method, (int(f.width), int(f.height)))
