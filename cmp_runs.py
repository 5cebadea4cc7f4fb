"""Device helper (untracked): how far two CUDA runs of the same plants drift (loop vs batch outputs)."""
import glob, json, sys
import numpy as np
sys.path.insert(0, ".")
from growsplat.geometry import transform_error
root = sorted(glob.glob("/tmp/bb/throughput-*"))[0] + "/out"
a, b = sys.argv[1], sys.argv[2]
dp, dg, rot, tr = [], [], [], []
for m in sorted(glob.glob(f"{root}/{a}/*/*/metrics.json")):
    m2 = m.replace(f"/out/{a}/", f"/out/{b}/")
    x, y = json.load(open(m)), json.load(open(m2))
    dp.append(y["heldout"]["psnr_masked"] - x["heldout"]["psnr_masked"])
    dg.append(y["train"]["gaussians"] - x["train"]["gaussians"])
for t in sorted(glob.glob(f"{root}/{a}/*/transforms.json")):
    x, y = json.load(open(t)), json.load(open(t.replace(f"/out/{a}/", f"/out/{b}/")))
    for u, v in zip(x["days"], y["days"]):
        if u["T_W_k"] and v["T_W_k"]:
            r, s = transform_error(np.array(u["T_W_k"]), np.array(v["T_W_k"]))
            rot.append(r); tr.append(s * 1000)
print(f"{a} vs {b}: {len(dp)} days; held-out PSNR masked difference [dB] mean {np.mean(dp):+.3f}, "
      f"max |.| {np.max(np.abs(dp)):.3f}; Gaussians difference max |.| {np.max(np.abs(dg))}; "
      f"T_W_k difference: rotation max {np.max(rot):.3f} deg, median {np.median(rot):.3f}; "
      f"translation max {np.max(tr):.2f} mm, median {np.median(tr):.2f} mm")
