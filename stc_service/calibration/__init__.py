"""Rig calibration: ChArUco boards, bundle adjustment, the SfM route and calibration files.

On arrays (no file I/O): ``board`` (definition and geometry; printing is its one I/O
function), ``detect``, ``intrinsics``, ``extrinsics`` (the pose graph), ``bundle`` (sparse
bundle adjustment), ``world`` (the floor board's world frame), ``charuco`` (the whole
ChArUco route), ``camera_model``, ``compare`` and ``report``.
Files and tools: ``interchange`` (COLMAP, OpenCV, Pose2Sim), ``sfm`` (pycolmap in a scratch
folder), ``capture_io`` (reading a take), ``layout`` (``stc rig show``), ``rigio`` (rig
configs), and ``commands`` / ``sfm_command``, which the ``stc calibrate`` CLI calls.
"""

from stc_service.calibration.errors import BoardSpecError, CalibrationError, InterchangeError

__all__ = ["BoardSpecError", "CalibrationError", "InterchangeError"]
