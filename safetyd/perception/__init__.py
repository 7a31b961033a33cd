"""Per-camera perception (the paper's section IV): background model,
illumination changes, frame level, egomotion, panorama patterns."""

from safetyd.perception.pipeline import CameraPerception

__all__ = ["CameraPerception"]
