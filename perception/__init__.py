"""Pose estimation of the steam-generator compartment: a DOPE-style keypoint network,
PnP with the floor prior, and ICP refinement against the twin's own compartment geometry.

The one entry point is :func:`perception.estimator.estimate_compartment_pose`.
Open3D needs ``libusb-1.0.so.0``: :mod:`perception._libusb` loads it before any module
here imports open3d (``icp`` imports it too, for the editable install's namespace path).
"""

from __future__ import annotations

from manway.perception import _libusb  # noqa: F401
