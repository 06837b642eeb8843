"""Small event-segmentation models and random inputs of each setting.

``model_and_text(setting, seed)``: a seeded model with BatchNorm statistics that are not the
identity, and 7 text embeddings of unequal norms; ``INPUTS[setting](b, h, w)``: a random input batch.

Shared by tests/models/test_event_seg_zero_shot.py and tests/experiments/test_finetune_fast_paths.py.
"""
import torch

from openess_lite.models import EventSegModel, ModelConfig


INPUTS = {"frame2voxel": lambda b, h, w: torch.randn(b, 5, h, w),
          "frame2recon": lambda b, h, w: torch.rand(b, 1, h, w),
          "frame2spike": lambda b, h, w: (torch.rand(b, 3, 5, h, w) < 0.3).float()}
CHANNELS = {"frame2voxel": 5, "frame2recon": 1, "frame2spike": 5}


def model_and_text(setting, seed=0):
    torch.manual_seed(seed)
    model = EventSegModel(ModelConfig(setting, CHANNELS[setting], frame_dim=16, text_dim=32, num_classes=7,
                                      feat_dim=24)).eval()
    for m in model.modules():  # BatchNorm statistics that are not the identity
        if isinstance(m, torch.nn.BatchNorm2d):
            m.running_mean.uniform_(-0.5, 0.5)
            m.running_var.uniform_(0.5, 2.0)
    return model, torch.randn(7, 32) * torch.rand(7, 1) * 3  # text embeddings of unequal norms
