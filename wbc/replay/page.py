"""The replay's one HTML file: the viewer's JavaScript, the scene and the runs, nothing fetched at view time.

The page holds

- meshcat's viewer (``meshcat/viewer/dist/main.min.js`` of the installed ``meshcat`` wheel: three.js with
  orbit controls, lights, a grid and a scene tree), embedded as it is;
- our replay code (``viewer.js``, ``viewer.css`` beside this module);
- ``<script id="wbc-replay" type="application/json">``: the scene and the runs (:func:`payload`), every
  array a reference ``{"offset": bytes, "dtype": "f4" | "f8" | "u1" | "u2" | "u4", "shape": [...]}`` into
- ``<script id="wbc-replay-data" type="application/octet-stream">``: the arrays, each 8-byte aligned,
  little-endian, concatenated, zlib-compressed and base64-encoded (the browser inflates them with its own
  ``DecompressionStream``).

:func:`load_replay` reads a page back (the tests compare its arrays with the log).
"""

from __future__ import annotations

import base64
import html
import importlib.util
import json
import os
import re
import zlib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from wbc.errors import BackendNotInstalled, ConfigurationError
from wbc.replay.runs import Run
from wbc.replay.scene import Scene

HERE = Path(__file__).parent
DTYPES = {"f4": np.float32, "f8": np.float64, "u1": np.uint8, "u2": np.uint16, "u4": np.uint32}
_SLOT = re.compile(r"<!--wbc:(\w+)-->")


def meshcat_js() -> str:
    """The text of meshcat's bundled viewer (three.js r132 inside), from the installed ``meshcat`` package."""
    spec = importlib.util.find_spec("meshcat")  # finds the package without importing it (zmq, tornado)
    locations = list(spec.submodule_search_locations or []) if spec is not None else []
    for location in locations:
        bundle = Path(location) / "viewer" / "dist" / "main.min.js"
        if bundle.is_file():
            return bundle.read_text(encoding="utf-8")
    raise BackendNotInstalled("the replay's viewer comes from the meshcat package, which is not installed (or has "
                              "no viewer/dist/main.min.js); install it with: pip install 'meshcat>=0.3.2'")


class _Buffers:
    """Arrays gathered into one little-endian byte string, each at an 8-byte aligned offset."""

    def __init__(self) -> None:
        self.parts: list[bytes] = []
        self.size = 0

    def add(self, array: npt.ArrayLike, dtype: str) -> dict[str, Any]:
        data = np.ascontiguousarray(np.asarray(array, dtype=DTYPES[dtype]).astype(f"<{dtype}", copy=False))
        ref = {"offset": self.size, "dtype": dtype, "shape": list(data.shape)}
        raw = data.tobytes()
        pad = (-len(raw)) % 8
        self.parts.append(raw + b"\0" * pad)
        self.size += len(raw) + pad
        return ref

    def encoded(self) -> str:
        return base64.b64encode(zlib.compress(b"".join(self.parts), 9)).decode("ascii")


def payload(scene: Scene, runs: Sequence[Run], title: str, robot_name: str, weight: float,
            fps: float) -> tuple[dict[str, Any], str]:
    """The page's JSON (the scene, the runs, array references) and its base64 data."""
    buf = _Buffers()
    meshes = [{"key": m.key, "vertices": buf.add(m.vertices, "f4"),
               "triangles": buf.add(m.triangles, "u2" if m.vertices.shape[0] < 65536 else "u4")}
              for m in scene.meshes]
    spec: dict[str, Any] = {
        "format": "wbc-replay 1", "title": title, "robot": robot_name, "weight": weight, "fps": fps,
        "source": scene.source, "t0": min(float(r.t[0]) for r in runs), "t1": max(float(r.t[-1]) for r in runs),
        "joints": [{"name": j.name, "index": j.index, "parent": j.parent, "placement": j.placement,
                    "kind": j.kind, "axis": j.axis, "iq": j.iq} for j in scene.joints],
        "meshes": meshes,
        "shapes": [{"name": s.name, "joint": s.joint, "placement": s.placement, "color": s.color,
                    "mesh": s.mesh, "box": s.box} for s in scene.shapes],
        "frames": {name: {"joint": joint, "placement": placement} for name, (joint, placement) in
                   scene.frames.items()},
        "runs": [],
    }
    for run in runs:
        spec["runs"].append({
            "label": run.label, "meta": run.meta, "notes": run.notes, "duration": run.duration,
            "rows": buf.add(run.rows, "u4"), "t": buf.add(run.t, "f8"), "q": buf.add(run.q, "f4"),
            "statuses": run.statuses, "status": buf.add(run.status, "u1"),
            "errors": {name: buf.add(err, "f4") for name, err in run.errors.items()}, "units": run.units,
            "points": {name: {"kind": kind, "values": buf.add(v, "f4"), "targets": buf.add(r, "f4")}
                       for name, (kind, v, r) in run.points.items()},
            "forces": {name: {"frame": frame, "values": buf.add(f, "f4")} for name, (frame, f) in run.forces.items()},
        })
    return spec, buf.encoded()


def _script_safe(text: str) -> str:
    """Text that cannot close the ``<script>`` element it is embedded in."""
    return text.replace("</", "<\\/")


def page_html(spec: dict[str, Any], data: str) -> str:
    """The whole page for a :func:`payload`."""
    slots = {
        "title": html.escape(str(spec["title"])),
        "css": (HERE / "viewer.css").read_text(encoding="utf-8"),
        "meshcat": _script_safe(meshcat_js()),
        "viewer": _script_safe((HERE / "viewer.js").read_text(encoding="utf-8")),
        "spec": _script_safe(json.dumps(spec, separators=(",", ":"), allow_nan=False)),
        "data": data,
    }
    template = (HERE / "template.html").read_text(encoding="utf-8")
    return _SLOT.sub(lambda m: slots[m.group(1)], template)


def write_text_atomic(path: Path, text: str) -> Path:
    """Write ``text`` to ``path`` through a temporary file beside it, so that a failure leaves no file."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        tmp.write_text(text, encoding="utf-8")
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def load_replay(path: str | Path) -> dict[str, Any]:
    """The JSON of a replay page with every array reference replaced by its numpy array."""
    text = Path(path).read_text(encoding="utf-8")
    spec_text = _element(text, "wbc-replay").replace("<\\/", "</")
    raw = zlib.decompress(base64.b64decode(_element(text, "wbc-replay-data")))

    def resolve(node: Any) -> Any:
        if isinstance(node, dict):
            if set(node) == {"offset", "dtype", "shape"}:
                dtype = np.dtype(DTYPES[node["dtype"]]).newbyteorder("<")
                count = int(np.prod(node["shape"])) if node["shape"] else 1
                return np.frombuffer(raw, dtype=dtype, count=count, offset=node["offset"]).reshape(node["shape"])
            return {k: resolve(v) for k, v in node.items()}
        if isinstance(node, list):
            return [resolve(v) for v in node]
        return node

    result: dict[str, Any] = resolve(json.loads(spec_text))
    return result


def _element(text: str, element_id: str) -> str:
    match = re.search(rf'<script id="{element_id}"[^>]*>(.*?)</script>', text, re.S)
    if match is None:
        raise ConfigurationError(f"not a wbc replay page: it has no <script id={element_id!r}>")
    return match.group(1).strip()
