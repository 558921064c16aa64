"""The shipped LIGGGHTS-NANO example scene (configs/liggghts_nano_aggregate.toml, docs/input_states.md):
its particles, bonds, bridge material, walls and protocol against the example's own inputs
(tests/data/liggghts_nano/data.aggregate and the numbers of its include.bonds,
include.potential_params* and in.liggghts, quoted here), and a shortened run of it, deterministic."""
import csv
import dataclasses
import io
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from taichi_dem.config import ImportSection, load_config
from taichi_dem.inputs import load_input, read_data_file
from taichi_dem.physics.sinter_bridge import BridgeModel

ROOT = Path(__file__).resolve().parent.parent
SCENE = ROOT / "configs" / "liggghts_nano_aggregate.toml"
EXAMPLE = ROOT / "tests" / "data" / "liggghts_nano" / "data.aggregate"
# include.bonds, the diagonal of the per-type-pair tables (types 1-13; m)
BOND_RADIUS = np.array([1.2, 1.44, 1.68, 1.92, 2.16, 2.4, 2.64, 2.88, 3.12, 3.6, 4.08, 4.32, 4.8]) * 1e-9
MAX_SEPARATION = np.array([5.05, 6.06, 7.07, 8.08, 9.09, 10.1, 11.11, 12.12, 13.13, 15.15, 17.17, 18.18, 20.2]) * 1e-9
OFF_DIAGONAL = {(1, 2): 5.555e-9, (1, 13): 1.262e-8, (12, 13): 1.919e-8}  # bondMaxSeparationDistance entries
SUBSTRATE_FACE = 1.6944e-8  # wall.stl's top face (m)


@pytest.fixture(scope="module")
def scene():
    return load_config(SCENE)


def example_atoms():
    """(type, position, contact diameter) of data.aggregate's atoms, in ID order."""
    rows = [line.split() for line in EXAMPLE.read_text().splitlines()[9:] if line.strip()]
    rows.sort(key=lambda r: int(r[0]))
    table = np.array([[float(v) for v in r] for r in rows])
    return table[:, 1].astype(int), table[:, 2:5], table[:, 5]


def test_shipped_data_file_is_the_example_converted(scene):
    """The example's file imported as the scene's header says equals the shipped file as the scene
    reads it: positions from the substrate's face, nominal radii, the same bonds."""
    options = ImportSection(atom_style="hybrid granular molecular", types={"1-13": "A"}, radius="contact",
                            bonds="molecules", substrate_z=SUBSTRATE_FACE)
    converted = read_data_file(EXAMPLE, options, scene.contact.contact_shell)
    shipped = load_input(scene)
    assert shipped.n == converted.n == 31
    assert np.allclose(shipped.pos, converted.pos, rtol=0, atol=1e-20)
    assert np.array_equal(shipped.radius, converted.radius)
    assert np.array_equal(shipped.bonds, converted.bonds) and np.array_equal(shipped.bond_r, converted.bond_r)
    types, pos, diameter = example_atoms()
    assert np.allclose(shipped.radius, diameter / 2 - 0.075e-9, rtol=1e-12)
    assert np.allclose(shipped.pos[:, 2], pos[:, 2] - SUBSTRATE_FACE, rtol=0, atol=1e-20)
    assert np.allclose(shipped.pos[:, :2], pos[:, :2] + 8.472e-8, rtol=0, atol=1e-20)  # xlo, ylo to the origin
    assert (shipped.component == 0).all() and (shipped.aggregate == 0).all()


def test_bonds_and_bond_radii_are_the_examples_tables(scene):
    """Bonds: every pair closer than the example's bondMaxSeparationDistance of its types, found by
    brute force over the example's atoms; radii: bondRadius of the pair's types."""
    types, pos, _ = example_atoms()
    for (a, b), value in OFF_DIAGONAL.items():  # the table is 1.01 x the nominal radius sum
        assert value == pytest.approx(0.5 * (MAX_SEPARATION[a - 1] + MAX_SEPARATION[b - 1]), rel=1e-3)
    limit = 0.5 * (MAX_SEPARATION[types - 1][:, None] + MAX_SEPARATION[types - 1][None, :])
    dist = np.linalg.norm(pos[:, None] - pos[None, :], axis=2)
    i, j = np.nonzero(np.triu(dist < limit, k=1))
    snap = load_input(scene)
    assert sorted(map(tuple, snap.bonds.tolist())) == sorted(zip(i.tolist(), j.tolist()))
    assert len(i) == 32
    expected = np.minimum(BOND_RADIUS[types[snap.bonds[:, 0]] - 1], BOND_RADIUS[types[snap.bonds[:, 1]] - 1])
    assert np.allclose(snap.bond_r, expected, rtol=1e-12)


def test_bridge_material_and_walls_are_the_examples(scene):
    """include.bonds (bondYoungs, bondPoisson, strengths), the kernel's bridge stiffness E A / L0
    from them, and in.liggghts / include.potential_params_noadhesion (walls, protocol)."""
    bridge = scene.sinter_bridge
    assert (bridge.youngs_modulus, bridge.poisson_ratio) == (5.6e10, 0.28)
    assert (bridge.tensile_strength, bridge.shear_strength) == (4.2e9, 4.2e9)
    assert (bridge.kinematics, bridge.compression_breaks, scene.contact.on_bonded) == ("liggghts_nano", True, True)
    model = BridgeModel.from_config(bridge)
    snap = load_input(scene)
    types, pos, _ = example_atoms()
    i, j = snap.bonds[:, 0], snap.bonds[:, 1]
    length0 = np.linalg.norm(pos[j] - pos[i], axis=1)  # the example's centre distances at step 0 (m)
    r_bond = np.minimum(BOND_RADIUS[types[i] - 1], BOND_RADIUS[types[j] - 1])  # its bondRadius table
    k_n = model.youngs * 1e12 * math.pi * snap.bond_r**2 / np.linalg.norm(np.diff(snap.pos[snap.bonds], axis=1)[:, 0],
                                                                        axis=1)  # N/m: kernel stress unit 1e12 Pa
    assert np.allclose(k_n, 5.6e10 * math.pi * r_bond**2 / length0, rtol=1e-9)  # bondYoungs A / L0
    walls = scene.walls
    assert (walls.particle_youngs_modulus, walls.particle_poisson_ratio) == (5.6e10, 0.5)
    for wall in (walls.substrate, walls.plate):
        assert (wall.model, wall.adhesion, wall.youngs_modulus, wall.poisson_ratio, wall.restitution,
                wall.friction, wall.rolling_friction) == ("hertz", False, 5.6e10, 0.5, 0.1, 0.2, 0.95)
    comp = scene.compaction
    assert comp.control == "displacement" and comp.withdraw == "lift"
    assert comp.plate_start + SUBSTRATE_FACE == pytest.approx(8.872e-8, rel=1e-12)  # cad2 moved up 8.872e-08
    assert comp.travel == pytest.approx(0.5 * 180000 * 5e-13, rel=1e-12)  # -0.5 m/s for 180000 steps of 0.5 ps
    assert comp.plate_speed == comp.withdraw_speed == 0.5
    assert scene.damping.viscous == 1e-11 and scene.damping.viscous_phases == ("unload", "relax")
    assert not scene.contact.capillary and not scene.contact.solvation  # the example's default set


def shortened_run(out: Path, *extra: str) -> subprocess.CompletedProcess:
    """The scene with the plate starting 1 nm above the aggregate and travelling 8 nm, relaxing
    at most 1 ns: every phase, in a test's time; `extra`: more --set KEY=VALUE."""
    snap = load_input(load_config(SCENE))
    top = float(np.max(snap.pos[:, 2] + snap.radius))
    sets = [f"compaction.plate_start={top + 1e-9!r}", "compaction.travel='8 nm'", "compaction.plate_speed='20 m/s'",
            "compaction.withdraw_speed='20 m/s'", "compaction.relax.max_time='1 ns'", "compaction.record_every=500",
            "export.vtk=false", *extra]
    argv = [sys.executable, "-m", "taichi_dem", "run", str(SCENE), "--out", str(out), "--threads", "1"]
    return subprocess.run(argv + [a for s in sets for a in ("--set", s)], capture_output=True, text=True,
                          timeout=900)


WALL = ROOT / "tests" / "data" / "liggghts_nano" / "wall.stl"
CAD2_MOVE = 8.872e-8  # in.liggghts: fix cad2 ... file wall.stl ... move 0.0 0.0 8.872e-08


def mesh_scene(folder, **extra):
    """The shipped scene reading the example's own files: data.aggregate in its frame, the walls
    from wall.stl as in.liggghts places them (cad1 where it is, cad2 moved up), no hand-computed
    substrate_z or plate_start; `extra` lines replace keys."""
    text = SCENE.read_text()
    for old, new in [('input = "liggghts_nano_aggregate.data"', f'input = "{EXAMPLE}"'),
                     ('plate_start = "71.776 nm"', ''),
                     ('[walls.substrate]', f'[walls.substrate]\nmesh = "{WALL.name}"'),
                     ('[walls.plate]', f'[walls.plate]\nmesh = "{WALL.name}"\nmesh_move = [0, 0, {CAD2_MOVE!r}]'),
                     *extra.items()]:
        assert old in text
        text = text.replace(old, new, 1)
    text += ('\n[run.import]\natom_style = "hybrid granular molecular"\ntypes = {"1-13" = "A"}\n'
             'radius = "contact"\nbonds = "molecules"\n')
    (folder / WALL.name).write_bytes(WALL.read_bytes())
    (folder / "scene.toml").write_text(text)
    return folder / "scene.toml"


def test_the_examples_wall_mesh_gives_the_heights_of_its_input(scene, tmp_path):
    """wall.stl, a slab from z = 0 to 16.944 nm: as the substrate its top face (data.aggregate's
    atoms sit on it), as the plate moved up 88.72 nm its bottom face; the scene read from the
    example's own files resolves to the substrate height and plate start the shipped scene states
    by hand, and its input to the shipped, converted state."""
    from taichi_dem.wall_mesh import read_wall_mesh

    substrate = read_wall_mesh(WALL, "walls.substrate.mesh", "substrate")
    plate = read_wall_mesh(WALL, "walls.plate.mesh", "plate", move=(0.0, 0.0, CAD2_MOVE))
    assert substrate.face_z == SUBSTRATE_FACE and plate.face_z == CAD2_MOVE
    assert substrate.face_area == pytest.approx((2 * 8.472e-8) ** 2, rel=1e-12)
    meshed = load_config(mesh_scene(tmp_path))
    assert meshed.run.import_.substrate_z == SUBSTRATE_FACE
    assert meshed.compaction.plate_start == pytest.approx(scene.compaction.plate_start, rel=1e-12)
    state, shipped = load_input(meshed), load_input(scene)
    assert np.allclose(state.pos, shipped.pos, rtol=0, atol=1e-20) and np.array_equal(state.bonds, shipped.bonds)
    assert state.meta["origin_m"] == [-8.472e-8, -8.472e-8, SUBSTRATE_FACE]


def test_the_wall_meshes_are_exported_where_the_walls_are(scene, tmp_path):
    """vtk/walls.vtp of the meshed scene: the substrate's 12 triangles with their top face at
    z = 0 and the plate's with its bottom face at the plate's height, both over the periodic cell."""
    from taichi_dem.analysis.vtk_io import WALL_PARTS, export_vtk, read_polydata
    from vtkmodules.vtkIOXML import vtkXMLPolyDataReader
    from taichi_dem.wall_mesh import scene_meshes

    meshed = load_config(mesh_scene(tmp_path))
    snap = dataclasses.replace(load_input(meshed), plate_z=40e-9)
    export_vtk(snap, tmp_path / "vtk", meshes=scene_meshes(meshed, snap))
    reader = vtkXMLPolyDataReader()
    reader.SetFileName(str(tmp_path / "vtk" / "walls.vtp"))
    reader.Update()
    poly, data = reader.GetOutput(), read_polydata(tmp_path / "vtk" / "walls.vtp")
    for part, face in (("substrate", 0.0), ("plate", 40e-9)):
        cells = np.flatnonzero(data["part"] == WALL_PARTS[part])
        assert len(cells) == 12
        ids = [[poly.GetCell(int(k)).GetPointId(j) for j in range(3)] for k in cells]  # GetCell reuses its cell
        corners = data["points"][np.array(ids)]
        z = corners[..., 2]
        assert (z.max() if part == "substrate" else z.min()) == pytest.approx(face, abs=1e-20)
        assert np.ptp(z) == pytest.approx(SUBSTRATE_FACE, rel=1e-12)  # the slab, its thickness
        xy = corners[..., :2].reshape(-1, 2)
        assert np.allclose(xy.min(axis=0), 0.0, atol=1e-20) and np.allclose(xy.max(axis=0), snap.box[:2], rtol=1e-12)


@pytest.mark.parametrize("change, message", [
    ({'mesh_move = [0, 0, 8.872e-08]': 'mesh_move = [0, 0, 0]'}, "must start above it"),
    ({'control = "displacement"': 'control = "force"', 'travel = "45 nm"': ''}, "compaction.control"),
    ({'[run.import]': '[run.import]\nsubstrate_z = "17 nm"'}, "disagrees with walls.substrate.mesh"),
])
def test_wall_meshes_that_do_not_fit_the_scene_are_refused(tmp_path, change, message):
    from taichi_dem.config import ConfigError

    path = mesh_scene(tmp_path, **{k: v for k, v in change.items() if k != '[run.import]'})
    if '[run.import]' in change:
        path.write_text(path.read_text().replace('[run.import]', change['[run.import]']))
    with pytest.raises(ConfigError, match=message):
        load_config(path)


@pytest.mark.parametrize("facets, message", [
    ([[(0, 0, 0), (1, 0, 0.2), (0, 1, 0)]], "inclined"),  # a tilted plane
    ([[(0, 0, 0), (1, 0, 0), (1, 0, 1)]], "no horizontal facet"),  # a vertical plane only
])
def test_a_mesh_that_is_not_a_plane_wall_is_refused(tmp_path, facets, message):
    from taichi_dem.wall_mesh import WallMeshError, read_wall_mesh

    import meshio

    points = np.array([p for f in facets for p in f], float) * 1e-7
    meshio.write(tmp_path / "w.stl", meshio.Mesh(points, [("triangle", np.arange(len(points)).reshape(-1, 3))]))
    with pytest.raises(WallMeshError, match=f"walls.substrate.mesh = .*{message}"):
        read_wall_mesh(tmp_path / "w.stl", "walls.substrate.mesh", "substrate")
    with pytest.raises(WallMeshError, match="no such file"):
        read_wall_mesh(tmp_path / "none.stl", "walls.substrate.mesh", "substrate")


def test_a_mesh_smaller_than_the_periodic_cell_is_refused(tmp_path):
    from taichi_dem.wall_mesh import WallMeshError, check_covers, read_wall_mesh

    mesh = read_wall_mesh(WALL, "walls.substrate.mesh", "substrate", scale=0.5)  # 84.72 nm wide
    check_covers(mesh.moved((4.236e-8, 4.236e-8, 0)), "walls.substrate.mesh", (8.472e-8, 8.472e-8))
    with pytest.raises(WallMeshError, match="not the periodic cell"):
        check_covers(mesh.moved((4.236e-8, 4.236e-8, 0)), "walls.substrate.mesh", (1.6944e-7, 1.6944e-7))


@pytest.mark.slow  # three CLI runs, each with its own set-up
def test_shortened_scene_runs_and_is_deterministic(tmp_path):
    """Twice as shipped (every step of each run() in one launch, `taichi_dem.fused`) and once with
    one step per launch: the same tables, to the last digit."""
    runs = [shortened_run(tmp_path / name, *extra)
            for name, extra in (("a", ()), ("b", ()), ("c", ("dem.steps_per_launch=1",)))]
    for r in runs:
        assert r.returncode == 0, r.stderr[-2000:]
    tables = [(tmp_path / name / "compaction.csv").read_text() for name in ("a", "b", "c")]
    assert tables[0] == tables[1] == tables[2]
    assert (tmp_path / "a" / "broken_bridges.csv").read_text() == (tmp_path / "c" / "broken_bridges.csv").read_text()
    rows = list(csv.DictReader(io.StringIO(tables[0])))
    assert [p for p in ("load", "unload", "relax") if p not in {r["phase"] for r in rows}] == []
    extent = np.array([float(r["extent_z_m"]) for r in rows])
    assert extent.min() < extent[0] - 5e-9  # the 8 nm travel squeezed the aggregate
    results = json.loads((tmp_path / "a" / "results.json").read_text())
    assert results["input"]["sha256"] == json.loads((tmp_path / "b" / "results.json").read_text())["input"]["sha256"]
