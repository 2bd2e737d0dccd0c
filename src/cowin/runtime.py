"""How a run uses the machine: device, precision (autocast), threads, ``torch.compile``, malloc.

Every command that runs the model resolves these here and prints `run_line` first, so a figure
always travels with the precision that made it.

**Precision.** ``fp32`` is the default of every command and of ``train.precision``: the published
figures (``docs/results.md``, the model card, the README's demo) were computed in fp32 and
reproduce on any CPU only in fp32; bf16 takes another rounding path and moves detections and AP.
``bf16`` autocasts the matrix products (weights stay fp32); ``auto`` picks bf16 where the device
multiplies it natively (a CUDA GPU that supports it, a CPU with AMX or AVX512_BF16) and fp32
elsewhere, where emulated bf16 is many times slower.

**Threads.** One process gets the cores it may use, shared evenly by the processes on the machine
(`default_threads`); an oversubscribed CPU run is many times slower. `use_threads` sets torch's
count and numpy's BLAS pool (OpenBLAS starts one thread a core, whatever torch was told) through
``threadpoolctl``: a loader worker's numpy products on 2 threads beside a 1-thread training process
took 1.3 of the 2 cores.

**Compile.** ``--compile PARTS`` on ``cowin train``, ``cowin predict`` and the benchmarks compiles
the named parts with inductor (`compile_parts`); on CPU inductor needs a C++ compiler. Eager stays
the default and the tested path. `nn.Module.compile` wraps a module's call and leaves its
parameters where they are, so parameter names, checkpoints and the ONNX export do not change. The
dense parts see one shape per config (the BEV grid is fixed); the encoder sees another number of
points in every scan, so it is compiled with dynamic shapes. ``benchmarks/bench_compile.py``
measures what each part gains.

**Freed memory kept between scans** (`keep_freed_memory`). PyTorch's CPU tensors come from
``malloc``. glibc serves a block above its mmap threshold (128 KiB at start, raised as such blocks
are freed, at most 32 MiB) with fresh pages from the kernel, and hands the free top of its heap
back once it passes the trim threshold, so each scan's BEV-sized buffers are faulted in and zeroed
by the kernel again on every forward. Setting both thresholds high lets the next scan reuse the
pages of the last one; ``benchmarks/bench_allocator.py`` measures it against glibc's defaults.
What it costs: freed memory stays with the process (its RSS keeps the peak of a scan). The
inference commands call it; training does not (its step was no faster with it).
``COWIN_MALLOC=system`` keeps glibc's defaults. Only glibc has these settings: elsewhere (macOS,
Windows, musl) it does nothing.
"""

import ctypes
import os
import platform
import shutil
import warnings
from collections.abc import Sequence
from typing import Literal, get_args

import torch
from threadpoolctl import threadpool_limits
from torch import nn

from cowin import machine
from cowin.errors import ConfigError, CowinError

Precision = Literal["fp32", "bf16"]
PrecisionChoice = Literal["fp32", "bf16", "auto"]
PRECISION_CHOICES: tuple[str, ...] = get_args(PrecisionChoice)
DEFAULT_PRECISION: PrecisionChoice = "fp32"  # the published figures reproduce in fp32 (above)
PRECISION_HELP = "fp32 (default: the published figures), bf16, or auto (bf16 where native)."
DEVICE_CHOICES = ("auto", "cpu", "cuda")


def resolve_device(name: str, local_rank: int = 0) -> torch.device:
    """``auto``: CUDA (this process's local rank) where it is there, else the CPU; ``cpu`` or
    ``cuda``; anything else, or ``cuda`` without a GPU, is a one-line `CowinError`."""
    if name not in DEVICE_CHOICES:
        raise CowinError(f"device must be one of {', '.join(DEVICE_CHOICES)}, got {name!r}")
    if name == "auto":
        name = "cuda" if torch.cuda.is_available() else "cpu"
    if name == "cuda":
        if not torch.cuda.is_available():
            raise CowinError("device 'cuda' asked for, but this torch sees no CUDA device")
        return torch.device("cuda", local_rank)
    return torch.device("cpu")


def native_bf16(device: torch.device) -> bool:
    """Whether ``device`` multiplies bf16 natively: a CUDA GPU that supports it, or a CPU with AMX
    or AVX512_BF16 (without them bf16 is emulated, many times slower than fp32)."""
    if device.type == "cuda":
        return bool(torch.cuda.is_available() and torch.cuda.is_bf16_supported())
    return bool(machine.cpu_bf16_flags())


_warned_slow_bf16: set[str] = set()


def check_precision(precision: str) -> PrecisionChoice:
    """``precision`` if it is one of `PRECISION_CHOICES`, else a one-line `CowinError`."""
    if precision not in PRECISION_CHOICES:
        raise CowinError(
            f"precision must be one of {', '.join(PRECISION_CHOICES)}, got {precision!r}"
        )
    return precision  # type: ignore[return-value]


def resolve_precision(precision: str, device: torch.device) -> Precision:
    """``auto`` -> bf16 where ``device`` has native bf16, else fp32; an explicit bf16 on a device
    without it runs, with one warning per device type and process."""
    precision = check_precision(precision)
    if precision == "auto":
        return "bf16" if native_bf16(device) else "fp32"
    if precision == "bf16" and not native_bf16(device) and device.type not in _warned_slow_bf16:
        _warned_slow_bf16.add(device.type)
        where = machine.cpu_model() if device.type == "cpu" else "this GPU"
        warnings.warn(
            f"bf16 asked for on {where}, which has no native bf16 (AMX / AVX512_BF16): it is "
            "emulated and can be many times slower than fp32 (precision auto picks fp32 here)",
            stacklevel=2,
        )
    return precision


def autocast(device: torch.device, precision: Precision) -> torch.autocast:
    """bf16 autocast on ``device`` for a resolved ``bf16``; a disabled context for ``fp32``."""
    return torch.autocast(device.type, dtype=torch.bfloat16, enabled=precision == "bf16")


def run_line(command: str, device: torch.device, precision: Precision, asked: str) -> str:
    """The first line of a command that runs the model: device, precision, threads, CPU."""
    how = precision if asked == precision else f"{precision} (asked {asked})"
    where = torch.cuda.get_device_name(device) if device.type == "cuda" else machine.cpu_model()
    native = "native bf16" if native_bf16(device) else "no native bf16"
    threads = torch.get_num_threads()
    return (
        f"cowin {command}: device {device.type} ({where}, {native}), precision {how}, "
        f"{threads} thread{'s' if threads != 1 else ''}"
    )


# -- threads ---------------------------------------------------------------------------------------


def default_threads(local_processes: int = 1) -> int:
    """The cores this process may use, shared evenly by the ``local_processes`` on this machine."""
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        cores = os.cpu_count() or 1
    return max(1, cores // max(1, local_processes))


def use_threads(threads: int) -> None:
    """Torch's intra-op threads and numpy's BLAS threads, both ``threads``, for this process."""
    torch.set_num_threads(threads)
    threadpool_limits(limits=threads, user_api="blas")  # a process-wide setting, kept


# -- torch.compile ---------------------------------------------------------------------------------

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


# -- malloc ----------------------------------------------------------------------------------------

ENV = "COWIN_MALLOC"
MODES = ("keep", "system")
# mallopt's parameter numbers (glibc's malloc.h)
M_TRIM_THRESHOLD = -1
M_MMAP_THRESHOLD = -3
MMAP_THRESHOLD = 32 * 2**20  # the largest glibc accepts on 64-bit (HEAP_MAX_SIZE / 2)
TRIM_THRESHOLD = 2**30  # free heap top kept before any is handed back: a scan's peak fits


def malloc_mode() -> str:
    """``COWIN_MALLOC``: ``keep`` (the default) or ``system``; anything else is a `ConfigError`."""
    mode = os.environ.get(ENV, "keep").strip().lower() or "keep"
    if mode not in MODES:
        raise ConfigError(f"{ENV} must be one of {', '.join(MODES)}, got {os.environ[ENV]!r}")
    return mode


def _glibc() -> ctypes.CDLL | None:
    if platform.system() != "Linux" or platform.libc_ver()[0] != "glibc":
        return None
    try:
        libc = ctypes.CDLL("libc.so.6")
        libc.mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
        return libc
    except (OSError, AttributeError):
        return None


def keep_freed_memory() -> bool:
    """Raise glibc's mmap and trim thresholds for this process; True when they were set.

    Process-wide and not undone: call it once, before the first scan, in a process that runs
    inference (the Python API leaves the choice to its caller)."""
    if malloc_mode() == "system":
        return False
    libc = _glibc()
    if libc is None:
        return False
    # both calls return 1 on success, 0 when glibc refuses the value
    mmap_set = libc.mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD) == 1
    return libc.mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD) == 1 and mmap_set
