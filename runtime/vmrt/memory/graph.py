"""The visual memory: a directed graph G = {I, E} of key images (paper Sec. II-III).

Nodes are key images (:class:`KeyImage`), identified by a non-negative integer id. Each
belongs to one branch (a visual path taught in one go); inside a branch the key images
are chained in teaching order by ``chain`` edges. ``junction`` edges link key images of
different branches where the branches meet; a node with a junction edge is a junction
node (the magenta triangles of the paper's Fig. 4).

An edge ``a -> b`` stores what the pair of key images measured (:class:`EdgeMeasurement`:
number of matches, rotation about the camera's vertical axis from the homography
decomposition); its cost E_i (eq. 1) is computed from it by :mod:`vmrt.memory.costs`
with configurable alpha/beta, so the weights can change without rebuilding the memory.

Ground-truth poses (``T_world_camera``) are kept for evaluation and plotting only; no
algorithm of this package reads them.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from typing import Any

import networkx as nx
import numpy as np

from vmrt.errors import VmrtError

EDGE_KINDS = ("chain", "junction")


@dataclass(eq=False)
class KeyImage:
    """One node of the visual memory.

    Attributes:
        id: node id (non-negative int, unique in the memory).
        branch: name of the branch (visual path) the key image belongs to.
        index: position of the key image inside its branch (0 = first taught).
        features: the cached image features (``vmrt.vision.features.Features``).
        K: 3x3 camera intrinsics (pixels) of the camera that took the image.
        image: the key image itself, uint8 (H, W) gray or (H, W, 3) RGB, or None when
            the memory was built without keeping images.
        stamp: capture time of the key image in the teach run (s).
        T_world_camera: 4x4 ground-truth pose of the optical frame (z forward, x right,
            y down) in the world, or None. Evaluation only, never used by algorithms.
    """

    id: int
    branch: str
    index: int
    features: Any
    K: np.ndarray
    image: np.ndarray | None = None
    stamp: float = 0.0
    T_world_camera: np.ndarray | None = None

    def __post_init__(self) -> None:
        self.K = np.asarray(self.K, dtype=np.float64)
        if self.K.shape != (3, 3):
            raise VmrtError(f"key image {self.id}: K must be 3x3, got shape {self.K.shape}")
        if self.T_world_camera is not None:
            self.T_world_camera = np.asarray(self.T_world_camera, dtype=np.float64)
            if self.T_world_camera.shape != (4, 4):
                raise VmrtError(
                    f"key image {self.id}: T_world_camera must be 4x4, "
                    f"got shape {self.T_world_camera.shape}"
                )


@dataclass(frozen=True)
class EdgeMeasurement:
    """What the homography between two neighbouring key images measured (paper Sec. III).

    Attributes:
        n_matches: number of (verified) feature matches between the two key images; the
            raw count, normalized into s_i of eq. (1) by :mod:`vmrt.memory.costs`.
        theta_u_y: y component (rad) of the axis-angle theta*u of R_a_b from the
            homography decomposition: the rotation about the camera's vertical axis.
        kind: "chain" (consecutive key images of a branch) or "junction" (across branches).
        t_a_b: translation from the decomposition (up to scale), or None; diagnostics.
    """

    n_matches: int
    theta_u_y: float
    kind: str = "chain"
    t_a_b: tuple[float, float, float] | None = None

    def __post_init__(self) -> None:
        if self.kind not in EDGE_KINDS:
            raise VmrtError(f"edge kind must be one of {EDGE_KINDS}, got {self.kind!r}")
        if self.n_matches < 0:
            raise VmrtError(f"edge n_matches must be >= 0, got {self.n_matches}")


@dataclass
class VisualMemory:
    """A visual memory: key images as nodes of a networkx DiGraph, measured edges.

    Attributes:
        feature_method: name of the feature extractor all key images use (the same one
            must describe query images).
        graph: the directed graph; node attribute ``key`` -> :class:`KeyImage`, edge
            attribute ``m`` -> :class:`EdgeMeasurement`.
        meta: free-form provenance (source of the teach run, build parameters); saved.
    """

    feature_method: str
    graph: nx.DiGraph = field(default_factory=nx.DiGraph)
    meta: dict[str, Any] = field(default_factory=dict)

    # -- nodes -----------------------------------------------------------------------
    def add_key_image(self, key: KeyImage) -> KeyImage:
        """Add a node; its id must be new."""
        if key.id in self.graph:
            raise VmrtError(f"memory: key image id {key.id} already exists")
        if int(key.id) < 0:
            raise VmrtError(f"memory: key image id must be >= 0, got {key.id}")
        method = getattr(key.features, "method", self.feature_method)
        if method != self.feature_method:
            raise VmrtError(
                f"memory: key image {key.id} has features {method!r}, "
                f"memory uses {self.feature_method!r}"
            )
        self.graph.add_node(int(key.id), key=key)
        return key

    def key(self, node_id: int) -> KeyImage:
        """The key image with this id (VmrtError naming the id if absent)."""
        try:
            return self.graph.nodes[int(node_id)]["key"]
        except (KeyError, ValueError, TypeError):
            raise VmrtError(
                f"memory: no key image {node_id!r} (ids 0..{self.next_id() - 1})"
            ) from None

    def __contains__(self, node_id: object) -> bool:
        return node_id in self.graph

    def __len__(self) -> int:
        return self.graph.number_of_nodes()

    def __iter__(self) -> Iterator[KeyImage]:
        for n in sorted(self.graph.nodes):
            yield self.graph.nodes[n]["key"]

    @property
    def ids(self) -> list[int]:
        return sorted(self.graph.nodes)

    def next_id(self) -> int:
        return max(self.graph.nodes, default=-1) + 1

    # -- edges -----------------------------------------------------------------------
    def add_edge(self, a: int, b: int, m: EdgeMeasurement) -> None:
        """Add the directed edge a -> b with its measurement (both nodes must exist)."""
        for n in (a, b):
            if n not in self.graph:
                raise VmrtError(f"memory: edge {a}->{b}: no key image {n}")
        if a == b:
            raise VmrtError(f"memory: edge {a}->{b}: self loop")
        self.graph.add_edge(int(a), int(b), m=m)

    def edge(self, a: int, b: int) -> EdgeMeasurement:
        try:
            return self.graph.edges[a, b]["m"]
        except KeyError:
            raise VmrtError(f"memory: no edge {a}->{b}") from None

    def edges(self) -> Iterable[tuple[int, int, EdgeMeasurement]]:
        for a, b, d in sorted(self.graph.edges(data=True), key=lambda e: (e[0], e[1])):
            yield a, b, d["m"]

    # -- branches and junctions ------------------------------------------------------
    def branches(self) -> dict[str, list[int]]:
        """Branch name -> its key-image ids in teaching order (by ``index``)."""
        out: dict[str, list[KeyImage]] = {}
        for k in self:
            out.setdefault(k.branch, []).append(k)
        return {b: [k.id for k in sorted(ks, key=lambda k: (k.index, k.id))] for b, ks in out.items()}

    def same_branch(self, a: int, b: int) -> bool:
        """Whether key images a and b belong to the same branch (Algorithm 2, line 20)."""
        return self.key(a).branch == self.key(b).branch

    def places(self) -> dict[str, int]:
        """Named places: ``<branch>:start`` and ``<branch>:end`` of every branch, and the
        names given at build time (``meta["places"]``: name -> key-image id)."""
        out: dict[str, int] = {}
        for b, ids in self.branches().items():
            out[f"{b}:start"], out[f"{b}:end"] = ids[0], ids[-1]
        for name, kid in (self.meta.get("places") or {}).items():
            out[str(name)] = int(kid)
        return out

    def resolve_place(self, target: str | int) -> int:
        """The key-image id of ``target``: an id (``12`` or ``"12"``), a named place
        (:meth:`places`) or ``<branch>:<index>`` (the index-th key image of that branch,
        negative from the end); VmrtError naming the valid forms otherwise."""
        text = str(target).strip()
        if text.lstrip("-").isdigit():
            kid = int(text)
            self.key(kid)  # VmrtError naming the ids if absent
            return kid
        places = self.places()
        if text in places:
            return places[text]
        branch, sep, index = text.rpartition(":")
        ids = self.branches().get(branch)
        if sep and ids is not None and index.lstrip("-").isdigit() and -len(ids) <= int(index) < len(ids):
            return ids[int(index)]
        raise VmrtError(f"memory: no key image or place {text!r} (ids 0..{self.next_id() - 1}; places: "
                        f"{', '.join(sorted(places)) or 'none'}; or <branch>:<index>)")

    def junction_nodes(self) -> list[int]:
        """Nodes that carry at least one junction edge (in or out)."""
        out = set()
        for a, b, m in self.edges():
            if m.kind == "junction":
                out.update((a, b))
        return sorted(out)

    def summary(self) -> dict[str, Any]:
        """Counts for ``vmrt memory info``."""
        kinds = [m.kind for _, _, m in self.edges()]
        nfeat = [len(k.features.keypoints) for k in self]
        return {
            "key_images": len(self),
            "edges": len(kinds),
            "chain_edges": kinds.count("chain"),
            "junction_edges": kinds.count("junction"),
            "branches": {b: len(ids) for b, ids in self.branches().items()},
            "junction_nodes": self.junction_nodes(),
            "feature_method": self.feature_method,
            "features_per_image": (
                {"min": int(min(nfeat)), "median": float(np.median(nfeat)), "max": int(max(nfeat))}
                if nfeat
                else {}
            ),
            "images_kept": sum(k.image is not None for k in self),
            "ground_truth_poses": sum(k.T_world_camera is not None for k in self),
        }
