"""Train the no-load torque ANN from a dataset file (no simulator needed).

``quadimpact-train-ann data/noload_train.npz [more.npz ...] --inputs paper --out model.npz
[--heldout data/noload_heldout.npz]``

Several dataset files train one model (e.g. the hung robot's and the walking robot's no-load
data); only their usable (no-load) samples are used.

MSE loss on the standardised measured motor current, Adam, a validation split by trajectory
(whole segments, so neighbouring 1 kHz samples never straddle the split), learning-rate decay
on plateau and early stopping on the validation loss. Prints the best validation MSE (A^2)
and max abs error (A), and the same on a held-out dataset when given; writes the weights as a
``TorqueModel`` file whose metadata records the data hash, motor constants and normalisation.
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

from estimator.ann import INPUT_SETS, PAPER_HIDDEN, TorqueModel, accuracy, dataset_inputs
from estimator.dataset import NoLoadDataset, concatenate, file_sha256, load_dataset


@dataclass(frozen=True)
class TrainConfig:
    """Training hyper-parameters (epochs are full passes over the training split)."""

    inputs: str = "paper"
    hidden: tuple[int, ...] = PAPER_HIDDEN
    max_epochs: int = 300
    batch_size: int = 1024
    learning_rate: float = 3e-3
    patience: int = 25  # epochs without validation improvement before stopping
    validation_fraction: float = 0.15
    seed: int = 0


def build_mlp(n_inputs: int, hidden: tuple[int, ...]) -> nn.Sequential:
    layers: list[nn.Module] = []
    fan_in = n_inputs
    for width in hidden:
        layers += [nn.Linear(fan_in, width), nn.Tanh()]
        fan_in = width
    layers.append(nn.Linear(fan_in, 2))
    return nn.Sequential(*layers)


def split_by_segment(
    segments: np.ndarray, fraction: float, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Boolean masks (train, validation) that keep every trajectory on one side."""
    unique = np.unique(segments)
    chosen = rng.choice(unique, size=max(1, int(round(fraction * unique.size))), replace=False)
    val = np.isin(segments, chosen)
    return ~val, val


def export(mlp: nn.Sequential, stats: dict[str, np.ndarray], metadata: dict) -> TorqueModel:
    linears = [m for m in mlp if isinstance(m, nn.Linear)]
    return TorqueModel(
        weights=[m.weight.detach().double().numpy().T.copy() for m in linears],
        biases=[m.bias.detach().double().numpy().copy() for m in linears],
        metadata=metadata,
        **stats,
    )


def train(dataset: NoLoadDataset, config: TrainConfig, log=print) -> tuple[TorqueModel, dict]:
    """Fit the MLP; returns the exported model and a training summary."""
    if config.inputs not in INPUT_SETS:
        raise ValueError(f"unknown input set {config.inputs!r}; choose from {sorted(INPUT_SETS)}")
    torch.manual_seed(config.seed)
    rng = np.random.default_rng(config.seed)
    x = dataset_inputs(dataset, config.inputs)
    y = dataset.flat("measured_current")
    train_mask, val_mask = split_by_segment(
        dataset.flat_segments(), config.validation_fraction, rng
    )
    usable = dataset.flat_usable()
    train_mask, val_mask = train_mask & usable, val_mask & usable
    stats = {
        "input_mean": x[train_mask].mean(0),
        "input_std": x[train_mask].std(0) + 1e-9,
        "output_mean": y[train_mask].mean(0),
        "output_std": y[train_mask].std(0) + 1e-9,
    }
    xn = torch.as_tensor((x - stats["input_mean"]) / stats["input_std"], dtype=torch.float32)
    yn = torch.as_tensor((y - stats["output_mean"]) / stats["output_std"], dtype=torch.float32)
    x_tr, y_tr = xn[train_mask], yn[train_mask]
    x_val, y_val = xn[val_mask], yn[val_mask]
    out_var = torch.as_tensor(stats["output_std"] ** 2, dtype=torch.float32)

    mlp = build_mlp(x.shape[1], config.hidden)
    opt = torch.optim.Adam(mlp.parameters(), lr=config.learning_rate)
    sched = torch.optim.lr_scheduler.ReduceLROnPlateau(opt, factor=0.5, patience=8)
    best = (np.inf, 0, None)
    history = []
    start = time.perf_counter()
    gen = torch.Generator().manual_seed(config.seed)
    for epoch in range(1, config.max_epochs + 1):
        mlp.train()
        order = torch.randperm(x_tr.shape[0], generator=gen)
        for i in range(0, order.numel(), config.batch_size):
            idx = order[i : i + config.batch_size]
            loss = nn.functional.mse_loss(mlp(x_tr[idx]), y_tr[idx])
            opt.zero_grad()
            loss.backward()
            opt.step()
        mlp.eval()
        with torch.no_grad():
            val_mse = float((((mlp(x_val) - y_val) ** 2) * out_var).mean())  # in A^2
        sched.step(val_mse)
        history.append(val_mse)
        if val_mse < best[0]:
            best = (val_mse, epoch, {k: v.clone() for k, v in mlp.state_dict().items()})
        if epoch % 10 == 0:
            log(f"  epoch {epoch}: validation MSE {val_mse:.3e} A^2 (best {best[0]:.3e})")
        if epoch - best[1] >= config.patience:
            break
    mlp.load_state_dict(best[2])
    metadata = {
        "input_set": config.inputs,
        "input_names": list(INPUT_SETS[config.inputs]),
        "output_names": ["current_hip", "current_knee"],
        "output_unit": "A",
        "hidden": list(config.hidden),
        "activation": "tanh",
        "motor": dataset.metadata["motor"],
        "geometry": dataset.metadata["geometry"],
        "hip_offsets": dataset.metadata.get("hip_offsets"),  # m, body frame (for body inputs)
        "accel_window": int(dataset.metadata.get("accel_window", 1)),  # ticks, for ddq
        "dataset": {k: dataset.metadata.get(k) for k in ("config", "noise", "urdf_sha256",
                                                         "control_rate_hz", "gains")},
        "train": asdict(config),
    }
    model = export(mlp, stats, metadata)
    val_subset = _subset(dataset, val_mask)
    summary = {
        "best_epoch": best[1],
        "epochs_run": len(history),
        "train_seconds": time.perf_counter() - start,
        "n_train": int(train_mask.sum()),
        "n_validation": int(val_mask.sum()),
        "validation": accuracy(model, val_subset, config.inputs),
    }
    return model, summary


def _subset(dataset: NoLoadDataset, mask: np.ndarray) -> NoLoadDataset:
    """A flat (ticks = samples, 1 leg) view of the masked samples, for ``accuracy``."""
    arrays = {k: v.reshape(-1, 1, 2)[mask] for k, v in dataset.arrays.items()}
    body = None if dataset.body is None else dataset.flat_body()[mask][:, None]
    return NoLoadDataset(
        arrays=arrays,
        segment=dataset.flat_segments()[mask][:, None],
        kind=dataset.kind.reshape(-1)[mask][:, None],
        metadata=dataset.metadata,
        body=body,
    )


def _report(name: str, acc: dict) -> str:
    return (
        f"{name}: MSE {acc['mse_true']:.3e} A^2 vs true current, {acc['mse_measured']:.3e} A^2 "
        f"vs measured; max abs error {acc['max_abs_true']:.4f} A (true), "
        f"{acc['max_abs_measured']:.4f} A (measured); n = {acc['n_samples']}"
    )


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("dataset", type=Path, nargs="+", help="one or more dataset files")
    parser.add_argument("--inputs", choices=sorted(INPUT_SETS), default="paper")
    parser.add_argument("--out", type=Path, default=None, help="default: <inputs>.npz")
    parser.add_argument("--heldout", type=Path, nargs="*", default=[],
                        help="held-out dataset files, each reported on its own")
    parser.add_argument("--max-epochs", type=int, default=TrainConfig.max_epochs)
    parser.add_argument("--batch-size", type=int, default=TrainConfig.batch_size)
    parser.add_argument("--learning-rate", type=float, default=TrainConfig.learning_rate)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    dataset = concatenate([load_dataset(path) for path in args.dataset])
    config = TrainConfig(inputs=args.inputs, max_epochs=args.max_epochs, seed=args.seed,
                         batch_size=args.batch_size, learning_rate=args.learning_rate)
    n_usable = int(dataset.flat_usable().sum())
    print(f"training '{args.inputs}' on {n_usable} usable samples from "
          f"{', '.join(map(str, args.dataset))}")
    model, summary = train(dataset, config)
    model.metadata["dataset"]["sha256"] = [file_sha256(path) for path in args.dataset]
    model.metadata["dataset"]["n_samples"] = n_usable
    print(
        f"best epoch {summary['best_epoch']} of {summary['epochs_run']}, "
        f"{summary['train_seconds']:.0f} s"
    )
    print(_report("validation", summary["validation"]))
    for path in args.heldout:
        held = accuracy(model, load_dataset(path), args.inputs)
        held["sha256"] = file_sha256(path)
        summary.setdefault("heldout", held)  # the first set: what model files always carried
        summary.setdefault("heldout_sets", {})[path.name] = held
        print(_report(f"held-out {path.name}", held))
    model.metadata["training_summary"] = summary
    out = args.out if args.out is not None else Path(f"{args.inputs}.npz")
    out.parent.mkdir(parents=True, exist_ok=True)
    model.save(out)
    print(f"wrote {out}")
    print(json.dumps({k: v for k, v in summary.items() if k != "validation"}, indent=1)[:2000])


if __name__ == "__main__":
    main()
