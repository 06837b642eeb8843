"""Event networks (one per event representation of the paper) and their projection heads.

=============  ======================================  ====================================
setting        input                                   network
=============  ======================================  ====================================
frame2voxel    voxel grids ``(B, bins, H, W)``         :class:`VoxelUNet` (E2VID-like UNet)
frame2recon    reconstructions ``(B, 1, H, W)``        :class:`ResNetSeg` (ResNet + FPN)
frame2spike    spike trains ``(B, T, C, H, W)``        :class:`SpikingFCN` (LIF neurons)
=============  ======================================  ====================================

Every network returns ``feat_dim`` features per pixel at the input resolution,
``(B, feat_dim, H, W)``; the projection heads (:mod:`.heads`) map them into the F2E space and
into CLIP's text space. :mod:`.event_seg` composes network and heads into
:class:`EventSegModel`, shaped by a :class:`ModelConfig` that every checkpoint stores, and
:func:`load_model` reads any of them back. The reconstruction networks of frame2recon
(:mod:`.e2vid`, :mod:`.recon_net`) and the LIF neuron of frame2spike (:mod:`.lif`) live here too.
"""
from .event_seg import BUNDLED_MODEL, EventSegModel, ModelConfig, load_model, save_model
from .lif import LIF, spike_fn
from .networks import SETTINGS, build_event_network
from .resnet_seg import ResNetSeg
from .voxel_unet import VoxelUNet

__all__ = ["SETTINGS", "build_event_network", "VoxelUNet", "ResNetSeg", "ModelConfig", "EventSegModel",
           "save_model", "load_model", "BUNDLED_MODEL", "LIF", "spike_fn"]
