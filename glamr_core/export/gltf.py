"""glTF 2.0 export: every person as a skinned, animated body mesh, plus the camera, in one .glb.

Written here with the standard library and numpy (the format is JSON + one binary buffer);
tests load it back with pygltflib (MIT, PyPI) and decode its accessors.

The scene (y up, metres: the world's ``(x, y, z)`` is written ``(x, z, -y)``, see
glamr_core.export.axes; Blender's glTF importer turns it back into z up):

- per person ``person_<id>``: a skeleton of 24 joint nodes ``<id>_<smpl joint name>`` (SMPL's
  tree) under a node ``person_<id>``, and a mesh node ``<id>_body`` (a scene root, as glTF
  wants skinned meshes) with a skin over them. The mesh is the run's body model
  (glamr_core.body_model) in the person's mean shape, at rest; glTF's linear blend skinning
  with the model's skinning weights (the 4 largest per vertex, renormalised: glTF's JOINTS_0 /
  WEIGHTS_0) poses it. The model's pose-corrective shapes are not representable and left out.
- one animation ``glamr`` over the run's stamps (seconds from the first committed frame):
  per person, the pelvis node's translation (the published pelvis position) and every joint's
  rotation (LINEAR; quaternions made sign-continuous), the other joints' translations (the
  per-frame bone offsets of the published shape, so the joints equal the published ones), and
  the pelvis's scale (STEP: 1 while the person is in the frame, 0 before, after and in gaps,
  which hides the body).
- ``camera``: a perspective camera (vertical field of view and aspect from the run's
  intrinsics when the outputs bag has them) animated along /glamr/camera_pose, and
  ``camera_path``: the camera centres as a line strip.
"""

from __future__ import annotations

import json
import struct
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from glamr_core import geometry
from glamr_core.body_model import BodyModel
from glamr_core.export.axes import rotation_to_y_up, to_y_up
from glamr_core.export.bvh_writer import frame_offsets
from glamr_core.export.run import RunData
from glamr_core.types import SMPL_JOINT_NAMES, SMPL_PARENTS

FloatArray = npt.NDArray[np.float64]

FLOAT, UINT, USHORT, UBYTE = 5126, 5125, 5123, 5121
ARRAY_BUFFER, ELEMENT_ARRAY_BUFFER = 34962, 34963
LINE_STRIP, TRIANGLES = 3, 4
#: glTF's camera looks down its -z with +y up; the optical frame looks down +z with +y down.
GLTF_CAMERA_FROM_OPTICAL = np.diag([1.0, -1.0, -1.0])
_COLOURS = (
    (0.85, 0.33, 0.10),
    (0.00, 0.45, 0.74),
    (0.47, 0.67, 0.19),
    (0.49, 0.18, 0.56),
    (0.93, 0.69, 0.13),
    (0.30, 0.75, 0.93),
    (0.64, 0.08, 0.18),
)


class _Builder:
    """The glTF JSON and its binary buffer, grown accessor by accessor."""

    def __init__(self) -> None:
        self.bin = bytearray()
        self.doc: dict[str, Any] = {
            "asset": {"version": "2.0", "generator": "GLAMR-ROS glamr export"},
            "scene": 0,
            "scenes": [{"name": "glamr", "nodes": []}],
            "nodes": [],
            "meshes": [],
            "materials": [],
            "skins": [],
            "cameras": [],
            "animations": [],
            "accessors": [],
            "bufferViews": [],
            "buffers": [],
        }

    def accessor(
        self,
        data: npt.NDArray[Any],
        component: int,
        kind: str,
        target: int | None = None,
        minmax: bool = False,
    ) -> int:
        """Append ``data`` (count rows of the element type) as a new bufferView + accessor."""
        while len(self.bin) % 4:
            self.bin.append(0)
        raw = np.ascontiguousarray(data).tobytes()
        view: dict[str, Any] = {"buffer": 0, "byteOffset": len(self.bin), "byteLength": len(raw)}
        if target is not None:
            view["target"] = target
        self.bin += raw
        self.doc["bufferViews"].append(view)
        acc: dict[str, Any] = {
            "bufferView": len(self.doc["bufferViews"]) - 1,
            "componentType": component,
            "count": int(data.shape[0]),
            "type": kind,
        }
        if minmax:
            flat = np.asarray(data, dtype=np.float64).reshape(data.shape[0], -1)
            acc["min"] = [float(v) for v in flat.min(axis=0)]
            acc["max"] = [float(v) for v in flat.max(axis=0)]
        self.doc["accessors"].append(acc)
        return len(self.doc["accessors"]) - 1

    def node(self, **fields: Any) -> int:
        self.doc["nodes"].append(fields)
        return len(self.doc["nodes"]) - 1

    def add(self, key: str, item: dict[str, Any]) -> int:
        self.doc[key].append(item)
        return len(self.doc[key]) - 1

    def glb(self) -> bytes:
        """The binary glTF file."""
        while len(self.bin) % 4:
            self.bin.append(0)
        doc = {k: v for k, v in self.doc.items() if v != []}
        doc["buffers"] = [{"byteLength": len(self.bin)}]
        js = json.dumps(doc, separators=(",", ":")).encode()
        js += b" " * (-len(js) % 4)
        total = 12 + 8 + len(js) + 8 + len(self.bin)
        return b"".join(
            [
                struct.pack("<III", 0x46546C67, 2, total),
                struct.pack("<II", len(js), 0x4E4F534A),
                js,
                struct.pack("<II", len(self.bin), 0x004E4942),
                bytes(self.bin),
            ]
        )


def _quat(r: FloatArray) -> npt.NDArray[np.float32]:
    """(T, ..., 3, 3) -> (T, ..., 4) x, y, z, w, sign-continuous along T."""
    q = np.asarray(geometry.matrix_to_quaternion(np.asarray(r, dtype=np.float64)))
    for i in range(1, q.shape[0]):
        flip = np.sum(q[i] * q[i - 1], axis=-1) < 0
        q[i][flip] *= -1.0
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    return q.astype(np.float32)


def _normals(v: FloatArray, faces: npt.NDArray[np.int64]) -> npt.NDArray[np.float32]:
    n = np.zeros_like(v)
    fn = np.cross(v[faces[:, 1]] - v[faces[:, 0]], v[faces[:, 2]] - v[faces[:, 0]])
    for k in range(3):
        np.add.at(n, faces[:, k], fn)
    norm = np.linalg.norm(n, axis=1, keepdims=True)
    n = np.where(norm > 1e-12, n / np.maximum(norm, 1e-12), np.array([0.0, 1.0, 0.0]))
    return n.astype(np.float32)


def _skin_weights(model: BodyModel) -> tuple[npt.NDArray[np.uint8], npt.NDArray[np.float32]]:
    """The 4 largest skinning weights per vertex (renormalised) and their joints."""
    w = np.asarray(model.lbs_weights.detach().cpu().numpy(), dtype=np.float64)
    top = np.argsort(-w, axis=1)[:, :4]
    tw = np.take_along_axis(w, top, axis=1)
    tw /= tw.sum(axis=1, keepdims=True)
    top = np.where(tw > 0, top, 0)  # unused slots: joint 0 with weight 0
    return top.astype(np.uint8), tw.astype(np.float32)


def gltf_bytes(run: RunData, people: list[str], model: BodyModel) -> bytes:
    """The .glb of ``people`` (ids of ``run``) and the camera (see the module docstring)."""
    b = _Builder()
    scene = b.doc["scenes"][0]["nodes"]
    t_run = (run.stamps_ns - run.stamps_ns[0]).astype(np.float64) / 1e9
    run_times = b.accessor(t_run.astype(np.float32), FLOAT, "SCALAR", minmax=True)
    channels: list[dict[str, Any]] = []
    samplers: list[dict[str, Any]] = []

    def animate(node: int, path: str, times: int, values: npt.NDArray[Any], interp: str) -> None:
        kind = {"translation": "VEC3", "scale": "VEC3", "rotation": "VEC4"}[path]
        out = b.accessor(values.astype(np.float32), FLOAT, kind)
        samplers.append({"input": times, "output": out, "interpolation": interp})
        channels.append({"sampler": len(samplers) - 1, "target": {"node": node, "path": path}})

    faces = np.asarray(model.faces, dtype=np.int64)
    shared: dict[str, int] = {}  # one copy of what every body mesh has in common
    for k, pid in enumerate(people):
        tr = run.person(pid)
        betas = tr.mean_betas()
        rest = np.asarray(model.rest_joints(betas), dtype=np.float64)
        verts = np.asarray(model.shaped_vertices(betas), dtype=np.float64)
        # skeleton nodes, SMPL order
        joint_nodes: list[int] = []
        for j, p in enumerate(SMPL_PARENTS):
            t = rest[j] - (rest[p] if p >= 0 else 0.0)
            joint_nodes.append(
                b.node(name=f"{pid}_{SMPL_JOINT_NAMES[j]}", translation=[float(x) for x in t])
            )
        for j, p in enumerate(SMPL_PARENTS):
            if p >= 0:
                b.doc["nodes"][joint_nodes[p]].setdefault("children", []).append(joint_nodes[j])
        ibm = np.tile(np.eye(4), (24, 1, 1))
        ibm[:, :3, 3] = -rest
        ibm_acc = b.accessor(
            ibm.transpose(0, 2, 1).reshape(24, 16).astype(np.float32), FLOAT, "MAT4"
        )  # column-major
        skin = b.add(
            "skins",
            {
                "name": f"{pid}_skin",
                "joints": joint_nodes,
                "inverseBindMatrices": ibm_acc,
                "skeleton": joint_nodes[0],
            },
        )
        if not shared:
            top, tw = _skin_weights(model)
            shared["JOINTS_0"] = b.accessor(top, UBYTE, "VEC4", ARRAY_BUFFER)
            shared["WEIGHTS_0"] = b.accessor(tw, FLOAT, "VEC4", ARRAY_BUFFER)
            small = model.num_vertices < 65535
            shared["indices"] = b.accessor(
                faces.reshape(-1).astype(np.uint16 if small else np.uint32),
                USHORT if small else UINT,
                "SCALAR",
                ELEMENT_ARRAY_BUFFER,
            )
        colour = _COLOURS[k % len(_COLOURS)]
        mat = b.add(
            "materials",
            {
                "name": f"{pid}_material",
                "pbrMetallicRoughness": {
                    "baseColorFactor": [*colour, 1.0],
                    "metallicFactor": 0.0,
                    "roughnessFactor": 0.8,
                },
            },
        )
        prim = {
            "attributes": {
                "POSITION": b.accessor(verts.astype(np.float32), FLOAT, "VEC3", ARRAY_BUFFER, True),
                "NORMAL": b.accessor(_normals(verts, faces), FLOAT, "VEC3", ARRAY_BUFFER),
                "JOINTS_0": shared["JOINTS_0"],
                "WEIGHTS_0": shared["WEIGHTS_0"],
            },
            "indices": shared["indices"],
            "material": mat,
            "mode": TRIANGLES,
        }
        mesh = b.add("meshes", {"name": f"{pid}_body", "primitives": [prim]})
        body = b.node(name=f"{pid}_body", mesh=mesh, skin=skin)
        person = b.node(
            name=f"person_{pid}",
            children=[joint_nodes[0]],
            extras={"track_id": pid, "frames": tr.num_frames},
        )
        scene += [person, body]  # a skinned mesh's node is a scene root (its transform unused)
        # animation
        times = b.accessor(
            ((tr.stamps_ns - run.stamps_ns[0]) / 1e9).astype(np.float32),
            FLOAT,
            "SCALAR",
            minmax=True,
        )
        local = np.empty((tr.num_frames, 24, 3, 3))
        local[:, 0] = rotation_to_y_up(geometry.axis_angle_to_matrix(tr.root_orient))
        local[:, 1:] = geometry.axis_angle_to_matrix(tr.body_pose)
        quats = _quat(local)
        offsets = frame_offsets(model, tr.betas)
        animate(joint_nodes[0], "translation", times, to_y_up(tr.root_position), "LINEAR")
        for j in range(24):
            animate(joint_nodes[j], "rotation", times, quats[:, j], "LINEAR")
            if j:
                animate(joint_nodes[j], "translation", times, offsets[:, j], "LINEAR")
        shown = np.zeros(len(t_run), dtype=bool)
        pos = np.searchsorted(run.stamps_ns, tr.stamps_ns)
        shown[pos] = tr.present
        animate(
            joint_nodes[0],
            "scale",
            run_times,
            np.repeat(shown.astype(np.float64)[:, None], 3, axis=1),
            "STEP",
        )
    _camera(b, run, t_run, run_times, animate)
    b.doc["animations"].append({"name": "glamr", "channels": channels, "samplers": samplers})
    b.doc["scenes"][0]["extras"] = {
        "up_axis": "y (GLAMR world z up written as (x, z, -y))",
        "units": "metres",
        "frames": len(t_run),
        "people": people,
    }
    return b.glb()


def _camera(b: _Builder, run: RunData, t_run: FloatArray, run_times: int, animate: Any) -> None:
    ok = np.all(np.isfinite(run.T_world_cam.reshape(len(t_run), 16)), axis=1)
    if not ok.any():
        return
    k = run.intrinsics
    persp: dict[str, Any] = {"znear": 0.05, "zfar": 1000.0, "yfov": 0.8}
    if k is not None:
        persp["yfov"] = float(2.0 * np.arctan2(k.height / 2.0, k.fy))
        persp["aspectRatio"] = float(k.width / k.height)
    cam = b.add("cameras", {"name": "camera", "type": "perspective", "perspective": persp})
    node = b.node(name="camera", camera=cam)
    b.doc["scenes"][0]["nodes"].append(node)
    T = run.T_world_cam[ok]
    centres = to_y_up(T[:, :3, 3])
    rot = rotation_to_y_up(T[:, :3, :3]) @ GLTF_CAMERA_FROM_OPTICAL
    times = (
        run_times
        if ok.all()
        else b.accessor(t_run[ok].astype(np.float32), FLOAT, "SCALAR", minmax=True)
    )
    animate(node, "translation", times, centres, "LINEAR")
    animate(node, "rotation", times, _quat(rot), "LINEAR")
    if len(centres) >= 2:
        line = b.accessor(centres.astype(np.float32), FLOAT, "VEC3", ARRAY_BUFFER, True)
        mat = b.add(
            "materials",
            {
                "name": "camera_path",
                "pbrMetallicRoughness": {
                    "baseColorFactor": [0.1, 0.1, 0.1, 1.0],
                    "metallicFactor": 0.0,
                },
            },
        )
        mesh = b.add(
            "meshes",
            {
                "name": "camera_path",
                "primitives": [
                    {"attributes": {"POSITION": line}, "mode": LINE_STRIP, "material": mat}
                ],
            },
        )
        b.doc["scenes"][0]["nodes"].append(b.node(name="camera_path", mesh=mesh))


def write_gltf(run: RunData, people: list[str], model: BodyModel, path: Path) -> Path:
    """Write :func:`gltf_bytes` to ``path`` (a .glb)."""
    path.write_bytes(gltf_bytes(run, people, model))
    return path
