"""What machine a run or benchmark ran on: CPU model, native bf16 support, threads, torch.

Benchmarks and training summaries print this next to their figures: the machines here differ (an
Intel with AMX bf16, an AMD EPYC without any native bf16, where bf16 matrix products are ~150x
slower than fp32), so figures are only compared within one run on one machine.
"""

import platform
from pathlib import Path

BF16_FLAGS = ("amx_bf16", "avx512_bf16")


def _cpuinfo() -> str:
    try:
        return Path("/proc/cpuinfo").read_text(errors="replace")
    except OSError:
        return ""


def cpu_model() -> str:
    for line in _cpuinfo().splitlines():
        if line.startswith("model name"):
            return line.split(":", 1)[1].strip()
    return platform.processor() or platform.machine() or "unknown CPU"


def cpu_bf16_flags() -> tuple[str, ...]:
    """The native bf16 instruction sets the CPU reports (empty: bf16 is emulated, slow)."""
    flags: set[str] = set()
    for line in _cpuinfo().splitlines():
        if line.startswith("flags"):
            flags |= set(line.split(":", 1)[1].split())
    return tuple(flag for flag in BF16_FLAGS if flag in flags)


def describe() -> dict[str, object]:
    import torch

    return {
        "cpu": cpu_model(),
        "cpu_bf16": list(cpu_bf16_flags()),
        "torch": torch.__version__,
        "threads": torch.get_num_threads(),
        "cuda": torch.cuda.get_device_name(0) if torch.cuda.is_available() else None,
    }


def describe_line() -> str:
    info = describe()
    bf16 = ", ".join(info["cpu_bf16"]) or "none (bf16 emulated: slow)"
    gpu = f"; GPU {info['cuda']}" if info["cuda"] else ""
    torch_part = f"torch {info['torch']}, {info['threads']} threads"
    return f"CPU {info['cpu']}; native bf16: {bf16}; {torch_part}{gpu}"
