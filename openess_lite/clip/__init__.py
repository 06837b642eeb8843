"""CLIP for the kit: open_clip loading (offline-first), prompts, and MaskCLIP densification.

* :func:`load` -- ``(model, preprocess, tokenizer)`` for any open_clip model or a bundled teacher
* :func:`text_embeddings` -- class embeddings from vocabularies x templates, ``(C, D)``
* :func:`dense_features` -- per-patch image features ``(B, D, h, w)`` (MaskCLIP or direct readout)
"""
from .dense import check_text_embeddings, dense_features, dense_logits, image_scores, pixel_text_cosine, pseudo_labels, upsample_to
from .load import BUNDLED_TEACHER_NAMES, bundled_weight_path, load, text_embeddings
from .prompts import (DSEC11_VOCABULARY, DDD17_VOCABULARY, MASKCLIP_TEMPLATES, SIMPLE_TEMPLATES,
                      get_vocabulary, normalize_vocabulary)

__all__ = ["load", "text_embeddings", "check_text_embeddings", "dense_features", "dense_logits", "pixel_text_cosine", "pseudo_labels",
           "upsample_to", "image_scores", "bundled_weight_path", "BUNDLED_TEACHER_NAMES", "DSEC11_VOCABULARY", "DDD17_VOCABULARY",
           "MASKCLIP_TEMPLATES", "SIMPLE_TEMPLATES", "get_vocabulary", "normalize_vocabulary"]
