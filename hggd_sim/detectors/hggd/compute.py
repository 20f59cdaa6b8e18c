"""Where and in what precision HGGD's network runs: resolved from the machine, not assumed.

Three settings, each with ``"auto"`` as its default (:class:`Compute` holds what they
resolve to):

* ``device``: ``"cpu"`` or ``"cuda"``; ``auto`` takes CUDA where torch sees a GPU.
* ``precision``: ``"fp32"`` or ``"bf16"``; ``auto`` takes bfloat16 only on a CPU that runs
  it natively (AMX or AVX512-BF16, within the ISA that ``ONEDNN_MAX_CPU_ISA`` and
  ``ATEN_CPU_CAPABILITY`` allow) and float32 everywhere else, CUDA included. On a CPU
  without native bfloat16, torch emulates it at 20-30x the cost of float32.
* ``runtime``: ``"torch"`` or ``"openvino"`` for NMG; ``auto`` takes OpenVINO for float32 on
  the CPU, where its fused kernels run NMG's point layers faster than torch's GEMMs
  (``experiments/bench_hggd.py``), and torch everywhere else (bfloat16 on AMX, CUDA).
"""

from __future__ import annotations

import functools
import importlib.util
import os
from dataclasses import asdict, dataclass
from typing import Any

from hggd_sim.errors import ConfigError
from hggd_sim.machine import cpu_name

DEVICES = ("auto", "cpu", "cuda")
PRECISIONS = ("auto", "fp32", "bf16")
RUNTIMES = ("auto", "torch", "openvino")

#: oneDNN's ISA names (``ONEDNN_MAX_CPU_ISA``) from which bfloat16 matrix products are native.
_ONEDNN_BF16_ISAS = ("AVX512_CORE_BF16", "AVX10_1_512", "AVX512_CORE_AMX", "AVX10_1_512_AMX", "ALL")


@dataclass(frozen=True)
class CpuInfo:
    """The CPU as torch sees it.

    Attributes:
        name: the model name and core count (:func:`hggd_sim.machine.cpu_name`).
        capability: torch's ATen vector ISA (``AVX2``, ``AVX512``, ``DEFAULT``, ...).
        amx: AMX tiles present.
        avx512_bf16: AVX512-BF16 present.
        native_bf16: bfloat16 matrix products run natively here, within the ISA limits
            the environment sets.
    """

    name: str
    capability: str
    amx: bool
    avx512_bf16: bool
    native_bf16: bool

    def describe(self) -> str:
        bf16 = "native bf16" if self.native_bf16 else "no native bf16"
        return f"{self.name} ({self.capability}, {bf16})"


@functools.cache
def cpu_info() -> CpuInfo:
    """This machine's :class:`CpuInfo` (imports torch)."""
    import torch

    capability = torch.backends.cpu.get_cpu_capability()
    amx = _cpu_flag(torch, "_is_amx_tile_supported")
    avx512_bf16 = _cpu_flag(torch, "_is_avx512_bf16_supported")
    limit = os.environ.get("ONEDNN_MAX_CPU_ISA", "ALL").strip().upper() or "ALL"
    native = (amx or avx512_bf16) and capability.startswith("AVX512") and limit in _ONEDNN_BF16_ISAS
    return CpuInfo(cpu_name(), capability, amx, avx512_bf16, native)


def _cpu_flag(torch, name: str) -> bool:
    """One of torch's CPU feature checks (``torch.cpu._is_*``); False where this torch lacks it."""
    check = getattr(torch.cpu, name, None)
    return bool(check()) if callable(check) else False


@dataclass(frozen=True)
class Compute:
    """What ``device``, ``precision`` and ``runtime`` resolved to on this machine."""

    device: str
    precision: str
    runtime: str

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def check_choice(field: str, value: object, choices: tuple[str, ...]) -> None:
    """Raise :class:`ConfigError` naming ``field`` unless ``value`` is one of ``choices``."""
    if value not in choices:
        raise ConfigError("", field, f"must be one of {', '.join(repr(c) for c in choices)}, got {value!r}")


def resolve(device: str = "auto", precision: str = "auto", runtime: str = "auto") -> Compute:
    """The :class:`Compute` these settings give here (imports torch).

    Raises:
        ConfigError: an unknown value, ``device = "cuda"`` where torch sees no GPU,
            ``runtime = "openvino"`` where OpenVINO is not installed or with bf16 or CUDA.
    """
    import torch

    check_choice("device", device, DEVICES)
    check_choice("precision", precision, PRECISIONS)
    check_choice("runtime", runtime, RUNTIMES)
    if device == "auto":
        device = "cuda" if torch.cuda.is_available() else "cpu"
    elif device == "cuda" and not torch.cuda.is_available():
        raise ConfigError("", "device", "'cuda' was asked for, but torch sees no CUDA device here")
    if precision == "auto":
        precision = "bf16" if device == "cpu" and cpu_info().native_bf16 else "fp32"
    has_openvino = importlib.util.find_spec("openvino") is not None
    if runtime == "auto":
        runtime = "openvino" if device == "cpu" and precision == "fp32" and has_openvino else "torch"
    elif runtime == "openvino":
        if not has_openvino:
            raise ConfigError(
                "", "runtime", "'openvino' was asked for, but the openvino package is not installed"
            )
        if device != "cpu" or precision != "fp32":
            raise ConfigError(
                "", "runtime", f"'openvino' runs float32 on the CPU only, not {precision} on {device}"
            )
    return Compute(device, precision, runtime)
