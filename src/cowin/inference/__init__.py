"""Inference: from the decoder's logits to detections (paper §3.5)."""

from cowin.inference.postprocess import Detections, postprocess, resolve_heading

__all__ = ["Detections", "postprocess", "resolve_heading"]
