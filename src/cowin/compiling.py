"""``torch.compile`` as an option (issue 11): compile chosen parts of a model, in place.

Eager stays the default and the tested path. ``--compile PARTS`` on ``cowin train``, ``cowin
predict`` and the benchmarks compiles the named parts with inductor; on CPU inductor needs a C++
compiler. `nn.Module.compile` wraps a module's call and leaves its parameters where they are, so
parameter names, checkpoints and the ONNX export do not change. The dense parts see one shape per
config (the BEV grid is fixed); the encoder sees another number of points in every scan, so it is
compiled with dynamic shapes. ``python benchmarks/bench_compile.py`` measures what each part gains.
"""

import os
import shutil
from collections.abc import Sequence

import torch
from torch import nn

from cowin.errors import CowinError

PARTS = ("encoder", "backbone", "pixel_decoder", "decoder_layers")
CXX_COMPILERS = ("g++", "c++", "clang++")


def parse_parts(text: str) -> tuple[str, ...]:
    """``none`` (or empty): nothing; ``all``: every part; else a comma list of `PARTS`."""
    names = [name.strip() for name in text.split(",") if name.strip()]
    if names in ([], ["none"]):
        return ()
    if names == ["all"]:
        return PARTS
    unknown = [name for name in names if name not in PARTS]
    if unknown:
        raise CowinError(
            f"--compile: unknown part {', '.join(unknown)}; "
            f"use none, all, or a comma list of {', '.join(PARTS)}"
        )
    return tuple(dict.fromkeys(names))  # in the given order, each once


def part_modules(model: nn.Module, part: str) -> list[nn.Module]:
    """The modules that ``part`` names in a `CowinModel` (the decoder layers one by one, so each
    keeps its own graph and the Python loop between them stays eager)."""
    match part:
        case "encoder":
            return [model.encoder]
        case "backbone":
            return [model.backbone]
        case "pixel_decoder":
            return [model.decoder.pixel_decoder]
        case "decoder_layers":
            return list(model.decoder.layers)
    raise CowinError(f"--compile: unknown part {part}")


def check_compiler(device: torch.device) -> None:
    """Inductor writes C++ on CPU: refuse early, in one line, where no compiler is installed."""
    if device.type != "cpu":
        return
    if os.environ.get("CXX") or any(shutil.which(name) for name in CXX_COMPILERS):
        return
    raise CowinError(
        "--compile on CPU needs a C++ compiler (torch inductor); none of "
        f"{', '.join(CXX_COMPILERS)} is on PATH and CXX is not set"
    )


def compile_parts(model: nn.Module, parts: str | Sequence[str], device: torch.device) -> nn.Module:
    """Compile ``parts`` of ``model`` in place (lazily: each graph compiles at its first call).

    ``parts``: names of `PARTS`, or one string as ``--compile`` takes it (``"all"``, a comma list).
    """
    if isinstance(parts, str):
        parts = parse_parts(parts)
    if not parts:
        return model
    check_compiler(device)
    for part in parts:
        for module in part_modules(model, part):
            # points per scan vary: the encoder's shapes are dynamic, the BEV parts' are fixed
            module.compile(dynamic=True if part == "encoder" else None)
    return model


def compiled_parts(model: nn.Module) -> tuple[str, ...]:
    """The parts of ``model`` that `compile_parts` compiled (a check for tests and notebooks)."""
    return tuple(
        part
        for part in PARTS
        if any(
            getattr(m, "_compiled_call_impl", None) is not None for m in part_modules(model, part)
        )
    )
