"""Stage I: detection, tracking with re-identification, 2D keypoints, camera-frame SMPL.

Modules: :mod:`.models` (BlazePose model files), :mod:`.detector` (BlazePose detector + coarse
HOG detector), :mod:`.landmarks` (BlazePose landmark model and its keypoint-model adapter),
:mod:`.seams` (the person-detector and keypoint-model Protocols and registries, keypoints by
name), :mod:`.tracker` (association and re-identification), :mod:`.hmr` (camera-frame SMPL
from named keypoints), :mod:`.schedule` (strips, edge tiles, the work budget), :mod:`.stage1`
(the per-frame :class:`~glamr_core.perception.stage1.Stage1`), :mod:`.video` (frames, recorded
runs); command lines: :mod:`.cli`, :mod:`.bench`, :mod:`.gt_tool`.
"""
