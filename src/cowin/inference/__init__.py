"""Inference: from the decoder's logits to detections (paper §3.5)."""

from cowin.inference.postprocess import (
    Detections,
    postprocess,
    postprocess_embeddings,
    resolve_heading,
)

__all__ = ["Detections", "postprocess", "postprocess_embeddings", "resolve_heading"]
