"""Writes the small mesh and texture files the import tests load.

Run from this folder: python3 make_assets.py (needs Pillow). The files are
committed; this script documents how they were made."""
import random
import struct

from PIL import Image

random.seed(7)


def block_texture(w, h, cell):
    """Random grey-blue blocks of `cell` px: corners for KLT, small PNGs."""
    img = Image.new("RGB", (w, h))
    px = img.load()
    cols = {}
    for y in range(h):
        for x in range(w):
            k = (x // cell, y // cell)
            if k not in cols:
                v = random.randint(30, 230)
                cols[k] = (v, random.randint(30, 230), 255 - v)
            px[x, y] = cols[k]
    return img


def cube(s, offset=(0.0, 0.0, 0.0), uv=True):
    """A closed cube of side s: per-face vertices (UV seams), outward CCW."""
    h = s / 2.0
    ox, oy, oz = offset
    faces = [  # (normal axis, sign)
        (0, 1), (0, -1), (1, 1), (1, -1), (2, 1), (2, -1)]
    verts, uvs, tris = [], [], []
    for axis, sign in faces:
        a, b = [(1, 2), (2, 0), (0, 1)][axis]
        corners = [(-1, -1), (1, -1), (1, 1), (-1, 1)]
        base = len(verts)
        for (ca, cb) in corners:
            p = [0.0, 0.0, 0.0]
            p[axis] = sign * h
            p[a] = ca * h
            p[b] = cb * h * sign
            verts.append((p[0] + ox, p[1] + oy, p[2] + oz))
            uvs.append(((ca + 1) / 2, (cb + 1) / 2))
        tris += [(base, base + 1, base + 2), (base, base + 2, base + 3)]
    return verts, (uvs if uv else None), tris


def write_obj(path, parts, mtllib=None):
    """parts: [(material or None, verts, uvs or None, tris)]"""
    out = ["# graspbed import test asset"]
    if mtllib:
        out.append(f"mtllib {mtllib}")
    vbase, tbase = 1, 1
    for k, (mat, verts, uvs, tris) in enumerate(parts):
        out.append(f"o part{k}")
        for v in verts:
            out.append("v %.6f %.6f %.6f" % v)
        if uvs:
            for t in uvs:
                out.append("vt %.6f %.6f" % t)
        if mat:
            out.append(f"usemtl {mat}")
        for t in tris:
            if uvs:
                out.append("f " + " ".join(f"{i + vbase}/{i + tbase}" for i in t))
            else:
                out.append("f " + " ".join(f"{i + vbase}" for i in t))
        vbase += len(verts)
        if uvs:
            tbase += len(uvs)
    open(path, "w").write("\n".join(out) + "\n")


# Textures of every kind the importer must read.
block_texture(1200, 542, 12).save("npot_1200x542.png", optimize=True)
block_texture(96, 64, 2).convert("L").save("tex_gray.png")
rgba = block_texture(96, 64, 2).convert("RGBA")
rgba.putalpha(200)
rgba.save("tex_rgba.png")
block_texture(96, 64, 2).save("tex.jpg", quality=90)
# 16-bit RGB PNG: Pillow writes 16-bit only for single-channel "I;16", so
# the colour one is written by hand (filter byte 0 per row).
import zlib
w16, h16 = 64, 48
src = block_texture(w16, h16, 2).load()
rows = b""
for y in range(h16):
    rows += b"\x00" + b"".join(struct.pack(">HHH", *(c * 257 for c in src[x, y])) for x in range(w16))
def chunk(t, d):
    return struct.pack(">I", len(d)) + t + d + struct.pack(">I", zlib.crc32(t + d) & 0xFFFFFFFF)
png = b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w16, h16, 16, 2, 0, 0, 0))
png += chunk(b"IDAT", zlib.compress(rows, 9)) + chunk(b"IEND", b"")
open("tex_16bit.png", "wb").write(png)
open("not_an_image.png", "w").write("this is text, not a PNG\n")

# A 6 cm cube with UVs whose material names the non-power-of-two texture.
v, t, f = cube(0.06)
write_obj("cube_npot.obj", [("tex", v, t, f)], "cube_npot.mtl")
open("cube_npot.mtl", "w").write("newmtl tex\nKd 1 1 1\nmap_Kd npot_1200x542.png\n")
# The same cube without a material (textures come from the scene).
write_obj("cube_uv.obj", [(None, v, t, f)])
# Origin 25 cm from the geometry.
v, t, f = cube(0.05, offset=(0.25, 0.0, 0.0))
write_obj("far_origin.obj", [(None, v, t, f)])
# No UVs at all.
v, _, f = cube(0.05, uv=False)
write_obj("no_uv.obj", [(None, v, None, f)])
# 50 mm cube in millimetres.
v, t, f = cube(50.0)
write_obj("cube_mm.obj", [(None, v, t, f)])
# A y-up box: 4 x 12 x 4 cm, tall along y.
v, t, f = cube(1.0)
v = [(x * 0.04, y * 0.12, z * 0.04) for (x, y, z) in v]
write_obj("tall_y_up.obj", [(None, v, None, f)])
# Two materials: a red block and a blue block side by side.
va, ta, fa = cube(0.04, offset=(0.0, -0.02, 0.0))
vb, tb, fb = cube(0.04, offset=(0.0, 0.02, 0.0))
write_obj("two_materials.obj", [("red", va, ta, fa), ("blue", vb, tb, fb)], "two_materials.mtl")
open("two_materials.mtl", "w").write("newmtl red\nKd 0.8 0.05 0.05\n\nnewmtl blue\nKd 0.05 0.1 0.8\n")
# A material naming an absolute Windows path that does not exist here.
v, t, f = cube(0.05)
write_obj("missing_texture.obj", [("wood", v, t, f)], "missing_texture.mtl")
open("missing_texture.mtl", "w").write("newmtl wood\nKd 1 1 1\nmap_Kd C:\\Users\\someone\\textures\\wood_diffuse.png\n")
# An open box: the cube without its top face.
v, t, f = cube(0.05)
f = f[:8] + f[10:]
write_obj("open_box.obj", [(None, v, t, f)])
# A flat quad: encloses no volume.
write_obj("flat_quad.obj", [(None, [(-0.03, -0.03, 0), (0.03, -0.03, 0), (0.03, 0.03, 0), (-0.03, 0.03, 0)], None, [(0, 1, 2), (0, 2, 3)])])

# The 5 cm cube as binary STL and ASCII PLY (shared vertices).
v, _, f = cube(0.05, uv=False)
with open("cube.stl", "wb") as s:
    s.write(b"graspbed import test cube".ljust(80, b" "))
    s.write(struct.pack("<I", len(f)))
    for tri in f:
        s.write(struct.pack("<3f", 0, 0, 0))
        for i in tri:
            s.write(struct.pack("<3f", *v[i]))
        s.write(b"\x00\x00")
with open("cube.ply", "w") as p:
    p.write(f"ply\nformat ascii 1.0\nelement vertex {len(v)}\nproperty float x\nproperty float y\nproperty float z\n")
    p.write(f"element face {len(f)}\nproperty list uchar int vertex_indices\nend_header\n")
    for x in v:
        p.write("%.6f %.6f %.6f\n" % x)
    for tri in f:
        p.write("3 %d %d %d\n" % tri)
