"""Rig calibration: ChArUco boards, bundle adjustment, the SfM route and calibration files.

Pure array modules (no file I/O): ``board`` (geometry), ``detect``, ``intrinsics``,
``extrinsics``, ``bundle``, ``world``, ``charuco`` (the whole ChArUco route), ``compare``,
``report``. File formats live in ``interchange`` and ``board`` (printing); ``sfm`` runs
pycolmap in a scratch folder; ``commands`` is what the ``stc calibrate`` CLI calls.
"""

from stc_service.calibration.errors import CalibrationError

__all__ = ["CalibrationError"]
