#!/usr/bin/env python3
"""Baseline of benches/train.rs: PyTorch on the CPU training the built-in trainer's networks with
the same optimiser on the same samples, one optimiser step at a time as `mulligan_learn::train`
takes them (minibatch gathered by index, loss read back every step). Prints JSON
{"steps_per_s": …} after a short warm-up.

    python train_baseline.py actor|critic STEPS THREADS DIR O A H HE BATCH HIDDEN1 HIDDEN2

DIR holds the samples train.rs wrote (little-endian f32): bc_obs / bc_actions (the actor's
H-action chunks) and critic_obs / critic_actions (the critic's h-action chunks)."""

import json
import math
import sys
import time

import numpy as np
import torch
from torch import nn

T = 100  # training timesteps, squaredcos_cap_v2 (diffusers' betas_for_alpha_bar, max β 0.999)
TIME_EMBED = 32
BINS, V_MIN, V_MAX, SIGMA_BINS, TAU = 51, 0.0, 1.0, 0.75, 0.7
LOG_SCALE_MAX = 3.0
WARMUP = 5


def mlp(sizes):
    layers = []
    for i, (a, b) in enumerate(zip(sizes, sizes[1:])):
        layers.append(nn.Linear(a, b))
        if i < len(sizes) - 2:
            layers.append(nn.SiLU())
    return nn.Sequential(*layers)


def alphas_cumprod():
    f = lambda t: math.cos((t + 0.008) / 1.008 * math.pi / 2) ** 2
    betas = [min(1 - f((i + 1) / T) / f(i / T), 0.999) for i in range(T)]
    return torch.tensor(np.cumprod(1 - np.array(betas)), dtype=torch.float32)


def standardize(x):
    mean = x.mean(0)
    return mean, 1.0 / x.std(0).clamp_min(1e-6)


def actor(steps, d, o, a, h, batch, hidden):
    obs = torch.from_numpy(np.fromfile(f"{d}/bc_obs.f32", dtype="<f4").reshape(-1, o))
    acts = torch.from_numpy(np.fromfile(f"{d}/bc_actions.f32", dtype="<f4").reshape(-1, h, a))
    lo, hi = acts.reshape(-1, a).min(0).values, acts.reshape(-1, a).max(0).values
    x0_all = (2 * (acts - lo) / (hi - lo).clamp_min(1e-6) - 1).reshape(-1, h * a)
    mean, inv = standardize(obs)
    half = TIME_EMBED // 2
    freqs = torch.exp(-math.log(1e4) * torch.arange(half) / (half - 1))
    net = mlp([o + h * a + TIME_EMBED, *hidden, h * a])
    opt = torch.optim.AdamW(net.parameters(), lr=1e-3, weight_decay=1e-6)
    ac = alphas_cumprod()
    g = torch.Generator().manual_seed(0)
    m = obs.shape[0]

    def step():
        idx = torch.randint(m, (batch,), generator=g)
        k = torch.randint(T, (batch,), generator=g)
        x0 = x0_all[idx]
        eps = torch.randn(x0.shape, generator=g)
        xk = ac[k].sqrt()[:, None] * x0 + (1 - ac[k]).sqrt()[:, None] * eps
        arg = k.float()[:, None] * freqs[None]
        inp = torch.cat([(obs[idx] - mean) * inv, xk, arg.sin(), arg.cos()], 1)
        loss = ((net(inp) - x0) ** 2).mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        return loss.item()

    return step


def hl_gauss(q, edges, sigma):
    """HL-Gauss projection of `q` onto the bins between `edges`. `q` is clamped into the support
    first (ours computes far-tail masses with erfc instead; the cost is the same)."""
    q = q.clamp(edges[0], edges[-1])
    cdf = torch.special.ndtr((edges[None, :] - q[:, None]) / sigma)
    mass = cdf[:, 1:] - cdf[:, :-1]
    return mass / mass.sum(1, keepdim=True)


def critic(steps, d, o, a, h, batch, hidden):
    obs = torch.from_numpy(np.fromfile(f"{d}/critic_obs.f32", dtype="<f4").reshape(-1, o))
    acts = torch.from_numpy(np.fromfile(f"{d}/critic_actions.f32", dtype="<f4").reshape(-1, h * a))
    om, oi = standardize(obs)
    am, ai = standardize(acts)
    ha = h * a
    rescale, qnet, vnet = mlp([o, *hidden, 2 * ha]), mlp([o + ha, *hidden, 1]), mlp([o, *hidden, BINS])
    params = [*rescale.parameters(), *qnet.parameters(), *vnet.parameters()]
    opt = torch.optim.AdamW(params, lr=3e-4, weight_decay=0.0)
    width = (V_MAX - V_MIN) / BINS
    edges = V_MIN + width * torch.arange(BINS + 1, dtype=torch.float32)
    centers = (edges[:-1] + edges[1:]) / 2
    sigma = SIGMA_BINS * width
    g = torch.Generator().manual_seed(0)
    m = obs.shape[0]
    # The λ-targets, once (train.rs computes its own once too): any values in [0, 1].
    with torch.no_grad():
        v_all = (vnet((obs - om) * oi).softmax(1) * centers).sum(1)
        targets = (0.5 * v_all + 0.5 * torch.rand(m, generator=g)).clamp(0, 1)

    def step():
        idx = torch.randint(m, (batch,), generator=g)
        s = (obs[idx] - om) * oi
        an = (acts[idx] - am) * ai
        r = rescale(s)
        mu, ell = r[:, :ha], LOG_SCALE_MAX * torch.tanh(r[:, ha:])
        q = qnet(torch.cat([s, (an - mu) * torch.exp(-ell)], 1)).squeeze(1)
        q_loss = ((q - targets[idx]) ** 2).mean()
        logp = torch.log_softmax(vnet(s), 1)
        qd = q.detach()
        v = (logp.exp() * centers).sum(1).detach()
        w = torch.where(qd - v < 0, 1 - TAU, TAU)
        ce = -(hl_gauss(qd, edges, sigma) * logp).sum(1)
        loss = q_loss + (ce * w).mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        return loss.item()

    return step


def main():
    model, steps, threads, d = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4]
    o, a, h, he, batch, h1, h2 = map(int, sys.argv[5:12])
    torch.set_num_threads(threads)
    torch.manual_seed(0)
    step = actor(steps, d, o, a, h, batch, [h1, h2]) if model == "actor" else critic(steps, d, o, a, he, batch, [h1, h2])
    for _ in range(WARMUP):
        step()
    start = time.perf_counter()
    for _ in range(steps):
        if not math.isfinite(step()):
            sys.exit("non-finite loss")
    print(json.dumps({"steps_per_s": steps / (time.perf_counter() - start), "torch": torch.__version__, "threads": threads}))


if __name__ == "__main__":
    main()
