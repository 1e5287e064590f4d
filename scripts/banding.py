#!/usr/bin/env python3
"""Banding across image rows in a box of a PNG: the mean absolute second difference of the
luminance down each column (horizontal bands one or a few pixels apart make it large; a
smooth shading gradient leaves it near zero), the same along each row (vertical stripes),
and the mean luminance of the box.

usage: scripts/banding.py IMAGE.png X0 X1 Y0 Y1 [IMAGE.png ...]
  e.g. scripts/banding.py before.png 180 330 110 170 after.png
The standard library only (zlib): 8-bit grey, grey-alpha, RGB or RGBA PNGs, any filter.
"""
import struct
import sys
import zlib


def read_png(path):
    data = open(path, "rb").read()
    if data[:8] != b"\x89PNG\r\n\x1a\n":
        sys.exit(f"{path}: not a PNG")
    pos, idat, w, h, ctype = 8, b"", 0, 0, 0
    while pos < len(data):
        (n,) = struct.unpack(">I", data[pos:pos + 4])
        kind, body = data[pos + 4:pos + 8], data[pos + 8:pos + 8 + n]
        pos += 12 + n
        if kind == b"IHDR":
            w, h, depth, ctype = struct.unpack(">IIBB", body[:10])
            if depth != 8 or body[12] != 0:
                sys.exit(f"{path}: only 8-bit, non-interlaced PNGs")
        elif kind == b"IDAT":
            idat += body
    bpp = {0: 1, 2: 3, 4: 2, 6: 4}[ctype]
    raw, stride = zlib.decompress(idat), w * bpp
    rows, prev = [], bytearray(stride)
    for y in range(h):
        f, line = raw[y * (stride + 1)], bytearray(raw[y * (stride + 1) + 1:(y + 1) * (stride + 1)])
        for i in range(stride):
            a = line[i - bpp] if i >= bpp else 0
            b, c = prev[i], prev[i - bpp] if i >= bpp else 0
            if f == 1:
                line[i] = (line[i] + a) & 255
            elif f == 2:
                line[i] = (line[i] + b) & 255
            elif f == 3:
                line[i] = (line[i] + (a + b) // 2) & 255
            elif f == 4:
                p = a + b - c
                pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
                line[i] = (line[i] + (a if pa <= pb and pa <= pc else b if pb <= pc else c)) & 255
        rows.append(line)
        prev = line
    if bpp < 3:
        return w, h, [[r[x * bpp] for x in range(w)] for r in rows]
    return w, h, [[0.299 * r[x * bpp] + 0.587 * r[x * bpp + 1] + 0.114 * r[x * bpp + 2]
                   for x in range(w)] for r in rows]


def main():
    args = sys.argv[1:]
    if len(args) < 5:
        sys.exit(__doc__)
    x0, x1, y0, y1 = map(int, args[1:5])
    for path in [args[0]] + args[5:]:
        _, _, lum = read_png(path)
        d2 = [abs(lum[y - 1][x] - 2 * lum[y][x] + lum[y + 1][x])
              for y in range(y0 + 1, y1 - 1) for x in range(x0, x1)]
        d2x = [abs(lum[y][x - 1] - 2 * lum[y][x] + lum[y][x + 1])
               for y in range(y0, y1) for x in range(x0 + 1, x1 - 1)]
        mean = sum(lum[y][x] for y in range(y0, y1) for x in range(x0, x1)) / ((y1 - y0) * (x1 - x0))
        print(f"{path}: banding {sum(d2) / len(d2):.3f} grey levels, "
              f"across columns {sum(d2x) / len(d2x):.3f}, mean {mean:.1f}")


if __name__ == "__main__":
    main()
