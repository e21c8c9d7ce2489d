"""The floating-point kernels that pick a run's last bits besides the code, and the environment
under which a new process on this machine computes with a recorded run's kernels instead of its
own: a run of an AVX2 machine can then be recomputed bit for bit on an AVX-512 one
(docs/design.md#determinism). The reverse cannot be: a machine runs no instructions it lacks."""

from __future__ import annotations

import os
import platform
from collections.abc import Mapping

# instruction-set levels, lowest first: a machine can be made to run any kernel of its level or below
AVX, AVX2, AVX512 = 1, 2, 3
TORCH_LEVELS = {"AVX2": AVX2, "AVX512": AVX512}  # torch.backends.cpu.get_cpu_capability()
OPENBLAS_LEVELS = {"Sandybridge": AVX, "Haswell": AVX2, "Zen": AVX2, "SkylakeX": AVX512, "Cooperlake": AVX512}
# AVX2 is the one capability a machine's torch can be lowered to: torch names none between AVX2 and
# AVX512, and an AVX512 run on an AVX512 machine needs nothing. Each library's own switch, read when
# it loads: ATen's kernels, oneDNN's (torch's float32 matmuls and linear layers go through it),
# MKL's, and numpy's SIMD loops above AVX2
TORCH_AVX2_ENV = {"ATEN_CPU_CAPABILITY": "avx2", "ONEDNN_MAX_CPU_ISA": "AVX2", "MKL_ENABLE_INSTRUCTIONS": "AVX2"}
NUMPY_ABOVE_AVX2 = ("AVX512", "X86_V4")  # name prefixes of numpy's dispatch targets past AVX2
# every variable that lowers a library's kernels (oneDNN's under its old name too). The record keeps
# those set: torch_cpu_capability names ATen's level alone, and a process whose oneDNN alone was
# lowered computes other bits under the same capability (docs/design.md#determinism)
LIMITS = (*TORCH_AVX2_ENV, "DNNL_MAX_CPU_ISA", "NPY_DISABLE_CPU_FEATURES", "OPENBLAS_CORETYPE")


def cpu_kernels() -> dict[str, str | dict[str, str] | None]:
    """What picks the bits of floating-point results besides the code: the processor, the
    instruction set torch dispatches to, OpenBLAS's kernel and the limits the process was started
    under (`kernel_limits`). Runs agree bit for bit across machines only where these agree."""
    import threadpoolctl
    import torch

    blas = [i.get("architecture") for i in threadpoolctl.threadpool_info() if i.get("internal_api") == "openblas"]
    model = None
    try:
        with open("/proc/cpuinfo") as fh:
            model = next((line.split(":", 1)[1].strip() for line in fh if line.startswith("model name")), None)
    except OSError:
        pass
    return {
        "cpu": model or platform.processor() or None,
        "torch_cpu_capability": torch.backends.cpu.get_cpu_capability(),
        "openblas_kernel": blas[0] if blas else None,
        "kernel_limits": {name: os.environ[name] for name in LIMITS if name in os.environ},
    }


def _numpy_targets_above_avx2() -> list[str]:
    try:
        from numpy._core._multiarray_umath import __cpu_dispatch__
    except ImportError:  # another numpy layout: its dispatch cannot be lowered
        return []
    return [t for t in __cpu_dispatch__ if t.startswith(NUMPY_ABOVE_AVX2)]


def kernels_env(recorded: Mapping[str, object], here: Mapping[str, object] | None = None) -> dict[str, str] | None:
    """The environment variables under which a new process here uses the `recorded` kernels
    (cpu_kernels' keys; a record older than `kernel_limits` ran under none): {} where they are this
    machine's own, None where this machine cannot run them (a higher instruction set, or a kernel
    this module does not know). The recorded limits come first: they lowered what the record names."""
    here = cpu_kernels() if here is None else here
    level = TORCH_LEVELS.get(here.get("torch_cpu_capability") or "", 0)
    env: dict[str, str] = dict(recorded.get("kernel_limits") or {})
    capability = recorded.get("torch_cpu_capability")
    if capability != here.get("torch_cpu_capability"):
        if capability != "AVX2" or level < AVX2:
            return None
        env.update(TORCH_AVX2_ENV)
        if targets := _numpy_targets_above_avx2():
            env["NPY_DISABLE_CPU_FEATURES"] = " ".join(targets)
    blas = recorded.get("openblas_kernel")
    if blas != here.get("openblas_kernel"):
        if blas not in OPENBLAS_LEVELS or OPENBLAS_LEVELS[blas] > level:
            return None
        env["OPENBLAS_CORETYPE"] = blas
    return env
