"""On-disk format of a visual memory: a folder a user can keep, copy and inspect.

::

    my_memory/
      memory.json      format name + version, feature method, nodes (branch, index, stamp,
                       K, ground-truth pose, feature count, image file), edges (matches,
                       theta_u_y, kind), branches, provenance, sha256 of the files below
      features.npz     per key image <id>: its Features arrays (keypoints, descriptors...)
      images/000012.png  the key images (lossless PNG; RGB stored as RGB)
      retrieval.npz    optional: the retrieval index (vocabulary, idf, bag-of-words)

Self-describing (``memory.json`` is readable text and says what everything is), loadable
without the original recording, versioned (``format``/``version``; a newer major version
is refused). Loading checks the checksums and shapes, so a truncated or corrupt file
fails with one line naming the file and the problem. Saving then loading gives back equal
arrays (float64 intrinsics and poses go through JSON as exact decimal reprs).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from vmrt.errors import VmrtError

from .graph import EdgeMeasurement, KeyImage, VisualMemory

FORMAT_NAME = "vmrt.visual_memory"
FORMAT_VERSION = 1
MANIFEST = "memory.json"
FEATURES_FILE = "features.npz"
RETRIEVAL_FILE = "retrieval.npz"


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _features_class():
    from vmrt.vision.features import Features

    return Features


def _split_features(feat: Any) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """A Features dataclass -> (array fields, JSON-able scalar fields)."""
    arrays, scalars = {}, {}
    for f in dataclasses.fields(feat):
        v = getattr(feat, f.name)
        if isinstance(v, np.ndarray):
            arrays[f.name] = v
        elif isinstance(v, tuple):
            scalars[f.name] = list(v)
        else:
            scalars[f.name] = v
    return arrays, scalars


def _write_png(path: Path, image: np.ndarray) -> None:
    import cv2

    img = image
    if img.ndim == 3 and img.shape[2] == 3:
        img = cv2.cvtColor(img, cv2.COLOR_RGB2BGR)
    ok, buf = cv2.imencode(".png", img)
    if not ok:
        raise VmrtError(f"{path}: could not encode image of shape {image.shape} as PNG")
    path.write_bytes(buf.tobytes())


def _read_png(path: Path, shape: list[int]) -> np.ndarray:
    import cv2

    if not path.is_file():
        raise VmrtError(f"{path}: missing key image file")
    data = np.frombuffer(path.read_bytes(), dtype=np.uint8)
    img = cv2.imdecode(data, cv2.IMREAD_UNCHANGED) if data.size else None
    if img is None:
        raise VmrtError(f"{path}: corrupt or truncated PNG")
    if img.ndim == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
    if list(img.shape) != list(shape):
        raise VmrtError(f"{path}: image shape {list(img.shape)}, memory.json says {list(shape)}")
    return img


def save_memory(memory: VisualMemory, folder: str | Path, *, retrieval: Any | None = None,
                keep_images: bool = True) -> Path:
    """Write ``memory`` to ``folder`` (created; an existing memory there is replaced).

    ``retrieval``: an optional retrieval index with ``to_arrays() -> dict`` to store with it.
    """
    folder = Path(folder).expanduser()
    if folder.exists() and not folder.is_dir():
        raise VmrtError(f"{folder}: exists and is not a folder")
    folder.mkdir(parents=True, exist_ok=True)
    (folder / MANIFEST).unlink(missing_ok=True)  # a half-written memory never looks valid
    img_dir = folder / "images"
    arrays: dict[str, np.ndarray] = {}
    nodes = []
    for k in memory:
        farr, fscal = _split_features(k.features)
        for name, arr in farr.items():
            arrays[f"{k.id}/{name}"] = arr
        node: dict[str, Any] = {
            "id": k.id,
            "branch": k.branch,
            "index": k.index,
            "stamp": float(k.stamp),
            "K": k.K.tolist(),
            "T_world_camera": None if k.T_world_camera is None else k.T_world_camera.tolist(),
            "features": {"scalars": fscal, "arrays": {n: [list(a.shape), a.dtype.str] for n, a in farr.items()}},
            "image": None,
        }
        if keep_images and k.image is not None:
            img_dir.mkdir(exist_ok=True)
            rel = f"images/{k.id:06d}.png"
            _write_png(folder / rel, k.image)
            node["image"] = {"file": rel, "shape": list(k.image.shape)}
        nodes.append(node)
    np.savez(folder / FEATURES_FILE, **arrays)
    files = {FEATURES_FILE: _sha256(folder / FEATURES_FILE)}
    if retrieval is not None:
        np.savez(folder / RETRIEVAL_FILE, **retrieval.to_arrays())
        files[RETRIEVAL_FILE] = _sha256(folder / RETRIEVAL_FILE)
    else:
        (folder / RETRIEVAL_FILE).unlink(missing_ok=True)
    edges = [
        {"from": a, "to": b, "n_matches": m.n_matches, "theta_u_y": m.theta_u_y,
         "kind": m.kind, "t_a_b": None if m.t_a_b is None else list(m.t_a_b)}
        for a, b, m in memory.edges()
    ]
    manifest = {
        "format": FORMAT_NAME,
        "version": FORMAT_VERSION,
        "description": "vmrt visual memory: key images (nodes) and measured edges; "
                       "edge costs are eq. (1) of Delfin et al., computed at load time",
        "feature_method": memory.feature_method,
        "meta": memory.meta,
        "branches": memory.branches(),
        "nodes": nodes,
        "edges": edges,
        "files": files,
    }
    tmp = folder / (MANIFEST + ".tmp")
    tmp.write_text(json.dumps(manifest, indent=1))
    tmp.replace(folder / MANIFEST)
    return folder


def _manifest(folder: Path) -> dict[str, Any]:
    path = folder / MANIFEST
    if not folder.exists():
        raise VmrtError(f"{folder}: no such visual memory")
    if folder.is_file():
        raise VmrtError(f"{folder}: a visual memory is a folder holding {MANIFEST}, this is a file")
    if not path.is_file():
        raise VmrtError(f"{path}: missing, {folder} is not a visual memory")
    try:
        man = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise VmrtError(f"{path}: corrupt or truncated JSON ({e})") from None
    if not isinstance(man, dict) or man.get("format") != FORMAT_NAME:
        got = man.get("format") if isinstance(man, dict) else type(man).__name__
        raise VmrtError(f"{path}: not a vmrt visual memory (format {got!r}, expected {FORMAT_NAME!r})")
    ver = man.get("version")
    if not isinstance(ver, int) or ver > FORMAT_VERSION or ver < 1:
        raise VmrtError(
            f"{path}: incompatible format version {ver!r} (this vmrt reads versions 1..{FORMAT_VERSION})"
        )
    return man


def load_manifest(folder: str | Path) -> dict[str, Any]:
    """The checked ``memory.json`` of a memory folder (no arrays loaded)."""
    return _manifest(Path(folder).expanduser())


def _load_npz(folder: Path, name: str, sha: str | None) -> dict[str, np.ndarray]:
    path = folder / name
    if not path.is_file():
        raise VmrtError(f"{path}: missing")
    if sha is not None and _sha256(path) != sha:
        raise VmrtError(f"{path}: checksum mismatch (truncated or modified after saving)")
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except (zipfile.BadZipFile, ValueError, OSError, EOFError) as e:
        raise VmrtError(f"{path}: corrupt or truncated ({e})") from None


def load_memory(folder: str | Path, *, load_images: bool = True) -> VisualMemory:
    """Read a memory folder written by :func:`save_memory` (VmrtError on any problem)."""
    folder = Path(folder).expanduser()
    man = _manifest(folder)
    path = folder / MANIFEST
    files = man.get("files", {})
    arrays = _load_npz(folder, FEATURES_FILE, files.get(FEATURES_FILE))
    Features = _features_class()
    mem = VisualMemory(feature_method=man.get("feature_method", ""), meta=man.get("meta", {}))
    try:
        for i, node in enumerate(man["nodes"]):  # noqa: B007 (i names the entry in the error below)
            nid = int(node["id"])
            fdesc = node["features"]
            kw: dict[str, Any] = {}
            for name, val in fdesc["scalars"].items():
                kw[name] = tuple(val) if isinstance(val, list) else val
            for name, (shape, dtype) in fdesc["arrays"].items():
                key = f"{nid}/{name}"
                if key not in arrays:
                    raise VmrtError(f"{folder / FEATURES_FILE}: missing array {key!r}")
                arr = arrays[key]
                if list(arr.shape) != list(shape) or arr.dtype.str != dtype:
                    raise VmrtError(
                        f"{folder / FEATURES_FILE}: array {key!r} is {list(arr.shape)} {arr.dtype.str}, "
                        f"memory.json says {shape} {dtype}"
                    )
                kw[name] = arr
            feats = Features(**kw)
            image = None
            if load_images and node.get("image"):
                image = _read_png(folder / node["image"]["file"], node["image"]["shape"])
            T = node.get("T_world_camera")
            mem.add_key_image(KeyImage(
                id=nid, branch=str(node["branch"]), index=int(node["index"]), features=feats,
                K=np.array(node["K"], dtype=np.float64), image=image, stamp=float(node["stamp"]),
                T_world_camera=None if T is None else np.array(T, dtype=np.float64),
            ))
        for e in man["edges"]:
            t = e.get("t_a_b")
            mem.add_edge(int(e["from"]), int(e["to"]), EdgeMeasurement(
                n_matches=int(e["n_matches"]), theta_u_y=float(e["theta_u_y"]), kind=str(e["kind"]),
                t_a_b=None if t is None else tuple(float(x) for x in t)))
    except VmrtError as e:
        if str(e).startswith(str(folder)):
            raise
        raise VmrtError(f"{path}: {e}") from None
    except (KeyError, TypeError, ValueError, IndexError) as e:
        where = f"nodes[{i}]" if "i" in locals() else "nodes/edges"
        raise VmrtError(f"{path}: malformed entry near {where} ({type(e).__name__}: {e})") from None
    return mem


def load_retrieval_arrays(folder: str | Path) -> dict[str, np.ndarray] | None:
    """The stored retrieval index arrays of a memory folder, or None if none was saved."""
    folder = Path(folder).expanduser()
    man = _manifest(folder)
    sha = man.get("files", {}).get(RETRIEVAL_FILE)
    if sha is None:
        return None
    return _load_npz(folder, RETRIEVAL_FILE, sha)


def load_retrieval_index(folder: str | Path, memory: VisualMemory):
    """The retrieval index stored with the memory if it still matches it, else None (a
    :class:`~vmrt.memory.localization.Localizer` then builds one on demand)."""
    from .retrieval import BowIndex

    arrays = load_retrieval_arrays(folder)
    if arrays is None:
        return None
    idx = BowIndex.from_arrays(arrays)
    return idx if idx.matches_memory(memory) else None


def memory_bytes(folder: str | Path) -> int:
    """Total size on disk of a memory folder (bytes)."""
    return sum(p.stat().st_size for p in Path(folder).expanduser().rglob("*") if p.is_file())


__all__ = [
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "load_manifest",
    "load_memory",
    "load_retrieval_arrays",
    "memory_bytes",
    "save_memory",
]
