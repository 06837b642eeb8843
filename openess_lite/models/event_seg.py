"""The composed event segmentation model, its :class:`ModelConfig`, and the one way to load it.

As in nanoGPT, the config sits beside the model and travels with it: every training checkpoint
(:func:`openess_lite.train.save_checkpoint`) and every exported model (:func:`save_model`) stores
``model_config``, so :func:`load_model` rebuilds any of them without the data it was trained on.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path

import torch
import torch.nn as nn

from .. import DATA_DIR
from .heads import ProjectionHead, f2e_heads, text_head
from .networks import build_event_network

EXPORT_FORMAT = "openess-lite-model/1"
TRAIN_FORMAT = "openess-lite-train/1"
BUNDLED_MODEL = DATA_DIR / "openess_voxel.pt"


@dataclass
class ModelConfig:
    """The shape of an :class:`EventSegModel` (everything needed to rebuild it).

    Attributes
    ----------
    setting : str
        ``frame2voxel`` | ``frame2recon`` | ``frame2spike`` (which event network).
    in_channels : int
        Channels of one encoded input (voxel bins, 1 for reconstructions, spike channels).
    frame_dim : int
        Channels of the frame teacher's features (input of the frame-side F2E head).
    text_dim : int
        Width of CLIP's text embeddings (output of the text head).
    num_classes : int
        Outputs of the linear classifier head (linear probing, fine-tuning).
    feat_dim, f2e_dim : int
        Event-network output channels; the shared F2E space.
    network_kwargs : dict
        Passed to the event network's constructor (e.g. ``base``, ``levels``).
    """

    setting: str
    in_channels: int
    frame_dim: int
    text_dim: int
    num_classes: int
    feat_dim: int = 64
    f2e_dim: int = 64
    network_kwargs: dict = field(default_factory=dict)


class EventSegModel(nn.Module):
    """Event network + F2E heads (event and frame side) + text head + linear classifier.

    ``forward(x)`` returns the text-space features ``(B, text_dim, H, W)`` (unit length) used for
    zero-shot segmentation; :meth:`features` the raw network features ``(B, feat_dim, H, W)``.
    """

    def __init__(self, config: ModelConfig):
        super().__init__()
        if not isinstance(config, ModelConfig):
            raise ValueError(f"EventSegModel takes a ModelConfig, got {type(config).__name__}")
        self.config = config
        self.setting = config.setting
        self.backbone = build_event_network(config.setting, config.in_channels, config.feat_dim,
                                            **config.network_kwargs)
        self.f2e_head, self.frame_head = f2e_heads(config.feat_dim, config.frame_dim, config.f2e_dim)
        self.text_head = text_head(config.feat_dim, config.text_dim)
        self.classifier = ProjectionHead(config.feat_dim, config.num_classes, normalize=False)

    def features(self, x: torch.Tensor, full_resolution: bool = True) -> torch.Tensor:
        """The network's features ``(B, feat_dim, H, W)``; ``full_resolution=False``: its own
        coarser map at stride ``self.backbone.native_stride`` (2), before the final upsampling."""
        return self.backbone(x, full_resolution=full_resolution)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.text_head(self.backbone(x))


def save_model(path, model: EventSegModel, *, half: bool = True, **record) -> Path:
    """Write an exported model (fp16 weights by default) with its ``model_config`` and any extra
    ``record`` entries (e.g. ``metrics``, ``run``), atomically; :func:`load_model` reads it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    state = {k: (v.half() if half and v.is_floating_point() else v) for k, v in model.state_dict().items()}
    tmp = path.with_name(path.name + ".partial")
    torch.save({"format": EXPORT_FORMAT, "model_config": asdict(model.config), "state_dict": state, **record}, tmp)
    tmp.replace(path)
    return path


def load_model(path=None) -> tuple[EventSegModel, dict]:
    """``(model, record)`` from an exported model or a training checkpoint; float32, eval mode.

    ``path`` defaults to the bundled ``data/synthetic/openess_voxel.pt``. ``record`` is the file's
    dict with ``record['model_config']`` as a :class:`ModelConfig`. Exported files written before
    the config was stored keep the same fields under ``'arch'`` (the bundled model is one): they
    are read as they are.
    """
    path = Path(path) if path is not None else BUNDLED_MODEL
    if not path.exists():
        raise FileNotFoundError(f"model file {path} not found; make it with "
                                f"`openess reproduce --export {path}`")
    record = torch.load(path, map_location="cpu", weights_only=False)
    fmt = record.get("format") if isinstance(record, dict) else None
    if fmt not in (EXPORT_FORMAT, TRAIN_FORMAT):
        raise ValueError(f"{path} is not an exported openess-lite model or training checkpoint")
    config = record.get("model_config", record.get("arch"))
    if config is None:
        raise ValueError(f"{path} records no model config (a training checkpoint from before configs were "
                         "stored): rerun the training that made it")
    record["model_config"] = ModelConfig(**config)
    state = record["state_dict"] if fmt == EXPORT_FORMAT else record["model"]
    model = EventSegModel(record["model_config"])
    model.load_state_dict({k: v.float() if v.is_floating_point() else v for k, v in state.items()})
    return model.eval(), record


__all__ = ["ModelConfig", "EventSegModel", "save_model", "load_model", "BUNDLED_MODEL"]
