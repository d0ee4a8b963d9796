"""What a result records of the code and the machine that made it."""

from __future__ import annotations

import pytest
import torch

from vom_torchrl.provenance import KERNEL_CAPS, cpu_kernels


def test_the_kernels_name_torchs_instruction_set_and_the_caps_set(monkeypatch: pytest.MonkeyPatch) -> None:
    """A run made on AVX2 repeats on an AVX-512 CPU only with all three caps at AVX2: each one set is kept."""
    for name in KERNEL_CAPS:
        monkeypatch.delenv(name, raising=False)
    capability = torch.backends.cpu.get_cpu_capability()
    assert cpu_kernels() == {"cpu_capability": capability}
    monkeypatch.setenv("MKL_ENABLE_INSTRUCTIONS", "AVX2")
    assert cpu_kernels() == {"cpu_capability": capability, "MKL_ENABLE_INSTRUCTIONS": "AVX2"}
