"""Device, precision and runtime: resolved from the machine, wired through, recorded."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from hggd_sim.detectors.hggd import compute
from hggd_sim.detectors.hggd.compute import Compute, CpuInfo, cpu_info, resolve
from hggd_sim.detectors.hggd.model_config import ModelConfig
from hggd_sim.detectors.hggd.nmg import NMG, FusedNMG
from hggd_sim.errors import ConfigError


def _cpu(monkeypatch, capability: str, amx: bool, bf16: bool, limit: str | None = None) -> CpuInfo:
    monkeypatch.setattr(torch.backends.cpu, "get_cpu_capability", lambda: capability)
    monkeypatch.setattr(torch.cpu, "_is_amx_tile_supported", lambda: amx)
    monkeypatch.setattr(torch.cpu, "_is_avx512_bf16_supported", lambda: bf16)
    if limit is None:
        monkeypatch.delenv("ONEDNN_MAX_CPU_ISA", raising=False)
    else:
        monkeypatch.setenv("ONEDNN_MAX_CPU_ISA", limit)
    cpu_info.cache_clear()
    try:
        return cpu_info()
    finally:
        cpu_info.cache_clear()


def test_native_bf16_needs_the_instructions_and_the_isa_limits_allowing_them(monkeypatch):
    assert _cpu(monkeypatch, "AVX512", amx=True, bf16=True).native_bf16
    assert _cpu(monkeypatch, "AVX512", amx=False, bf16=True).native_bf16
    assert not _cpu(monkeypatch, "AVX2", amx=False, bf16=False).native_bf16
    assert not _cpu(monkeypatch, "AVX512", amx=False, bf16=False).native_bf16  # AVX-512 without BF16
    # The AVX2 class emulated on an AMX machine: either limit takes native bf16 away.
    assert not _cpu(monkeypatch, "AVX2", amx=True, bf16=True).native_bf16
    assert not _cpu(monkeypatch, "AVX512", amx=True, bf16=True, limit="AVX2").native_bf16
    assert _cpu(monkeypatch, "AVX512", amx=True, bf16=True, limit="avx512_core_amx").native_bf16


def _resolve_on(monkeypatch, native_bf16: bool, cuda: bool, **settings) -> Compute:
    info = CpuInfo("test CPU", "AVX512" if native_bf16 else "AVX2", native_bf16, native_bf16, native_bf16)
    monkeypatch.setattr(compute, "cpu_info", lambda: info)
    monkeypatch.setattr(torch.cuda, "is_available", lambda: cuda)
    return resolve(**settings)


def test_auto_takes_bf16_only_where_it_is_native_and_cuda_where_there_is_a_gpu(monkeypatch):
    assert _resolve_on(monkeypatch, native_bf16=False, cuda=False) == Compute("cpu", "fp32", "openvino")
    assert _resolve_on(monkeypatch, native_bf16=True, cuda=False) == Compute("cpu", "bf16", "torch")
    assert _resolve_on(monkeypatch, native_bf16=True, cuda=True) == Compute("cuda", "fp32", "torch")
    assert _resolve_on(monkeypatch, native_bf16=True, cuda=True, device="cpu") == Compute(
        "cpu", "bf16", "torch"
    )
    forced = _resolve_on(monkeypatch, native_bf16=False, cuda=False, precision="bf16")
    assert forced == Compute("cpu", "bf16", "torch")
    torch_fp32 = _resolve_on(monkeypatch, native_bf16=False, cuda=False, runtime="torch")
    assert torch_fp32 == Compute("cpu", "fp32", "torch")


@pytest.mark.parametrize(
    ("settings", "field", "words"),
    [
        ({"device": "cuda"}, "device", "no CUDA device"),
        ({"device": "tpu"}, "device", "must be one of"),
        ({"precision": "fp16"}, "precision", "must be one of"),
        ({"runtime": "openvino", "precision": "bf16"}, "runtime", "float32 on the CPU only"),
    ],
)
def test_impossible_settings_are_refused_by_name(monkeypatch, settings, field, words):
    with pytest.raises(ConfigError, match=words) as err:
        _resolve_on(monkeypatch, native_bf16=False, cuda=False, **settings)
    assert err.value.field == field


@pytest.mark.parametrize("fusion", [True, False])
def test_openvino_nmg_equals_the_eager_module(fusion):
    pytest.importorskip("openvino")
    from hggd_sim.detectors.hggd.ov_runtime import OpenVinoNMG

    torch.manual_seed(0)
    nmg = NMG(ModelConfig(fusion=fusion)).eval()
    with torch.no_grad():  # non-trivial batch norms and a non-identity input transform
        for m in nmg.modules():
            if isinstance(m, torch.nn.BatchNorm1d):
                m.running_mean.uniform_(-0.2, 0.2)
                m.running_var.uniform_(0.5, 1.5)
        nmg.transform.fc[-1].weight.normal_(0, 0.05)
    compiled = OpenVinoNMG(nmg)
    rng = np.random.default_rng(0)
    for regions in (1, 17, 48):  # the region count is dynamic
        points = torch.from_numpy(rng.normal(0, 0.02, (regions, 512, 3)).astype(np.float32))
        semantic = (
            torch.from_numpy(rng.uniform(0, 1, (regions, 512, 32)).astype(np.float32)) if fusion else None
        )
        grasp2d = torch.from_numpy(rng.uniform(-1, 1, (regions, 3)).astype(np.float32))
        with torch.no_grad():
            want = nmg(points, semantic, grasp2d)
        got = compiled(points, semantic, grasp2d)
        for w, g in zip(want, got):
            assert g.shape == w.shape
            np.testing.assert_allclose(g.numpy(), w.numpy(), rtol=1e-4, atol=1e-4)
        assert np.abs(want[0].numpy()).max() > 0.1  # the comparison is not of zeros


def test_openvino_ghm_equals_the_eager_module():
    pytest.importorskip("openvino")
    from hggd_sim.detectors.hggd.ghm import GHM
    from hggd_sim.detectors.hggd.ov_runtime import OpenVinoGHM

    torch.manual_seed(0)
    config = ModelConfig(height=96, width=160)
    ghm = GHM(config).eval()
    with torch.no_grad():
        for m in ghm.modules():
            if isinstance(m, torch.nn.BatchNorm2d):
                m.running_mean.uniform_(-0.2, 0.2)
                m.running_var.uniform_(0.5, 1.5)
    compiled = OpenVinoGHM(ghm)
    x = torch.from_numpy(np.random.default_rng(0).normal(0, 1, (1, 4, 96, 160)).astype(np.float32))
    with torch.no_grad():
        want = ghm(x)
    got = compiled(x)
    assert set(got) == set(want)
    for name, w in want.items():
        assert got[name].shape == w.shape, name
        np.testing.assert_allclose(got[name].numpy(), w.numpy(), rtol=1e-3, atol=1e-3, err_msg=name)
    assert float(want["heatmap"].abs().max()) > 0.01


def test_the_detector_builds_the_model_where_compute_resolves(monkeypatch):
    """The device reaches the checkpoint loader and the runtime picks NMG's implementation."""
    from hggd_sim.detectors.hggd import detector as det
    from hggd_sim.detectors.hggd import model as model_module

    seen = []

    def fake_load(path, device="cpu"):
        seen.append(device)
        return model_module.HGGD(ModelConfig()).eval(), {}

    monkeypatch.setattr(model_module, "load_checkpoint", fake_load)
    monkeypatch.setattr(compute, "resolve", lambda *a: Compute("cuda", "fp32", "torch"))
    monkeypatch.setattr(torch.nn.Module, "to", lambda self, *a, **k: self)  # no GPU here
    built = det.HggdDetector(det.HggdSettings())
    assert seen == ["cuda"] and built.compute.device == "cuda"
    assert isinstance(built.nmg, FusedNMG) and not built.bf16

    monkeypatch.setattr(compute, "resolve", lambda *a: Compute("cpu", "bf16", "torch"))
    built = det.HggdDetector(det.HggdSettings(fused_nmg=False))
    assert built.bf16 and built.nmg is None and seen[-1] == "cpu"


def test_a_run_records_the_compute_and_refuses_to_mix_precisions(monkeypatch, tmp_path):
    from dataclasses import replace

    from hggd_sim.detectors.registry import load_policy
    from hggd_sim.protocol.run import describe_compute, run_config
    from hggd_sim.protocol.store import RunConfigMismatch, RunStore
    from hggd_sim.task import load_task

    task, policy = load_task("pile"), load_policy("hggd")
    fp32 = run_config(task, replace(policy, settings=replace(policy.settings, precision="fp32")), 0)
    compute_fp32 = fp32.environment["compute"]
    assert compute_fp32["precision"] == "fp32" and compute_fp32["device"] in ("cpu", "cuda")
    assert fp32.environment["cpu"] and "fp32" in describe_compute(fp32)
    assert "compute" not in run_config(task, load_policy("antipodal"), 0).environment

    RunStore.open(tmp_path / "run", fp32).close()
    other_cpu = replace(fp32, environment={**fp32.environment, "cpu": "another CPU"})
    RunStore.open(tmp_path / "run", other_cpu).close()  # the CPU's name alone does not block
    bf16 = replace(fp32, environment={**fp32.environment, "compute": {**compute_fp32, "precision": "bf16"}})
    with pytest.raises(RunConfigMismatch, match="environment.compute.precision"):
        RunStore.open(tmp_path / "run", bf16)
