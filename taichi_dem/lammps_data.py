"""LAMMPS / LIGGGHTS data files <-> state snapshots (interchange with other DEM codes).

Atom styles (columns of the `Atoms` section, optional image flags ix iy iz at the end):

=========================  ===============================================
style                      columns
=========================  ===============================================
sphere                     atom-ID atom-type diameter density x y z
granular (LIGGGHTS)        atom-ID atom-type diameter density x y z
bpm/sphere                 atom-ID molecule-ID atom-type diameter density x y z
hybrid granular molecular  atom-ID atom-type x y z diameter density molecule-ID
=========================  ===============================================

`Velocities`: atom-ID vx vy vz wx wy wz. `Bonds`: bond-ID bond-type atom-1 atom-2.
Mapping (docs/input_states.md): atom types -> components by `types` ({type: component}; default
every type A, component 0); molecule ID m > 0 -> aggregate m - 1, 0 -> -1; diameter -> 2 x
nominal radius (`radius="nominal"`) or 2 x (nominal radius + contact_shell) (`radius="contact"`,
the DEM diameter LIGGGHTS-NANO's files hold); the lower box corner moves to the origin. Bonds:
the Bonds section (`bonds="file"`), the pairs of one molecule closer than `bond_distance` x the
sum of their nominal radii (`"molecules"`, LIGGGHTS-NANO's bondMaxSeparationDistance), or none;
they become intact sinter bridges of radius `bridge_ratio` x min(R_i, R_j) (docs/dem.md: 0.48).
Densities are not part of a state; they are reported in `meta` on import and written from
`density` on export. Unit styles: si, cgs, micro, nano (the file's, given by the caller).
Files written here name their type map in the title (``types 1:A,2:B``), so they read back as
written whatever the default.
"""
from __future__ import annotations

import io
import logging
import re
from pathlib import Path

import numpy as np

from taichi_dem.files import write_text
from taichi_dem.physics.sinter_bridge import BRIDGE_RATIO
from taichi_dem.snapshot import Snapshot

log = logging.getLogger("taichi_dem")

STYLES: dict[str, tuple[str, ...]] = {
    "sphere": ("id", "type", "diameter", "density", "x", "y", "z"),
    "granular": ("id", "type", "diameter", "density", "x", "y", "z"),
    "bpm/sphere": ("id", "molecule", "type", "diameter", "density", "x", "y", "z"),
    "hybrid granular molecular": ("id", "type", "x", "y", "z", "diameter", "density", "molecule"),
}
# (length, mass, time) of one unit of each LAMMPS unit style, in SI
UNIT_STYLES: dict[str, tuple[float, float, float]] = {
    "si": (1.0, 1.0, 1.0), "cgs": (1e-2, 1e-3, 1.0), "micro": (1e-6, 1e-15, 1e-6),
    "nano": (1e-9, 1e-21, 1e-9),
}
_SECTIONS = ("Atoms", "Velocities", "Masses", "Bonds", "Angles", "Dihedrals", "Impropers",
             "Pair Coeffs", "PairIJ Coeffs", "Bond Coeffs", "Angle Coeffs", "Dihedral Coeffs",
             "Improper Coeffs", "Ellipsoids", "Lines", "Triangles", "Bodies")
_HEADER = re.compile(r"^\s*([-+0-9.eE]+)\s+(atoms|bonds|angles|dihedrals|impropers|atom types|bond types|"
                     r"angle types|dihedral types|improper types|extra bond per atom|extra angle per atom|"
                     r"extra dihedral per atom|extra improper per atom|extra special per atom|ellipsoids|"
                     r"lines|triangles|bodies)\s*$")
_BOUNDS = re.compile(r"^\s*([-+0-9.eE]+)\s+([-+0-9.eE]+)\s+(xlo xhi|ylo yhi|zlo zhi)\s*$")


class LammpsDataError(ValueError):
    """A malformed or unsupported data file; the message names the line."""


def _units(units: str) -> tuple[float, float, float]:
    if units not in UNIT_STYLES:
        raise LammpsDataError(f"unit style {units!r}: supported are {', '.join(UNIT_STYLES)}")
    return UNIT_STYLES[units]


RADIUS_CONVENTIONS = ("nominal", "contact")
BOND_SOURCES = ("file", "molecules", "none")
_OWN_TYPES = re.compile(r"\btypes (\d+:[AB](?:,\d+:[AB])*)")  # the type map in a title written here


def read_data(path: str | Path, units: str = "si", atom_style: str | None = None,
              bridge_ratio: float = BRIDGE_RATIO, types: dict[int, int] | None = None, radius: str = "nominal",
              contact_shell: float = 0.0, bonds: str = "file", bond_distance: float = 1.01,
              substrate_z: float | None = None) -> Snapshot:
    """Read a LAMMPS/LIGGGHTS data file into an SI snapshot. `atom_style` defaults to the comment
    after `Atoms` (``Atoms # bpm/sphere``). types: {atom type: component} (None: the map in the
    title of a file taichi-dem wrote, else every type component 0); radius: what the diameter
    column is, "nominal" or "contact" (= 2 (R + contact_shell), contact_shell in m); bonds:
    "file", "molecules" (same-molecule pairs with r < bond_distance (R_i + R_j)) or "none".
    The lower box corner moves to the origin; `substrate_z` (m, in the file's frame; None: zlo)
    is the substrate's height instead, z = 0 after the move (a wall mesh above zlo)."""
    length, mass, time = _units(units)
    path = Path(path)
    if radius not in RADIUS_CONVENTIONS:
        raise LammpsDataError(f"radius convention {radius!r}: allowed {', '.join(RADIUS_CONVENTIONS)}")
    if bonds not in BOND_SOURCES:
        raise LammpsDataError(f"bonds {bonds!r}: allowed {', '.join(BOND_SOURCES)}")
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except OSError as exc:
        raise LammpsDataError(f"{path}: cannot read ({exc.strerror})") from None
    except UnicodeDecodeError:
        raise LammpsDataError(f"{path}: not a text file (a LAMMPS data file is text; a state .npz needs no import)") from None
    if types is None and lines and (own := _OWN_TYPES.search(lines[0])):
        types = parse_type_map(own.group(1))
    counts, bounds, sections = _parse(lines, path)
    if "atoms" not in counts or "Atoms" not in sections:
        raise LammpsDataError(f"{path}: no atoms (the header needs 'N atoms' and an Atoms section)")
    for axis in ("x", "y", "z"):
        if axis not in bounds:
            raise LammpsDataError(f"{path}: the header has no '{axis}lo {axis}hi' line")
    style_line, style_comment, atom_rows = sections["Atoms"]
    style = atom_style or style_comment
    if style not in STYLES:
        raise LammpsDataError(f"{path}:{style_line}: atom style {style!r} is not supported "
                              f"(supported: {', '.join(STYLES)}); name it after 'Atoms #' or pass it")
    n = int(counts["atoms"])
    table = _table(atom_rows, n, len(STYLES[style]), path, "Atoms", allow_extra=3)
    cols = {name: table[:, k] for k, name in enumerate(STYLES[style])}
    lo = np.array([bounds[a][0] for a in "xyz"])
    box = np.array([bounds[a][1] - bounds[a][0] for a in "xyz"])
    order = np.argsort(cols["id"], kind="stable")
    ids = cols["id"][order].astype(np.int64)
    if np.any(np.diff(ids) == 0):
        bad = int(np.flatnonzero(np.diff(ids) == 0)[0]) + 1
        raise LammpsDataError(f"{path}:{atom_rows[order[bad]][0]}: duplicate atom ID {ids[bad]} (also on line "
                              f"{atom_rows[order[bad - 1]][0]})")
    pos = np.stack([cols["x"], cols["y"], cols["z"]], axis=1)[order]
    if table.shape[1] == len(STYLES[style]) + 3:
        pos = pos + table[order, -3:] * box
    origin = lo * length
    if substrate_z is not None:
        if not bounds["z"][0] * length <= substrate_z < bounds["z"][1] * length:
            raise LammpsDataError(f"{path}: substrate_z {substrate_z:.6g} m is outside the box's z range "
                                  f"[{bounds['z'][0] * length:.6g}, {bounds['z'][1] * length:.6g}) m")
        origin[2] = substrate_z
    pos = pos * length - origin
    if substrate_z is not None and np.any(pos[:, 2] < 0):
        bad = int(np.flatnonzero(pos[:, 2] < 0)[0])
        raise LammpsDataError(f"{path}:{atom_rows[order[bad]][0]}: atom {ids[bad]} lies below the substrate "
                              f"(z = {pos[bad, 2]:.6g} m above it); set substrate_z to the substrate's height")
    atom_types = cols["type"][order].astype(np.int64)
    component = _components(atom_types, types, [atom_rows[k][0] for k in order], path)
    shell = contact_shell if radius == "contact" else 0.0
    radius_m = 0.5 * cols["diameter"][order] * length - shell  # nominal radii
    if np.any(radius_m <= 0):
        bad = int(np.flatnonzero(radius_m <= 0)[0])
        raise LammpsDataError(f"{path}:{atom_rows[order[bad]][0]}: diameter {cols['diameter'][order][bad]:g} gives "
                              f"a nominal radius {radius_m[bad]:.4g} m (radius convention {radius!r}); "
                              "a nominal radius must be positive")
    _check_scale(path, units, radius_m, box * length)
    molecule = cols.get("molecule", np.zeros(n))[order].astype(np.int64)
    vel = np.zeros((n, 3))
    omega = np.zeros((n, 3))
    if "Velocities" in sections:
        vt = _table(sections["Velocities"][2], n, 7, path, "Velocities")
        index = _index_of(ids, vt[:, 0].astype(np.int64), sections["Velocities"][2], path)
        vel[index] = vt[:, 1:4] * length / time
        omega[index] = vt[:, 4:7] / time
    pairs = np.zeros((0, 2), np.int64)
    if bonds == "file" and counts.get("bonds", 0) > 0:
        if "Bonds" not in sections:
            raise LammpsDataError(f"{path}: the header says {int(counts['bonds'])} bonds but there is no Bonds section")
        bt = _table(sections["Bonds"][2], int(counts["bonds"]), 4, path, "Bonds")
        pairs = _index_of(ids, bt[:, 2:4].astype(np.int64).reshape(-1), sections["Bonds"][2], path,
                          repeat=2).reshape(-1, 2)
        pairs = np.sort(pairs, axis=1)
    elif bonds == "molecules":
        if "molecule" not in cols:
            raise LammpsDataError(f"{path}: bonds from molecules need molecule IDs; atom style {style} has none "
                                  "(use bpm/sphere or 'hybrid granular molecular', or bonds = \"file\")")
        pairs = molecule_bonds(pos, radius_m, box * length, molecule, bond_distance)  # box: lateral period
    density = cols["density"][order] * mass / length**3
    box = box * length
    box[2] = bounds["z"][1] * length - origin[2]
    return Snapshot(pos=pos, radius=radius_m, box=box, vel=vel, omega=omega,
                    component=component, aggregate=np.where(molecule > 0, molecule - 1, -1).astype(np.int32),
                    bonds=pairs, bond_r=bridge_ratio * np.minimum(radius_m[pairs[:, 0]], radius_m[pairs[:, 1]]),
                    meta={"source": str(path), "atom_style": style, "units": units, "radius": radius,
                          "substrate_z_m": float(origin[2]), "origin_m": origin.tolist(),
                          "bonds_from": bonds, "types": {str(t): "AB"[component[k]] for t, k in
                                                         zip(*np.unique(atom_types, return_index=True))},
                          "density_kg_m3": {"min": float(density.min()), "max": float(density.max())}})


def parse_type_map(text: str) -> dict[int, int]:
    """{atom type: component} of ``1-13:A,14:B`` (types or ranges of types, each to A or B)."""
    return type_map(type_table(text))


def type_table(text: str) -> dict[str, str]:
    """``1-13:A,14:B`` as the table [run.import] types holds: {"1-13": "A", "14": "B"}."""
    table = {}
    for item in (part.strip() for part in text.split(",") if part.strip()):
        types, sep, comp = item.rpartition(":")
        if not sep:
            raise LammpsDataError(f"type map item {item!r}: expected TYPES:COMPONENT, e.g. 1-13:A or 14:B")
        table[types.strip()] = comp.strip()
    type_map(table)
    return table


def type_map(table: dict[str, str]) -> dict[int, int]:
    """{atom type: component} of {"1-13": "A", "14": "B"} (keys: a type or a range lo-hi of
    types; values A or B); overlapping entries are refused."""
    out: dict[int, int] = {}
    for key, comp in table.items():
        if comp not in ("A", "B"):
            raise LammpsDataError(f"type map {key!r} = {comp!r}: a component is A or B")
        lo, _, hi = str(key).partition("-")
        try:
            first, last = int(lo), int(hi or lo)
        except ValueError:
            raise LammpsDataError(f"type map key {key!r}: expected an atom type (14) or a range (1-13)") from None
        if first < 1 or last < first:
            raise LammpsDataError(f"type map key {key!r}: atom types are positive and a range is lo-hi with lo <= hi")
        for t in range(first, last + 1):
            if t in out:
                raise LammpsDataError(f"type map: atom type {t} is mapped twice (in {key!r} and before)")
            out[t] = "AB".index(comp)
    return out


def _components(atom_types: np.ndarray, types: dict[int, int] | None, lines: list[int], path: Path) -> np.ndarray:
    """Component of each atom by the type map (None: every type A); an unmapped type names its line."""
    if atom_types.min(initial=1) < 1:
        bad = int(np.flatnonzero(atom_types < 1)[0])
        raise LammpsDataError(f"{path}:{lines[bad]}: atom type {atom_types[bad]}; atom types are positive")
    if types is None:
        return np.zeros(len(atom_types), np.int8)
    known = np.array(sorted(types))
    mapped = np.isin(atom_types, known)
    if not mapped.all():
        bad = int(np.flatnonzero(~mapped)[0])
        raise LammpsDataError(f"{path}:{lines[bad]}: atom type {atom_types[bad]} is not in the type map (it maps "
                              f"types {_ranges(known)}); add it, e.g. --type-map {atom_types[bad]}:A")
    lookup = np.zeros(int(known.max()) + 1, np.int8)
    lookup[known] = [types[int(t)] for t in known]
    return lookup[atom_types]


def _ranges(values: np.ndarray) -> str:
    """``1-13, 15`` of sorted integers."""
    runs, start = [], values[0]
    for a, b in zip(values, [*values[1:], None]):
        if b is None or b != a + 1:
            runs.append(f"{start}-{a}" if a != start else f"{a}")
            start = b
    return ", ".join(runs)


def molecule_bonds(pos: np.ndarray, radius: np.ndarray, box: np.ndarray, molecule: np.ndarray,
                   factor: float) -> np.ndarray:
    """Pairs (i < j) of one molecule (ID > 0) whose centres are closer than factor (R_i + R_j),
    laterally periodic (minimum image in x and y), found with a k-d tree (scipy)."""
    from scipy.spatial import cKDTree

    from taichi_dem.measure import minimum_image

    if len(pos) < 2:
        return np.zeros((0, 2), np.int64)
    z0 = pos[:, 2].min()
    height = max(3.0 * (pos[:, 2].max() - z0) + 4.0 * factor * radius.max(), box[2], 1e-300)
    wrapped = np.column_stack([np.mod(pos[:, 0], box[0]), np.mod(pos[:, 1], box[1]), pos[:, 2] - z0])
    wrapped[:, :2] = np.where(wrapped[:, :2] >= box[:2], 0.0, wrapped[:, :2])  # fmod rounding at the edge
    tree = cKDTree(wrapped, boxsize=[box[0], box[1], height])
    candidates = tree.query_pairs(2.0 * factor * radius.max(), output_type="ndarray")
    if not len(candidates):
        return np.zeros((0, 2), np.int64)
    i, j = candidates[:, 0], candidates[:, 1]
    r = np.linalg.norm(minimum_image(pos[j] - pos[i], box), axis=1)
    keep = (molecule[i] == molecule[j]) & (molecule[i] > 0) & (r < factor * (radius[i] + radius[j]))
    out = np.sort(candidates[keep], axis=1)
    return out[np.lexsort((out[:, 1], out[:, 0]))].astype(np.int64)


def _check_scale(path: Path, units: str, radius: np.ndarray, box: np.ndarray) -> None:
    """Refuse a box that is not larger than the largest particle; warn when the radii (m) are
    sub-angstrom or macroscopic under the chosen unit style: likely the wrong --units."""
    if np.any(box <= 2.0 * radius.max()):
        raise LammpsDataError(f"{path}: the box {box.tolist()} m is not larger than the largest particle "
                              f"({2.0 * radius.max():.3g} m across) in --units {units}")
    median = float(np.median(radius))
    if not 1e-10 <= median <= 1e-6:
        others = {style: median / UNIT_STYLES[units][0] * factors[0] for style, factors in UNIT_STYLES.items()}
        guess = min(others, key=lambda st: abs(np.log10(others[st] / 5e-9)))
        log.warning("%s: the median particle radius is %.3g m in --units %s, far from the nanometre scale; is the "
                    "file in --units %s (median radius %.3g m)?", path, median, units, guess, others[guess])


def _parse(lines: list[str], path: Path):
    """Header counts, box bounds and the sections: {name: (line number, style comment, rows)},
    rows being (line number, text) of the non-blank lines."""
    counts: dict[str, float] = {}
    bounds: dict[str, tuple[float, float]] = {}
    sections: dict[str, tuple[int, str, list[tuple[int, str]]]] = {}
    current: list[tuple[int, str]] | None = None
    for number, raw in enumerate(lines[1:], start=2):  # line 1 is the title
        text, _, comment = raw.partition("#")
        stripped = text.strip()
        if not stripped:
            continue
        if stripped in _SECTIONS:
            if stripped in sections:
                raise LammpsDataError(f"{path}:{number}: section {stripped!r} appears twice")
            current = []
            sections[stripped] = (number, comment.strip(), current)
            continue
        if current is not None:
            current.append((number, stripped))
            continue
        if m := _HEADER.match(stripped):
            counts[m.group(2)] = float(m.group(1))
        elif m := _BOUNDS.match(stripped):
            bounds[m.group(3)[0]] = (float(m.group(1)), float(m.group(2)))
        elif stripped.endswith("xy xz yz"):
            raise LammpsDataError(f"{path}:{number}: triclinic boxes are not supported")
        else:
            raise LammpsDataError(f"{path}:{number}: not a header line or a section name: {stripped!r}")
    return counts, bounds, sections


def _table(rows: list[tuple[int, str]], expected: int, n_cols: int, path: Path, section: str,
           allow_extra: int = 0) -> np.ndarray:
    """Numeric table of a section with `expected` rows of n_cols (or n_cols + allow_extra) values."""
    if len(rows) != expected:
        where = rows[-1][0] if rows else "?"
        raise LammpsDataError(f"{path}:{where}: section {section} has {len(rows)} lines, the header says {expected}")
    width = len(rows[0][1].split()) if rows else n_cols
    if width not in (n_cols, n_cols + allow_extra):
        raise LammpsDataError(f"{path}:{rows[0][0]}: {section} line has {width} values, expected {n_cols}"
                              + (f" or {n_cols + allow_extra}" if allow_extra else ""))
    out = np.empty((len(rows), width))
    for k, (number, text) in enumerate(rows):
        fields = text.split()
        if len(fields) != width:
            raise LammpsDataError(f"{path}:{number}: {section} line has {len(fields)} values, expected {width}")
        try:
            out[k] = [float(f) for f in fields]
        except ValueError:
            raise LammpsDataError(f"{path}:{number}: {section} line has a value that is not a number: {text!r}") from None
    return out


def _index_of(sorted_ids: np.ndarray, wanted: np.ndarray, rows, path: Path, repeat: int = 1) -> np.ndarray:
    """Particle indices of atom IDs; an unknown ID names its line."""
    index = np.searchsorted(sorted_ids, wanted)
    index = np.minimum(index, len(sorted_ids) - 1)
    bad = np.flatnonzero(sorted_ids[index] != wanted)
    if len(bad):
        raise LammpsDataError(f"{path}:{rows[bad[0] // repeat][0]}: atom ID {wanted[bad[0]]} is not in Atoms")
    return index


def write_data(snap: Snapshot, path: str | Path, atom_style: str = "bpm/sphere", units: str = "si",
               density: float | np.ndarray = 4230.0, radius: str = "nominal", contact_shell: float = 0.0) -> Path:
    """Write a snapshot as a LAMMPS data file (atomically). Lateral positions are wrapped into the
    box with image flags; the z bounds are [0, box z], grown to hold every centre (a centre below
    z = 0 moves the origin on reading back). Broken bridges are not written. Styles without
    molecule IDs cannot carry bonds. density (kg/m^3): one value or one per particle. radius:
the diameter column as the nominal or the contact diameter 2 (R + contact_shell), m."""
    density = np.broadcast_to(np.asarray(density, dtype=np.float64), (snap.n,))  # kg/m^3, one or per particle
    bad = density[~(np.isfinite(density) & (density > 0))]
    if len(bad):
        raise LammpsDataError(f"density {bad[0]:g} kg/m^3: must be a positive number (TiO2: 4230)")
    if atom_style not in STYLES:
        raise LammpsDataError(f"atom style {atom_style!r}: supported are {', '.join(STYLES)}")
    length, mass, time = _units(units)
    bonds = snap.bonds[snap.bond_intact]
    if len(bonds) and "molecule" not in STYLES[atom_style]:
        raise LammpsDataError(f"atom style {atom_style} has no bonds; use bpm/sphere or "
                              "'hybrid granular molecular' for a state with sinter bridges")
    if snap.component.max(initial=0) > 1:
        raise LammpsDataError("only components 0 and 1 (atom types 1 and 2) can be written")
    shell = 0.0 if radius == "nominal" else contact_shell
    n = snap.n
    image = np.zeros((n, 3))
    image[:, :2] = np.floor(snap.pos[:, :2] / snap.box[:2])
    pos = snap.pos - image * snap.box
    zlo = min(0.0, float(snap.pos[:, 2].min(initial=0.0)))  # centres must lie inside the box
    zhi = max(float(snap.box[2]), float(np.nextafter(snap.pos[:, 2].max(initial=0.0), np.inf)))
    cols = {"id": np.arange(1, n + 1), "type": snap.component + 1, "diameter": 2 * (snap.radius + shell) / length,
            "density": density * length**3 / mass, "x": pos[:, 0] / length,
            "y": pos[:, 1] / length, "z": pos[:, 2] / length, "molecule": snap.aggregate + 1}
    out = io.StringIO()
    out.write(f"taichi-dem state ({units} units, atom style {atom_style}, types 1:A,2:B, {radius} diameters)"
              f"\n\n{n} atoms\n{len(bonds)} bonds\n"
              f"2 atom types\n{1 if len(bonds) else 0} bond types\n\n")
    out.write(f"0 {snap.box[0] / length:.17g} xlo xhi\n0 {snap.box[1] / length:.17g} ylo yhi\n"
              f"{zlo / length:.17g} {zhi / length:.17g} zlo zhi\n\n")
    out.write(f"Atoms # {atom_style}\n\n")
    table = np.column_stack([cols[c] for c in STYLES[atom_style]] + [image])
    fmt = ["%d" if c in ("id", "type", "molecule") else "%.17g" for c in STYLES[atom_style]] + ["%d"] * 3
    np.savetxt(out, table, fmt=fmt)
    out.write("\nVelocities\n\n")
    np.savetxt(out, np.column_stack([cols["id"], snap.vel * time / length, snap.omega * time]),
               fmt=["%d"] + ["%.17g"] * 6)
    if len(bonds):
        out.write("\nBonds\n\n")
        np.savetxt(out, np.column_stack([np.arange(1, len(bonds) + 1), np.ones(len(bonds)), bonds + 1]),
                   fmt="%d")
    return write_text(path, out.getvalue())
