"""`python -m taichi_dem` is the `taichi-dem` command."""
from taichi_dem.cli import main

raise SystemExit(main())
