"""safetyd: a safety supervisor for a robot arm among people, with fisheye cameras."""

__version__ = "0.1.0"
