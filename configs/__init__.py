"""Example scene configs, shipped inside the package as `taichi_dem.configs` (quickstart.toml is
the default main job of `taichi-dem run`)."""
