"""Backbones: BEV map -> F_1..F_4 with declared channels and strides (SPCN §3.2, ResNet-50 §4.4)."""
