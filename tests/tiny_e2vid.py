"""A tiny random E2VID and the reconstruction it gives, computed by hand.

``e2vid``: a module-scoped fixture, the network (2 encoders, 8 base channels) and its official-format
checkpoint file; ``e2vid_by_hand``: its reconstruction from voxel grids cut by hand.

Shared by tests/models/test_e2vid_frame2recon.py and tests/experiments/test_study_real_data.py.
"""
import pytest
import torch
import torch.nn.functional as F

from openess_lite.encodings.voxel import voxel_grid
from openess_lite.models import e2vid as E2V


@pytest.fixture(scope="module")
def e2vid(tmp_path_factory):
    """A small random E2VID (2 encoders, 8 base channels) and its official-format checkpoint file."""
    torch.manual_seed(7)
    model = E2V.E2VIDRecurrent({"num_bins": 5, "num_encoders": 2, "base_num_channels": 8}).eval()
    path = E2V.save_e2vid_checkpoint(model, tmp_path_factory.mktemp("e2vid") / "E2VID_tiny.pth.tar")
    return {"model": model, "path": path}


def e2vid_by_hand(model, ev, height, width):
    """The reference: grids of round(0.35 H W) events counted back from the last event, each a raw
    voxel grid standardised over its non-zero cells, zero-padded to a multiple of 2^encoders, fed
    oldest first through the network from a zero state; the last image, cropped."""
    n = round(0.35 * height * width)
    bounds = list(range(len(ev), 0, -n))[::-1]            # grid ends, oldest first
    starts = [max(0, b - n) for b in bounds]
    m = 2 ** model.num_encoders
    states, img = None, None
    with torch.no_grad():
        for a, b in zip(starts, bounds):
            g = voxel_grid(ev[a:b], 5, height, width)
            nz = g != 0
            g[nz] = (g[nz] - g[nz].mean()) / g[nz].std()
            x = F.pad(g[None], (0, (-width) % m, 0, (-height) % m))
            img, states = model(x, states)
    return img[0, :, :height, :width]
