"""Event encodings: the three inputs of the paper's settings (frame2voxel, frame2recon, frame2spike),
as pure data transforms (no trained weights; the networks live in :mod:`openess_lite.models`).

* :mod:`.voxel`: ``voxel_grid_reference`` (the paper's equation as a loop), ``voxel_grid`` (its
  fast path), the ESS chunk layout, ``VoxelEncoder`` (the ``encode`` callable for ``EventSegDataset``);
* :mod:`.recon`: leaky-integration reconstruction, ReconNet's input, reconstruction quality;
* :mod:`.spikes`: Poisson rate coding.
"""
from .recon import fit_gain_offset, leaky_integration, recon_input, reconstruction_metrics
from .spikes import poisson_encode, spike_rates
from .voxel import (VoxelEncoder, ess_voxel_chunks, normalize_nonzero, numba_available, time_coordinates, voxel_grid,
                    voxel_grid_reference)

__all__ = ["voxel_grid_reference", "voxel_grid", "ess_voxel_chunks", "normalize_nonzero", "time_coordinates",
           "VoxelEncoder", "numba_available", "leaky_integration", "fit_gain_offset", "reconstruction_metrics", "recon_input",
           "poisson_encode", "spike_rates"]
