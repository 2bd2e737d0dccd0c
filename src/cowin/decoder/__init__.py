"""The mask decoder (§3.3): `MaskDecoder` and its `DecoderConfig`."""

from cowin.decoder.mask_decoder import DecoderConfig, MaskDecoder

__all__ = ["DecoderConfig", "MaskDecoder"]
