"""Fisheye camera model (equidistant projection) and panorama unwarping."""

from safetyd.camera.fisheye import FisheyeCamera
from safetyd.camera.panorama import PanoramaMaps

__all__ = ["FisheyeCamera", "PanoramaMaps"]
