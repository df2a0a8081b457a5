# Regenerates tests/data/preprocess_torch.json (torch F.interpolate values for tests/preprocess.rs).
# Run from the repository root: conformance/.venv/bin/python tests/data/gen_preprocess_torch.py
import sys, json, numpy as np, torch, torch.nn.functional as F
sys.path.insert(0, "conformance")  # run from the repository root
from unipose9d_ref.preprocess import crop_image
rng = np.random.default_rng(7)
out = {}
# plain resizes
cases = []
for (c,h,w,oh,ow) in [(1,3,5,2,4),(2,4,4,7,9),(1,6,5,6,3),(1,13,13,4,4)]:
    x = rng.integers(0,256,size=(c,h,w)).astype(np.float32)
    y = F.interpolate(torch.from_numpy(x)[None], size=(oh,ow), mode="bilinear", align_corners=False, antialias=False)[0].numpy()
    cases.append(dict(c=c,h=h,w=w,oh=oh,ow=ow,input=x.ravel().tolist(),output=y.ravel().astype(float).tolist()))
out["resize"] = cases
# crop: image 30x40, mask an irregular blob touching the left edge, so the square leaves the image
H,W = 30,40
img = rng.integers(0,256,size=(H,W,3)).astype(np.uint8)
mask = np.zeros((H,W),np.uint8)
mask[3:25, 0:9] = 255
mask[10:12, 9:13] = 255
mask[5,2] = 0
crops = []
for size in [16, 37]:
    crop, x0, y0, side, bbox, sq = crop_image(img, mask, size)
    crops.append(dict(size=size, x0=int(x0), y0=int(y0), side=int(side), crop=crop[0].numpy().ravel().astype(float).tolist()))
out["crop"] = dict(width=W, height=H, rgb=img.ravel().tolist(), mask=(mask.ravel()>0).astype(int).tolist(), cases=crops)
json.dump(out, open("tests/data/preprocess_torch.json","w"))
print(crops[0]["x0"], crops[0]["y0"], crops[0]["side"])
