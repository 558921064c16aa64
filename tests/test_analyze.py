"""`taichi-dem analyze` on a state file and on a run folder."""
import json

import numpy as np
import pytest

from helpers import assert_plot
from taichi_dem.cli import main
from taichi_dem.snapshot import Snapshot, save_snapshot


def layer_state(path):
    """One layer of 16 touching spheres (r = 2 nm) on the substrate of a 16 nm box: solid
    fraction pi/6 up to their tops; every sphere touches 4 (periodic), none bonded."""
    r = 2.0
    g = np.arange(4) * 2 * r + r
    pos = np.stack(np.meshgrid(g, g, [r], indexing="ij"), -1).reshape(-1, 3)
    return save_snapshot(Snapshot(pos=pos * 1e-9, radius=np.full(16, r) * 1e-9, box=[16e-9, 16e-9, 10e-9],
                                  component=np.arange(16) % 2), path)


def test_analyze_a_state_file(backend, tmp_path):
    state = layer_state(tmp_path / "layer.npz")
    args = ["analyze", str(state), "--set", "analysis.grid_spacing='0.1975 nm'", "--set", "analysis.height_quantile=1.0",
            "--set", "analysis.pore_sizes=true"]
    assert main(args) == 0
    out = tmp_path / "layer_analysis"
    results = json.loads((out / "results.json").read_text())
    assert 1 - results["porosity"]["porosity"] == pytest.approx(np.pi / 6, rel=0.005)
    mean = results["coordination"]["mean"]
    assert mean["total"] == 4 and mean["non_bonded"] == 4 and mean["bonded"] == 0
    assert mean["heterogeneous"] == 2 and mean["homogeneous"] == 2  # checkerboard rows: A B A B
    assert results["analysis"]["grid_spacing"] == "0.1975 nm"
    # resistances (rho = 1 ohm m): through-plane 16 spheres in parallel, each two halves
    # rho / (pi r); in-plane 4 rows in parallel, each 8 halves and 3 contact constrictions
    # rho / (2 a), a = sqrt((r + 0.075 nm)^2 - r^2) (the circle of the DEM spheres, contact_shell 0.075 nm)
    r = 2e-9
    half, constriction = 1 / (np.pi * r), 1 / (2 * np.sqrt((r + 0.075e-9) ** 2 - r**2))
    res = results["resistance"]
    assert res["through_plane"]["resistance_ohm"] == pytest.approx(2 * half / 16, rel=1e-8)
    assert res["in_plane"]["resistance_ohm"] == pytest.approx((8 * half + 3 * constriction) / 4, rel=1e-8)
    assert res["in_plane"]["sheet_resistance_ohm"] == pytest.approx(res["in_plane"]["resistance_ohm"])
    assert res["in_plane"]["current_balance"] < 1e-8
    # pore sizes: the largest ball of the layer's pore space sits in a hollow of the top face
    # between four spheres, centred on the top (the slab ends there), of radius (sqrt(3) - 1) r;
    # those balls cover most of the pore volume: the mode is within 10 % of it (measured 2.78 nm
    # against 2.93 nm, the largest in the image 2.995 nm, within a grid spacing)
    from taichi_dem.analysis.vtk_io import read_image, read_polydata

    largest = 2 * (np.sqrt(3) - 1) * r
    image = read_image(out / "vtk" / "pore_size.vti")
    assert list(image["dimensions"]) == results["porosity"]["grid_points"]
    assert abs(image["pore_diameter"].max() - largest) < 0.1975e-9 and image["pore_diameter"].min() == 0
    assert results["pore_sizes"]["diameter_mode_m"] == pytest.approx(largest, rel=0.1)
    particles = read_polydata(out / "vtk" / "particles_analysis.vtp")
    assert (particles["coordination"] == 4).all() and np.isfinite(particles["potential_in_plane"]).all()
    assert (out / "porosity_profile.csv").is_file()
    assert_plot(out / "plots" / "porosity_profile.png", colours=["r", "b"])  # the mean and the film height
    assert main(args) == 1  # an existing results folder is not replaced silently
    assert main([*args, "--overwrite"]) == 0
    assert main(["analyze", str(state), "--set", "analysis.grid_spacin=1"]) == 2


def test_pore_sizes_in_chunks_equal_the_whole_grid(backend, tmp_path):
    """A simple cubic stack of touching spheres, 5 layers: pore sizes streamed chunk by chunk along
    z with a small analysis.max_pore_grid_points are those of the whole grid, and so is the VTK image
    (streamed chunk by chunk)."""
    r = 2.0
    g = np.arange(4) * 2 * r + r
    pos = np.stack(np.meshgrid(g, g, np.arange(5) * 2 * r + r, indexing="ij"), -1).reshape(-1, 3)
    state = save_snapshot(Snapshot(pos=pos * 1e-9, radius=np.full(len(pos), r) * 1e-9, box=[16e-9, 16e-9, 30e-9],
                                   component=np.zeros(len(pos), int)), tmp_path / "stack.npz")
    base = ["analyze", str(state), "--set", "analysis.grid_spacing='0.25 nm'", "--set", "analysis.height_quantile=1.0",
            "--set", "analysis.pore_sizes=true", "--set", "analysis.resistance.enabled=false"]
    results = {}
    for name, limit, image in (("whole", 10**8, 10**9), ("chunks", 64 * 64 * 16, 10**9), ("no_image", 10**8, 1000)):
        assert main([*base, "--out", str(tmp_path / name), "--set", f"analysis.max_pore_grid_points={limit}",
                     "--set", f"analysis.max_image_points={image}"]) == 0
        results[name] = json.loads((tmp_path / name / "results.json").read_text())["pore_sizes"]
    whole, chunks = results["whole"], results["chunks"]
    assert whole["chunks"] == 1 and chunks["chunks"] > 2 and "image_skipped" not in whole
    assert "max_image_points" in results["no_image"]["image_skipped"]  # a grid too large for its image
    assert not (tmp_path / "no_image" / "vtk" / "pore_size.vti").exists()
    assert results["no_image"]["diameter_mean_m"] == whole["diameter_mean_m"]
    for key in ("diameter_mode_m", "diameter_median_m", "diameter_mean_m"):
        assert chunks[key] == whole[key]
    # the largest sphere in the cubic cell's pore: radius (sqrt(3) - 1) r
    assert whole["diameter_mode_m"] == pytest.approx(2 * (np.sqrt(3) - 1) * r * 1e-9, rel=0.15)
    from taichi_dem.analysis.vtk_io import read_image

    images = [read_image(tmp_path / name / "vtk" / "pore_size.vti") for name in ("whole", "chunks")]
    assert np.array_equal(images[0]["pore_diameter"], images[1]["pore_diameter"])
    assert images[0]["pore_diameter"].max() == pytest.approx(2 * (np.sqrt(3) - 1) * r * 1e-9, rel=0.15)


def test_analysis_reports_its_progress_through_the_pore_grid(backend, tmp_path):
    """analyze(..., progress) hears the fraction of the pore-size grid done, up to 1, chunk by chunk."""
    from taichi_dem.analysis import analyze, settings
    from taichi_dem.config import validate_config
    from taichi_dem.snapshot import load_snapshot

    snap = load_snapshot(layer_state(tmp_path / "layer.npz"))
    cfg = validate_config({"analysis": {"grid_spacing": "0.25 nm", "max_pore_grid_points": 64 * 64 * 4, "vtk": False,
                                        "resistance": {"enabled": False}}}).analysis
    heard = []
    analyze(snap, tmp_path / "out", settings(cfg), heard.append)
    assert len(heard) > 2 and heard == sorted(heard) and heard[-1] == 1.0
