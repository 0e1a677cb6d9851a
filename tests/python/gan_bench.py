"""PyTorch timing of the same model and step as lodestar's GAN benchmark.
Usage: gan_bench.py WIDTH STEP_REPS [INFER_REPS]; the inferences are timed first, then the
steps, as on the Candle side; prints `torch INFER_S STEP_S PEAK_RSS_MB` (medians; the peak
resident set of the whole process, the kernel's VmHWM)."""

import statistics
import sys
import time

import torch

sys.path.insert(0, __file__.rsplit("/", 1)[0])
from gan_reference import Discriminator, Generator, bce  # noqa: E402

torch.set_num_threads(int(__import__("os").environ.get("TORCH_THREADS", "2")))


def main(width, reps, infer_reps, batch=16):
    g, dm, dp = Generator(width), Discriminator("map", width), Discriminator("point", width)
    x = {k: torch.rand(batch, c, 64, 64) * 2 - 1 for k, c in [("map", 3), ("point", 3), ("noise", 1), ("roi", 3)]}
    og = torch.optim.Adam(g.parameters(), 1e-4, betas=(0.5, 0.99))
    om = torch.optim.Adam(dm.parameters(), 1e-5, betas=(0.5, 0.99))
    op = torch.optim.Adam(dp.parameters(), 1e-5, betas=(0.5, 0.99))
    infer, step = [], []
    g.eval()
    with torch.no_grad():  # one untimed inference first, as the Candle side does
        g(x["map"], x["point"], x["noise"])
    for _ in range(infer_reps):
        t = time.perf_counter()
        with torch.no_grad():
            g(x["map"], x["point"], x["noise"])
        infer.append(time.perf_counter() - t)
    g.train()
    for _ in range(reps):
        t = time.perf_counter()
        for _ in range(2):
            with torch.no_grad():
                fake = g(x["map"], x["point"], x["noise"])
            for d, opt, cond in ((dm, om, x["map"]), (dp, op, x["point"])):
                opt.zero_grad()
                loss = 0.5 * (bce(d(cond, x["roi"]), 1.0) + bce(d(cond, fake), 0.0))
                loss.backward()
                opt.step()
        og.zero_grad()
        fake = g(x["map"], x["point"], x["noise"])
        loss = 0.75 * bce(dm(x["map"], fake), 1.0) + 0.25 * bce(dp(x["point"], fake), 1.0)
        loss.backward()
        og.step()
        step.append(time.perf_counter() - t)
    # VmHWM, not getrusage: ru_maxrss carries the parent's peak across fork + exec.
    with open("/proc/self/status") as f:
        peak_mb = next(int(l.split()[1]) for l in f if l.startswith("VmHWM:")) / 1024
    print(f"torch {statistics.median(infer)} {statistics.median(step)} {peak_mb}")


if __name__ == "__main__":
    main(int(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3]) if len(sys.argv) > 3 else int(sys.argv[2]))
