"""SMPL body model: rest skeleton, forward kinematics, skinned vertices (batched, differentiable).

Public API (small and stable; shapes use ``...`` for any leading batch dims):

- :func:`load_body_model` (path | None) -> :class:`BodyModel`. Resolution order: the explicit
  path (e.g. ``BodyModelConfig.model_path``), else the environment variable
  ``GLAMR_SMPL_MODEL``, else the committed default self-made model
  (``glamr_core/data/default_body_model.npz``, see glamr_core.body_model_builder). Files:
  an SMPL-format ``.npz`` (what ``glamr import-smpl`` writes) or an official SMPL ``.pkl``
  (read without chumpy, see :func:`load_smpl_pickle`).
- ``BodyModel.rest_joints(betas (..., B) | None)`` -> (..., 24, 3): T-pose joints of a shape,
  in the model's frame (pelvis of the default model's mean shape at the origin).
- ``BodyModel.joints(body_pose (..., 23, 3), root_orient (..., 3) | None,
  root_position (..., 3) | None, betas (..., B) | None)`` -> (..., 24, 3): forward kinematics
  only (the fast path, no vertices).
- ``BodyModel.forward(...)`` (same arguments) -> :class:`BodyOutput` (joints (..., 24, 3),
  vertices (..., V, 3)); ``joints_from_rotmats`` / ``forward_rotmats`` take (..., 24, 3, 3)
  rotation matrices (root first) instead of axis-angle, e.g. from 6D.
- :func:`forward_kinematics` for any tree (rotations, rest joints, parents).

Conventions: SMPL joint order (glamr_core.types.SMPL_JOINT_NAMES); axis-angle in radians;
metres. The model's native frame is SMPL's (y up, x = body's left, z = body's forward);
``root_orient`` rotates it into the caller's frame (see glamr_core.geometry for the z-up world).
**Root position = the pelvis joint position** in the caller's frame, never SMPL's ``transl``:
SMPL places the pelvis at ``J_0(betas) + transl`` (the root rotates about J_0), so
``transl = root_position - rest_joints(betas)[..., 0, :]``
(:meth:`BodyModel.transl_from_root_position`). ``root_position=None`` puts the pelvis at the
origin; ``root_orient=None`` is the identity; ``betas=None`` is the mean shape; betas with fewer
entries than the model has are zero-padded.

Inputs may be torch tensors (outputs are tensors in the model's dtype, differentiable) or numpy
arrays (outputs are float64 numpy arrays). The implementation is a direct SMPL forward
(Loper et al. 2015: shape blend shapes, joint regression, pose blend shapes, kinematic chain,
linear blend skinning) written here, so the default model runs without smplx; tests check it
against smplx on the same file.
"""

from __future__ import annotations

import os
import pickle
import sys
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO, NamedTuple, TypeVar, overload

import numpy as np
import numpy.typing as npt
import torch
from torch import Tensor

from glamr_core import geometry
from glamr_core.errors import InputDataError, ModelError
from glamr_core.types import NUM_BODY_JOINTS, NUM_JOINTS, SMPL_PARENTS

ArrayT = TypeVar("ArrayT", np.ndarray, Tensor)  # type: ignore[type-arg]

SMPL_MODEL_ENV = "GLAMR_SMPL_MODEL"
DEFAULT_MODEL_PATH = Path(__file__).resolve().parent / "data" / "default_body_model.npz"

#: Keys an SMPL-format file must provide (shapes: V vertices, B betas, P = 207 pose features).
REQUIRED_KEYS = (
    "v_template",
    "shapedirs",
    "posedirs",
    "J_regressor",
    "weights",
    "kintree_table",
    "f",
)

#: Landmark vertices of the official SMPL topology (6,890 vertices), as in smplx's
#: ``vertex_ids['smplh']`` (the SMPL-H body shares SMPL's mesh).
SMPL_6890_LANDMARKS: dict[str, int] = {
    "nose": 332, "right_eye": 6260, "left_eye": 2800, "right_ear": 4071, "left_ear": 583,
    "right_thumb": 6191, "right_index": 5782, "right_middle": 5905, "right_ring": 6016,
    "right_pinky": 6133, "left_thumb": 2746, "left_index": 2319, "left_middle": 2445,
    "left_ring": 2556, "left_pinky": 2673, "left_big_toe": 3216, "left_small_toe": 3226,
    "left_heel": 3387, "right_big_toe": 6617, "right_small_toe": 6624, "right_heel": 6787,
}  # fmt: skip


@dataclass(frozen=True)
class BodyModelConfig:
    """Which body model file to use."""

    model_path: str = ""
    """SMPL-format .npz or official SMPL .pkl; "" = $GLAMR_SMPL_MODEL if set, else the default
    self-made model shipped in glamr_core/data."""


class BodyOutput(NamedTuple):
    """Result of :meth:`BodyModel.forward`.

    Attributes:
        joints: (..., 24, 3) posed joints, caller's frame.
        vertices: (..., V, 3) posed vertices, or None when not requested.
    """

    joints: Tensor
    vertices: Tensor | None


# --------------------------------------------------------------------------------------------
# kinematics


def forward_kinematics(
    rotmats: Tensor, rest_joints: Tensor, parents: tuple[int, ...]
) -> tuple[Tensor, Tensor]:
    """Kinematic chain. rotmats (..., J, 3, 3) local rotations (root first, parents before
    children), rest_joints (..., J, 3) rest positions, parents (J,) with -1 for the root.

    Returns (joints (..., J, 3), global rotations (..., J, 3, 3)); the root joint stays at its
    rest position (add a translation yourself).
    """
    n = len(parents)
    if rotmats.shape[-3:] != (n, 3, 3) or rest_joints.shape[-2:] != (n, 3):
        raise InputDataError(
            f"forward_kinematics: rotmats must be (..., {n}, 3, 3) and rest_joints (..., {n}, 3), "
            f"got {tuple(rotmats.shape)} and {tuple(rest_joints.shape)}"
        )
    rots: list[Tensor] = []
    pos: list[Tensor] = []
    for j, p in enumerate(parents):
        if p < 0:
            rots.append(rotmats[..., j, :, :])
            pos.append(rest_joints[..., j, :])
        else:
            if p >= j:
                raise InputDataError(f"forward_kinematics: parent {p} of joint {j} must come first")
            offset = rest_joints[..., j, :] - rest_joints[..., p, :]
            rots.append(rots[p] @ rotmats[..., j, :, :])
            pos.append(pos[p] + (rots[p] @ offset[..., None])[..., 0])
    batch = geometry.batch_shape(rotmats.shape[:-3], rest_joints.shape[:-2])
    joints = torch.stack([x.expand(*batch, 3) for x in pos], -2)
    grot = torch.stack([x.expand(*batch, 3, 3) for x in rots], -3)
    return joints, grot


# --------------------------------------------------------------------------------------------
# the model


class BodyModel(torch.nn.Module):
    """An SMPL-format body model (see the module doc for the API and conventions).

    Attributes:
        name: where it came from (file path or model name).
        parents: (24,) kinematic tree, -1 for the root.
        faces: (F, 3) int64 triangle vertex ids (numpy).
        landmarks: landmark name -> vertex id (nose, eyes, ears, toes, heels, fingertips...,
            whichever the model defines).
    """

    v_template: Tensor
    shapedirs: Tensor
    posedirs: Tensor
    J_regressor: Tensor
    lbs_weights: Tensor
    J_template: Tensor
    J_shapedirs: Tensor

    def __init__(
        self,
        arrays: Mapping[str, npt.NDArray[Any]],
        name: str,
        dtype: torch.dtype = torch.float32,
    ) -> None:
        super().__init__()
        missing = [k for k in REQUIRED_KEYS if k not in arrays]
        if missing:
            raise ModelError(
                f"body model {name}: missing {missing}; an SMPL-format file needs {REQUIRED_KEYS} "
                "(convert official SMPL .pkl files with `glamr import-smpl`)"
            )
        v = np.asarray(arrays["v_template"], dtype=np.float64)
        n_v = v.shape[0]
        shapedirs = np.asarray(arrays["shapedirs"], dtype=np.float64)
        posedirs = np.asarray(arrays["posedirs"], dtype=np.float64)
        jreg = _dense(arrays["J_regressor"])
        weights = np.asarray(arrays["weights"], dtype=np.float64)
        kintree = np.asarray(arrays["kintree_table"]).astype(np.int64)
        faces = np.asarray(arrays["f"]).astype(np.int64)
        expect = {
            "v_template": (v.shape, (n_v, 3)),
            "shapedirs": (shapedirs.shape[:2], (n_v, 3)),
            "posedirs": (posedirs.shape, (n_v, 3, 9 * NUM_BODY_JOINTS)),
            "J_regressor": (jreg.shape, (NUM_JOINTS, n_v)),
            "weights": (weights.shape, (n_v, NUM_JOINTS)),
            "kintree_table": (kintree.shape, (2, NUM_JOINTS)),
        }
        for key, (got, want) in expect.items():
            if tuple(got) != want or shapedirs.ndim != 3:
                raise ModelError(
                    f"body model {name}: {key} has shape {tuple(got)}, expected {want} "
                    "(SMPL layout: v_template (V,3), shapedirs (V,3,B), posedirs (V,3,207), "
                    "J_regressor (24,V), weights (V,24), kintree_table (2,24))"
                )
        parents = tuple(int(p) for p in kintree[0])
        parents = (-1, *parents[1:])
        if parents != SMPL_PARENTS:
            raise ModelError(
                f"body model {name}: kintree_table parents {parents} are not SMPL's 24-joint tree"
            )
        self.name = name
        self.parents: tuple[int, ...] = parents
        self.faces: npt.NDArray[np.int64] = faces
        self.landmarks: dict[str, int] = _landmarks(arrays, n_v)
        self.pose_dependent = bool(np.any(posedirs != 0))
        self.register_buffer("v_template", torch.tensor(v, dtype=dtype))
        self.register_buffer("shapedirs", torch.tensor(shapedirs, dtype=dtype))
        # (P, V*3) as smplx stores it: v_posed = pose_feature @ posedirs
        self.register_buffer(
            "posedirs", torch.tensor(posedirs.reshape(n_v * 3, -1).T.copy(), dtype=dtype)
        )
        self.register_buffer("J_regressor", torch.tensor(jreg, dtype=dtype))
        self.register_buffer("lbs_weights", torch.tensor(weights, dtype=dtype))
        self.register_buffer("J_template", torch.tensor(jreg @ v, dtype=dtype))
        self.register_buffer(
            "J_shapedirs", torch.tensor(np.einsum("jv,vcb->jcb", jreg, shapedirs), dtype=dtype)
        )

    # ---------------------------------------------------------------------- construction

    @classmethod
    def from_file(
        cls, path: str | os.PathLike[str], dtype: torch.dtype = torch.float32
    ) -> BodyModel:
        """Load an SMPL-format .npz or an official SMPL .pkl (without chumpy)."""
        return cls(load_smpl_arrays(path), name=str(path), dtype=dtype)

    @classmethod
    def default(cls, dtype: torch.dtype = torch.float32) -> BodyModel:
        """The committed self-made default model."""
        return cls.from_file(DEFAULT_MODEL_PATH, dtype=dtype)

    # ---------------------------------------------------------------------- properties

    @property
    def num_betas(self) -> int:
        return int(self.shapedirs.shape[-1])

    @property
    def num_vertices(self) -> int:
        return int(self.v_template.shape[0])

    @property
    def dtype(self) -> torch.dtype:
        return self.v_template.dtype

    # ---------------------------------------------------------------------- API

    @overload
    def rest_joints(self, betas: None = None) -> Tensor: ...
    @overload
    def rest_joints(self, betas: ArrayT) -> ArrayT: ...
    def rest_joints(self, betas: Any = None) -> Any:
        """T-pose joints (..., 24, 3) for betas (..., B) (None: mean shape, a (24, 3) tensor)."""
        b = self._betas(_t(betas, self), ())
        out = self.J_template + torch.einsum("jcb,...b->...jc", self.J_shapedirs, b)
        return out if betas is None else _ret(out, betas)

    def standing_pelvis_height(self) -> float:
        """Pelvis height (m) of the mean shape standing in the rest pose: the pelvis above the
        lower foot joint (SMPL's rest pose is y-up) plus 4 cm of sole. The one formula of the
        stage III baselines ('static', 'camera_frame')."""
        rest = self.rest_joints().detach().cpu().double().numpy()
        return float(rest[0, 1] - min(rest[10, 1], rest[11, 1]) + 0.04)

    @overload
    def shaped_vertices(self, betas: None = None) -> Tensor: ...
    @overload
    def shaped_vertices(self, betas: ArrayT) -> ArrayT: ...
    def shaped_vertices(self, betas: Any = None) -> Any:
        """T-pose vertices (..., V, 3) for betas (..., B) (None: mean shape, a tensor)."""
        b = self._betas(_t(betas, self), ())
        out = self.v_template + torch.einsum("vcb,...b->...vc", self.shapedirs, b)
        return out if betas is None else _ret(out, betas)

    def transl_from_root_position(
        self, root_position: ArrayT, betas: ArrayT | None = None
    ) -> ArrayT:
        """SMPL ``transl`` (..., 3) that puts the pelvis at root_position (..., 3)."""
        rp = _tr(root_position, self)
        j0 = self._rest(self._betas(_t(betas, self), rp.shape[:-1]))[..., 0, :]
        return _ret(rp - j0, root_position)

    def root_position_from_transl(self, transl: ArrayT, betas: ArrayT | None = None) -> ArrayT:
        """Pelvis position (..., 3) of an SMPL body with ``transl`` (..., 3)."""
        tr = _tr(transl, self)
        j0 = self._rest(self._betas(_t(betas, self), tr.shape[:-1]))[..., 0, :]
        return _ret(tr + j0, transl)

    def joints(
        self,
        body_pose: ArrayT,
        root_orient: ArrayT | None = None,
        root_position: ArrayT | None = None,
        betas: ArrayT | None = None,
    ) -> ArrayT:
        """Forward kinematics only: joints (..., 24, 3). body_pose (..., 23, 3) axis-angle,
        root_orient (..., 3), root_position (..., 3) pelvis, betas (..., B)."""
        rot = self._rotmats(body_pose, root_orient)
        out = self._forward(rot, _t(root_position, self), _t(betas, self), False).joints
        return _ret(out, body_pose)

    def forward(  # type: ignore[override]
        self,
        body_pose: Tensor | npt.NDArray[Any],
        root_orient: Tensor | npt.NDArray[Any] | None = None,
        root_position: Tensor | npt.NDArray[Any] | None = None,
        betas: Tensor | npt.NDArray[Any] | None = None,
        vertices: bool = True,
    ) -> BodyOutput:
        """Joints (..., 24, 3) and vertices (..., V, 3) (tensors, also for numpy inputs)."""
        rot = self._rotmats(body_pose, root_orient)
        return self._forward(rot, _t(root_position, self), _t(betas, self), vertices)

    def joints_from_rotmats(
        self,
        rotmats: ArrayT,
        root_position: ArrayT | None = None,
        betas: ArrayT | None = None,
    ) -> ArrayT:
        """Joints (..., 24, 3) from rotation matrices (..., 24, 3, 3), root first."""
        out = self._forward(_tr(rotmats, self), _t(root_position, self), _t(betas, self), False)
        return _ret(out.joints, rotmats)

    def forward_rotmats(
        self,
        rotmats: Tensor,
        root_position: Tensor | None = None,
        betas: Tensor | None = None,
        vertices: bool = True,
    ) -> BodyOutput:
        """Joints and vertices from rotation matrices (..., 24, 3, 3), root first."""
        return self._forward(rotmats.to(self.dtype), root_position, betas, vertices)

    # ---------------------------------------------------------------------- internals

    def _rotmats(self, body_pose: Any, root_orient: Any) -> Tensor:
        bp = _tr(body_pose, self)
        if bp.shape[-2:] != (NUM_BODY_JOINTS, 3):
            raise InputDataError(
                f"body_pose must be (..., 23, 3) axis-angle, got {tuple(bp.shape)}; "
                "reshape a flat (..., 69) pose with .reshape(..., 23, 3)"
            )
        ro = _t(root_orient, self)
        if ro is None:
            ro = torch.zeros(3, dtype=bp.dtype, device=bp.device)
        if ro.shape[-1:] != (3,):
            raise InputDataError(f"root_orient must be (..., 3) axis-angle, got {tuple(ro.shape)}")
        batch = geometry.batch_shape(bp.shape[:-2], ro.shape[:-1])
        aa = torch.cat(
            [ro.expand(*batch, 3)[..., None, :], bp.expand(*batch, NUM_BODY_JOINTS, 3)], -2
        )
        return geometry.axis_angle_to_matrix(aa)

    def _betas(self, betas: Tensor | None, batch: tuple[int, ...] | torch.Size) -> Tensor:
        nb = self.num_betas
        if betas is None:
            return torch.zeros(*batch, nb, dtype=self.dtype, device=self.v_template.device)
        if betas.shape[-1] > nb:
            extra = betas[..., nb:]
            if torch.any(extra != 0):
                raise InputDataError(
                    f"betas have {betas.shape[-1]} entries but {self.name} has {nb} shape "
                    "directions; pass at most that many (or zeros beyond them)"
                )
            betas = betas[..., :nb]
        if betas.shape[-1] < nb:
            pad = torch.zeros(
                *betas.shape[:-1], nb - betas.shape[-1], dtype=betas.dtype, device=betas.device
            )
            betas = torch.cat([betas, pad], -1)
        return betas

    def _rest(self, betas: Tensor) -> Tensor:
        return self.J_template + torch.einsum("jcb,...b->...jc", self.J_shapedirs, betas)

    def _forward(
        self,
        rot: Tensor,
        root_position: Tensor | None,
        betas: Tensor | None,
        with_vertices: bool,
    ) -> BodyOutput:
        if rot.shape[-3:] != (NUM_JOINTS, 3, 3):
            raise InputDataError(f"rotations must be (..., 24, 3, 3), got {tuple(rot.shape)}")
        b = self._betas(betas, ())
        rest = self._rest(b)  # (..b, 24, 3)
        joints, grot = forward_kinematics(rot, rest, self.parents)
        shift = -rest[..., :1, :]
        if root_position is not None:
            if root_position.shape[-1:] != (3,):
                raise InputDataError(
                    f"root_position must be (..., 3), got {tuple(root_position.shape)}"
                )
            shift = shift + root_position[..., None, :]
        joints = joints + shift
        if not with_vertices:
            return BodyOutput(joints, None)
        v = self.v_template + torch.einsum("vcb,...b->...vc", self.shapedirs, b)
        if self.pose_dependent:
            eye = torch.eye(3, dtype=rot.dtype, device=rot.device)
            feat = (rot[..., 1:, :, :] - eye).flatten(-3)
            pd = feat @ self.posedirs
            v = v + pd.reshape(*pd.shape[:-1], self.num_vertices, 3)
        # A_j = [R_j, p_j - R_j rest_j]  (p_j: posed joint before the root shift)
        t = (joints - shift) - (grot @ rest[..., None])[..., 0]
        a = torch.cat([grot, t[..., None]], -1).flatten(-2)  # (..., 24, 12)
        tv = self.lbs_weights @ a
        tv = tv.reshape(*tv.shape[:-1], 3, 4)  # (..., V, 3, 4)
        verts = (tv[..., :3] @ v[..., None])[..., 0] + tv[..., 3] + shift
        return BodyOutput(joints, verts)


def _dense(x: Any) -> npt.NDArray[np.float64]:
    if hasattr(x, "toarray"):
        return np.asarray(x.toarray(), dtype=np.float64)
    return np.asarray(x, dtype=np.float64)


def _landmarks(arrays: Mapping[str, npt.NDArray[Any]], n_v: int) -> dict[str, int]:
    if "landmark_names" in arrays and "landmark_vertex_ids" in arrays:
        names = [str(n) for n in np.asarray(arrays["landmark_names"]).tolist()]
        ids = [int(i) for i in np.asarray(arrays["landmark_vertex_ids"]).tolist()]
        return dict(zip(names, ids, strict=True))
    if n_v == 6890:
        return dict(SMPL_6890_LANDMARKS)
    return {}


def _t(x: Any, model: BodyModel) -> Tensor | None:
    return None if x is None else _tr(x, model)


def _tr(x: Any, model: BodyModel) -> Tensor:
    if isinstance(x, Tensor):
        return x.to(model.dtype)
    return torch.as_tensor(np.asarray(x, dtype=np.float64)).to(model.dtype)


def _ret(out: Tensor, like: ArrayT) -> ArrayT:
    if isinstance(like, Tensor):
        return out
    arr: ArrayT = out.detach().cpu().numpy().astype(np.float64)
    return arr


# --------------------------------------------------------------------------------------------
# files


def resolve_model_path(path: str | os.PathLike[str] | None = None) -> Path:
    """Explicit path, else $GLAMR_SMPL_MODEL, else the default model; checks it exists."""
    if path is not None and str(path) != "":
        chosen, origin = Path(path).expanduser(), "the configured model_path"
    elif os.environ.get(SMPL_MODEL_ENV):
        chosen, origin = Path(os.environ[SMPL_MODEL_ENV]).expanduser(), f"${SMPL_MODEL_ENV}"
    else:
        chosen, origin = DEFAULT_MODEL_PATH, "the default model"
    if not chosen.is_file():
        raise ModelError(
            f"body model file {chosen} (from {origin}) does not exist; point it at an SMPL .npz "
            f"or .pkl, or unset {SMPL_MODEL_ENV} to use the default self-made model"
        )
    return chosen


def default_model_path() -> Path:
    """The body model file used when none is configured: $GLAMR_SMPL_MODEL if set, else the
    committed default. It may be an .npz or an official .pkl: read it with
    :func:`load_smpl_arrays`."""
    return resolve_model_path(None)


def load_body_model(
    path: str | os.PathLike[str] | None = None, dtype: torch.dtype = torch.float32
) -> BodyModel:
    """The body model to use: ``path`` if given, else $GLAMR_SMPL_MODEL, else the default."""
    return BodyModel.from_file(resolve_model_path(path), dtype=dtype)


def load_smpl_arrays(path: str | os.PathLike[str]) -> dict[str, npt.NDArray[Any]]:
    """Read an SMPL-format .npz, or an official SMPL .pkl, into plain numpy arrays."""
    p = Path(path)
    try:
        if p.suffix == ".npz":
            with np.load(p, allow_pickle=False) as z:
                return {k: z[k] for k in z.files}
        if p.suffix == ".pkl":
            return load_smpl_pickle(p)
    except ModelError:
        raise
    except (OSError, ValueError, pickle.UnpicklingError, EOFError) as err:
        raise ModelError(f"cannot read body model {p}: {err}") from err
    raise ModelError(f"body model {p}: unknown file type {p.suffix!r}; use an SMPL .npz or .pkl")


class _ChumpyStandIn:
    """Takes the place of any chumpy class while unpickling: keeps the pickled state."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        self._args = args

    def __setstate__(self, state: Any) -> None:
        self.__dict__["_state"] = state

    def value(self, key: str) -> npt.NDArray[Any]:
        state = self.__dict__.get("_state")
        if isinstance(state, dict) and "x" in state:
            return np.asarray(state["x"])
        kind = type(state).__name__
        raise ModelError(
            f"SMPL pickle: {key} is a derived chumpy expression ({kind} state without 'x'); "
            "only stored chumpy arrays can be read without chumpy"
        )


class _SmplUnpickler(pickle.Unpickler):
    def find_class(self, module: str, name: str) -> Any:
        if module == "chumpy" or module.startswith("chumpy."):
            return _ChumpyStandIn
        if module.startswith("scipy.sparse"):
            import scipy.sparse

            if hasattr(scipy.sparse, name):
                return getattr(scipy.sparse, name)
        if module.startswith("numpy.core"):  # pickles from numpy 1.x
            module = "numpy._core" + module[len("numpy.core") :]
        return super().find_class(module, name)


def load_smpl_pickle(path: str | os.PathLike[str]) -> dict[str, npt.NDArray[Any]]:
    """Read an official SMPL .pkl (Python 2 pickle with chumpy arrays and a scipy.sparse
    J_regressor) without chumpy; returns the SMPL-format arrays (see :data:`REQUIRED_KEYS`)."""
    with open(path, "rb") as fh:
        raw = _unpickle(fh)
    if not isinstance(raw, dict):
        raise ModelError(f"SMPL pickle {path}: expected a dict, got {type(raw).__name__}")
    out: dict[str, npt.NDArray[Any]] = {}
    for key in REQUIRED_KEYS:
        if key not in raw:
            raise ModelError(f"SMPL pickle {path}: key {key!r} missing (found {sorted(raw)})")
        val = raw[key]
        if isinstance(val, _ChumpyStandIn):
            out[key] = val.value(key)
        elif key == "J_regressor":
            out[key] = _dense(val)
        else:
            out[key] = np.asarray(val)
    kt = out["kintree_table"].astype(np.int64)
    kt[0, 0] = -1  # stored as uint32 4294967295
    out["kintree_table"] = kt
    return out


def _unpickle(fh: BinaryIO) -> Any:
    return _SmplUnpickler(fh, encoding="latin1").load()


def write_smpl_npz(arrays: Mapping[str, npt.NDArray[Any]], dst: str | os.PathLike[str]) -> None:
    """Write SMPL-format arrays as a clean (pickle-free) compressed .npz."""
    clean = {k: np.asarray(arrays[k]) for k in REQUIRED_KEYS}
    clean["J_regressor"] = _dense(arrays["J_regressor"]).astype(np.float32)
    for k in ("v_template", "shapedirs", "posedirs", "weights"):
        clean[k] = clean[k].astype(np.float32)
    clean["kintree_table"] = clean["kintree_table"].astype(np.int64)
    clean["f"] = clean["f"].astype(np.int64)
    for k in ("landmark_names", "landmark_vertex_ids", "vertex_part", "model_name", "height_m"):
        if k in arrays:
            clean[k] = np.asarray(arrays[k])
    if "landmark_names" not in clean and clean["v_template"].shape[0] == 6890:
        clean["landmark_names"] = np.array(list(SMPL_6890_LANDMARKS))
        clean["landmark_vertex_ids"] = np.array(list(SMPL_6890_LANDMARKS.values()), dtype=np.int64)
    np.savez_compressed(dst, **clean)  # type: ignore[arg-type]


# --------------------------------------------------------------------------------------------
# `glamr import-smpl`


def add_arguments(parser: Any) -> None:
    parser.add_argument("src", help="official SMPL model file (.pkl, e.g. SMPL_NEUTRAL.pkl)")
    parser.add_argument("dst", help="output .npz (then set GLAMR_SMPL_MODEL to it)")


def run(args: Any) -> int:
    arrays = load_smpl_arrays(args.src)
    model = BodyModel(arrays, name=str(args.src))  # validates shapes and the tree
    write_smpl_npz(arrays, args.dst)
    print(
        f"wrote {args.dst}: {model.num_vertices} vertices, {model.num_betas} betas, "
        f"pose correctives {'yes' if model.pose_dependent else 'no'}; "
        f"use it with: export {SMPL_MODEL_ENV}={Path(args.dst).resolve()}",
        file=sys.stdout,
    )
    return 0
