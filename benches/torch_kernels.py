"""Times the ops of benches/kernels.rs in PyTorch (CPU, float32, 2 threads), same shapes.

Usage (any venv with torch): RAYON_NUM_THREADS=2 python benches/torch_kernels.py
Prints one line per op: name, median ms over repeats.
"""

import math
import statistics
import time

import torch
import torch.nn.functional as F

torch.set_num_threads(2)
torch.manual_seed(0)


def bench(name, fn, min_time=1.0, warmup=5):
    for _ in range(warmup):
        fn()
    times = []
    start = time.perf_counter()
    while time.perf_counter() - start < min_time or len(times) < 10:
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    med = statistics.median(times)
    print(f"{name:32s} {med * 1e3:9.3f} ms  (n={len(times)})", flush=True)
    return med


def attention(qkv, heads):
    b, l, d3 = qkv.shape
    d = d3 // 3
    q, k, v = qkv.reshape(b, l, 3, heads, d // heads).permute(2, 0, 3, 1, 4)
    attn = (q * (1.0 / math.sqrt(d // heads))) @ k.transpose(-2, -1)
    return (attn.softmax(-1) @ v).transpose(1, 2).reshape(b, l, d)


def sdpa(qkv, heads):
    b, l, d3 = qkv.shape
    d = d3 // 3
    q, k, v = qkv.reshape(b, l, 3, heads, d // heads).permute(2, 0, 3, 1, 4)
    return F.scaled_dot_product_attention(q, k, v).transpose(1, 2).reshape(b, l, d)


def main():
    print(f"torch {torch.__version__}, threads {torch.get_num_threads()}, "
          f"{torch.backends.cpu.get_cpu_capability()}")
    with torch.inference_mode():
        x = torch.rand(257, 384) * 4 - 2
        w, b = torch.rand(384), torch.rand(384)
        bench("layer_norm_257x384", lambda: F.layer_norm(x, (384,), w, b, 1e-6))
        x = torch.rand(257, 1536) * 8 - 4
        bench("gelu_erf_257x1536", lambda: F.gelu(x))
        x = torch.rand(6, 257, 257) * 16 - 8
        bench("softmax_6x257x257", lambda: x.softmax(-1))
        qkv = torch.rand(1, 257, 3 * 384) * 4 - 2
        bench("attention_1x257x384_h6 (manual)", lambda: attention(qkv, 6))
        bench("attention_1x257x384_h6 (sdpa)", lambda: sdpa(qkv, 6))
        x = torch.rand(1, 384, 16, 16)
        cw, cb = torch.rand(384, 384, 3, 3) * 0.02, torch.rand(384) * 0.1
        bench("conv3x3_384_16x16", lambda: F.conv2d(x, cw, cb, padding=1))
        x = torch.rand(2048, 2051)
        lw, lb = torch.rand(512, 2051) * 0.02, torch.rand(512) * 0.1
        bench("linear_relu_2048x2051x512", lambda: F.relu(F.linear(x, lw, lb)))
        a, bm = torch.rand(1024, 1024), torch.rand(1024, 1024)
        med = bench("matmul_1024_f32", lambda: a @ bm)
        print(f"{'':32s} {2 * 1024**3 / med / 1e9:9.1f} GFLOP/s")


if __name__ == "__main__":
    main()
