#!/usr/bin/env python3
"""Writes the seed inputs of the stage-reader fuzz targets (small valid files plus hand-made edge
cases), one directory per target under OUT (default: fuzz/seeds, not committed; the committed
corpora in fuzz/corpus/ are these seeds merged with what the fuzz runs found, see
bench/RESULTS.md). Pure Python (struct, zlib); HDF5 seeds need h5import (hdf5-tools)."""
import os
import shutil
import struct
import subprocess
import sys
import tempfile
import zlib

OUT = sys.argv[1] if len(sys.argv) > 1 else os.path.join(os.path.dirname(__file__), "seeds")


def put(target, name, data):
    d = os.path.join(OUT, target)
    os.makedirs(d, exist_ok=True)
    with open(os.path.join(d, name), "wb") as f:
        f.write(data.encode() if isinstance(data, str) else data)


# ---- images ---------------------------------------------------------------------------------
def png(w, h, depth=8, colour=0, pixels=None):
    """Greyscale (colour 0) or RGB (colour 2) PNG, 8 or 16 bits."""
    ch = 3 if colour == 2 else 1
    bpp = ch * depth // 8
    rows = b""
    for y in range(h):
        row = bytes((x * 37 + y * 11 + k) & 0xFF for x in range(w * bpp) for k in [0])
        rows += b"\x00" + (pixels[y] if pixels else row)
    def chunk(t, d):
        return struct.pack(">I", len(d)) + t + d + struct.pack(">I", zlib.crc32(t + d) & 0xFFFFFFFF)
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, depth, colour, 0, 0, 0))
            + chunk(b"IDAT", zlib.compress(rows)) + chunk(b"IEND", b""))


def tiff(pages, big_endian=False):
    """Uncompressed greyscale TIFF; pages = [(w, h, bits, sampleformat, spp)]."""
    e = ">" if big_endian else "<"
    out = bytearray((b"MM" if big_endian else b"II") + struct.pack(e + "HI", 42, 0))
    prev_next = 4
    for (w, h, bits, fmt, spp) in pages:
        data = bytes((i * 7) & 0xFF for i in range(w * h * spp * bits // 8))
        data_off = len(out)
        out += data
        if len(out) % 2:
            out += b"\x00"
        tags = [(256, 4, 1, w), (257, 4, 1, h), (258, 3, 1, bits), (259, 3, 1, 1),
                (262, 3, 1, 1 if spp == 1 else 2), (273, 4, 1, data_off), (277, 3, 1, spp),
                (278, 4, 1, h), (279, 4, 1, len(data)), (284, 3, 1, 1), (339, 3, 1, fmt)]
        ifd = len(out)
        struct.pack_into(e + "I", out, prev_next, ifd)
        out += struct.pack(e + "H", len(tags))
        for tag, typ, count, value in tags:
            if typ == 3:
                out += struct.pack(e + "HHIHH", tag, typ, count, value, 0)
            else:
                out += struct.pack(e + "HHII", tag, typ, count, value)
        prev_next = len(out)
        out += struct.pack(e + "I", 0)
    return bytes(out)


def imaging_header(mode, dtype=0, endian=0, shape=(0, 0, 0), roi=None):
    flags = 1 if roi else 0
    r = roi or (0, 0, 0, 0, 0, 0)
    return struct.pack("<BBBB3Q6Q", mode, dtype, endian, flags, *shape, *r)


def imaging():
    t = "imaging_reader"
    put(t, "tif8", imaging_header(0) + tiff([(8, 6, 8, 1, 1)]))
    put(t, "tif16_be", imaging_header(0) + tiff([(5, 4, 16, 1, 1)], big_endian=True))
    put(t, "tif_float", imaging_header(0) + tiff([(4, 4, 32, 3, 1)]))
    put(t, "tif_multipage", imaging_header(0) + tiff([(6, 5, 8, 1, 1)] * 3))
    put(t, "tif_pages_differ", imaging_header(0) + tiff([(6, 5, 8, 1, 1), (5, 5, 8, 1, 1)]))
    put(t, "tif_rgb", imaging_header(0) + tiff([(4, 3, 8, 1, 3)]))
    put(t, "tif_roi", imaging_header(0, roi=(1, 1, 1, 3, 2, 2)) + tiff([(6, 5, 8, 1, 1)] * 3))
    put(t, "png8", imaging_header(1) + png(7, 5))
    put(t, "png16", imaging_header(1) + png(4, 4, depth=16))
    put(t, "png_rgb", imaging_header(1) + png(3, 3, colour=2))
    put(t, "png_roi", imaging_header(1, roi=(2, 1, 0, 3, 3, 1)) + png(7, 5))
    put(t, "png_roi_outside", imaging_header(1, roi=(6, 0, 0, 3, 1, 1)) + png(7, 5))
    put(t, "raw_u8", imaging_header(2, 0, 0, (2, 3, 4)) + bytes(range(24)))
    put(t, "raw_u16_be", imaging_header(2, 1, 1, (1, 2, 3)) + bytes(range(12)))
    put(t, "raw_f32", imaging_header(2, 2, 0, (1, 1, 2)) + struct.pack("<2f", 1.5, -2.0))
    put(t, "raw_size_mismatch", imaging_header(2, 0, 0, (2, 2, 2)) + bytes(7))
    put(t, "raw_roi", imaging_header(2, 0, 0, (2, 3, 4), roi=(1, 1, 1, 2, 2, 1)) + bytes(24))
    # Hand-made edges: a ROI whose offset + extent wraps around 2^64, and a shape whose byte
    # count wraps around 2^64 to the file size (16 = 2^64 + 16 mod 2^64).
    put(t, "png_roi_wraps", imaging_header(1, roi=(2**64 - 1, 0, 0, 2, 1, 1)) + png(7, 5))
    put(t, "raw_roi_wraps", imaging_header(2, 0, 0, (1, 1, 4), roi=(2**64 - 2, 0, 0, 4, 1, 1)) + bytes(4))
    put(t, "raw_shape_wraps", imaging_header(2, 0, 0, (1099510579201, 1048577, 16)) + bytes(16))
    put(t, "raw_shape_wraps_empty", imaging_header(2, 0, 0, (2**32, 2**32, 1)))
    a, b = png(5, 4), png(5, 4)
    put(t, "dir_two_png", imaging_header(3, 0, 0, (len(a), 0, 0)) + a + b)
    c = png(4, 4)
    put(t, "dir_png_sizes_differ", imaging_header(3, 0, 0, (len(a), 0, 0)) + a + c)
    d, e = tiff([(4, 3, 8, 1, 1)]), tiff([(4, 3, 16, 1, 1)])
    put(t, "dir_tif_depths_differ", imaging_header(3, 1, 0, (len(d), 0, 0)) + d + e)
    put(t, "dir_empty_slice", imaging_header(3, 0, 0, (len(a), 0, 0)) + a)
    h5 = hdf5_volume()
    if h5:
        put(t, "h5_u8", imaging_header(4) + h5)
        put(t, "h5_roi", imaging_header(4, roi=(0, 1, 0, 2, 1, 1)) + h5)
    put(t, "garbage_tif", imaging_header(0) + b"II*\x00\xff\xff\xff\xff")
    put(t, "garbage_png", imaging_header(1) + b"\x89PNG\r\n\x1a\n\x00\x00")


def hdf5_volume():
    if not shutil.which("h5import"):
        return None
    with tempfile.TemporaryDirectory() as d:
        with open(os.path.join(d, "v.txt"), "w") as f:
            f.write(" ".join(str(i) for i in range(2 * 2 * 3)))
        with open(os.path.join(d, "v.cfg"), "w") as f:
            f.write("PATH volume\nINPUT-CLASS TEXTIN\nRANK 3\nDIMENSION-SIZES 2 2 3\n"
                    "OUTPUT-CLASS IN\nOUTPUT-SIZE 8\nOUTPUT-ARCHITECTURE STD\n"
                    "OUTPUT-BYTE-ORDER LE\n")
        subprocess.run(["h5import", os.path.join(d, "v.txt"), "-c", os.path.join(d, "v.cfg"),
                        "-o", os.path.join(d, "v.h5")], check=True, capture_output=True)
        with open(os.path.join(d, "v.h5"), "rb") as f:
            return f.read()


# ---- meshes ---------------------------------------------------------------------------------
TET_V = [(0, 0, 0), (1, 0, 0), (0, 1, 0), (0, 0, 1)]
TET_F = [(0, 2, 1), (0, 1, 3), (0, 3, 2), (1, 2, 3)]


def stl_ascii():
    s = "solid tet\n"
    for f in TET_F:
        s += " facet normal 0 0 0\n  outer loop\n"
        for i in f:
            s += "   vertex %g %g %g\n" % TET_V[i]
        s += "  endloop\n endfacet\n"
    return s + "endsolid tet\n"


def stl_binary(faces=TET_F, verts=TET_V, count=None):
    b = b"binary tet".ljust(80, b" ") + struct.pack("<I", len(faces) if count is None else count)
    for f in faces:
        b += struct.pack("<3f", 0, 0, 0)
        for i in f:
            b += struct.pack("<3f", *verts[i])
        b += b"\x00\x00"
    return b


def obj():
    s = "# tetrahedron\no tet\n" + "".join("v %g %g %g\n" % v for v in TET_V)
    s += "vn 0 0 1\nvt 0 0\n"
    return s + "".join("f %d/1/1 %d/1/1 %d/1/1\n" % tuple(i + 1 for i in f) for f in TET_F)


def ply_ascii(extra=""):
    s = ("ply\nformat ascii 1.0\ncomment tet\nelement vertex 4\nproperty float x\n"
         "property float y\nproperty float z\n" + extra + "element face 4\n"
         "property list uchar int vertex_indices\nend_header\n")
    s += "".join(("%g %g %g" % v) + (" 0" if extra else "") + "\n" for v in TET_V)
    return s + "".join("3 %d %d %d\n" % f for f in TET_F)


def ply_binary(vtype="float", ctype="uchar", itype="int", order="<"):
    codes = {"float": "f", "double": "d", "uchar": "B", "int": "i", "uint": "I", "short": "h",
             "ushort": "H", "char": "b"}
    fmt = "binary_little_endian" if order == "<" else "binary_big_endian"
    s = ("ply\nformat %s 1.0\nelement vertex 4\nproperty %s x\n"
         "property %s y\nproperty %s z\nelement face 4\nproperty list %s %s vertex_indices\n"
         "end_header\n" % (fmt, vtype, vtype, vtype, ctype, itype)).encode()
    for v in TET_V:
        s += struct.pack(order + "3" + codes[vtype], *v)
    for f in TET_F:
        s += struct.pack(order + codes[ctype], 3) + struct.pack(order + "3" + codes[itype], *f)
    return s


def meshes():
    for t in ("mesh",):
        stl, objb, ply = b"\x00", b"\x01", b"\x02"
        put(t, "stl_ascii", stl + stl_ascii().encode())
        put(t, "stl_binary", stl + stl_binary())
        put(t, "stl_binary_solid_header", stl + b"solid" + stl_binary()[5:])
        put(t, "stl_binary_count_too_big", stl + stl_binary(count=2**32 - 1))
        put(t, "stl_binary_nan", stl + stl_binary(verts=[(float("nan"), 0, 0)] + TET_V[1:]))
        put(t, "stl_ascii_no_end", stl + stl_ascii().encode()[:-14])
        put(t, "stl_ascii_two_vertices", stl + b"solid x\nouter loop\nvertex 0 0 0\nvertex 1 0 0\nendloop\nendsolid\n")
        put(t, "obj", objb + obj().encode())
        put(t, "obj_quad_negative", objb + b"v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf -4 -3 -2 -1\n")
        put(t, "obj_bad_index", objb + b"v 0 0 0\nv 1 0 0\nv 1 1 0\nf 1 2 4\n")
        put(t, "obj_index_zero", objb + b"v 0 0 0\nv 1 0 0\nv 1 1 0\nf 0 1 2\n")
        put(t, "obj_huge_index", objb + b"v 0 0 0\nf 1 1 99999999999999999999\n")
        put(t, "ply_ascii", ply + ply_ascii().encode())
        put(t, "ply_ascii_extra_property", ply + ply_ascii("property uchar red\n").encode())
        put(t, "ply_ascii_huge_list", ply + ply_ascii().replace("3 1 2 3\n", "1000000000000 1 2 3\n").encode())
        put(t, "ply_ascii_huge_count", ply + ply_ascii().replace("element vertex 4", "element vertex 18446744073709551615").encode())
        put(t, "ply_binary_float", ply + ply_binary())
        put(t, "ply_binary_double_ushort", ply + ply_binary("double", "uchar", "ushort"))
        put(t, "ply_binary_uint", ply + ply_binary("float", "int", "uint"))
        put(t, "ply_binary_huge_count",
            ply + ply_binary().replace(b"element vertex 4", b"element vertex 4611686018427387905"))
        put(t, "ply_no_header_end", ply + b"ply\nformat ascii 1.0\nelement vertex 1\n")
        put(t, "ply_binary_big_endian", ply + ply_binary(order=">"))
        put(t, "ply_binary_empty_elements",
            ply + ply_binary().replace(b"end_header", b"element junk 200000000\nend_header"))


# ---- TOML -----------------------------------------------------------------------------------
CRUSH = """# every key of the crush scene
[contact]
model = "hertz_mindlin"
modulus = 7e10
stiffness_ratio = 1.5
poisson = 0.2
friction = 0.4
restitution = 0.6
[ball]
density = 2650.0
[bond]
modulus = 5e9
stiffness_ratio = 2.0
radius_multiplier = 0.8
unbreakable = false
tensile_strength = { distribution = "weibull", mean = 2e7, modulus = 5.0 }
[bond.shear_strength]
distribution = "normal"
mean = 3e7
sd = 3e6
[time]
step = 0.0
safety_factor = 0.25
local_damping = 0.7
density_scale = 10.0
skin = 0.1
check_interval = 1000
blowup_factor = 100.0
hertz_reference_overlap = 0.01
[gravity]
acceleration = [0.0, 0.0, -9.81]
[crush]
axis = "a"
platen_speed = 0.05
platen_friction = -1.0
clearance = 0.01
drop_fraction = 0.5
post_failure_strain = 0.05
max_strain = 0.5
max_steps = 100000
max_inertial_number = 1e-3
[output]
series_interval = 100
snapshot_interval = 0
vtk = false
plots = false
"""

OEDO = """[contact]
model = "linear"
modulus = 1e8
friction = 0.5
restitution = 1.0
[ball]
density = 2650.0
[bond]
modulus = 1e8
tensile_strength = { distribution = "weibull", mean = 2e7, modulus = 5.0 }
shear_strength = { distribution = "constant", mean = 2e7 }
[time]
step = 0.0
safety_factor = 0.25
allow_supercritical = false
local_damping = 0.7
density_scale = 1e4
check_interval = 1000
[sample]
pick = "list"
grains = [1, 2, 3]
count = 0
controls = false
rotate = true
target_d50 = 0.0
target_cu = 0.0
cylinder_diameter = 0.0
diameter_ratio = 5.0
initial_fraction = 0.2
max_attempts = 2000
growth = 0.1
clearance = 0.01
[deposition]
gravity = 2.5e5
friction = 0.1
equilibrium_ratio = 1e-3
kinetic_ratio = 1e-4
max_steps = 2000000
check_every = 500
[compression]
control = "servo"
target_stress = 20e6
strain_rate = 0.0
inertial_number = 1e-3
unload_to = 2e6
stress_levels = [1e6, 5e6, 20e6]
servo_tolerance = 0.01
wall_friction = 0.0
gravity = 9.81
approach_factor = 3.0
approach_fraction = 1e-3
max_strain = 0.95
[output]
strain_step = 0.005
grading_at = [1e6, 5e6, 20e6]
void_ratio_solid = "balls"
hardin_cutoff = 0.0
fractal_dimension = 2.6
plots = false
vtk = false
"""

PIPE = """[pipeline]
state = "out/.ct2dem"
report = "out/report.md"
[jobs.phantom]
stage = "phantom"
output = "out/phantom"
options = { size = 64, grains = 10, seed = 1 }
[jobs.imaging]
stage = "imaging"
input = "phantom"
output = "out/labels.h5"
options = { voxel-size = 1e-5, min-voxels = 50, fill = true, roi = [0, 0, 0, 32, 32, 32] }
[jobs.evaluate]
stage = "imaging"
inputs = ["imaging", "phantom:truth.h5", "./local.h5"]
output = "out/eval.h5"
[jobs.shape]
stage = "shape"
input = "imaging"
output = "out/shapes.h5"
shards = 4
grains = [1, 2, 3, 7]
options = { degree = 8 }
[jobs.packing]
stage = "packing"
input = "shape"
output = "out/agglomerates.h5"
[jobs.crush]
stage = "dem"
command = "crush"
input = "packing"
files = { scene = "crush_scene.toml" }
grains = "1-5,9"
output = "out/crush.h5"
[jobs.oedometer]
stage = "dem"
command = "oedometer"
input = "packing"
output = "out/oedometer.h5"
"""


def toml():
    put("dem_scene", "full", CRUSH)
    put("dem_scene", "empty", "")
    put("dem_scene", "linear_constant", '[contact]\nmodel = "linear"\n[bond]\nunbreakable = true\n'
        '[bond.tensile_strength]\ndistribution = "constant"\nmean = 1e7\n')
    put("dem_scene", "unknown_key", "[contact]\nmodell = \"linear\"\n")
    put("dem_scene", "wrong_type", "[time]\ncheck_interval = 1.5\n")
    put("dem_scene", "negative", "[time]\ncheck_interval = -1\nskin = -1.0\n")
    put("dem_scene", "huge_int", "[time]\ncheck_interval = 9223372036854775807\n")
    put("dem_scene", "nan_inf", "[contact]\nmodulus = nan\nfriction = inf\n")
    put("dem_scene", "bad_syntax", "[contact\nmodel = \n")
    put("dem_scene", "vector_short", "[gravity]\nacceleration = [1, 2]\n")
    put("oedometer_scene", "full", OEDO)
    put("oedometer_scene", "empty", "")
    put("oedometer_scene", "random_pick", '[sample]\npick = "random"\ncount = 5\n[compression]\ncontrol = "strain"\n')
    put("oedometer_scene", "huge_ints", "[sample]\ncount = 9223372036854775807\nmax_attempts = -9223372036854775808\n"
        "grains = [4294967296, 1]\n[time]\ncheck_interval = 4294967297\n")
    put("oedometer_scene", "servo_unsorted", '[compression]\ncontrol = "servo"\nstress_levels = [5e6, 1e6, nan]\n')
    put("oedometer_scene", "wrong_types", "[sample]\ngrains = [1.5]\n[output]\ngrading_at = \"x\"\n")
    put("oedometer_scene", "bad_syntax", "[[sample]]\n= 3\n")
    put("pipeline_config", "full", PIPE)
    put("pipeline_config", "empty", "")
    put("pipeline_config", "cycle", '[jobs.a]\nstage = "shape"\ninput = "b"\noutput = "a.h5"\n'
        '[jobs.b]\nstage = "packing"\ninput = "a"\noutput = "b.h5"\n')
    put("pipeline_config", "duplicate_output", '[jobs.a]\nstage = "shape"\ninput = "x.h5"\noutput = "o.h5"\n'
        '[jobs.b]\nstage = "packing"\ninput = "a"\noutput = "o.h5"\n')
    put("pipeline_config", "grain_range_top", '[jobs.a]\nstage = "shape"\ninput = "x.h5"\noutput = "o.h5"\n'
        'grains = "4294967290-4294967295"\n')
    put("pipeline_config", "grain_range_wide", '[jobs.a]\nstage = "shape"\ninput = "x.h5"\noutput = "o.h5"\n'
        'grains = "0-10000000"\n')
    put("pipeline_config", "grain_negative", '[jobs.a]\nstage = "shape"\ninput = "x.h5"\noutput = "o.h5"\n'
        'grains = [-1]\nshards = 0\n')
    put("pipeline_config", "unknown_stage", '[jobs.a]\nstage = "meshing"\noutput = "o.h5"\n')
    put("pipeline_config", "dem_no_command", '[jobs.a]\nstage = "dem"\ninput = "x.h5"\noutput = "o.h5"\n')
    put("pipeline_config", "nested_options", '[jobs.a]\nstage = "shape"\ninput = "x.h5"\noutput = "o.h5"\n'
        'options = { a = { b = 1 }, c = [[1, 2], "x"], d = 1979-05-27T07:32:00Z, e = nan }\n')
    put("pipeline_config", "subpath_escape", '[jobs.p]\nstage = "phantom"\noutput = "p"\n'
        '[jobs.a]\nstage = "imaging"\ninput = "p:../../../etc/passwd"\noutput = "o.h5"\n')


if __name__ == "__main__":
    imaging()
    meshes()
    toml()
    for t in sorted(os.listdir(OUT)):
        print(t, len(os.listdir(os.path.join(OUT, t))))
