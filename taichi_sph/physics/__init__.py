"""One module per physical effect. Each provides Taichi functions for one pair term of a pass."""
