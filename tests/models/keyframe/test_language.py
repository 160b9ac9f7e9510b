"""The hashed tokenizer, the learned language encoder, and the encoder factory's errors."""

import sys

import pytest
import torch

from aloha_gpa.models.keyframe.language import (
    CLIPLanguageEncoder,
    LearnedLanguageEncoder,
    build_language_encoder,
    tokenize,
)

torch.set_num_threads(1)


def test_tokenize_is_deterministic_pads_and_truncates():
    ids = tokenize(["Pick up the RED cube!", "pick up the red cube", "a b c d e f g"], 6, 100)
    assert ids.shape == (3, 6) and ids.dtype == torch.int64
    assert torch.equal(ids[0], ids[1])  # case and punctuation do not matter
    assert (ids[0, :5] > 0).all() and ids[0, 5] == 0  # five words, then padding
    assert (ids[2] > 0).all()  # seven words truncated to six
    assert torch.equal(ids[2], tokenize(["a b c d e f"], 6, 100)[0])
    assert ((ids >= 0) & (ids < 100)).all()
    assert ids[0, 4] == 1 + 0x30FEB1B8 % 99  # crc32(b"cube"): the same in every process, unlike hash()
    assert not torch.equal(tokenize(["insert the peg"], 6, 100), tokenize(["transfer the cube"], 6, 100))


def test_learned_encoder_output_shape_and_text_dependence():
    encoder = LearnedLanguageEncoder(16, max_tokens=8, vocab_size=64, n_heads=2, dropout=0.0)
    out = encoder(["insert the peg", "transfer the cube", ""])
    assert out.shape == (3, 8, 16) and encoder.width == 16
    assert torch.isfinite(out).all()
    assert not torch.allclose(out[0], out[1])


def test_clip_encoder_errors(tmp_path, monkeypatch):
    missing = tmp_path / "RN50.pt"
    with pytest.raises(ValueError, match=f"^{missing}: CLIP weights file not found$"):
        CLIPLanguageEncoder(missing)
    missing.write_bytes(b"")
    monkeypatch.setitem(sys.modules, "clip", None)  # importing it now raises ImportError
    with pytest.raises(ValueError, match="needs OpenAI's clip package"):
        CLIPLanguageEncoder(missing)


def test_build_language_encoder_kinds_and_errors():
    assert isinstance(build_language_encoder("learned", 16, 8, None), LearnedLanguageEncoder)
    with pytest.raises(ValueError, match="unknown language encoder 'bert'"):
        build_language_encoder("bert", 16, 8, None)
    with pytest.raises(ValueError, match="needs clip_weights"):
        build_language_encoder("clip", 512, 77, None)
    with pytest.raises(ValueError, match="max_tokens=8, width=16"):
        build_language_encoder("clip", 16, 8, "RN50.pt")
