"""Per-op torch f32 times of one DINOv2-S/14 block at 224 px (257 tokens), the same ops and
shapes as examples/vit_ops.rs (random weights: timing depends only on the shapes).

Usage (any venv with torch): python benches/torch_vit_ops.py THREADS [REPEATS]
"""
import sys, time, statistics, math
import torch, torch.nn.functional as F
t = int(sys.argv[1]); torch.set_num_threads(t); torch.manual_seed(0)
R = int(sys.argv[2]) if len(sys.argv) > 2 else 41
def med(f):
    for _ in range(5): f()
    ts = []
    for _ in range(R):
        t0 = time.perf_counter(); f(); ts.append(time.perf_counter() - t0)
    return statistics.median(ts) * 1e3
with torch.inference_mode():
    x = torch.randn(1, 257, 384)
    w, b = torch.rand(384), torch.rand(384)
    qw, qb = torch.randn(1152, 384) * .05, torch.randn(1152) * .1
    pw, pb = torch.randn(384, 384) * .05, torch.randn(384) * .1
    f1w, f1b = torch.randn(1536, 384) * .05, torch.randn(1536) * .1
    f2w, f2b = torch.randn(384, 1536) * .05, torch.randn(384) * .1
    h = F.layer_norm(x, (384,), w, b, 1e-6)
    qkv = F.linear(h, qw, qb)
    def attn(qkv):
        q, k, v = qkv.reshape(1, 257, 3, 6, 64).permute(2, 0, 3, 1, 4)
        a = (q * 0.125) @ k.transpose(-2, -1)
        return (a.softmax(-1) @ v).transpose(1, 2).reshape(1, 257, 384)
    a = attn(qkv)
    f = F.gelu(F.linear(h, f1w, f1b))
    r = {}
    r['layer_norm'] = med(lambda: F.layer_norm(x, (384,), w, b, 1e-6))
    r['qkv'] = med(lambda: F.linear(h, qw, qb))
    r['attention'] = med(lambda: attn(qkv))
    r['proj+res'] = med(lambda: x + F.linear(a, pw, pb))
    r['fc1'] = med(lambda: F.linear(h, f1w, f1b))
    r['fc1+gelu'] = med(lambda: F.gelu(F.linear(h, f1w, f1b)))
    r['fc2+res'] = med(lambda: x + F.linear(f, f2w, f2b))
    def block(x):
        h = F.layer_norm(x, (384,), w, b, 1e-6)
        x = x + F.linear(attn(F.linear(h, qw, qb)), pw, pb)
        h = F.layer_norm(x, (384,), w, b, 1e-6)
        return x + F.linear(F.gelu(F.linear(h, f1w, f1b)), f2w, f2b)
    r['block'] = med(lambda: block(x))
    img = torch.randn(1, 3, 224, 224); cw = torch.randn(384, 3, 14, 14) * .05
    r['patch_embed'] = med(lambda: F.conv2d(img, cw, b, stride=14))
    print('torch threads', t)
    for k_, v in r.items(): print(f"{k_:12} {v:8.3f} ms   x12 = {v*12:7.2f}")
