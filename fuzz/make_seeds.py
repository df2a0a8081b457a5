"""Writes the small seed inputs under fuzz/seeds/<target>/ (run from fuzz/ with numpy + Pillow)."""
import json, os, struct
import numpy as np
from PIL import Image

def out(target, name, data):
    os.makedirs(f"seeds/{target}", exist_ok=True)
    with open(f"seeds/{target}/{name}", "wb") as f:
        f.write(data)

def png(arr, mode=None):
    import io
    b = io.BytesIO()
    Image.fromarray(arr, mode) if mode else Image.fromarray(arr)
    (Image.fromarray(arr, mode) if mode else Image.fromarray(arr)).save(b, format="PNG")
    return b.getvalue()

def jpg(arr):
    import io
    b = io.BytesIO(); Image.fromarray(arr).save(b, format="JPEG", quality=80); return b.getvalue()

rng = np.random.default_rng(0)
d16 = (rng.integers(0, 3000, size=(6, 8))).astype(np.uint16); d16[0, 0] = 0; d16[1, 1] = 65535
out("depth_png", "d16.png", png(d16))
out("depth_png", "rgb_enc.png", png(rng.integers(0, 255, size=(4, 5, 3)).astype(np.uint8)))
out("depth_png", "d8.png", png(np.full((3, 3), 7, np.uint8)))
def npy(arr):
    import io
    b = io.BytesIO(); np.save(b, arr); return b.getvalue()
out("depth_npy", "f4.npy", npy(rng.random((4, 5)).astype("<f4")))
out("depth_npy", "u2.npy", npy(rng.integers(0, 9, size=(3, 2)).astype("<u2")))
out("depth_npy", "f8_fortran.npy", npy(np.asfortranarray(rng.random((3, 4)))))
m = np.zeros((8, 8), np.uint8); m[2:6, 1:5] = 255
out("mask", "bin.png", png(m))
ids = np.full((8, 8), 255, np.uint8); ids[:, :3] = 1; ids[:, 3:5] = 2
out("mask", "ids.png", png(ids))
out("mask", "rgba.png", png(rng.integers(0, 255, size=(4, 4, 4)).astype(np.uint8)))
out("mask", "ids16.png", png(rng.integers(0, 600, size=(5, 5)).astype(np.uint16)))
img = rng.integers(0, 255, size=(8, 10, 3)).astype(np.uint8)
out("rgb", "rgb.png", png(img)); out("rgb", "rgb.jpg", jpg(img))
out("rgb", "grey.png", png(img[:, :, 0]))
for i, j in enumerate([
    {"fx": 500, "fy": 501, "cx": 320, "cy": 240},
    {"K": [500, 0, 320, 0, 501, 240, 0, 0, 1]},
    {"cam_K": [[500, 0, 320], [0, 501, 240], [0, 0, 1]]},
    {"0": {"cam_K": [500, 0, 320, 0, 501, 240, 0, 0, 1], "depth_scale": 0.1}, "3": {"cam_K": [1, 0, 0, 0, 1, 0, 0, 0, 1]}},
    [[1, 0, 2], [0, 1, 2], [0, 0, 1]],
    {"intrinsics": {"fx": 1, "fy": 1, "cx": 0, "cy": 0}},
]):
    out("intrinsics_json", f"k{i}.json", json.dumps(j).encode())
out("detections", "dets.jsonl", b'{"scene_id": 1, "im_id": 0, "obj_id": 5, "score": 0.9, "mask": "m.png"}\n'
    b'{"scene_id": 2, "im_id": 4, "segmentation": {"size": [8, 8], "counts": [3, 10, 51]}}\n'
    b'{"scene_id": 2, "im_id": 4, "bbox": [1, 1, 2, 1.5]}\n')
out("detections", "dets.json", b'[{"scene_id": 1, "im_id": 2, "segmentation": {"size": [8, 8], "counts": "52203"}}]')
out("detections", "rle.txt", b"583N")
def st(meta, tensors):
    header = {"__metadata__": meta}
    off = 0; blobs = []
    for name, arr in tensors.items():
        b = arr.tobytes(); header[name] = {"dtype": "F32", "shape": list(arr.shape), "data_offsets": [off, off + len(b)]}
        off += len(b); blobs.append(b)
    h = json.dumps(header).encode(); h += b" " * ((8 - len(h) % 8) % 8)
    return struct.pack("<Q", len(h)) + h + b"".join(blobs)
out("safetensors_header", "a.safetensors", st({"unipose9d.config": "{}"}, {"w": np.ones((2, 3), np.float32)}))
out("safetensors_header", "b.safetensors", st({"format": "pt"}, {"a": np.zeros((1,), np.float32), "b": np.ones((2, 2), np.float32)}))
