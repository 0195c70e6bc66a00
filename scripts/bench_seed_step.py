#!/usr/bin/env python3
"""Time the seed's kind of training step on this CPU: a NeRF MLP, forward and backward.

    python scripts/bench_seed_step.py            # about 2 min here
    python scripts/bench_seed_step.py --json

A re-implementation from the seed's appendix (A.3), not the authors' code: an
8-layer, 256-wide ReLU MLP with a skip at layer 4 and NeRF's positional encoding
(10 frequencies, 63 inputs), a density head only (no colour, no view
direction); a coarse and a fine MLP sampled 64 and 128 times per ray; one step
marches a batch of 4096 camera rays and a 64 x 64 light map (4096 light rays)
through both. Rays are random and the fine samples are stratified rather than
importance-sampled (the sampling pattern does not change the MLP's cost). Uses
``torch`` on the CPU with 2 threads; measures MLP samples per second forward +
backward, and from it the time of one step and of a fit of 100 views of 64 x 64
for 300 epochs, the seed's setting.
"""

from __future__ import annotations

import argparse
import json
import sys
import time


def build_mlp(torch, width: int = 256, depth: int = 8, inputs: int = 63):
    nn = torch.nn

    class NerfDensity(nn.Module):
        """NeRF's MLP with a skip connection at layer 4 and a single density output."""

        def __init__(self):
            super().__init__()
            self.layers = nn.ModuleList()
            for i in range(depth):
                n_in = inputs if i == 0 else width + (inputs if i == 4 else 0)
                self.layers.append(nn.Linear(n_in, width))
            self.sigma = nn.Linear(width, 1)

        def forward(self, x):
            h = x
            for i, layer in enumerate(self.layers):
                if i == 4:
                    h = torch.cat([h, x], dim=-1)
                h = torch.relu(layer(h))
            return self.sigma(h)

    return NerfDensity()


def encode(torch, p, freqs: int = 10):
    """NeRF positional encoding, (n, 3) -> (n, 3 + 6 * freqs)."""
    out = [p]
    for k in range(freqs):
        out += [torch.sin(2.0**k * p), torch.cos(2.0**k * p)]
    return torch.cat(out, dim=-1)


def render_depth(torch, mlp, origins, dirs, n: int, chunk: int):
    """Expected depth of rays with ``n`` samples each (volume rendering), shape (rays,)."""
    t = torch.linspace(1.0, 6.0, n).expand(origins.shape[0], n)
    t = t + torch.rand_like(t) * (5.0 / n)
    pts = (origins[:, None] + dirs[:, None] * t[..., None]).reshape(-1, 3)
    sigma = torch.cat([mlp(encode(torch, pts[i:i + chunk])) for i in range(0, len(pts), chunk)])
    sigma = torch.relu(sigma.reshape(-1, n))
    alpha = 1 - torch.exp(-sigma * (5.0 / n))
    trans = torch.cumprod(torch.cat([torch.ones_like(alpha[:, :1]), 1 - alpha[:, :-1]], 1), 1)
    return (alpha * trans * t).sum(1)


def step(torch, coarse, fine, opt, rays: int, n_coarse: int, n_fine: int, chunk: int) -> int:
    """One training step (camera batch + light map); returns MLP samples evaluated."""
    opt.zero_grad()
    for _ in range(2):  # the camera batch, then the light's map
        o = torch.randn(rays, 3) * 0.1 + torch.tensor([0.0, 0.0, -3.5])
        d = torch.nn.functional.normalize(torch.randn(rays, 3) * 0.2 + torch.tensor([0.0, 0, 1]),
                                          dim=-1)
        # Backward per pass and network (gradients accumulate): the same arithmetic as
        # one backward of the summed loss, with a quarter of the activation memory.
        for mlp, n in ((coarse, n_coarse), (fine, n_fine)):
            render_depth(torch, mlp, o, d, n, chunk).mean().backward()
    opt.step()
    return 2 * rays * (n_coarse + n_fine)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rays", type=int, default=1024,
                        help="rays per pass (the seed: 4096; the cost is linear in it, and "
                        "4096 needs about 10 GB of activations)")
    parser.add_argument("--steps", type=int, default=2)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--chunk", type=int, default=65536, help="MLP batch (memory bound)")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    import torch

    torch.manual_seed(0)
    torch.set_num_threads(args.threads)
    coarse, fine = build_mlp(torch), build_mlp(torch)
    opt = torch.optim.Adam(list(coarse.parameters()) + list(fine.parameters()), lr=5e-4)
    times, samples = [], 0
    for _ in range(args.steps):
        t0 = time.perf_counter()
        samples = step(torch, coarse, fine, opt, args.rays, 64, 128, args.chunk)
        times.append(time.perf_counter() - t0)
    best = min(times)
    rate = samples / best
    # The seed's step: 4096 camera rays + a 64 x 64 light map, 64 + 128 samples each;
    # an epoch over 100 views of 64 x 64 is 100 such steps.
    seed_step = 2 * 4096 * (64 + 128) / rate
    result = {"impl": "torch-nerf-mlp", "torch": torch.__version__, "threads": args.threads,
              "rays": args.rays, "samples_per_step": samples, "step_s": best,
              "mlp_ksps": rate / 1e3, "seed_step_s": seed_step,
              "fit_days_100views_300epochs": seed_step * 100 * 300 / 86400}
    if args.json:
        print(json.dumps(result))
    else:
        print(f"{args.rays} camera + {args.rays} light rays x (64 + 128) samples: {best:.1f} s, "
              f"{result['mlp_ksps']:.1f} k MLP samples/s fwd+bwd; the seed's step (4096 + 4096 "
              f"rays) {seed_step:.1f} s; 100 views x 300 epochs = "
              f"{result['fit_days_100views_300epochs']:.1f} days")
    return 0


if __name__ == "__main__":
    sys.exit(main())
