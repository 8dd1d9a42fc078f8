"""Tiny randomly initialised GroundingDINO and SAM (no downloads), for wiring tests."""

from __future__ import annotations

from pathlib import Path

import torch
import transformers as tf

VOCAB = ["[PAD]", "[UNK]", "[CLS]", "[SEP]", "[MASK]", ".", "a", "chair", "table", "the", "tv", "stand", "##s", "lamp"]


def tiny_gdino(d: Path):
    """(model, processor) of a tiny GroundingDINO with a BERT tokenizer from a small vocab file in ``d``."""
    d = Path(d)
    d.mkdir(parents=True, exist_ok=True)
    (d / "vocab.txt").write_text("\n".join(VOCAB) + "\n")
    tok = tf.BertTokenizerFast.from_pretrained(str(d))
    backbone = tf.SwinConfig(
        embed_dim=8, depths=[1, 1, 1, 1], num_heads=[1, 1, 1, 1], window_size=4, image_size=64,
        out_indices=[2, 3, 4],
    )
    text = tf.BertConfig(
        vocab_size=len(VOCAB), hidden_size=32, num_hidden_layers=1, num_attention_heads=2,
        intermediate_size=32, max_position_embeddings=64,
    )
    cfg = tf.GroundingDinoConfig(
        backbone_config=backbone, text_config=text, d_model=32, encoder_layers=1, decoder_layers=2,
        encoder_ffn_dim=32, decoder_ffn_dim=32, encoder_attention_heads=2, decoder_attention_heads=2,
        num_queries=12, max_text_len=32,
    )
    torch.manual_seed(0)
    model = tf.GroundingDinoForObjectDetection(cfg).eval()
    from transformers.models.grounding_dino.image_processing_pil_grounding_dino import (
        GroundingDinoImageProcessorPil,
    )

    image_proc = GroundingDinoImageProcessorPil(size={"shortest_edge": 64, "longest_edge": 96})
    return model, tf.GroundingDinoProcessor(image_processor=image_proc, tokenizer=tok)


def tiny_sam():
    """(model, processor) of a tiny SAM."""
    vision = tf.SamVisionConfig(
        hidden_size=32, output_channels=16, num_hidden_layers=2, num_attention_heads=2, image_size=64,
        patch_size=8, window_size=4, global_attn_indexes=[1], num_pos_feats=8, mlp_dim=32,
    )
    prompt = tf.SamPromptEncoderConfig(hidden_size=16, image_size=64, patch_size=8, mask_input_channels=4)
    decoder = tf.SamMaskDecoderConfig(
        hidden_size=16, mlp_dim=32, num_hidden_layers=2, num_attention_heads=2, iou_head_hidden_dim=16
    )
    torch.manual_seed(0)
    model = tf.SamModel(tf.SamConfig(vision_config=vision, prompt_encoder_config=prompt, mask_decoder_config=decoder))
    from transformers.models.sam.image_processing_pil_sam import SamImageProcessorPil

    image_proc = SamImageProcessorPil(
        size={"longest_edge": 64}, pad_size={"height": 64, "width": 64},
        mask_size={"longest_edge": 16}, mask_pad_size={"height": 16, "width": 16},
    )
    return model.eval(), tf.SamProcessor(image_processor=image_proc)


def save_tiny_models(d: Path) -> tuple[Path, Path]:
    """Write both tiny models to ``d/gdino`` and ``d/sam``; returns the two folders."""
    g, sm = Path(d) / "gdino", Path(d) / "sam"
    model, proc = tiny_gdino(g)
    model.save_pretrained(g)
    proc.save_pretrained(g)
    model, proc = tiny_sam()
    model.save_pretrained(sm)
    proc.save_pretrained(sm)
    return g, sm
