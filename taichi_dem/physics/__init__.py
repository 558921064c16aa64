"""Contact and bond models as small Taichi functions."""
