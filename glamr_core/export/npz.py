"""SMPL parameters as an AMASS-style ``.npz``, one per person.

AMASS's keys, in its conventions (z-up world, SMPL ``transl``, axis-angle radians):

| key | shape | content |
|---|---|---|
| ``trans`` | (T, 3) | SMPL ``transl``: pelvis = ``J_0(betas) + trans`` (the body model's J_0) |
| ``root_orient`` | (T, 3) | the body frame -> the z-up world |
| ``pose_body`` | (T, 63) | SMPL joints 1-21 (what AMASS's SMPL-H body pose holds) |
| ``pose_hand`` | (T, 6) | SMPL joints 22-23 (left / right hand; SMPL-24 has no fingers) |
| ``poses`` | (T, 72) | root + 23 joints, SMPL's full pose vector |
| ``betas`` | (B,) | the person's shape (mean over the track) |
| ``mocap_framerate`` | () | frames per second (from the stamps) |
| ``gender``, ``surface_model_type`` | () | ``neutral``, ``smpl`` |

plus GLAMR's own: ``observed`` (T,) (false where infilled), ``present`` (T,) (false where the
person was missing and the body is held), ``stamps_ns`` (T,) int64, ``frame_index`` (T,),
``root_position`` (T, 3) (the pelvis), ``joints`` (T, 24, 3) (world, as published),
``confidence`` (T,), ``track_id``, ``body_model`` (the model file the export used for ``trans``).

``trans`` depends on the body model's pelvis rest position: load the file with the model the
run used (the default self-made one unless $GLAMR_SMPL_MODEL was set), or rebuild ``trans``
from ``root_position``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from glamr_core.body_model import BodyModel
from glamr_core.export.run import PersonTrack

AMASS_KEYS = ("trans", "root_orient", "pose_body", "betas", "mocap_framerate")


def npz_arrays(track: PersonTrack, model: BodyModel, fps: float) -> dict[str, Any]:
    """The arrays of one person's .npz (see the module docstring)."""
    betas = track.mean_betas()
    t = track.num_frames
    trans = np.asarray(
        model.transl_from_root_position(
            track.root_position, np.broadcast_to(betas, (t, len(betas))).copy()
        ),
        dtype=np.float64,
    )
    body = track.body_pose.reshape(t, 69)
    return {
        "trans": trans,
        "root_orient": track.root_orient.astype(np.float64),
        "pose_body": body[:, :63].copy(),
        "pose_hand": body[:, 63:].copy(),
        "poses": np.concatenate([track.root_orient, body], axis=1),
        "betas": betas,
        "num_betas": np.int64(betas.shape[0]),
        "mocap_framerate": np.float64(fps),
        "gender": np.str_("neutral"),
        "surface_model_type": np.str_("smpl"),
        "observed": track.observed.copy(),
        "present": track.present.copy(),
        "stamps_ns": track.stamps_ns.copy(),
        "frame_index": track.frame_index.copy(),
        "root_position": track.root_position.copy(),
        "joints": track.joints.copy(),
        "confidence": track.confidence.copy(),
        "track_id": np.str_(track.track_id),
        "body_model": np.str_(model.name),
    }


def write_npz(track: PersonTrack, model: BodyModel, fps: float, path: Path) -> Path:
    """Write :func:`npz_arrays` to ``path`` (uncompressed, loads with ``allow_pickle=False``)."""
    with path.open("wb") as f:
        np.savez(f, **npz_arrays(track, model, fps))
    return path
