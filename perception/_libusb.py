"""Load ``libusb-1.0.so.0`` globally so that ``import open3d`` finds it (import this first)."""

from __future__ import annotations

import ctypes

import libusb_package

ctypes.CDLL(str(libusb_package.get_library_path()), mode=ctypes.RTLD_GLOBAL)
