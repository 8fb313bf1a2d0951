"""Writers for run output: HDF5 (state, restart, diagnostics) and ParaView (VTU + PVD)."""
