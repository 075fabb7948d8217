"""Retrieval stage before Algorithm 2: a bag of visual words over our own features.

The paper compares the current image with every key image (7 s for 90). Here a
vocabulary of visual words quantizes every key image into a tf-idf vector
(L2-normalized). The vocabulary is a two-level tree (Nister and Stewenius 2006 style):
``branching`` coarse k-means centres over a sample of the memory's descriptors, then
``branching`` fine centres inside each coarse cell, so W = branching^2 words (1024 by
default) while a descriptor is compared with only 2 * branching centres. A query is
quantized the same way and scored against all key images by cosine similarity; only the
``top_k`` best are verified by matching + homography. Scoring is one (N x W) matrix-vector
product, which at these sizes (N <= ~10^4 key images, W ~ 10^3 words) is faster in numpy
than a sparse inverted index and gives the same scores.

Binary descriptors (ORB, uint8 packed bits) are unpacked to 0/1 vectors, where squared
Euclidean distance equals Hamming distance, so the same k-means applies.

tf-idf: tf_w = n_w / n (word count over descriptor count of the image),
idf_w = log(N / (1 + N_w)) + 1 with N_w the number of key images containing word w.

Views (``views=3``): a robot turned by theta off the heading of a key image sees the key
image's content shifted sideways by about f tan(theta) pixels (a third of the width at 20
degrees, half at 30), so a whole-image vector shares only part of its words with the key
image's. Every key image is therefore also indexed by its left and right parts (keypoints
left of ``PART_EDGE`` of the width, right of 1 - ``PART_EDGE``), and a query scores a key
image by the best of: whole against whole, the query's right part against the key image's
left part (the robot turned left), its left part against the key image's right part.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from vmrt.errors import VmrtError

from .graph import VisualMemory

PART_EDGE = 0.55  # a part view holds the keypoints within this share of the width from its side


def _as_float(desc: np.ndarray) -> np.ndarray:
    """Descriptors as float32 rows; binary (uint8) ones unpacked to bits."""
    d = np.asarray(desc)
    if d.dtype == np.uint8:
        return np.unpackbits(d, axis=1).astype(np.float32)
    return d.astype(np.float32, copy=False)


def quantize(desc_f: np.ndarray, words: np.ndarray, words_sq: np.ndarray | None = None) -> np.ndarray:
    """Nearest visual word (index) of every descriptor row (squared Euclidean)."""
    if len(desc_f) == 0:
        return np.zeros(0, dtype=np.int64)
    if words_sq is None:
        words_sq = (words * words).sum(1)
    # ||x - c||^2 = ||x||^2 - 2 x.c + ||c||^2 ; ||x||^2 is constant per row
    score = desc_f @ words.T
    score *= -2.0
    score += words_sq[None, :]
    return np.argmin(score, axis=1)


def kmeans(x: np.ndarray, k: int, *, iters: int = 12, seed: int = 0) -> np.ndarray:
    """Plain Lloyd k-means with k-means++-like seeding on a subsample (deterministic)."""
    rng = np.random.default_rng(seed)
    n = len(x)
    if n == 0:
        raise VmrtError("retrieval: no descriptors to build a vocabulary from")
    k = min(k, n)
    # seeding: greedy k-means++ on a subsample, then Lloyd iterations on all of x
    centres = [x[rng.integers(n)]]
    sub = x[rng.choice(n, size=min(n, 20 * k), replace=False)]
    d2 = ((sub - centres[0]) ** 2).sum(1)
    for _ in range(1, k):
        p = d2 / d2.sum() if d2.sum() > 0 else None
        c = sub[rng.choice(len(sub), p=p)]
        centres.append(c)
        d2 = np.minimum(d2, ((sub - c) ** 2).sum(1))
    c = np.array(centres, dtype=np.float32)
    for _ in range(iters):
        lab = quantize(x, c)
        sums = np.zeros_like(c)
        np.add.at(sums, lab, x)
        cnt = np.bincount(lab, minlength=len(c)).astype(np.float32)
        empty = cnt == 0
        c[~empty] = sums[~empty] / cnt[~empty, None]
        if empty.any():  # re-seed empty clusters on random points
            c[empty] = x[rng.choice(n, size=int(empty.sum()), replace=False)]
    return c


@dataclass
class Vocabulary:
    """Two-level vocabulary tree: word = coarse * B + fine (B = branching).

    Attributes:
        coarse: (B, D) float32 coarse centres.
        fine: (B, B, D) float32 fine centres of every coarse cell.
    """

    coarse: np.ndarray
    fine: np.ndarray

    @property
    def n_words(self) -> int:
        return int(self.fine.shape[0] * self.fine.shape[1])

    @classmethod
    def train(cls, x: np.ndarray, branching: int = 32, seed: int = 0) -> Vocabulary:
        coarse = kmeans(x, branching, seed=seed)
        b = len(coarse)
        lab = quantize(x, coarse)
        fine = np.zeros((b, b, x.shape[1]), np.float32)
        for c in range(b):
            members = x[lab == c]
            if len(members) == 0:
                members = coarse[c:c + 1]
            f = kmeans(members, b, seed=seed + 1 + c)
            if len(f) < b:  # fewer members than centres: repeat (those words stay rare)
                f = np.concatenate([f, np.repeat(f[:1], b - len(f), 0)])
            fine[c] = f
        return cls(coarse, fine)

    def quantize(self, x: np.ndarray) -> np.ndarray:
        """Word index of every descriptor row (float32, see ``_as_float``)."""
        if len(x) == 0:
            return np.zeros(0, np.int64)
        b = self.fine.shape[1]
        c = quantize(x, self.coarse)
        words = np.empty(len(x), np.int64)
        for cell in np.unique(c):
            sel = np.flatnonzero(c == cell)
            words[sel] = cell * b + quantize(x[sel], self.fine[cell])
        return words


@dataclass
class BowIndex:
    """Bag-of-words retrieval index over the key images of one memory.

    Attributes:
        vocabulary: the two-level vocabulary tree.
        idf: (W,) float32 inverse document frequencies.
        ids: (N,) int64 key-image ids, row order of ``vectors``.
        vectors: (N, W) float32 L2-normalized tf-idf vectors.
        binary: whether descriptors are binary (unpacked before quantization).
        left, right: (N, W) float32 vectors of the key images' left and right parts (the
            views, module docstring), or None for an index of whole images only.
    """

    vocabulary: Vocabulary
    idf: np.ndarray
    ids: np.ndarray
    vectors: np.ndarray
    binary: bool
    left: np.ndarray | None = None
    right: np.ndarray | None = None

    @property
    def n_views(self) -> int:
        """Views per key image: 3 (whole, left, right) or 1 (whole)."""
        return 3 if self.left is not None and self.right is not None else 1

    @classmethod
    def build(cls, memory: VisualMemory, *, branching: int = 32, sample: int = 60000,
              seed: int = 0) -> BowIndex:
        """Vocabulary from a seeded sample of the memory's descriptors, then all vectors."""
        keys = list(memory)
        if not keys:
            raise VmrtError("retrieval: the memory is empty")
        binary = keys[0].features.descriptors.dtype == np.uint8
        rng = np.random.default_rng(seed)
        per = max(1, sample // len(keys))
        chunks = []
        for k in keys:
            d = k.features.descriptors
            if len(d) > per:
                d = d[np.sort(rng.choice(len(d), per, replace=False))]
            chunks.append(_as_float(d))
        x = np.concatenate(chunks) if chunks else np.zeros((0, 1), np.float32)
        voc = Vocabulary.train(x, branching, seed=seed)
        ids = np.array([k.id for k in keys], dtype=np.int64)
        parts = [cls._hists(k.features, voc) for k in keys]  # (whole, left, right) each
        hist = np.stack([p[0] for p in parts])
        df = (hist > 0).sum(0)
        idf = (np.log(len(keys) / (1.0 + df)) + 1.0).astype(np.float32)
        index = cls(vocabulary=voc, idf=idf, ids=ids,
                    vectors=np.zeros((0, voc.n_words), np.float32), binary=binary)
        index.vectors, index.left, index.right = (
            np.stack([index._vector(p[i]) for p in parts]).astype(np.float32) for i in range(3))
        return index

    @staticmethod
    def _hist(desc: np.ndarray, voc: Vocabulary) -> np.ndarray:
        lab = voc.quantize(_as_float(desc))
        return np.bincount(lab, minlength=voc.n_words).astype(np.float32)

    @staticmethod
    def _hists(features: Any, voc: Vocabulary) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Word histograms of the whole image and of its left and right parts (one quantization)."""
        lab = voc.quantize(_as_float(features.descriptors))
        x = np.asarray(features.keypoints, dtype=np.float64)[:, 0] if len(lab) else np.zeros(0)
        w = float(features.image_size[0])
        out = []
        for sel in (slice(None), x < PART_EDGE * w, x > (1.0 - PART_EDGE) * w):
            out.append(np.bincount(lab[sel], minlength=voc.n_words).astype(np.float32))
        return out[0], out[1], out[2]

    def _vector(self, hist: np.ndarray) -> np.ndarray:
        n = hist.sum()
        v = (hist / n if n > 0 else hist) * self.idf
        norm = float(np.linalg.norm(v))
        return v / norm if norm > 0 else v

    def vector(self, features: Any) -> np.ndarray:
        """The tf-idf vector of one image's features."""
        return self._vector(self._hist(features.descriptors, self.vocabulary))

    def scores(self, features: Any, views: int = 1) -> np.ndarray:
        """(N,) cosine scores of every key image (row order of ``ids``): with ``views=3`` the best
        of whole/whole, query right/key left and query left/key right (module docstring)."""
        if (features.descriptors.dtype == np.uint8) != self.binary:
            raise VmrtError("retrieval: query descriptors and vocabulary differ in kind (binary/float)")
        if views == 1:
            return self.vectors @ self.vector(features)
        if views != 3 or self.n_views != 3:
            raise VmrtError(f"retrieval: views must be 1 or 3 (this index holds {self.n_views}), got {views!r}")
        whole, left, right = (self._vector(h) for h in self._hists(features, self.vocabulary))
        s = self.vectors @ whole
        np.maximum(s, self.left @ right, out=s)  # the robot turned left: the key's left is on our right
        np.maximum(s, self.right @ left, out=s)
        return s

    def query(self, features: Any, top_k: int, views: int = 1) -> list[tuple[int, float]]:
        """The ``top_k`` key images most similar to ``features``: [(id, cosine score)]."""
        scores = self.scores(features, views)
        k = min(int(top_k), len(scores))
        if k <= 0:
            return []
        top = np.argpartition(-scores, k - 1)[:k]
        top = top[np.lexsort((self.ids[top], -scores[top]))]
        return [(int(self.ids[i]), float(scores[i])) for i in top]

    def matches_memory(self, memory: VisualMemory) -> bool:
        return sorted(self.ids.tolist()) == memory.ids

    # -- persistence (stored in the memory folder as retrieval.npz) --------------------
    def to_arrays(self) -> dict[str, np.ndarray]:
        out = {"coarse": self.vocabulary.coarse, "fine": self.vocabulary.fine, "idf": self.idf,
               "ids": self.ids, "vectors": self.vectors, "binary": np.array(self.binary)}
        if self.n_views == 3:
            out["left"], out["right"] = self.left, self.right
        return out

    @classmethod
    def from_arrays(cls, a: dict[str, np.ndarray]) -> BowIndex:
        """The index stored by :meth:`to_arrays`; one stored before the views (no "left" and
        "right" arrays) loads with whole-image vectors only (``n_views == 1``)."""
        try:
            return cls(vocabulary=Vocabulary(a["coarse"], a["fine"]), idf=a["idf"], ids=a["ids"],
                       vectors=a["vectors"], binary=bool(a["binary"]), left=a.get("left"), right=a.get("right"))
        except KeyError as e:
            raise VmrtError(f"retrieval.npz: missing array {e}") from None
