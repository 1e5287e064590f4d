#!/usr/bin/env python3
"""Writes a VTK ImageData (.vti) file from a raw little-endian f32 volume, its samples stored
as Float64 or Int8, appended raw, zlib-compressed in blocks of 32 KiB (as VTK writes them):
a big file in the two stored types the renderer converts, to measure reading them.

usage: scripts/make-vti.py IN.raw X,Y,Z Float64|Int8 OUT.vti
  e.g. shearwarp phantom shepp-logan --size 384 --type f32 -o /tmp/s.raw
       scripts/make-vti.py /tmp/s.raw 384,384,384 Float64 /tmp/s64.vti
"""
import array
import struct
import sys
import zlib

src, dims, ty, out = sys.argv[1:5]
x, y, z = (int(d) for d in dims.split(","))
BLOCK = 32768
f = array.array("f")
with open(src, "rb") as fh:
    f.frombytes(fh.read())
if sys.byteorder != "little":
    f.byteswap()
assert len(f) == x * y * z, f"{src} holds {len(f)} samples, {dims} needs {x * y * z}"
lo, hi = min(f), max(f)
if ty == "Float64":
    data = array.array("d", f).tobytes()
elif ty == "Int8":
    scale = 254.0 / (hi - lo) if hi > lo else 0.0
    data = array.array("b", (int(round((v - lo) * scale)) - 127 for v in f)).tobytes()
else:
    sys.exit(f"type {ty}: Float64 or Int8")
if sys.byteorder != "little" and ty == "Float64":
    sys.exit("write on a little-endian machine")
blocks = [zlib.compress(data[i : i + BLOCK], 6) for i in range(0, len(data), BLOCK)]
last = len(data) - (len(blocks) - 1) * BLOCK
header = struct.pack(f"<{3 + len(blocks)}Q", len(blocks), BLOCK, last, *(len(b) for b in blocks))
xml = (
    '<?xml version="1.0"?>\n<VTKFile type="ImageData" version="1.0" byte_order="LittleEndian"'
    ' header_type="UInt64" compressor="vtkZLibDataCompressor">\n'
    f'<ImageData WholeExtent="0 {x - 1} 0 {y - 1} 0 {z - 1}" Origin="0 0 0" Spacing="1 1 1">\n'
    f'<Piece Extent="0 {x - 1} 0 {y - 1} 0 {z - 1}">\n<PointData Scalars="s">\n'
    f'<DataArray type="{ty}" Name="s" format="appended" offset="0"/>\n'
    "</PointData>\n</Piece>\n</ImageData>\n"
    '<AppendedData encoding="raw">\n _'
)
tmp = out + ".part"
with open(tmp, "wb") as fh:
    fh.write(xml.encode())
    fh.write(header)
    for b in blocks:
        fh.write(b)
    fh.write(b"\n</AppendedData>\n</VTKFile>\n")
import os

os.replace(tmp, out)
print(f"{out}: {ty}, {len(data)} bytes in {len(blocks)} blocks, {os.path.getsize(out)} on disk")
