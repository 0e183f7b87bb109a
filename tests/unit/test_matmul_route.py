"""The fp32 CPU matmul route (shared/rl/perf.py): oneDNN only where it computes fp32, decided once
per process, bad requests refused, and MKL back on request."""

from __future__ import annotations

import pytest
import torch

from shared.rl import perf


@pytest.fixture
def fresh(monkeypatch):
    """An undecided route; torch's setting as it was afterwards."""
    before = torch.backends.mkldnn.matmul.fp32_precision
    monkeypatch.setattr(perf, "_route", {})
    monkeypatch.delenv("SRRL_MATMUL", raising=False)
    yield monkeypatch
    torch.backends.mkldnn.matmul.fp32_precision = before


def bf16_matmul(a, b, **kwargs):
    """What oneDNN does to fp32 where it may compute in bf16 (AMX): inputs rounded to bf16."""
    if a.dtype == torch.float32:
        a, b = a.bfloat16().float(), b.bfloat16().float()
    return torch.ops.aten.matmul(a, b)


def test_the_route_taken_here_computes_fp32():
    route = perf.route_matmuls()  # this machine's, as make_agent takes it
    assert route in ("onednn", "mkl")
    g = torch.Generator().manual_seed(1)
    a, b = torch.randn(3, 256, 302, generator=g), torch.randn(3, 302, 128, generator=g)
    exact = a.double() @ b.double()
    w = b[0].mT.contiguous()  # a linear layer's (out, in) weight
    products = [(a @ b, exact), (torch.bmm(a, b), exact)]
    products.append((torch.nn.functional.linear(a[0], w), exact[0]))
    for got, ref in products:
        assert perf.relative_error(got, ref) < 1e-5
    with perf.mkl_matmuls():
        mkl = a @ b
    assert torch.allclose(a @ b, mkl, rtol=1e-4, atol=1e-4)


def test_the_probe_tells_bf16_from_fp32(monkeypatch):
    assert perf._probe_is_fp32()  # torch's products here, whichever library
    monkeypatch.setattr(perf.torch, "matmul", bf16_matmul)
    assert not perf._probe_is_fp32()


def test_auto_takes_onednn_only_on_amd_avx512_and_only_if_exact(fresh):
    fresh.setattr(perf, "_amd", lambda: False)  # an Intel CPU: MKL is fast there
    torch.backends.mkldnn.matmul.fp32_precision = "none"
    assert perf.route_matmuls() == "mkl"
    assert torch.backends.mkldnn.matmul.fp32_precision == "none"

    fresh.setattr(perf, "_route", {})
    torch.backends.mkldnn.matmul.fp32_precision = "none"
    fresh.setattr(perf, "_amd", lambda: True)
    fresh.setattr(perf, "_avx512", lambda: True)
    fresh.setattr(perf, "_probe_is_fp32", lambda: False)  # a CPU where oneDNN would use bf16
    assert perf.route_matmuls() == "mkl"
    assert torch.backends.mkldnn.matmul.fp32_precision == "none"  # put back

    fresh.setattr(perf, "_route", {})
    fresh.setattr(perf, "_probe_is_fp32", lambda: True)
    if torch.backends.mkldnn.is_available():
        assert perf.route_matmuls() == "onednn"
        assert torch.backends.mkldnn.matmul.fp32_precision == "bf16"
        assert perf.route_matmuls("onednn") == "onednn"  # what auto took: no conflict
        with perf.mkl_matmuls():
            assert torch.backends.mkldnn.matmul.fp32_precision == "none"
        assert torch.backends.mkldnn.matmul.fp32_precision == "bf16"


def test_requests_are_checked(fresh):
    fresh.setenv("SRRL_MATMUL", "fast")
    with pytest.raises(ValueError, match="SRRL_MATMUL='fast': expected one of auto, mkl, onednn"):
        perf.route_matmuls()
    fresh.setenv("SRRL_MATMUL", "mkl")
    torch.backends.mkldnn.matmul.fp32_precision = "none"
    assert perf.route_matmuls() == "mkl"
    assert torch.backends.mkldnn.matmul.fp32_precision == "none"
    assert perf.route_matmuls() == "mkl"  # decided once: the same answer again
    with pytest.raises(ValueError, match="already routed"):
        perf.route_matmuls("onednn")


def test_onednn_asked_where_torch_would_not_route_is_refused(fresh):
    fresh.setattr(perf, "_avx512", lambda: False)  # an AVX2 CPU: torch keeps MKL anyway
    with pytest.raises(ValueError, match="on AVX-512 CPUs only"):
        perf.route_matmuls("onednn")
    with pytest.raises(ValueError, match="matmul route='fast'"):
        perf.route_matmuls("fast")


def test_make_agent_routes_the_process(fresh):
    from shared.rl.agents import make_agent
    from shared.rl.config import agent_config

    make_agent(agent_config("sac", "small"), 4, 2)
    assert perf._route["taken"] in ("onednn", "mkl")


def test_onednn_asked_where_it_would_use_bf16_is_refused(fresh):
    fresh.setattr(perf, "_probe_is_fp32", lambda: False)
    fresh.setattr(perf, "_avx512", lambda: True)
    torch.backends.mkldnn.matmul.fp32_precision = "none"
    if not torch.backends.mkldnn.is_available():
        pytest.skip("torch built without oneDNN")
    with pytest.raises(ValueError, match="computes fp32 matmuls in bf16"):
        perf.route_matmuls("onednn")
    assert torch.backends.mkldnn.matmul.fp32_precision == "none"


def test_mkl_matmuls_puts_the_route_back():
    perf.route_matmuls()  # (mkl_matmuls decides the route first: read the setting after it)
    before = torch.backends.mkldnn.matmul.fp32_precision
    with perf.mkl_matmuls():
        assert torch.backends.mkldnn.matmul.fp32_precision == "none"
    assert torch.backends.mkldnn.matmul.fp32_precision == before


def test_cuda_matmul_precision_sets_the_flag_inside_only():
    before = torch.backends.cuda.matmul.fp32_precision
    with perf.cuda_matmul_precision("tf32"):
        assert torch.backends.cuda.matmul.fp32_precision == "tf32"
    assert torch.backends.cuda.matmul.fp32_precision == before
    with pytest.raises(KeyError), perf.cuda_matmul_precision("tf32"):
        raise KeyError("an update that fails")
    assert torch.backends.cuda.matmul.fp32_precision == before
    with perf.cuda_matmul_precision(None):  # amp off or bf16: the process's setting, untouched
        assert torch.backends.cuda.matmul.fp32_precision == before
