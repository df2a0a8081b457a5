"""Times the Linear shapes of examples/bf16_gemm.rs in PyTorch on the CPU: f32 and bf16 autocast
(`torch.autocast("cpu", dtype=torch.bfloat16)`, what a torch user on this CPU would pick; oneDNN
runs it on AMX / AVX512-BF16 where present; the weight is cast at every call, as autocast does
for tensors outside its cache), and plain bf16 with the weight cast once (`bf16 w`, the
kernel-only peer). 2 threads, median ms of 25 runs.

Usage (any venv with torch): python benches/torch_bf16_kernels.py
"""

import statistics
import time

import torch
import torch.nn.functional as F

torch.set_num_threads(2)

SHAPES = [
    ("vit.qkv", 257, 1152, 384),
    ("vit.proj", 257, 384, 384),
    ("vit.fc1", 257, 1536, 384),
    ("vit.fc2", 257, 384, 1536),
    ("vit.patch_embed", 256, 384, 588),
    ("pointnet.radius_fc2 (chunk)", 4096, 128, 128),
    ("pointnet.fuse0", 1024, 256, 384),
    ("pair.split_point", 1024, 2048, 1024),
    ("pair.layer", 2048, 512, 512),
    ("nocs.layer", 2048, 512, 512),
    ("box.layer0", 2048, 256, 512),
]


def med(fn, reps=25, warmup=5):
    for _ in range(warmup):
        fn()
    ts = []
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts)


def main():
    print(f"torch {torch.__version__}, threads {torch.get_num_threads()}, "
          f"{torch.backends.cpu.get_cpu_capability()}")
    print(f"{'shape':28} {'m':>6} {'n':>6} {'k':>6} {'f32 ms':>10} {'bf16ac ms':>10}"
          f" {'bf16 w ms':>10}")
    with torch.inference_mode():
        for name, m, n, k in SHAPES:
            x = torch.rand(m, k) * 2 - 1
            w = torch.rand(n, k) * 2 - 1
            t32 = med(lambda: F.linear(x, w))

            def ac():
                with torch.autocast("cpu", dtype=torch.bfloat16):
                    return F.linear(x, w)

            t16 = med(ac)
            wb = w.bfloat16()
            tpre = med(lambda: F.linear(x.bfloat16(), wb).float())
            print(f"{name:28} {m:>6} {n:>6} {k:>6} {t32 * 1e3:>10.3f} {t16 * 1e3:>10.3f}"
                  f" {tpre * 1e3:>10.3f}")


if __name__ == "__main__":
    main()
