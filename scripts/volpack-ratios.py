#!/usr/bin/env python3
"""Ratios shearwarp / VolPack from saved outputs of scripts/volpack-compare.sh.

usage: scripts/volpack-ratios.py RUN.txt [RUN.txt ...]

Per run and scale: frame-time ratios on two threads and one (shearwarp's median ms per frame
over VolPack's), preprocessing against VolPack's whole preprocessing (vpVolumeNormals +
vpClassifyVolume) and against vpClassifyVolume alone; then the median of each over the runs.
"""
import re
import statistics
import sys

rows = {}
for path in sys.argv[1:]:
    text = open(path).read()
    vp = [float(m) for m in re.findall(r"volpack classified:.*?ms_per_frame median ([\d.]+)", text)]
    vp_prep = [float(m) for m in re.findall(r"volpack classified:.*?prep_ms ([\d.]+)", text)]
    vp_all = [float(m) for m in re.findall(r"volpack prep:.*?total_ms ([\d.]+)", text)]
    for i, scale in enumerate(["x1", "x2", "x4"]):
        block = text.split(f"== shearwarp {scale}")[1].split("== shearwarp")[0]
        sw = {t: re.search(rf"threads {t}: ms_per_frame median ([\d.]+).*?preprocess_ms ([\d.]+)", block)
              for t in ("2", "1")}
        r = rows.setdefault(scale, {k: [] for k in ("vp_ms", "2t", "1t", "prep_all_2t", "prep_cls_2t")})
        r["vp_ms"].append(vp[i])
        r["2t"].append(float(sw["2"].group(1)) / vp[i])
        r["1t"].append(float(sw["1"].group(1)) / vp[i])
        r["prep_all_2t"].append(float(sw["2"].group(2)) / vp_all[i])
        r["prep_cls_2t"].append(float(sw["2"].group(2)) / vp_prep[i])
print("scale  VolPack ms (median)  2 threads  1 thread  prep/VolPack all  prep/vpClassifyVolume  (runs)")
for scale, r in rows.items():
    m = {k: statistics.median(v) for k, v in r.items()}
    runs = " ".join(f"{a:.2f}/{b:.2f}" for a, b in zip(r["2t"], r["1t"]))
    print(f"{scale}     {m['vp_ms']:8.2f}           {m['2t']:.2f}       {m['1t']:.2f}      "
          f"{m['prep_all_2t']:.2f}              {m['prep_cls_2t']:.2f}        ({runs})")
