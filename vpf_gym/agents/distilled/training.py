"""Training the distilled policy: its torch twin and a supervised fit on FC's labels.

:func:`to_torch` builds the torch module that computes exactly what
:class:`~vpf_gym.agents.distilled.policy.MLPPolicy` computes (clip, standardise, ``tanh``
layers, linear output, scale), :func:`from_torch` reads its weights back, and :func:`fit`
regresses FC's omega on the recorded inputs with Adam (mean squared error, on the CPU,
one thread). ``benchmarks/distill_fc.py`` collects the data (behaviour cloning and
DAgger). Needs torch (the ``rl`` extra); running a trained policy does not.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from typing import Any

import numpy as np

from vpf_gym.agents.distilled.policy import INPUTS, MLPPolicy


def _torch() -> Any:
    try:
        import torch
    except ImportError as exc:  # pragma: no cover - torch is in the rl and dev extras
        raise ImportError(
            "training the distilled policy needs torch: pip install -e '.[rl]'"
        ) from exc
    return torch


def to_torch(policy: MLPPolicy) -> Any:
    """A ``torch.nn.Module`` computing ``policy.forward`` (float64), for training."""
    torch = _torch()
    nn = torch.nn

    class Net(nn.Module):  # type: ignore[misc,name-defined]
        def __init__(self) -> None:
            super().__init__()
            self.layers = nn.ModuleList(
                nn.Linear(w.shape[1], w.shape[0]).double() for w in policy.weights
            )
            with torch.no_grad():
                for lin, w, b in zip(self.layers, policy.weights, policy.biases, strict=True):
                    lin.weight.copy_(torch.as_tensor(w))
                    lin.bias.copy_(torch.as_tensor(b))
            for name in ("x_mean", "x_std", "x_low", "x_high"):
                self.register_buffer(name, torch.as_tensor(getattr(policy, name)))
            self.out_scale = policy.out_scale

        def forward(self, x: Any) -> Any:
            h = (torch.clamp(x, self.x_low, self.x_high) - self.x_mean) / self.x_std
            for lin in self.layers[:-1]:
                h = torch.tanh(lin(h))
            return self.layers[-1](h)[:, 0] * self.out_scale

    return Net()


def from_torch(net: Any, like: MLPPolicy) -> MLPPolicy:
    """The :class:`MLPPolicy` with ``net``'s weights and ``like``'s scalings."""
    ws = [lin.weight.detach().cpu().numpy().astype(np.float64) for lin in net.layers]
    bs = [lin.bias.detach().cpu().numpy().astype(np.float64) for lin in net.layers]
    return MLPPolicy(
        ws, bs, like.inputs, like.x_mean, like.x_std, like.x_low, like.x_high, like.out_scale
    )


def init_policy(
    inputs: Sequence[str],
    hidden: Sequence[int],
    x: np.ndarray,
    ranges: dict[str, tuple[float, float]],
    out_scale: float,
    seed: int,
) -> MLPPolicy:
    """A fresh policy: torch's default init (seeded), scalings from the data ``x``.

    ``x`` has one column per name of ``inputs``; each is clipped to ``ranges[name]`` and
    standardised by the clipped data's mean and standard deviation.
    """
    torch = _torch()
    torch.manual_seed(seed)
    lo = np.array([ranges[n][0] for n in inputs], dtype=np.float64)
    hi = np.array([ranges[n][1] for n in inputs], dtype=np.float64)
    xc = np.clip(x, lo, hi)
    mean, std = xc.mean(axis=0), np.maximum(xc.std(axis=0), 1e-6)
    sizes = [len(inputs), *hidden, 1]
    ws, bs = [], []
    for n_in, n_out in itertools.pairwise(sizes):
        lin = torch.nn.Linear(n_in, n_out)
        ws.append(lin.weight.detach().numpy().astype(np.float64))
        bs.append(lin.bias.detach().numpy().astype(np.float64))
    return MLPPolicy(ws, bs, tuple(inputs), mean, std, lo, hi, out_scale)


def fit(
    policy: MLPPolicy,
    x: np.ndarray,
    y: np.ndarray,
    epochs: int,
    lr: float,
    batch: int,
    seed: int,
    val_fraction: float = 0.1,
) -> tuple[MLPPolicy, dict[str, float]]:
    """Train ``policy`` (warm start) to map ``x`` to ``y`` [rad/s]; (policy, losses).

    Adam with the learning rate decayed linearly to a tenth over ``epochs``; a seeded
    ``val_fraction`` of the rows is held back for the validation error. Losses are
    root mean squared errors [rad/s].
    """
    torch = _torch()
    torch.set_num_threads(1)
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    order = rng.permutation(len(y))
    n_val = round(val_fraction * len(y))
    val, train = order[:n_val], order[n_val:]
    xt = torch.as_tensor(np.asarray(x, dtype=np.float64))
    yt = torch.as_tensor(np.asarray(y, dtype=np.float64))
    net = to_torch(policy)
    opt = torch.optim.Adam(net.parameters(), lr=lr)
    sched = torch.optim.lr_scheduler.LambdaLR(
        opt, lambda e: 1.0 - 0.9 * min(e, epochs) / max(epochs, 1)
    )
    for _ in range(epochs):
        perm = train[rng.permutation(len(train))]
        for i in range(0, len(perm), batch):
            idx = torch.as_tensor(perm[i : i + batch])
            loss = torch.mean((net(xt[idx]) - yt[idx]) ** 2)
            opt.zero_grad()
            loss.backward()
            opt.step()
        sched.step()
    with torch.no_grad():
        err = (net(xt) - yt).numpy()

    def rms(idx: np.ndarray) -> float:
        return float(np.sqrt(np.mean(err[idx] ** 2))) if len(idx) else float("nan")

    return from_torch(net, policy), {"train_rmse": rms(train), "val_rmse": rms(val)}


def columns(x_all: np.ndarray, inputs: Sequence[str]) -> np.ndarray:
    """The columns of ``inputs`` from rows holding every one of :data:`INPUTS`."""
    return np.asarray(x_all)[:, [INPUTS.index(n) for n in inputs]]
