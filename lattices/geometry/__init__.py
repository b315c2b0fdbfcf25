"""Pure geometry kernels over arrays: bases, curves, meshes."""
