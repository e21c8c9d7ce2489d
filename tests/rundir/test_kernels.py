"""kernels_env: which recorded kernels this machine can be made to compute with, and how."""

import json
import os
import subprocess
import sys

import pytest

from evofeat.rundir.kernels import LIMITS, cpu_kernels, kernels_env

AVX512_MACHINE = {"cpu": "x", "torch_cpu_capability": "AVX512", "openblas_kernel": "SkylakeX"}
AVX2_MACHINE = {"cpu": "y", "torch_cpu_capability": "AVX2", "openblas_kernel": "Haswell"}


def test_a_machines_own_kernels_need_no_forcing():
    assert kernels_env(AVX2_MACHINE, AVX2_MACHINE) == {}
    assert kernels_env(cpu_kernels()) == {}


def test_an_avx2_run_is_forced_on_an_avx512_machine_in_every_library():
    env = kernels_env(AVX2_MACHINE, AVX512_MACHINE)
    assert env["ATEN_CPU_CAPABILITY"] == "avx2"
    assert env["ONEDNN_MAX_CPU_ISA"] == "AVX2"
    assert env["MKL_ENABLE_INSTRUCTIONS"] == "AVX2"
    assert env["OPENBLAS_CORETYPE"] == "Haswell"


def test_only_the_kernel_that_differs_is_forced():
    env = kernels_env({**AVX512_MACHINE, "openblas_kernel": "Haswell"}, AVX512_MACHINE)
    assert env == {"OPENBLAS_CORETYPE": "Haswell"}


def test_a_machine_cannot_run_kernels_above_its_own_or_unknown_ones():
    assert kernels_env(AVX512_MACHINE, AVX2_MACHINE) is None
    assert kernels_env({**AVX2_MACHINE, "openblas_kernel": "SkylakeX"}, AVX2_MACHINE) is None
    assert kernels_env({**AVX2_MACHINE, "openblas_kernel": "Madeup"}, AVX2_MACHINE) is None
    assert kernels_env({"torch_cpu_capability": None, "openblas_kernel": "Haswell"}, AVX2_MACHINE) is None


def test_a_process_under_the_forcing_reports_the_forced_kernels():
    """The variables take in a new process: its own record names the kernels asked for."""
    here = cpu_kernels()
    lowest = {**AVX2_MACHINE, "cpu": here["cpu"]}
    env = kernels_env(lowest, here)
    if env is None:
        pytest.skip(f"this machine ({here}) is below AVX2: nothing to force down to")
    probe = "from evofeat.rundir.kernels import cpu_kernels; import json; print(json.dumps(cpu_kernels()))"
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True,
                         env={**os.environ, **env}).stdout
    assert json.loads(out) == {**lowest, "kernel_limits": {**here["kernel_limits"], **env}}


def test_a_recorded_limit_is_kept_where_the_kernels_are_this_machines_own():
    """A process whose oneDNN alone was lowered names the same torch capability as an unlowered
    one, and computes other bits: only its limits tell them apart, and its recomputation needs them."""
    lowered = {**AVX512_MACHINE, "kernel_limits": {"ONEDNN_MAX_CPU_ISA": "AVX2"}}
    assert kernels_env(lowered, AVX512_MACHINE) == {"ONEDNN_MAX_CPU_ISA": "AVX2"}
    assert kernels_env({**AVX2_MACHINE, "kernel_limits": {"ONEDNN_MAX_CPU_ISA": "AVX2"}}, AVX512_MACHINE) == {
        **kernels_env(AVX2_MACHINE, AVX512_MACHINE), "ONEDNN_MAX_CPU_ISA": "AVX2"}
    assert kernels_env(lowered, AVX2_MACHINE) is None


def test_a_process_records_the_limits_it_was_started_under_and_no_others():
    probe = "from evofeat.rundir.kernels import cpu_kernels; import json; print(json.dumps(cpu_kernels()))"
    clean = {k: v for k, v in os.environ.items() if k not in LIMITS}
    for limits in ({}, {"ONEDNN_MAX_CPU_ISA": "AVX2"}):
        out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True,
                             env={**clean, **limits}).stdout
        assert json.loads(out)["kernel_limits"] == limits
