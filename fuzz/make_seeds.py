"""Writes the fuzzers' seed corpora (fuzz/seeds/<target>/) from the project's real files.

The meshes are the real ones (tests/data, /work/shared/meshes' copies) in their own format and converted
into every other format and encoding the loaders read (ascii and binary PLY in both byte orders, ascii and
binary STL, OBJ with and without texture and normal indices, OFF variants); the scenes are the bundled
ones plus one that sets every field. Deterministic: running it again writes the same bytes.

The USD layers of fuzz/seeds/usd_layer/ are not written here: they are viscomelt's own output (the
stage, a clip and the manifest of the point cache and of the surface mesh, crate and text) of a 27-particle
wax cube over 2 frames, copied from `viscomelt run` and left alone by this script.

    python3 fuzz/make_seeds.py
"""

from __future__ import annotations

import pathlib
import shutil
import struct

ROOT = pathlib.Path(__file__).resolve().parent.parent
SEEDS = ROOT / "fuzz" / "seeds"


def read_off(path: pathlib.Path) -> tuple[list[tuple[float, float, float]], list[list[int]]]:
    words = [line.split("#")[0].split() for line in path.read_text().splitlines()]
    words = [w for w in words if w]
    assert words[0][0] == "OFF"
    vertex_count, face_count = int(words[1][0]), int(words[1][1])
    vertices = [tuple(float(x) for x in w[:3]) for w in words[2 : 2 + vertex_count]]
    faces = [[int(i) for i in w[1 : 1 + int(w[0])]] for w in words[2 + vertex_count : 2 + vertex_count + face_count]]
    return vertices, faces  # type: ignore[return-value]


def read_ascii_ply(path: pathlib.Path) -> tuple[list[tuple[float, float, float]], list[list[int]]]:
    lines = path.read_text().splitlines()
    end = lines.index("end_header")
    counts = {line.split()[1]: int(line.split()[2]) for line in lines[:end] if line.startswith("element")}
    body = lines[end + 1 :]
    vertices = [tuple(float(x) for x in line.split()[:3]) for line in body[: counts["vertex"]]]
    faces = [[int(i) for i in line.split()[1:]] for line in body[counts["vertex"] : counts["vertex"] + counts["face"]]]
    return vertices, faces  # type: ignore[return-value]


def triangles(faces: list[list[int]]) -> list[tuple[int, int, int]]:
    return [(f[0], f[k], f[k + 1]) for f in faces for k in range(1, len(f) - 1)]


def normal(a, b, c) -> tuple[float, float, float]:
    u = [b[i] - a[i] for i in range(3)]
    v = [c[i] - a[i] for i in range(3)]
    n = (u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0])
    length = sum(x * x for x in n) ** 0.5 or 1.0
    return (n[0] / length, n[1] / length, n[2] / length)


def off_text(vertices, faces, header: str = "OFF\n", colours: bool = False) -> str:
    out = [header, f"{len(vertices)} {len(faces)} 0\n"]
    out += [f"{x:g} {y:g} {z:g}" + (" 255 128 0 255" if colours else "") + "\n" for x, y, z in vertices]
    out += [f"{len(f)} " + " ".join(map(str, f)) + (" 0 0 255" if colours else "") + "\n" for f in faces]
    return "".join(out)


def obj_text(vertices, faces, style: str) -> str:
    out = ["# converted by fuzz/make_seeds.py\no part\n"]
    out += [f"v {x:g} {y:g} {z:g}\n" for x, y, z in vertices]
    if style == "full":
        out += ["vt 0 0\nvt 1 0\nvt 0 1\n", "vn 0 0 1\n"]
    for f in faces:
        if style == "full":
            out.append("f " + " ".join(f"{i + 1}/{1 + k % 3}/1" for k, i in enumerate(f)) + "\n")
        elif style == "relative":
            out.append("f " + " ".join(str(i - len(vertices)) for i in f) + "\n")
        else:
            out.append("f " + " ".join(str(i + 1) for i in f) + "\n")
    return "".join(out)


def ply_header(fmt: str, vertex_count: int, face_count: int, temperature: bool) -> bytes:
    lines = ["ply", f"format {fmt} 1.0", "comment converted by fuzz/make_seeds.py", f"element vertex {vertex_count}"]
    lines += ["property float x", "property float y", "property float z"]
    if temperature:
        lines.append("property float temperature")
    lines += [f"element face {face_count}", "property list uchar int vertex_indices", "element edge 1"]
    lines += ["property int vertex1", "property int vertex2", "end_header"]
    return ("\n".join(lines) + "\n").encode()


def ply_binary(vertices, faces, order: str, temperature: bool) -> bytes:
    fmt = "binary_little_endian" if order == "<" else "binary_big_endian"
    out = bytearray(ply_header(fmt, len(vertices), len(faces), temperature))
    for x, y, z in vertices:
        out += struct.pack(order + "3f", x, y, z)
        if temperature:
            out += struct.pack(order + "f", 20.0 + 50.0 * z)
    for f in faces:
        out += struct.pack(order + "B", len(f)) + struct.pack(order + f"{len(f)}i", *f)
    out += struct.pack(order + "2i", 0, 1)
    return bytes(out)


def ply_ascii(vertices, faces, temperature: bool) -> bytes:
    out = [ply_header("ascii", len(vertices), len(faces), temperature).decode()]
    out += [f"{x:g} {y:g} {z:g}" + (f" {20 + 50 * z:g}" if temperature else "") + "\n" for x, y, z in vertices]
    out += [f"{len(f)} " + " ".join(map(str, f)) + "\n" for f in faces]
    out.append("0 1\n")
    return "".join(out).encode()


def stl_ascii(vertices, faces) -> str:
    out = ["solid converted\n"]
    for a, b, c in triangles(faces):
        n = normal(vertices[a], vertices[b], vertices[c])
        out.append(f"  facet normal {n[0]:g} {n[1]:g} {n[2]:g}\n    outer loop\n")
        out += [f"      vertex {x:g} {y:g} {z:g}\n" for x, y, z in (vertices[a], vertices[b], vertices[c])]
        out.append("    endloop\n  endfacet\n")
    out.append("endsolid converted\n")
    return "".join(out)


def stl_binary(vertices, faces, header: bytes) -> bytes:
    tris = triangles(faces)
    out = bytearray(header.ljust(80, b" ")[:80]) + struct.pack("<I", len(tris))
    for a, b, c in tris:
        out += struct.pack("<3f", *normal(vertices[a], vertices[b], vertices[c]))
        for i in (a, b, c):
            out += struct.pack("<3f", *vertices[i])
        out += b"\0\0"
    return bytes(out)


# A unit cube with quads, the smallest closed mesh with polygons.
CUBE_VERTICES = [(x, y, z) for z in (0.0, 1.0) for y in (0.0, 1.0) for x in (0.0, 1.0)]
CUBE_FACES = [[0, 2, 3, 1], [4, 5, 7, 6], [0, 1, 5, 4], [2, 6, 7, 3], [0, 4, 6, 2], [1, 3, 7, 5]]

EVERY_FIELD_SCENE = """\
[scene]
fps = 30.0
frames = 3
gravity = [0.0, 0.0, -9.81]
particle_spacing = 0.01

[solver]
pressure = "wcsph"
viscosity = "implicit"
viscous_operator = "weiler"
rigid = "off"
heat = "explicit"
kernel = "cubic"
cfl = 0.3
max_dt = 0.002
threads = 1
sound_speed = 20.0
motion = true
density_tolerance = 1e-3
divergence_tolerance = 1e-3
pressure_max_iterations = 50
rigid_creep_fraction = 0.2
viscosity_tolerance = 1e-4
viscosity_max_iterations = 100

[[material]]
name = "wax"
preset = "paraffin_wax"
density = 900.0
yield_stress = 10.0
consistency = 0.5
power_index = 0.8
jump_solid = 1e6
jump_liquid = 1.0
jump_interpolation = "log"
solid_temperature = 45.0
liquid_temperature = 60.0
conductivity = 0.25
specific_heat = 2900.0
latent_heat = 2e5

[[material]]
name = "lava"
preset = "basaltic_lava"

[[object]]
name = "block"
primitive = { box = { min = [0.0, 0.0, 0.0], max = [0.05, 0.05, 0.05] } }
material = "wax"
translate = [0.0, 0.0, 0.01]
rotate_deg = [0.0, 0.0, 45.0]
velocity = [0.1, 0.0, 0.0]
temperature = { gradient = { axis = "Z", from = 20.0, to = 70.0 } }

[[object]]
name = "ball"
primitive = { sphere = { center = [0.2, 0.0, 0.05], radius = 0.03 } }
material = "lava"
temperature = { uniform = 1200.0 }

[[object]]
name = "rod"
primitive = { cylinder = { base = [0.0, 0.2, 0.0], axis = "Y", radius = 0.01, height = 0.05 } }
material = "wax"
fit_size = 0.04

[[object]]
name = "model"
mesh = "model.ply"
material = "wax"
temperature = { vertex = true }

[[collider]]
ground = { height = 0.0 }
friction = 0.5
temperature = 80.0

[[collider]]
box = { min = [-0.5, -0.5, 0.0], max = [0.5, 0.5, 0.5], inside = true }
friction = 0.0

[[collider]]
mesh = "bowl.stl"
friction = 1.0

[thermal]
ambient = 20.0
surface_transfer = 10.0
time_scale = 10.0

[[thermal.source]]
region = { sphere = { center = [0.0, 0.0, 0.1], radius = 0.05 } }
power_density = 1e6

[domain]
min = [-0.5, -0.5, -0.1]
max = [0.5, 0.5, 0.6]
periodic = ["X"]

[output]
dir = "out"
usd = "melt.usda"
attributes = ["velocity", "temperature", "phase"]
stats = "stats.jsonl"
vdb = { pattern = "surface.####.vdb", voxel_size = 0.005, particle_radius = 0.01, smoothing = 1, filter = "gaussian", filter_width = 1, temperature = true }
mesh = { file = "surface.usda", adaptivity = 0.1 }
"""


def main() -> None:
    data = ROOT / "tests" / "data"
    eight = read_off(data / "eight.off")
    sphere = read_ascii_ply(data / "sphere.ply")
    seeds: dict[str, dict[str, bytes]] = {
        "mesh_off": {
            "eight.off": (data / "eight.off").read_bytes(),
            "sphere.off": off_text(*sphere).encode(),
            "cube_quads_coff.off": off_text(CUBE_VERTICES, CUBE_FACES, header="COFF\n", colours=True).encode(),
            "cube_counts_on_header.off": off_text(CUBE_VERTICES, CUBE_FACES, header="# a comment\nOFF ").encode(),
        },
        "mesh_ply": {
            "sphere_ascii.ply": (data / "sphere.ply").read_bytes(),
            "sphere_le.ply": ply_binary(*sphere, "<", temperature=False),
            "sphere_be_temperature.ply": ply_binary(*sphere, ">", temperature=True),
            "cube_ascii_temperature.ply": ply_ascii(CUBE_VERTICES, CUBE_FACES, temperature=True),
            "cube_le.ply": ply_binary(CUBE_VERTICES, CUBE_FACES, "<", temperature=False),
        },
        "mesh_stl": {
            "sphere_binary.stl": (data / "sphere.stl").read_bytes(),
            "sphere_ascii.stl": stl_ascii(*sphere).encode(),
            "cube_binary_solid_header.stl": stl_binary(CUBE_VERTICES, CUBE_FACES, b"solid but binary"),
            "cube_ascii.stl": stl_ascii(CUBE_VERTICES, CUBE_FACES).encode(),
        },
        "mesh_obj": {
            "eight.obj": obj_text(*eight, "plain").encode(),
            "sphere_full.obj": obj_text(*sphere, "full").encode(),
            "cube_quads_relative.obj": obj_text(CUBE_VERTICES, CUBE_FACES, "relative").encode(),
            "cube_two_objects.obj": (obj_text(CUBE_VERTICES, CUBE_FACES[:3], "plain") + "o other\n"
                                     + "".join("f " + " ".join(str(i + 1) for i in f) + "\n" for f in CUBE_FACES[3:])).encode(),
        },
        "scene": {
            "demo.toml": (ROOT / "examples" / "demo.toml").read_bytes(),
            "usd_block.toml": (data / "usd_block.toml").read_bytes(),
            "vdb_melt.toml": (data / "vdb_melt.toml").read_bytes(),
            "every_field.toml": EVERY_FIELD_SCENE.encode(),
        },
    }
    for target, files in seeds.items():
        folder = SEEDS / target
        if folder.exists():
            shutil.rmtree(folder)
        folder.mkdir(parents=True)
        for name, content in files.items():
            (folder / name).write_bytes(content)
        print(f"{folder.relative_to(ROOT)}: {len(files)} files, {sum(map(len, files.values()))} bytes")


if __name__ == "__main__":
    main()
