"""Train the momentum-hybrid's correction network, and the ablation: ann-ukf vs
momentum-observer vs momentum-hybrid on the same recorded readings.

    python -m estimator_lab.hybrid_ablation train [--control-hz 500] [--steps 200]
    python -m estimator_lab.hybrid_ablation evaluate [--seeds 5000 5003] [--steps 200]
    python -m estimator_lab.hybrid_ablation train --control-hz 1000
    python -m estimator_lab.hybrid_ablation evaluate --control-hz 1000 \
        --out results/estimators/hybrid/1000hz

``train``: the momentum calibration's data (``estimator_lab.momentum_calibration.collect``:
QuadImpactFlat-v0, training seeds 1000..1019, zero and uniform random actions, the cheap
oracle in the loop), the raw observer (shipped gain, no dead band) replayed offline, and its
residual on the truly free swing ticks as the network's target (tau_ext = 0 there). The
network (``estimator.hybrid``: 2 tanh layers of ``HIDDEN``, numpy, Adam, seed 0) is fit
twice on halves of the seeds (even / odd) to measure the corrected free-swing residual out
of fold, which sets the dead band by the observer's rule (1.1 x the 0.999 quantile), then
once on all seeds: that one ships as ``estimator/models/momentum_hybrid.<rate>hz.npz``.
The candidate gains per rate are ``GAINS`` (the observer's calibrated K and faster ones); the
lagged changes span the 500 Hz model's 2 / 4 / 8 ms (``time_lags``), and at another rate the
chosen gain and inputs are fit once more over the 500 Hz ticks (1 / 2 / 4), the better
out-of-fold F1 shipping. ``--no-input-study`` skips the input study (a record, not part of
the choice).

``evaluate``: seeds 5000..5002 (neither the training seeds nor the test courses of
``agents.rollout.TEST_SEED_BASE``), flat (QuadImpactFlat-v0) and mixed (QuadImpact-v0)
terrain, zero and random actions; every estimator is built by name (``make_estimator``) and
replayed over the SAME recorded sensor blocks, block by block as the env runs it. Metrics are
``estimator_lab.in_env.Tally``'s against the any-link truth (``leg_normal`` >= 1 N): F1, the
share of truly free swing ticks flagged, the touchdown delay median, the per-contact Spearman
of |F| vs the true normal force (median over contacts >= 20 ms); plus the free-swing spread of
the residual before and after the correction. Writes ``results/estimators/hybrid/results.md``
and ``results.json``.

``--cache DIR`` keeps the recorded episodes between runs (pickles; not committed).
"""

from __future__ import annotations

import argparse
import json
import pickle
import sys
import time
from pathlib import Path

import numpy as np

from estimator.hybrid import (
    HYBRID_PREFIX,
    LAGS,
    N_INPUTS,
    Correction,
    CorrectionInputs,
    mlp_forward,
)
from estimator.momentum import MomentumObserver, calibration_path, load_calibration
from estimator.protocol import SensorBlock
from estimator_lab.in_env import FREE_MARGIN_MS, Tally, free_swing, ms_to_ticks
from estimator_lab.momentum_calibration import (
    CONTACT_N,
    MARGIN,
    QUANTILE,
    TRAINING_SEEDS,
    collect,
    replay,
    score,
    scored,
    threshold_rule,
)

ROOT = Path(__file__).resolve().parents[1]
MODELS_DIR = ROOT / "estimator" / "models"
RESULTS_DIR = ROOT / "results" / "estimators" / "hybrid"
HIDDEN = (48, 48)
EPOCHS = 40
BATCH = 256
LEARNING_RATE = 2e-3
WEIGHT_DECAY = 1e-5
CLIP_QUANTILE = 0.999
EVAL_SEEDS = (5000, 5003)
# 1/s per rate: the observer's calibrated gain (200 at 500 Hz, 300 at 1 kHz) and faster ones
GAINS = {500.0: (200.0, 300.0, 400.0), 1000.0: (300.0, 400.0, 600.0)}
LAGS_RATE = 500.0  # LAGS are ticks at this rate; other rates get the same times by default


def time_lags(control_hz: float) -> tuple[int, ...]:
    """LAGS converted to ``control_hz`` so they span the same times (2, 4, 8 ms)."""
    return tuple(max(1, round(lag * control_hz / LAGS_RATE)) for lag in LAGS)
SPREADS = ("raw", "corrected", "correction on free swing", "correction in contact")
ESTIMATORS = ("ann-ukf", "momentum-observer", "momentum-hybrid")
TERRAINS = {"flat": "QuadImpactFlat-v0", "mixed": "QuadImpact-v0"}
GROUPS = ("zero", "random")


# ---------------------------------------------------------------------- data


def episodes(seeds: range, control_hz: float, steps: int, groups, env_id: str,
             cache: Path | None) -> list[dict]:
    """``collect``'s episodes, from ``cache`` if recorded there before."""
    if cache is not None:
        path = cache / f"{env_id}_{control_hz:g}_{steps}_{seeds.start}_{seeds.stop}_" \
                       f"{'-'.join(groups)}.pkl"
        if path.exists():
            return pickle.loads(path.read_bytes())
    out = collect(seeds, control_hz, steps, groups=tuple(groups), env_id=env_id)
    if cache is not None:
        cache.mkdir(parents=True, exist_ok=True)
        path.write_bytes(pickle.dumps(out))
    return out


def blocks_as_run(ep: dict) -> list[SensorBlock]:
    """The blocks after the reset tick, as ``momentum_calibration.replay`` runs them."""
    return [ep["blocks"][0].ticks(1), *ep["blocks"][1:]]


def episode_inputs(ep: dict, control_hz: float, torque_per_amp: float,
                   lags: tuple[int, ...] = LAGS) -> np.ndarray:
    """The correction's inputs over every tick of the episode, (T, 4, N_INPUTS)."""
    stream = CorrectionInputs(ep["robot"], 1.0 / control_hz, torque_per_amp, lags)
    parts = [stream(ep["first"])[0]]
    parts += [stream(block)[0] for block in blocks_as_run(ep)]
    return np.concatenate(parts)


def free_mask(ep: dict, control_hz: float) -> np.ndarray:
    """(T, 4) truly free swing ticks over the scored part (False in the settle block)."""
    cut = scored(ep)
    out = np.zeros(ep["leg"].shape, bool)
    out[cut] = free_swing(ep["swing"][cut], ep["leg"][cut] >= CONTACT_N,
                          ms_to_ticks(FREE_MARGIN_MS, control_hz))
    return out


def episode_data(eps: list[dict], control_hz: float, gain: float,
                 lags: tuple[int, ...] = LAGS) -> list[dict]:
    """Per episode: the correction's inputs (T, 4, N_INPUTS) with ``lags``, the raw residual
    (T, 4, 2) at ``gain`` and the truly free swing ticks (T, 4)."""
    observer = MomentumObserver(control_hz=control_hz, gain=gain, threshold=(np.inf, np.inf))
    return [{"x": episode_inputs(ep, control_hz, observer.inertia.torque_per_amp, lags),
             "r": replay(observer, ep)[0], "free": free_mask(ep, control_hz),
             "seed": ep["seed"]} for ep in eps]


def training_set(data: list[dict]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(inputs (n, N_INPUTS), raw residual (n, 2), seed (n,)) on the free swing tick-legs."""
    return (np.concatenate([d["x"][d["free"]] for d in data]),
            np.concatenate([d["r"][d["free"]] for d in data]),
            np.concatenate([np.full(int(d["free"].sum()), d["seed"]) for d in data]))


# ---------------------------------------------------------------------- the network


def fit(x: np.ndarray, y: np.ndarray, seed: int = 0, hidden=HIDDEN, epochs: int = EPOCHS
        ) -> tuple[np.ndarray, np.ndarray, tuple, tuple]:
    """An MLP of ``hidden`` tanh layers fit to y (n, 2) by Adam on the mean squared error
    of y scaled per joint; returns (mean, scale, weights, biases) with the output scale
    folded into the last layer."""
    rng = np.random.default_rng(seed)
    mean, scale = x.mean(0), x.std(0)
    scale = np.where(scale > 1e-9, scale, 1.0)
    xn = (x - mean) / scale
    y_scale = y.std(0) + 1e-9
    yn = y / y_scale
    sizes = (x.shape[1], *hidden, 2)
    ws = [rng.normal(0, 1 / np.sqrt(a), (a, b)) for a, b in zip(sizes[:-1], sizes[1:], strict=True)]
    bs = [np.zeros(b) for b in sizes[1:]]
    params = ws + bs
    m = [np.zeros_like(p) for p in params]
    v = [np.zeros_like(p) for p in params]
    step = 0
    n = xn.shape[0]
    for epoch in range(epochs):
        lr = LEARNING_RATE * (0.5 * (1 + np.cos(np.pi * epoch / epochs)))
        order = rng.permutation(n)
        for start in range(0, n, BATCH):
            idx = order[start:start + BATCH]
            h = [xn[idx]]
            for i in range(len(ws)):
                z = h[-1] @ ws[i] + bs[i]
                h.append(np.tanh(z) if i < len(ws) - 1 else z)
            grad = 2.0 * (h[-1] - yn[idx]) / len(idx)
            gw, gb = [None] * len(ws), [None] * len(ws)
            for i in reversed(range(len(ws))):
                gw[i] = h[i].T @ grad + WEIGHT_DECAY * ws[i]
                gb[i] = grad.sum(0)
                if i:
                    grad = (grad @ ws[i].T) * (1.0 - h[i] ** 2)
            step += 1
            for j, g in enumerate(gw + gb):
                m[j] = 0.9 * m[j] + 0.1 * g
                v[j] = 0.999 * v[j] + 0.001 * g * g
                params[j] -= lr * (m[j] / (1 - 0.9**step)) / (
                    np.sqrt(v[j] / (1 - 0.999**step)) + 1e-8)
            ws, bs = params[:len(ws)], params[len(ws):]
    ws = [w.copy() for w in ws]
    bs = [b.copy() for b in bs]
    ws[-1] = ws[-1] * y_scale
    bs[-1] = bs[-1] * y_scale
    return mean, scale, tuple(ws), tuple(bs)


def _spread(r: np.ndarray) -> dict:
    a = np.abs(r)
    return {"mean_abs": a.mean(0).tolist(), "std": r.std(0).tolist(),
            "q99": np.quantile(a, 0.99, 0).tolist(),
            "q999": np.quantile(a, QUANTILE, 0).tolist()}


# the network's input columns (``estimator.hybrid.CorrectionInputs``) by group
# (q, dq, torque, body, then per lag of LAGS the changes of dq and of the torque, the leg)
INPUT_GROUPS = {"q": [0, 1], "dq": [2, 3], "torque": [4, 5], "body": [6, 7, 8, 9],
                "dq changes": [10 + 4 * i + j for i in range(3) for j in (0, 1)],
                "torque changes": [12 + 4 * i + j for i in range(3) for j in (0, 1)],
                "leg": [22, 23, 24, 25]}
INPUT_STUDY = (("all inputs", ()),
               ("without the changes of dq", ("dq changes",)),
               ("without the changes of the torque", ("torque changes",)),
               ("without any lagged change", ("dq changes", "torque changes")),
               ("without the IMU body features", ("body",)),
               ("without the measured torque and its changes", ("torque", "torque changes")),
               ("q and dq only", ("torque", "body", "dq changes", "torque changes", "leg")))


# the input sets the shipped model is chosen from (with the gain)
CANDIDATE_INPUTS = (INPUT_STUDY[0], INPUT_STUDY[5])


def _masked(x: np.ndarray, drop: tuple[str, ...]) -> np.ndarray:
    """``x`` with the input groups ``drop`` held at 0 (a constant the network ignores)."""
    if not drop:
        return x
    x = x.copy()
    for group in drop:
        x[..., INPUT_GROUPS[group]] = 0.0
    return x


def gain_study(eps: list[dict], data: list[dict], control_hz: float, gain: float,
               drop: tuple[str, ...] = ()) -> dict:
    """The hybrid at ``gain`` on the training episodes, out of fold: 2 networks on the even /
    odd seeds, each episode corrected by the one that did not see it; the dead band by the
    rule on the corrected free swing; the contact F1 of those corrected residuals (and the
    plain observer's at the same gain, its threshold by the same rule, for reference)."""
    x, y, seed_of = training_set(data)
    x = _masked(x, drop)
    clip = np.quantile(np.abs(y), CLIP_QUANTILE, axis=0)
    models = {}
    for fold in (0, 1):
        train_rows = seed_of % 2 != fold
        models[fold] = fit(x[train_rows], y[train_rows])
    corrected = [d["r"] - np.clip(mlp_forward(*models[d["seed"] % 2][2:],
                                              (_masked(d["x"], drop)
                                               - models[d["seed"] % 2][0])
                                              / models[d["seed"] % 2][1]), -clip, clip)
                 for d in data]
    free_corrected = np.concatenate([c[d["free"]] for c, d in zip(corrected, data, strict=True)])
    threshold = threshold_rule(np.abs(free_corrected))
    plain = threshold_rule(np.abs(y))
    hybrid_score = score(eps, [np.any(np.abs(c) > threshold, -1) for c in corrected],
                         control_hz)
    plain_score = score(eps, [np.any(np.abs(d["r"]) > plain, -1) for d in data], control_hz)
    return {"gain": gain, "threshold": threshold.tolist(), "clip": clip.tolist(),
            "f1": hybrid_score["f1"], "free_swing_flagged": hybrid_score["free_swing_flagged"],
            "observer_threshold": plain.tolist(), "observer_f1": plain_score["f1"],
            "observer_free_swing_flagged": plain_score["free_swing_flagged"],
            "free_swing_raw": _spread(y), "free_swing_corrected_out_of_fold":
                _spread(free_corrected),
            "variance_explained_out_of_fold": (1 - free_corrected.var(0) / y.var(0)).tolist()}


def train(control_hz: float, steps: int, seeds: range, cache: Path | None,
          gains=None, input_study: bool = True, lag_study: bool = True) -> dict:
    """Gain and inputs chosen together by the out-of-fold F1 with the lags of
    ``time_lags`` (the 500 Hz ticks' times); then, at a rate where those differ from
    ``LAGS`` and with ``lag_study``, the chosen gain and inputs once more with ``LAGS`` (the
    same ticks), and the lags of the better out-of-fold F1 ship."""
    from agents.rollout import TEST_SEED_BASE

    if seeds.stop > TEST_SEED_BASE or seeds.start < TRAINING_SEEDS[0] or \
            seeds.stop > TRAINING_SEEDS[1]:
        raise SystemExit(f"train only on the training seeds {TRAINING_SEEDS}")
    gains = tuple(gains or GAINS.get(float(control_hz)) or GAINS[500.0])
    lags = time_lags(control_hz)
    start = time.perf_counter()
    cal = load_calibration(calibration_path(control_hz))
    eps = episodes(seeds, control_hz, steps, GROUPS, "QuadImpactFlat-v0", cache)
    print(json.dumps({"collected": len(eps), "seconds": round(time.perf_counter() - start, 1)}),
          file=sys.stderr, flush=True)
    rows, datas, studied = [], {}, {}
    for gain in gains:
        datas[gain] = episode_data(eps, control_hz, gain, lags)
        for label, drop in CANDIDATE_INPUTS:
            row = {"inputs": label, "lags": list(lags),
                   **gain_study(eps, datas[gain], control_hz, gain, drop)}
            rows.append(row)
            studied[gain, drop] = row
            print(json.dumps({k: row[k] for k in ("gain", "inputs", "f1", "observer_f1",
                                                  "threshold")}
                             | {"seconds": round(time.perf_counter() - start, 1)}),
                  file=sys.stderr, flush=True)
    best = max(rows, key=lambda row: row["f1"])
    gain = best["gain"]
    chosen = dict(CANDIDATE_INPUTS)[best["inputs"]]
    lag_rows = []
    if lag_study and tuple(lags) != tuple(LAGS):
        same_ticks = episode_data(eps, control_hz, gain, LAGS)
        row = {"inputs": best["inputs"], "lags": list(LAGS),
               **gain_study(eps, same_ticks, control_hz, gain, chosen)}
        lag_rows = [{"lags": list(lags), "basis": "same times as the 500 Hz ticks",
                     "f1": best["f1"], "free_swing_flagged": best["free_swing_flagged"]},
                    {"lags": list(LAGS), "basis": "same ticks as at 500 Hz",
                     "f1": row["f1"], "free_swing_flagged": row["free_swing_flagged"]}]
        print(json.dumps(lag_rows), file=sys.stderr, flush=True)
        if row["f1"] > best["f1"]:
            best, lags, datas[gain] = row, tuple(LAGS), same_ticks
            studied = {(gain, chosen): row}
    inputs_rows = []
    for label, drop in (INPUT_STUDY if input_study else ()):
        row = studied.get((gain, drop)) or gain_study(eps, datas[gain], control_hz, gain, drop)
        inputs_rows.append({"inputs": label, "dropped": list(drop),
                            **{k: row[k] for k in ("f1", "free_swing_flagged", "threshold",
                                                   "variance_explained_out_of_fold")}})
        print(json.dumps(inputs_rows[-1]), file=sys.stderr, flush=True)
    x, y, _ = training_set(datas[gain])
    clip = np.asarray(best["clip"])
    threshold = np.asarray(best["threshold"])
    dropped = np.array(sorted(c for group in chosen for c in INPUT_GROUPS[group]), int)
    x = _masked(x, chosen)
    mean, scale, ws, bs = fit(x, y)
    in_sample = y - np.clip(mlp_forward(ws, bs, (x - mean) / scale), -clip, clip)
    meta = {
        "inputs": best["inputs"], "dropped_groups": list(chosen),
        "dropped_columns": dropped.tolist(),
        "estimator": "momentum-hybrid", "control_hz": control_hz, "gain": gain,
        "n_inputs": N_INPUTS, "lags_ticks": list(lags),
        "lags_ms": [1000.0 * lag / control_hz for lag in lags], "lag_study": lag_rows,
        "hidden": list(HIDDEN), "epochs": EPOCHS, "batch": BATCH,
        "learning_rate": LEARNING_RATE, "weight_decay": WEIGHT_DECAY, "seed": 0,
        "clip": clip.tolist(), "threshold": threshold.tolist(),
        "observer_gain": cal["gain"], "observer_threshold": cal["threshold"],
        "rule": f"threshold per joint = {MARGIN} x quantile {QUANTILE} of the out-of-fold "
                f"corrected |r| on truly free swing ticks (2 folds: even / odd seeds); gain and "
                f"inputs = the best out-of-fold any-link F1 of {list(gains)} 1/s x "
                f"{[c[0] for c in CANDIDATE_INPUTS]} on the same episodes, lags "
                f"{list(time_lags(control_hz))} ticks (the 500 Hz {list(LAGS)} ticks' times)"
                + (f", then {list(LAGS)} ticks at the chosen gain and inputs, the better "
                   "out-of-fold F1 kept" if lag_rows else ""),
        "data": {"env": "QuadImpactFlat-v0", "seeds": [seeds.start, seeds.stop],
                 "groups": list(GROUPS), "steps": steps, "free_swing_tick_legs": len(y)},
        "free_swing_raw": best["free_swing_raw"],
        "free_swing_corrected_out_of_fold": best["free_swing_corrected_out_of_fold"],
        "free_swing_corrected_in_sample": _spread(in_sample),
        "variance_explained_out_of_fold": best["variance_explained_out_of_fold"],
        "gain_study": rows,
        "input_study": inputs_rows,
        "command": f"python -m estimator_lab.hybrid_ablation train --control-hz "
                   f"{control_hz:g} --steps {steps} --seeds {seeds.start} {seeds.stop}"
                   + ("" if input_study else " --no-input-study"),
        "seconds": round(time.perf_counter() - start, 1),
    }
    model = Correction(mean, scale, ws, bs, clip, threshold, gain, True, meta, dropped,
                       tuple(lags))
    model.save(MODELS_DIR / f"{HYBRID_PREFIX}{control_hz:g}hz.npz")
    return meta


# ---------------------------------------------------------------------- the ablation


def run_estimator(estimator, ep: dict, raw: bool = False
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(detected (T, 4), |F| (T, 4), residual (T, 4, 2)) over every tick: the estimate's
    ``detail.residual`` (zeros if it has none), or with ``raw`` the hybrid's uncorrected
    residual (``MomentumHybrid.detail_raw``, the observer at the hybrid's gain)."""
    estimator.reset(ep["first"], ep["robot"])
    flags, forces, residuals = [np.zeros((1, 4), bool)], [np.zeros((1, 4))], \
        [np.zeros((1, 4, 2))]
    for block in blocks_as_run(ep):
        est = estimator.run(block)
        flags.append(est.detected)
        forces.append(est.force_magnitude)
        if raw:
            residuals.append(estimator.detail_raw)
        else:
            residuals.append(getattr(est.detail, "residual",
                                     np.zeros((block.n_ticks, 4, 2))))
    return np.concatenate(flags), np.concatenate(forces), np.concatenate(residuals)


def _metrics(tally: Tally) -> dict:
    p = tally.report()["pooled"]
    keys = ("f1", "free_flagged_share", "delay_median_ms", "delay_p95_ms",
            "spearman_per_contact_median", "spearman_pooled",
            "touchdowns", "misses", "free_swing_ticks", "contact_events_for_force")
    return {k: p[k] for k in keys}


def evaluate(control_hz: float, steps: int, seeds: range, cache: Path | None) -> dict:
    from agents.rollout import TEST_SEED_BASE
    from estimator.registry import make_estimator

    if seeds.stop > TEST_SEED_BASE:
        raise SystemExit(f"evaluate on held-out seeds below the test courses {TEST_SEED_BASE}")
    if set(seeds) & set(range(*TRAINING_SEEDS)):
        raise SystemExit(f"the evaluation seeds overlap the training seeds {TRAINING_SEEDS}")
    built = {name: make_estimator(name, control_hz) for name in ESTIMATORS}
    pooled = {name: Tally(control_hz) for name in ESTIMATORS}
    spread_pooled: dict[str, list] = {k: [] for k in SPREADS}
    cells = {}
    for terrain, env_id in TERRAINS.items():
        for group in GROUPS:
            eps = episodes(seeds, control_hz, steps, (group,), env_id, cache)
            tallies = {name: Tally(control_hz) for name in ESTIMATORS}
            spread: dict[str, list] = {k: [] for k in SPREADS}
            timing = {name: 0.0 for name in ESTIMATORS}
            ticks = 0
            for ep in eps:
                cut = scored(ep)
                free = free_mask(ep, control_hz)
                ticks += int(ep["leg"][cut].shape[0])
                for name, est in built.items():
                    start = time.perf_counter()
                    flag, force, residual = run_estimator(est, ep)
                    timing[name] += time.perf_counter() - start
                    for tally in (tallies[name], pooled[name]):
                        tally.add(flag[cut], force[cut], ep["leg"][cut], ep["swing"][cut])
                    if name == "momentum-hybrid":
                        raw = run_estimator(est, ep, raw=True)[2]
                        contact = np.zeros(free.shape, bool)
                        contact[cut] = ep["leg"][cut] >= CONTACT_N
                        spread["corrected"].append(residual[free])
                        spread["raw"].append(raw[free])
                        spread["correction on free swing"].append(raw[free] - residual[free])
                        spread["correction in contact"].append(raw[contact] - residual[contact])
            for key in spread:
                spread_pooled[key] += spread[key]
            cells[f"{terrain}/{group}"] = {
                "env_id": env_id, "episodes": len(eps), "ticks": ticks,
                "metrics": {name: _metrics(t) for name, t in tallies.items()},
                "free_swing_residual": {k: _spread(np.concatenate(v))
                                        for k, v in spread.items()},
                "seconds": {k: round(v, 2) for k, v in timing.items()},
            }
    hybrid = built["momentum-hybrid"].inner
    return {
        "control_hz": control_hz, "seeds": [seeds.start, seeds.stop], "steps": steps,
        "truth": f"leg_normal >= {CONTACT_N} N (any link of the leg)",
        "cells": cells,
        "pooled": {"metrics": {name: _metrics(t) for name, t in pooled.items()},
                   "free_swing_residual": {k: _spread(np.concatenate(v))
                                           for k, v in spread_pooled.items()}},
        "thresholds": {"momentum-observer": built["momentum-observer"].threshold.tolist(),
                       "momentum-hybrid": hybrid.threshold.tolist()},
        "training": hybrid.correction.meta,
        "command": f"python -m estimator_lab.hybrid_ablation evaluate --control-hz "
                   f"{control_hz:g} --steps {steps} --seeds {seeds.start} {seeds.stop}",
    }


def _f(value, fmt="{:.3f}") -> str:
    return "-" if value is None else fmt.format(value)


def summary(result: dict) -> str:
    """The pooled comparison in words, and per cell which estimator has the best F1."""
    m = result["pooled"]["metrics"]
    parts = [f"{name} F1 {m[name]['f1']:.4f}, free {m[name]['free_flagged_share']:.2%}, "
             f"rho {m[name]['spearman_per_contact_median']:.3f}" for name in ESTIMATORS]
    best = {cell: max(ESTIMATORS, key=lambda n: data["metrics"][n]["f1"])
            for cell, data in result["cells"].items()}
    return ("Pooled: " + "; ".join(parts) + ". Best F1 per cell: "
            + ", ".join(f"{cell} {name}" for cell, name in best.items()) + ".")


def markdown(result: dict) -> str:
    lines = [
        "# Ablation: ann-ukf vs momentum-observer vs momentum-hybrid",
        "",
        f"Written by `{result['command']}` (after `{result['training']['command']}`).",
        "",
        f"{result['control_hz']:g} Hz; seeds {result['seeds'][0]}..{result['seeds'][1] - 1} "
        f"(held out: the hybrid trained and both momentum estimators calibrated on "
        f"{result['training']['data']['seeds'][0]}..{result['training']['data']['seeds'][1] - 1}"
        f"); {result['steps']} env steps per episode; flat = QuadImpactFlat-v0, mixed = "
        "QuadImpact-v0; zero / uniform random actions. All three estimators replayed "
        f"offline on the same recorded sensor blocks. Truth: {result['truth']}.",
        "",
        "F1: any-link contact F1 per tick. free: share of truly free swing ticks flagged. "
        "delay: touchdown delay median (ms). rho: per-contact Spearman of |F| vs the true "
        "normal force, median over contacts >= 20 ms.",
        "",
        summary(result),
        "",
        "| cell | estimator | F1 | free | delay ms (p95) | rho | touchdowns (missed) |",
        "|---|---|---|---|---|---|---|",
    ]
    rows = [*result["cells"].items(), ("pooled", result["pooled"])]
    for cell, data in rows:
        for name, m in data["metrics"].items():
            lines.append(f"| {cell} | {name} | {_f(m['f1'], '{:.4f}')} | "
                         f"{_f(m['free_flagged_share'], '{:.2%}')} | "
                         f"{_f(m['delay_median_ms'], '{:.1f}')} "
                         f"({_f(m['delay_p95_ms'], '{:.1f}')}) | "
                         f"{_f(m['spearman_per_contact_median'])} | "
                         f"{m['touchdowns']} ({m['misses']}) |")
    t = result["training"]
    lines += [
        "",
        "## What the network learns: residual spread (N*m, hip / knee)",
        "",
        f"raw: the observer's residual at the hybrid's gain K = {t['gain']:g} 1/s; "
        "corrected: minus the network's prediction (training rows: the shipped K's study); "
        "correction on free swing / in contact: the network's output itself on the truly free "
        "swing ticks and on the true contact ticks (a correction that grows in contact would "
        "cancel the contact's torque).",
        "",
        "| data | residual | mean abs | std | q99 abs | q999 abs |",
        "|---|---|---|---|---|---|",
    ]

    def row(label, kind, s):
        mean_abs = s.get("mean_abs")
        mean_abs = "-" if mean_abs is None else f"{mean_abs[0]:.3f} / {mean_abs[1]:.3f}"
        return (f"| {label} | {kind} | {mean_abs} | {s['std'][0]:.3f} / {s['std'][1]:.3f} | "
                f"{s['q99'][0]:.3f} / {s['q99'][1]:.3f} | "
                f"{s['q999'][0]:.3f} / {s['q999'][1]:.3f} |")

    lines.append(row("training", "raw", t["free_swing_raw"]))
    lines.append(row("training", "corrected, out of fold",
                     t["free_swing_corrected_out_of_fold"]))
    lines.append(row("training", "corrected, in sample", t["free_swing_corrected_in_sample"]))
    for cell, data in rows:
        s = data["free_swing_residual"]
        for kind in SPREADS:
            lines.append(row(cell, kind, s[kind]))
    lines += [
        "",
        "## Gain study (training seeds 1000..1019, flat, zero + random; out of fold)",
        "",
        "Each gain K: the observer's residual, the network fit on half the seeds and applied "
        "to the other half, the dead band by the rule on those corrected free swings, and the "
        "contact F1 of the result; the plain observer at the same K (its own rule) beside it. "
        "The shipped gain and inputs are the best hybrid F1.",
        "",
        "| K 1/s | hybrid inputs | hybrid F1 | hybrid free | hybrid dead band | observer F1 "
        "| observer free | observer dead band | variance explained (hip / knee) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for g in t.get("gain_study", []):
        lines.append(
            f"| {g['gain']:g} | {g.get('inputs', 'all inputs')} | {g['f1']:.4f} | "
            f"{g['free_swing_flagged']:.2%} | "
            f"{g['threshold'][0]:.2f} / {g['threshold'][1]:.2f} | {g['observer_f1']:.4f} | "
            f"{g['observer_free_swing_flagged']:.2%} | {g['observer_threshold'][0]:.2f} / "
            f"{g['observer_threshold'][1]:.2f} | {g['variance_explained_out_of_fold'][0]:.1%}"
            f" / {g['variance_explained_out_of_fold'][1]:.1%} |")
    if t.get("input_study"):
        lines += [
            "",
            f"## Input study (training seeds, K = {t['gain']:g} 1/s, out of fold)",
            "",
            "The same fit with input groups held at 0: what the network's skill rests on.",
            "",
            "| inputs | hybrid F1 | free | dead band | variance explained (hip / knee) |",
            "|---|---|---|---|---|",
        ]
        for g in t["input_study"]:
            lines.append(
                f"| {g['inputs']} | {g['f1']:.4f} | {g['free_swing_flagged']:.2%} | "
                f"{g['threshold'][0]:.2f} / {g['threshold'][1]:.2f} | "
                f"{g['variance_explained_out_of_fold'][0]:.1%} / "
                f"{g['variance_explained_out_of_fold'][1]:.1%} |")
    if t.get("lag_study"):
        lines += [
            "",
            f"## Lag study (training seeds, K = {t['gain']:g} 1/s, {t['inputs']}, out of fold)",
            "",
            "The lagged changes of dq (and of the torque) over the 500 Hz model's 1 / 2 / 4 "
            "ticks: the same times (2 / 4 / 8 ms) or the same ticks; the better F1 ships.",
            "",
            "| lags (ticks) | basis | hybrid F1 | free |",
            "|---|---|---|---|",
        ]
        for g in t["lag_study"]:
            lines.append(f"| {' / '.join(map(str, g['lags']))} | {g['basis']} | "
                         f"{g['f1']:.5f} | {g['free_swing_flagged']:.3%} |")
    thr = result["thresholds"]
    lags = t.get("lags_ticks", [1, 2, 4])
    lag_ms = " / ".join(f"{1000 * v / result['control_hz']:g}" for v in lags)
    lines += [
        "",
        f"Lagged changes over {' / '.join(map(str, lags))} ticks "
        f"({lag_ms} ms).",
        "",
        f"Dead bands (hip / knee N*m): momentum-observer {thr['momentum-observer'][0]:.3f} / "
        f"{thr['momentum-observer'][1]:.3f}, momentum-hybrid {thr['momentum-hybrid'][0]:.3f}"
        f" / {thr['momentum-hybrid'][1]:.3f}. Out-of-fold variance of the free-swing residual "
        f"explained by the network: {t['variance_explained_out_of_fold'][0]:.1%} (hip), "
        f"{t['variance_explained_out_of_fold'][1]:.1%} (knee).",
        "",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("mode", choices=("train", "evaluate"))
    parser.add_argument("--control-hz", type=float, default=500.0)
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--seeds", type=int, nargs=2, default=None, metavar=("FIRST", "STOP"))
    parser.add_argument("--cache", type=Path, default=None,
                        help="keep the recorded episodes here between runs")
    parser.add_argument("--out", type=Path, default=RESULTS_DIR)
    parser.add_argument("--no-input-study", action="store_true",
                        help="train: skip the input study (not part of the selection)")
    args = parser.parse_args(argv)
    if args.mode == "train":
        seeds = range(*(args.seeds or TRAINING_SEEDS))
        meta = train(args.control_hz, args.steps, seeds, args.cache,
                     input_study=not args.no_input_study)
        print(json.dumps({k: meta[k] for k in ("gain", "threshold",
                                                "variance_explained_out_of_fold", "seconds")}))
        return
    seeds = range(*(args.seeds or EVAL_SEEDS))
    result = evaluate(args.control_hz, args.steps, seeds, args.cache)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "results.json").write_text(json.dumps(result, indent=1) + "\n")
    (args.out / "results.md").write_text(markdown(result))
    print(markdown(result))


if __name__ == "__main__":
    main()
