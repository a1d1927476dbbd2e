"""--precision: the towers under autocast against fp32 (the oracle), what auto picks, and the bad names."""

import pytest
import torch

from tests.common import cuda_only
from text2mesh.encoders import load_encoder
from text2mesh.encoders import precision as precision_module
from text2mesh.encoders.precision import PRECISIONS, autocast, matmul_precision, resolve_precision, speed_warning
from text2mesh.errors import ConfigError


def _cosine(a: torch.Tensor, b: torch.Tensor) -> float:
    return float(torch.nn.functional.cosine_similarity(a.flatten(), b.flatten(), dim=0))


def _loss_gradient(encoder, images: torch.Tensor, text: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The stylize loss's gradient on the images (minus the cosine with the prompt), and the embeddings."""
    images = images.clone().requires_grad_(True)
    embeddings = encoder.encode_image(images)
    (-torch.nn.functional.cosine_similarity(embeddings, text).mean()).backward()
    return images.grad, embeddings.detach()


# Measured on a 2-core AMD EPYC (AVX2, no bf16 instructions), seed 0: the demo encoder's image
# gradient cosine 0.990 (bf16) and 0.9989 (fp16) over 3 images, embeddings >= 0.99998; ViT-B-32
# (random weights, 1 image) 0.99994 and 0.99996. The bounds leave about 2x those gaps.
@pytest.mark.parametrize("name, images, gradient_bound, embedding_bound", [
    pytest.param("demo", 3, 0.98, 0.9999, id="demo"),
    pytest.param("ViT-B-32", 1, 0.9995, 0.9995, id="ViT-B-32", marks=pytest.mark.slow),  # bf16 backward: ~10 s here
])
def test_bf16_gradients_and_embeddings_agree_with_fp32(name, images, gradient_bound, embedding_bound):
    torch.manual_seed(0)
    fp32 = load_encoder(name, None if name != "demo" else "openai")
    bf16 = fp32.at_precision("bf16")
    assert bf16.precision == "bf16" and bf16.model is fp32.model  # the weights are shared, not converted
    assert next(fp32.model.parameters()).dtype == torch.float32
    batch = torch.rand(images, 3, fp32.image_size, fp32.image_size)
    text = fp32.encode_text(["a red vase"])
    exact_gradient, exact = _loss_gradient(fp32, batch, text)
    gradient, embeddings = _loss_gradient(bf16, batch, text)
    assert gradient.dtype == torch.float32 and embeddings.dtype == torch.float32
    assert _cosine(gradient, exact_gradient) > gradient_bound
    assert 0.95 < float(gradient.norm() / exact_gradient.norm()) < 1.05
    assert float(torch.nn.functional.cosine_similarity(embeddings, exact).min()) > embedding_bound
    assert _cosine(bf16.encode_text(["a red vase"]), text) > embedding_bound
    # and it really ran in bf16: the embeddings are not fp32's bit for bit
    assert not torch.equal(embeddings, exact)


def test_auto_is_fp16_on_cuda_bf16_on_cpus_with_bf16_instructions_and_fp32_elsewhere():
    assert resolve_precision("auto", torch.device("cuda")) == "fp16"
    assert resolve_precision("auto", "mps") == "fp32"
    for flags in ({"avx2", "avx512_bf16"}, {"amx_tile", "amx_bf16"}):  # Cooper Lake / Zen 4; Sapphire Rapids
        assert resolve_precision("auto", "cpu", flags) == "bf16"
    for flags in (set(), {"avx2", "fma"}, {"avx512f", "avx512_vnni"}):  # Zen 3, Skylake-X: emulated
        assert resolve_precision("auto", "cpu", flags) == "fp32"
    for name in ("fp32", "fp16", "bf16"):
        assert resolve_precision(name, "cpu") == name == resolve_precision(name, torch.device("cuda"))
    assert PRECISIONS == ("auto", "fp32", "fp16", "bf16")


def test_the_cpu_s_bf16_instructions_are_what_torch_reports():
    has = torch.cpu._is_avx512_bf16_supported() or torch.cpu._is_amx_tile_supported()
    assert precision_module.native_bf16_cpu() == has


def test_emulated_precision_on_a_cpu_is_one_warning_line_with_the_slowdown_and_auto_s_choice():
    zen3, zen4, sapphire = {"avx2", "fma"}, {"avx2", "avx512f", "avx512_bf16"}, {"avx512_bf16", "amx_tile", "amx_fp16"}
    line = speed_warning("bf16", "cpu", "ViT-B-32", flags=zen3)
    assert line.startswith("--precision bf16 on the CPU: this CPU has no bf16 instructions (AVX512-BF16 or AMX)")
    assert "about 30x slower than in fp32" in line and line.endswith("--precision auto picks fp32 here (drop the flag)")
    assert "about 7x slower" in speed_warning("bf16", "cpu", "demo", flags=zen3) and "\n" not in line
    assert speed_warning("bf16", "cpu", flags=zen4) is None and speed_warning("bf16", "cpu", flags=sapphire) is None
    fp16 = speed_warning("fp16", "cpu", "ViT-B-32", flags=zen4)  # auto would take the CPU's bf16 instead
    assert "no fp16 instructions (AMX-FP16)" in fp16 and "about 35x" in fp16 and "auto picks bf16 here" in fp16
    assert speed_warning("fp16", "cpu", flags=sapphire) is None  # not emulated there (its speed is unmeasured)
    for name, device in (("bf16", "cuda"), ("fp16", torch.device("cuda")), ("fp32", "cpu"), ("auto", "cpu")):
        assert speed_warning(name, device, flags=zen3) is None


def test_an_unknown_precision_is_one_line_before_the_load():
    with pytest.raises(ConfigError, match="--precision must be one of auto, fp32, fp16, bf16, got 'half'") as error:
        load_encoder("no-such-model", precision="half")  # refused before the model name is even looked up
    assert "\n" not in str(error.value)


def test_fp32_is_no_autocast_and_the_copy_keeps_its_own_text_cache():
    encoder = load_encoder("demo")
    assert encoder.at_precision("fp32") is encoder and encoder.at_precision("auto").precision in ("fp32", "bf16")
    with autocast("fp32", "cpu"):
        assert not torch.is_autocast_enabled("cpu")
    with autocast("bf16", "cpu"):
        assert torch.is_autocast_enabled("cpu") and torch.get_autocast_dtype("cpu") == torch.bfloat16
    exact = encoder.encode_text(["a red vase"])
    reduced = encoder.at_precision("bf16").encode_text(["a red vase"])
    assert not torch.equal(exact, reduced) and torch.equal(encoder.encode_text(["a red vase"]), exact)


def test_tf32_only_on_cuda_and_only_when_not_strict_fp32():
    before = torch.get_float32_matmul_precision()
    with matmul_precision("fp16", "cpu"):
        assert torch.get_float32_matmul_precision() == before
    with matmul_precision("fp32", torch.device("cuda")):
        assert torch.get_float32_matmul_precision() == before
    with matmul_precision("fp16", torch.device("cuda")):  # a flag only: nothing runs on the GPU here
        assert torch.get_float32_matmul_precision() == "high"
    assert torch.get_float32_matmul_precision() == before


@pytest.mark.cuda
@cuda_only
def test_fp16_on_cuda_agrees_with_fp32():
    torch.manual_seed(0)
    fp32 = load_encoder("ViT-B-32", None, device="cuda")
    fp16 = fp32.at_precision("auto")
    assert fp16.precision == "fp16"
    batch = torch.rand(4, 3, 224, 224, device="cuda")
    text = fp32.encode_text(["a red vase"])
    exact_gradient, exact = _loss_gradient(fp32, batch, text)
    gradient, embeddings = _loss_gradient(fp16, batch, text)
    assert _cosine(gradient, exact_gradient) > 0.999
    assert float(torch.nn.functional.cosine_similarity(embeddings, exact).min()) > 0.9995
