"""Every bundled model gives, on test samples, the outputs it gave before the kit's code was reorganised.

``tests/data/bundled_predictions.npz`` was written by the code as it stood before the second
restructure of the library (that code computed the same quantities under its old module names):
on 8 samples of the bundled test split (the test checks 4 of them),

- the exported event network ``openess_voxel.pt``: its zero-shot label maps (H, W) per sample;
- the two CLIP teachers (``teacher_vit.pt`` densified by MaskCLIP, ``teacher_dense.pt``): their
  frame pseudo-labels and class text embeddings, as the teacher cache stores them;
- the self-supervised frame teacher ``frame_teacher_ssl.pt``: its frame features, 4x4 average-pooled;
- the reconstruction network ``recon_net.pt``: the frame2recon inputs it makes, 4x4 average-pooled.

A refactoring that changes any of these changed what the kit computes. On the machine that wrote
the file every label is identical; on another CPU a floating-point tie may flip a rare pixel, so the
label maps must agree on at least 99.9 % of pixels and the features to 1e-3.

To regenerate after an intended change of a bundled model: ``python tests/test_bundled_predictions.py --write``.
"""
import sys
import tempfile
import warnings
from pathlib import Path

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from openess_lite import DATA_DIR
from openess_lite import cache as C
from openess_lite.datasets.synthetic_split import split_path
from openess_lite.distill_data import encode_split, load_distill_data
from openess_lite.evaluate import predict
from openess_lite.models import load_model

REFERENCE = Path(__file__).resolve().parent / "data" / "bundled_predictions.npz"
REFERENCE_INDICES = list(range(0, 80, 10))   # the 8 test samples of the reference file
INDICES = REFERENCE_INDICES[::2]             # 4 of them, spread over the split's sequences, checked here
MIN_LABEL_AGREEMENT = 0.999


def pool4(x: torch.Tensor) -> np.ndarray:
    return F.avg_pool2d(x.float(), 4).numpy()


def bundled_outputs(indices=INDICES) -> dict:
    """The outputs listed in the module docstring, computed by the current code."""
    model, info = load_model(DATA_DIR / "openess_voxel.pt")
    params = C.CacheParams(**info["run"]["cache_params"])
    out = {"indices": np.array(indices)}
    with tempfile.TemporaryDirectory() as tmp, warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cache = C.build_cache(split_path("test"), Path(tmp) / "cache.h5", params, indices=indices, progress=False)
        test = load_distill_data(split_path("test"), cache, info["model_config"].setting, progress=False)
    out["openess_voxel"] = predict(model, test, test.text_embeddings[info["text_role"]]).numpy().astype(np.uint8)
    for role, labels in test.pseudo_labels.items():
        out[f"pseudo_labels_{role}"] = labels.numpy().astype(np.uint8)
    for role, text in test.text_embeddings.items():
        out[f"text_embeddings_{role}"] = text.numpy().astype(np.float32)
    out["frame_features_ssl_pool4"] = pool4(test.frame_features)
    out["recon_net_inputs_pool4"] = pool4(encode_split(split_path("test"), "frame2recon", indices=indices))
    return out


@pytest.fixture(scope="module")
def outputs():
    return bundled_outputs()


@pytest.fixture(scope="module")
def reference():
    ref = dict(np.load(REFERENCE))
    rows = [REFERENCE_INDICES.index(i) for i in INDICES]
    return {k: (v if k.startswith("text_") else v[rows]) for k, v in ref.items()}


def test_the_reference_covers_every_bundled_model(reference):
    assert np.load(REFERENCE)["indices"].tolist() == REFERENCE_INDICES
    assert reference["indices"].tolist() == INDICES
    expected = {"indices", "openess_voxel", "pseudo_labels_maskclip", "pseudo_labels_dense_teacher",
                "text_embeddings_maskclip", "text_embeddings_dense_teacher", "frame_features_ssl_pool4",
                "recon_net_inputs_pool4"}
    assert set(reference) == expected


@pytest.mark.parametrize("name", ["openess_voxel", "pseudo_labels_maskclip", "pseudo_labels_dense_teacher"])
def test_label_maps_are_unchanged(outputs, reference, name):
    now, then = outputs[name], reference[name]
    assert now.shape == then.shape
    agreement = float((now == then).mean())
    assert agreement >= MIN_LABEL_AGREEMENT, f"{name}: only {agreement:.5%} of pixels as before"


@pytest.mark.parametrize("name", ["text_embeddings_maskclip", "text_embeddings_dense_teacher",
                                  "frame_features_ssl_pool4", "recon_net_inputs_pool4"])
def test_features_are_unchanged(outputs, reference, name):
    now, then = outputs[name], reference[name]
    assert now.shape == then.shape
    np.testing.assert_allclose(now, then, rtol=1e-3, atol=1e-3, err_msg=name)


if __name__ == "__main__" and "--write" in sys.argv:
    np.savez_compressed(REFERENCE, **bundled_outputs(REFERENCE_INDICES))
    print("wrote", REFERENCE)
