"""Time per control tick: the naive per-leg path vs the production ``ImpactEstimator``.

    python benchmarks/bench_estimator.py [--model paper|extended|body] [--repeats 7]
        [--ticks 2000]
        [--baseline results/bench_estimator.json] [--label after] [--out-dir results]

(a) naive: for each of the 4 legs, a torch forward pass of the shipped MLP, filterpy's
    UnscentedKalmanFilter predict/update (``estimator.ukf.reference_ukf``) and the impact
    mapping of eq. 9-10 plus the foot force;
(b) production: ``ImpactEstimator.step`` with batch_shape (4,);
(c) production batched over (1024, 4) legs, reported per leg-step;
(d) production ``ImpactEstimator.run`` over blocks of 25 ticks (what the env calls once per
    policy step), per tick.
The ``body`` model (the env's default) also takes the IMU's per-leg features: a walking
body's, synthetic (gravity plus a small sway), the same for every path.
Where ``ImpactEstimator`` takes a ``backend`` argument, (b) and (c) are timed for the default
(``auto``) and for each explicit backend (``numpy``, ``numba``); the targets apply to the
default.

Each figure is the median over ``--repeats`` runs of ``--ticks`` ticks after a warm-up, timed
with ``time.perf_counter``. Both paths see the same synthetic swing and noisy current; the
script checks that they agree before timing.

The table is printed and written to ``OUT_DIR/bench_estimator.json`` and ``.md`` (atomically).
With ``--baseline`` (a JSON written by an earlier run, e.g. on the code before a change) each
row also gets the earlier figure and the ratio this run / baseline (< 1: faster now).
"""

from __future__ import annotations

import argparse
import inspect
import json
import os
import platform
import statistics
import time
from pathlib import Path

import numpy as np
import torch
from torch import nn

from estimator.ann import TorqueModel, load_pretrained, make_inputs
from estimator.fileio import atomic_path
from estimator.impact import foot_force, lever_arm_force, torque_excess
from estimator.pipeline import ImpactEstimator, accel_window_ticks
from estimator.ukf import FilterParams, paper_params, reference_ukf

TARGET_TICK_US = 15.0  # per control tick, 4 legs
TARGET_LEG_STEP_US = 1.0  # per leg-step, batched over 1024 envs
DT = 1e-3
ENV_BLOCK = 25  # ticks per env step: what the env passes to ImpactEstimator.run


def torch_mlp(model: TorqueModel) -> nn.Sequential:
    """The shipped MLP as torch layers (float64), normalisation folded in, output in A."""
    layers: list[nn.Module] = []
    for i, (w, b) in enumerate(model._layers):
        linear = nn.Linear(w.shape[0], w.shape[1]).double()
        with torch.no_grad():
            linear.weight.copy_(torch.as_tensor(w.T))
            linear.bias.copy_(torch.as_tensor(b))
        layers.append(linear)
        if i < len(model._layers) - 1:
            layers.append(nn.Tanh())
    return nn.Sequential(*layers).eval()


def record(ticks: int, shape: tuple[int, ...], model: TorqueModel, seed: int = 0):
    """A smooth swing (q rad, dq rad/s), the driver's noisy current (A) and, for a model
    with body inputs, the IMU's per-leg features (None otherwise)."""
    rng = np.random.default_rng(seed)
    t = (np.arange(ticks) * DT)[(slice(None),) + (None,) * (len(shape) + 1)]
    amp = rng.uniform(0.1, 0.4, shape + (2,))
    w = 2 * np.pi * rng.uniform(0.5, 2.0, shape + (2,))
    phase = rng.uniform(0, 2 * np.pi, shape + (2,))
    q = np.array([0.0, 1.3]) + amp * np.sin(w * t + phase)
    dq = amp * w * np.cos(w * t + phase)
    ddq = np.diff(dq, axis=0, prepend=dq[:1]) / DT
    body = None
    if model.n_inputs == 10:
        sway = np.sin(2 * np.pi * 2.5 * t[..., 0])
        body = np.broadcast_to(np.stack([0.5 * sway, 9.81 + 1.0 * sway, 0.2 * sway,
                                         5.0 * sway], -1), q.shape[:-1] + (4,)).copy()
    inputs = make_inputs(q, dq, None if model.n_inputs == 4 else ddq, body)
    current = model.predict_current(inputs) + rng.normal(0, 0.05, q.shape)
    current[ticks // 2 :] += rng.normal(0, 3.0, shape + (2,))  # contacts halfway through
    return q, dq, current, body


class NaivePath:
    """One torch forward, one filterpy UKF and the impact mapping per leg, leg by leg."""

    def __init__(self, model: TorqueModel, params: FilterParams, q0, dq0, body0=None,
                 legs: int = 4):
        self.model, self.params, self.legs = model, params, legs
        self.mlp = torch_mlp(model)
        self.scale = model.torque_per_amp
        self.threshold = np.asarray(params.threshold)
        self.uses_acceleration = model.n_inputs >= 6
        # The joint acceleration over the model's window, as the production path takes it.
        self.window = accel_window_ticks(model.metadata, DT)
        self.past_dq = [[np.asarray(dq0[i], float)] * self.window for i in range(legs)]
        self.prev_tp = [self._tp(q0[i], dq0[i], np.zeros(2), None if body0 is None
                                 else body0[i]) for i in range(legs)]
        self.ukfs = [reference_ukf(params, self.prev_tp[i]) for i in range(legs)]

    def _tp(self, q, dq, ddq, body=None) -> np.ndarray:
        parts = (q, dq, ddq) if self.uses_acceleration else (q, dq)
        parts += () if body is None else (body,)
        x = torch.as_tensor(np.concatenate(parts), dtype=torch.float64)
        with torch.no_grad():
            return self.mlp(x).numpy() * self.scale

    def step(self, q, dq, current, body=None) -> np.ndarray:
        forces = np.empty((self.legs, 2))
        for i in range(self.legs):
            ddq = (dq[i] - self.past_dq[i][-self.window]) / (self.window * DT)
            tp = self._tp(q[i], dq[i], ddq, None if body is None else body[i])
            ukf = self.ukfs[i]
            ukf.predict(u=tp - self.prev_tp[i])
            ukf.update(current[i] * self.scale)
            excess = torque_excess(ukf.x, tp, self.threshold)
            lever_arm_force(np.abs(excess))
            forces[i] = foot_force(q[i], excess)
            self.prev_tp[i] = tp
            self.past_dq[i] = [*self.past_dq[i][1:], np.asarray(dq[i], float)]
        return forces


def time_loop(fn, q, dq, current, body=None, block: int = 1) -> float:
    """Seconds per tick for one pass over the record, ``block`` ticks per call."""
    start = time.perf_counter()
    n = (q.shape[0] - 1) // block * block
    for k in range(1, n + 1, block):
        rows = slice(k, k + block) if block > 1 else k
        fn(q[rows], dq[rows], current[rows], None if body is None else body[rows])
    return (time.perf_counter() - start) / n


def median_time(make, q, dq, current, body, repeats: int, warmup: int, block: int = 1
                ) -> float:
    """Median seconds per tick; ``make()`` returns a fresh step (or, with ``block`` > 1, run)
    function started at tick 0."""
    fn = make()
    if block > 1:  # a run function: warm it on whole blocks
        time_loop(fn, q[:warmup + 1], dq[:warmup + 1], current[:warmup + 1],
                  None if body is None else body[:warmup + 1], block)
    else:
        for k in range(1, warmup + 1):
            fn(q[k], dq[k], current[k], None if body is None else body[k])
    return statistics.median(time_loop(make(), q, dq, current, body, block)
                             for _ in range(repeats))


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--model", choices=("paper", "extended", "body"), default="paper")
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--ticks", type=int, default=2000, help="ticks per timed run (4 legs)")
    parser.add_argument("--batched-ticks", type=int, default=200,
                        help="ticks per timed run for the (1024, 4) batch")
    parser.add_argument("--torch-threads", type=int, default=1)
    parser.add_argument("--baseline", default=None,
                        help="JSON of an earlier run: adds its figures and the ratio")
    parser.add_argument("--label", default="after", help="name of this run in the results")
    parser.add_argument("--out-dir", default="results", help="where the JSON/MD tables go")
    args = parser.parse_args(argv)
    if args.repeats < 1 or args.ticks < 10 or args.batched_ticks < 10:
        parser.error("need --repeats >= 1, --ticks >= 10, --batched-ticks >= 10")
    torch.set_num_threads(args.torch_threads)

    model = load_pretrained(args.model)
    params = paper_params()
    q, dq, current, body = record(args.ticks, (4,), model)
    qb, dqb, currentb, bodyb = record(args.batched_ticks, (1024, 4), model, seed=1)

    def make_naive():
        naive = NaivePath(model, params, q[0], dq[0], None if body is None else body[0])
        return naive.step

    has_backend = "backend" in inspect.signature(ImpactEstimator.__init__).parameters
    backends = [None, "numpy", "numba"] if has_backend else [None]

    def make_production(batch_q=q, batch_dq=dq, backend=None, batch_body=body, run=False):
        extra = {} if backend is None else {"backend": backend}
        est = ImpactEstimator(model, params, batch_shape=batch_q.shape[1:-1], **extra)
        est.reset(batch_q[0], batch_dq[0], body=None if batch_body is None else batch_body[0])
        return est.run if run else est.step

    # The paths compute the same thing (filterpy == closed form, torch == numpy).
    worst = 0.0
    for backend in backends:
        naive, prod = make_naive(), make_production(backend=backend)
        for k in range(1, min(args.ticks, 1000)):
            b = None if body is None else body[k]
            f_naive = naive(q[k], dq[k], current[k], b)
            f_prod = prod(q[k], dq[k], current[k], b).force
            worst = max(worst, float(np.max(np.abs(f_naive - f_prod))))
    if worst > 1e-6:
        raise SystemExit(f"naive and production paths disagree: max |dF| = {worst:.3g} N")

    warm = min(200, args.ticks - 1)
    t_naive = median_time(make_naive, q, dq, current, body, args.repeats, warm)
    t_prod, t_batch = {}, {}
    for backend in backends:
        t_prod[backend] = median_time(lambda b=backend: make_production(backend=b), q, dq,
                                      current, body, args.repeats, warm)
        t_batch[backend] = median_time(lambda b=backend: make_production(qb, dqb, b, bodyb),
                                       qb, dqb, currentb, bodyb, args.repeats,
                                       min(20, args.batched_ticks - 1))
    t_run = median_time(lambda: make_production(run=True), q, dq, current, body,
                        args.repeats, min(4 * ENV_BLOCK, args.ticks - 1), block=ENV_BLOCK)

    rows = [("naive", "(a) naive: torch + filterpy UKF + mapping/leg", t_naive, 4)]
    for backend in backends:
        tag = f" [{backend or 'default'}]" if has_backend else ""
        rows.append((f"step (4,) {backend or 'default'}",
                     f"(b) ImpactEstimator.step, batch (4,){tag}", t_prod[backend], 4))
        rows.append((f"step (1024, 4) {backend or 'default'}",
                     f"(c) ImpactEstimator.step, batch (1024, 4){tag}", t_batch[backend], 4096))
    rows.append(("run (25 ticks, 4) default",
                 f"(d) ImpactEstimator.run, {ENV_BLOCK}-tick blocks, batch (4,) [default]",
                 t_run, 4))
    table = {
        "label": args.label,
        "model": args.model,
        "preset": "paper",
        "repeats": args.repeats,
        "ticks": args.ticks,
        "batched_ticks": args.batched_ticks,
        "versions": {"numpy": np.__version__, "torch": torch.__version__,
                     "python": platform.python_version()},
        "cpus": os.cpu_count(),
        "naive_forces_agree_to_N": worst,
        "rows": [{"key": key, "path": label, "us_per_tick": t * 1e6,
                  "us_per_leg_step": t * 1e6 / legs, "legs": legs}
                 for key, label, t, legs in rows],
    }
    tick, per_leg_step = t_prod[None], t_batch[None] / 4096
    table["targets"] = {
        "us_per_tick_4_legs": {"target": TARGET_TICK_US, "value": tick * 1e6,
                               "met": tick * 1e6 <= TARGET_TICK_US},
        "us_per_leg_step_1024x4": {"target": TARGET_LEG_STEP_US, "value": per_leg_step * 1e6,
                                   "met": per_leg_step * 1e6 <= TARGET_LEG_STEP_US},
    }
    if args.baseline is not None:
        add_baseline(table, json.loads(Path(args.baseline).read_text()))

    print(f"model {args.model} ({model.n_inputs} inputs, "
          f"{len(model.weights) - 1}x{model.weights[0].shape[1]} tanh), preset paper; "
          f"median of {args.repeats} runs x {args.ticks} ticks ({args.batched_ticks} batched)")
    print(f"numpy {np.__version__}, torch {torch.__version__} ({args.torch_threads} thread), "
          f"python {platform.python_version()}, {os.cpu_count()} CPUs")
    print(f"naive and production forces agree to {worst:.1e} N")
    print()
    print(markdown_table(table))
    print()
    print(f"speed-up naive / production (4 legs): {t_naive / tick:.1f}x")
    for name, target in table["targets"].items():
        print(f"target {name} <= {target['target']:g} us: {target['value']:.3f} us "
              f"{'met' if target['met'] else 'MISSED'}")
    write_results(table, Path(args.out_dir))


def add_baseline(table: dict, baseline: dict) -> None:
    """Each row gets the baseline's figure (matched by key) and the ratio now / baseline."""
    earlier = {row["key"]: row for row in baseline.get("rows", [])}
    table["baseline_label"] = baseline.get("label", "baseline")
    for row in table["rows"]:
        if row["key"] in earlier:
            row["baseline_us_per_tick"] = earlier[row["key"]]["us_per_tick"]
            row["ratio_to_baseline"] = row["us_per_tick"] / row["baseline_us_per_tick"]


def markdown_table(table: dict) -> str:
    with_baseline = "baseline_label" in table
    head = "| path | µs per tick | µs per leg-step |"
    rule = "|---|---|---|"
    if with_baseline:
        head += f" {table['baseline_label']}: µs per tick | now / {table['baseline_label']} |"
        rule += "---|---|"
    lines = [head, rule]
    for row in table["rows"]:
        line = f"| {row['path']} | {row['us_per_tick']:.1f} | {row['us_per_leg_step']:.3f} |"
        if with_baseline:
            if "ratio_to_baseline" in row:
                line += f" {row['baseline_us_per_tick']:.1f} | {row['ratio_to_baseline']:.3f} |"
            else:
                line += " – | – |"
        lines.append(line)
    return "\n".join(lines)


def write_results(table: dict, out_dir: Path) -> None:
    """``bench_estimator.json`` and ``bench_estimator.md`` in ``out_dir``, atomically."""
    with atomic_path(out_dir / "bench_estimator.json", suffix=".json") as tmp:
        tmp.write_text(json.dumps(table, indent=2) + "\n")
    header = (f"# Estimator speed ({table['label']})\n\nModel {table['model']}, preset "
              f"{table['preset']}; median of {table['repeats']} runs x {table['ticks']} ticks "
              f"({table['batched_ticks']} for the (1024, 4) batch); numpy "
              f"{table['versions']['numpy']}, python {table['versions']['python']}, "
              f"{table['cpus']} CPUs. Written by `benchmarks/bench_estimator.py`.\n\n")
    with atomic_path(out_dir / "bench_estimator.md", suffix=".md") as tmp:
        tmp.write_text(header + markdown_table(table) + "\n")


if __name__ == "__main__":
    main()
