"""Evaluate impact estimators against PyBullet's contact forces.

``quadimpact-report --calibration-data data/noload_calibration.npz [--control-hz 500]``
(defaults: 60 contact, 40 gentle, 60 soft and 260 contact-free episodes of 4 legs each, and
at trot speed (swings of 0.15-0.30 s) 60 contact, 60 soft and 260 contact-free episodes;
report in ``results/estimator``)

Everything runs at ``--control-hz`` (default ``quadenv.rates.CONTROL_RATE_HZ``, 500 Hz;
1000 gives the report of before the switch): the scenarios' physics and control
(``Scene(time_step=1 / control_hz)``), every estimator (``dt = 1 / control_hz``, the shipped
calibrations of that rate, ``calibration_path(model, control_hz)``), and every figure in ms
from that rate's tick; the windows given in time (``PER_CONTACT_MIN_MS``) are converted to
ticks at the rate. The model-based baseline's calibration data must be no-load data of that
rate (``quadimpact-collect --control-hz``). ``metrics.json`` records the rate
(``control_hz``): ``quadimpact-evaluate-in-env`` uses the model-based calibration only at it.
Table I (``paper``) is used as published, whatever the rate.

Runs seeded ``estimator_lab.scenarios`` episodes (seeds disjoint from the no-load data used for
training and calibration), then every estimator offline on exactly the same recordings:

* ``raw residual``: |T_m - T_p| against the calibrated no-load maximum, no filter;
* ``paper``: the paper ANN with Table I;
* ``paper ANN + calibrated``: the paper ANN with its calibrated filter;
* ``calibrated``: the extended ANN with its calibrated filter (the default estimator);
* ``model-based``: PyBullet inverse dynamics + friction instead of the ANN, same filter
  calibration procedure (the "complex dynamic model" the paper avoids).

Detection runs in the paper's swing lifecycle (reset at A, stop at the first detection);
force fidelity and per-sample F1 in continuous mode; the trot-speed contact sets count false
alarms on the trot-speed free swings. Table II's pre-collision gap of the default estimator is
split into driver noise, acceleration lag and network error (``gap_decomposition``), and the
issue's offline targets are marked met or missed. Writes ``report.md``, ``metrics.json`` and
PNG plots (the paper's Fig. 7/8 and Table II) to ``--out``.
"""

from __future__ import annotations

import argparse
import json
import math
import textwrap
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy import stats

from estimator.ann import load_pretrained
from estimator.calibrate import calibrate
from estimator.dataset import load_dataset, window_acceleration
from estimator.fileio import atomic_path, save_figure
from estimator.impact import foot_force, lever_arm_force, torque_excess
from estimator.pipeline import (
    ImpactEstimator,
    accel_window_ticks,
    calibration_path,
    load_calibration,
    raw_residual_threshold,
)
from estimator.ukf import FilterParams, paper_params
from estimator_lab.inverse_dynamics import InverseDynamicsModel
from estimator_lab.scenarios import Scenario, run_scenario
from quadenv.motor import DriverNoise
from quadenv.rates import CONTROL_RATE_HZ

CONTACT_SEED0 = 100_000  # scenario seeds: disjoint from collection seeds 0..9999
GENTLE_SEED0 = 150_000
SOFT_SEED0 = 170_000
FREE_SEED0 = 200_000
TROT_CONTACT_SEED0 = 400_000  # trot-speed sets: disjoint from the above and the tests' 300_000
TROT_SOFT_SEED0 = 420_000
TROT_FREE_SEED0 = 450_000
ONSET_FORCE = 1.0  # N: contact starts at the first tick with true normal force >= this
PER_CONTACT_MIN_MS = 10.0  # shortest contact event for the per-contact Spearman
PLOT_MIN_ONSET_MS = 100.0  # the tracking plot's swing: contact after at least this


def ms_to_ticks(ms: float, control_hz: float) -> int:
    """A time of ``ms`` in whole ticks at ``control_hz``, rounded up, at least 1: 10 ms is
    10 ticks at 1 kHz and 5 at 500 Hz."""
    return max(1, math.ceil(ms * control_hz / 1000.0 - 1e-9))


@dataclass
class Batch:
    """Episodes padded to one length: arrays (E, T, 4, ...), ``inside`` (E, T, 4) windows."""

    q: np.ndarray
    dq: np.ndarray
    ddq: np.ndarray
    measured_current: np.ndarray
    body: np.ndarray
    normal_force: np.ndarray
    foot_force: np.ndarray
    inside: np.ndarray
    episodes: list[Scenario]
    dt_ms: float = 1000.0 / CONTROL_RATE_HZ  # one tick of the episodes, ms

    @property
    def control_hz(self) -> float:
        return 1000.0 / self.dt_ms

    @classmethod
    def stack(cls, episodes: list[Scenario]) -> Batch:
        n_t = max(ep.q.shape[0] for ep in episodes)

        def pad(name: str) -> np.ndarray:
            arrs = []
            for ep in episodes:
                a = getattr(ep, name)
                # Pad by repeating the last tick: finite values the estimators can step on.
                extra = np.repeat(a[-1:], n_t - a.shape[0], axis=0)
                arrs.append(np.concatenate([a, extra], axis=0))
            return np.stack(arrs)

        ticks = np.arange(n_t)[None, :, None]
        windows = np.stack([ep.window_ticks for ep in episodes])[:, None, :]
        steps = {ep.time_step for ep in episodes}
        if len(steps) != 1:
            raise ValueError(f"episodes of different ticks in one batch: {sorted(steps)} s")
        return cls(
            q=pad("q"), dq=pad("dq"), ddq=pad("ddq"), measured_current=pad("measured_current"),
            body=pad("body"),
            normal_force=pad("normal_force"), foot_force=pad("foot_force"),
            inside=ticks < windows, episodes=episodes, dt_ms=1000.0 * steps.pop(),
        )


@dataclass
class Detector:
    """A named estimator configuration: a torque model and filter parameters (or raw)."""

    name: str
    model: object
    params: FilterParams
    raw: bool = False
    swing_params: FilterParams | None = None  # swing mode's, where it differs (``params``)


def run_detector(det: Detector, batch: Batch, mode: str) -> dict[str, np.ndarray]:
    """Step the detector over the batch; returns detected (E, T, 4), force magnitude, gaps."""
    e, n_t = batch.q.shape[:2]
    detected = np.zeros((e, n_t, 4), bool)
    force = np.zeros((e, n_t, 4))
    gap = np.zeros((e, n_t, 4, 2))
    tf = np.zeros((e, n_t, 4, 2))
    tp_all = np.zeros((e, n_t, 4, 2))
    n_body = det.model.n_inputs - 6 if det.model.n_inputs > 6 else 0
    dt = batch.dt_ms / 1000.0
    if det.raw:
        # The model's own acceleration input: the difference over its accel_window's time
        # span, in ticks at the batch's rate (as the estimator does).
        window = accel_window_ticks(getattr(det.model, "metadata", {}), dt)
        ddq = np.moveaxis(window_acceleration(np.moveaxis(batch.dq, 1, 0), window, dt), 0, 1)
        inputs = np.concatenate([batch.q, batch.dq, ddq, batch.body], axis=-1)
        inputs = inputs[..., :det.model.n_inputs]
        tp = det.model.predict_torque(inputs)
        tm = batch.measured_current * det.model.torque_per_amp
        excess = torque_excess(tm, tp, det.params.threshold)
        hit = np.any(lever_arm_force(np.abs(excess)) > 0, axis=-1)
        if mode == "swing":
            hit = np.maximum.accumulate(hit, axis=1)
        f = foot_force(batch.q, excess)
        return {"detected": hit, "force": np.hypot(f[..., 0], f[..., 1]),
                "gap": np.abs(tm - tp), "tf": tm, "tp": tp}
    params = det.swing_params if mode == "swing" and det.swing_params else det.params
    est = ImpactEstimator(det.model, params, batch_shape=(e, 4), mode=mode, dt=dt)
    est.reset(batch.q[:, 0], batch.dq[:, 0], body=batch.body[:, 0] if n_body else None)
    for t in range(n_t):
        res = est.step(batch.q[:, t], batch.dq[:, t], batch.measured_current[:, t],
                       batch.body[:, t] if n_body else None)
        detected[:, t] = res.detected
        force[:, t] = res.force_magnitude
        gap[:, t] = np.abs(res.filtered_torque - res.predicted_torque)
        tf[:, t] = res.filtered_torque
        tp_all[:, t] = res.predicted_torque
    return {"detected": detected, "force": force, "gap": gap, "tf": tf, "tp": tp_all}


def _first(mask: np.ndarray) -> np.ndarray:
    """Index of the first True along axis 1, or -1: (E, T, 4) -> (E, 4)."""
    idx = np.argmax(mask, axis=1)
    return np.where(mask.any(axis=1), idx, -1)


def detection_metrics(contact: Batch, c_out: dict, free: Batch, f_out: dict) -> dict:
    onset = _first((contact.normal_force >= ONSET_FORCE) & contact.inside)
    detect = _first(c_out["detected"] & contact.inside)
    has_contact = onset >= 0
    hit = has_contact & (detect >= onset)
    early = has_contact & (detect >= 0) & (detect < onset)
    delays = (detect - onset)[hit] * contact.dt_ms
    e_idx, l_idx = np.nonzero(hit)
    force_at_detection = contact.normal_force[e_idx, detect[hit], l_idx]
    free_alarm = _first(f_out["detected"] & free.inside) >= 0
    n_contact = int(has_contact.sum())
    return {
        "contact_swings": n_contact,
        "recall": float(hit.sum() / max(n_contact, 1)),
        "early_alarms": int(early.sum()),
        "misses": int((has_contact & (detect < 0)).sum()),
        "delay_ms_median": float(np.median(delays)) if delays.size else float("nan"),
        "delay_ms_p95": float(np.percentile(delays, 95)) if delays.size else float("nan"),
        "force_at_detection_n_median": float(np.median(force_at_detection))
        if delays.size else float("nan"),
        "free_swings": int(free_alarm.size),
        "false_alarms_per_1000": float(1000.0 * free_alarm.sum() / free_alarm.size),
    }


PER_CONTACT_MIN_TICKS = 10  # ticks at 1 kHz: ``per_contact_spearman``'s default


def per_contact_spearman(estimated: np.ndarray, true: np.ndarray, touching: np.ndarray,
                         min_ticks: int = PER_CONTACT_MIN_TICKS) -> tuple[list[float], int]:
    """Spearman's rho of estimated against true |F| within each contact event.

    Arrays are (E, T, 4); an event is one (episode, leg): its ticks are those where
    ``touching`` (true |F| >= 1 N inside the swing + hold window). Events with fewer than
    ``min_ticks`` such ticks, or a constant estimate or true force over them (rho undefined),
    are skipped. Returns (the rho of each event used, the number of events in all).
    """
    rhos = []
    e_idx, l_idx = np.nonzero(touching.any(axis=1))
    for e, leg in zip(e_idx, l_idx, strict=True):
        m = touching[e, :, leg]
        est, ref = estimated[e, m, leg], true[e, m, leg]
        if m.sum() >= min_ticks and np.ptp(est) > 0 and np.ptp(ref) > 0:
            rhos.append(float(stats.spearmanr(est, ref)[0]))
    return rhos, int(e_idx.size)


def force_metrics(contact: Batch, c_out: dict) -> dict:
    true = np.hypot(contact.foot_force[..., 0], contact.foot_force[..., 1])
    touching = (true >= ONSET_FORCE) & contact.inside
    est, ref = c_out["force"][touching], true[touching]
    per_contact, n_events = per_contact_spearman(
        c_out["force"], true, touching, ms_to_ticks(PER_CONTACT_MIN_MS, contact.control_hz))
    state_true = (contact.normal_force >= ONSET_FORCE) & contact.inside
    state_est = c_out["detected"] & contact.inside
    tp = (state_true & state_est).sum()
    precision = tp / max(state_est.sum(), 1)
    recall = tp / max(state_true.sum(), 1)
    return {
        "pearson": float(stats.pearsonr(est, ref)[0]) if np.ptp(est) > 0 else float("nan"),
        "spearman": float(stats.spearmanr(est, ref)[0]) if np.ptp(est) > 0 else float("nan"),
        "spearman_per_contact_median": float(np.median(per_contact)) if per_contact else
        float("nan"),
        "spearman_per_contact_events": [len(per_contact), n_events],
        "rmse_n": float(np.sqrt(np.mean((est - ref) ** 2))),
        "true_force_mean_n": float(ref.mean()),
        "contact_state_f1": float(2 * precision * recall / max(precision + recall, 1e-12)),
    }


def table_ii(contact: Batch, c_out: dict) -> dict:
    """Min/max |T_f - T_p| before the collision, per joint, N*cm (the paper's Table II)."""
    onset = _first((contact.normal_force >= ONSET_FORCE) & contact.inside)
    ticks = np.arange(contact.q.shape[1])[None, :, None]
    before = (ticks < np.where(onset >= 0, onset, contact.q.shape[1])[:, None, :]) & contact.inside
    gap = c_out["gap"][before] * 100.0
    return {"hip_min": float(gap[:, 0].min()), "hip_max": float(gap[:, 0].max()),
            "knee_min": float(gap[:, 1].min()), "knee_max": float(gap[:, 1].max())}


QUIET_DRIVER = DriverNoise(kind="none", level=0.0, floor_std=0.0)
GAP_PARTS = ("noise", "lag", "network", "residue")


class _ZeroTorque:
    """T_p = 0: an ``ImpactEstimator`` on it, fed a torque z, has T_f - T_p = L(z), the
    default filter applied to z alone (the gap is linear in the residual, see below)."""

    n_inputs = 4
    torque_per_amp = 1.0
    metadata: dict = {}

    def predict_torque(self, inputs: np.ndarray) -> np.ndarray:
        return np.zeros(np.shape(inputs)[:-1] + (2,))


def filter_residual(params: FilterParams, q: np.ndarray, residual: np.ndarray,
                    dt: float = 1.0 / CONTROL_RATE_HZ) -> np.ndarray:
    """T_f - T_p of a continuous-mode filter with ``params`` at tick ``dt`` (s) whose
    residual T_m - T_p is ``residual`` (E, T, 4, 2) N*m: the estimator's own kernels on a
    zero torque model."""
    e, n_t = q.shape[:2]
    est = ImpactEstimator(_ZeroTorque(), params, batch_shape=(e, 4), mode="continuous",
                          measurement="torque", backend="numpy", dt=dt)
    est.reset(q[:, 0], np.zeros_like(q[:, 0]))
    out = np.empty_like(residual)
    for t in range(n_t):
        out[:, t] = est.step(q[:, t], np.zeros_like(q[:, t]), residual[:, t]).filtered_torque
    return out


def gap_decomposition(noisy: Batch, quiet: Batch, model, params: FilterParams,
                      idm: InverseDynamicsModel, reference_gap: np.ndarray | None = None
                      ) -> dict:
    """Split the default estimator's pre-collision gap T_f - T_p into four parts, N*cm.

    ``noisy`` and ``quiet`` are the same seeded swings with the default driver noise and
    with the noise off (the reading does not act on the physics, so q and dq agree; checked).
    With k_t the torque per amp, a_b[k] = (dq[k] - dq[k-1]) / dt the acceleration the
    extended model is given, a_f[k] = (dq[k+1] - dq[k]) / dt the acceleration the current of
    tick k produces, and ID the exact fixed-base inverse dynamics + friction, the residual
    r = T_m - ANN(q, dq, a_b) is exactly the sum of

    * noise = k_t i_meas - k_t i_meas(noise off), the driver's current noise;
    * residue = k_t i_meas(noise off) - ID(q, dq, a_f), what the exact model misses (~0 on
      the hung robot: PyBullet integrates semi-implicitly, so ID with a_f is the torque);
    * lag = ID(q, dq, a_f) - ID(q, dq, a_b), the cost of the one-tick-late acceleration to
      even an exact model;
    * network = ID(q, dq, a_b) - ANN(q, dq, a_b), the network's error on its own input.

    The filter is linear in r (the gain sequence does not depend on the data), so the gap is
    the sum of the filtered parts, L(r) = sum L(part). Over pre-collision ticks (inside the
    window, before the onset, not the episode's last tick, which has no a_f), per joint:
    ``total_max`` (Table II's max |T_f - T_p| in continuous mode), ``at_max`` (each part's
    signed L(part) at the tick of ``total_max``, with the total's sign: they sum to it),
    ``alone_max`` (max |L(part)| on its own), and RMS of each; ``raw`` the same without the
    filter. ``check``: the largest |q - q_quiet| and |L(r) - reference_gap|.
    """
    dt = noisy.dt_ms / 1000.0
    k_t = model.torque_per_amp
    q, dq, a_b = noisy.q, noisy.dq, noisy.ddq.copy()
    a_b[:, 0] = 0.0  # the estimator starts at tick 0 with no earlier rate: no acceleration
    a_f = np.zeros_like(dq)
    a_f[:, :-1] = (dq[:, 1:] - dq[:, :-1]) / dt
    t_m, t_quiet = k_t * noisy.measured_current, k_t * quiet.measured_current
    inputs_b = np.concatenate([q, dq, a_b], axis=-1)
    tp = model.predict_torque(np.concatenate([inputs_b, noisy.body], axis=-1)
                              [..., :model.n_inputs])
    id_b = idm.predict_torque(inputs_b)
    id_f = idm.predict_torque(np.concatenate([q, dq, a_f], axis=-1))
    parts = {"noise": t_m - t_quiet, "lag": id_f - id_b, "network": id_b - tp,
             "residue": t_quiet - id_f}
    onset = _first((noisy.normal_force >= ONSET_FORCE) & noisy.inside)
    n_t = q.shape[1]
    ticks = np.arange(n_t)[None, :, None]
    lengths = np.array([ep.q.shape[0] for ep in noisy.episodes])[:, None, None]
    before = ((ticks < np.where(onset >= 0, onset, n_t)[:, None, :]) & noisy.inside
              & (ticks < lengths - 1))
    total = filter_residual(params, q, t_m - tp, dt)
    filtered = {k: filter_residual(params, q, v, dt) for k, v in parts.items()}
    result = {"ticks": int(before.sum()), "check": {
        "max_abs_q_difference": float(np.abs(q - quiet.q).max()),
        "max_abs_dq_difference": float(np.abs(dq - quiet.dq).max()),
        "max_abs_sum_minus_total_ncm": float(100 * np.abs(sum(filtered.values()) - total)
                                             [before].max()),
    }}
    if reference_gap is not None:
        result["check"]["max_abs_total_minus_estimator_ncm"] = float(
            100 * np.abs(total - reference_gap)[before].max())
    for label, tot, part in (("filtered", total, filtered), ("raw", t_m - tp, parts)):
        per_joint = {}
        for j, joint in enumerate(("hip", "knee")):
            g = tot[..., j][before] * 100.0
            worst = int(np.argmax(np.abs(g)))
            sign = np.sign(g[worst])
            per_joint[joint] = {
                "total_max": float(np.abs(g[worst])),
                "total_rms": float(np.sqrt(np.mean(g ** 2))),
                "at_max": {k: float(sign * v[..., j][before][worst] * 100) for k, v in
                           part.items()},
                "alone_max": {k: float(np.abs(v[..., j][before]).max() * 100) for k, v in
                              part.items()},
                "rms": {k: float(np.sqrt(np.mean((v[..., j][before] * 100) ** 2))) for k, v
                        in part.items()},
            }
        result[label] = per_joint
    return result


def build_detectors(calibration_data: Path | None, control_hz: float = CONTROL_RATE_HZ
                    ) -> tuple[list[Detector], dict]:
    """The report's detectors with the shipped calibrations at ``control_hz``; the
    model-based one calibrated on ``calibration_data`` (no-load data of that rate)."""
    body, extended, paper = (load_pretrained(name) for name in ("body", "extended", "paper"))
    body_cal = load_calibration(calibration_path("body", control_hz))
    ext_cal = load_calibration(calibration_path("extended", control_hz))
    paper_cal = load_calibration(calibration_path("paper", control_hz))
    # The raw detector thresholds |T_m - T_p| at the calibration's largest no-load raw
    # residual, with the same 1.1 margin; it runs no filter, so its sigmas are unused.
    raw_thr = raw_residual_threshold(calibration_path("body", control_hz))
    raw_params = FilterParams((1.0, 1.0), (1.0, 1.0), tuple(raw_thr))
    fixed = load_calibration(calibration_path("body", control_hz), rule="fixed")
    info = {}
    detectors = [
        Detector("raw residual (body ANN, no filter)", body, raw_params, raw=True),
        Detector("paper (paper ANN + Table I)", paper, paper_params()),
        Detector("paper ANN + calibrated filter", paper, paper_cal),
        Detector("extended ANN (hung robot only) + calibrated filter", extended, ext_cal),
        Detector("body ANN + calibrated filter, fixed threshold", body, fixed),
        Detector("body ANN + calibrated filter, state-dependent threshold", body, body_cal),
        Detector(DEFAULT, body, body_cal, swing_params=fixed),
    ]
    if calibration_data is not None:
        idm = InverseDynamicsModel()
        dataset = load_dataset(calibration_data)
        data_hz = float(dataset.metadata.get("control_rate_hz") or 1000.0)
        if abs(data_hz - control_hz) > 1e-6 * control_hz:
            raise ValueError(f"{calibration_data} is no-load data at {data_hz:g} Hz; the "
                             f"report runs at {control_hz:g} Hz (collect it with "
                             f"quadimpact-collect --control-hz {control_hz:g})")
        id_params, summary = calibrate(idm, dataset)
        info["model_based_calibration"] = {"filter": id_params.to_dict(), **summary}
        detectors.append(Detector("model-based (PyBullet ID + calibrated filter)", idm,
                                  id_params))
    return detectors, info


SEED0 = {"contact": CONTACT_SEED0, "gentle": GENTLE_SEED0, "soft": SOFT_SEED0,
         "free": FREE_SEED0, "trot_contact": TROT_CONTACT_SEED0, "trot_soft": TROT_SOFT_SEED0,
         "trot_free": TROT_FREE_SEED0}
FREE_SET = {"contact": "free", "gentle": "free", "soft": "free", "trot_contact": "trot_free",
            "trot_soft": "trot_free"}  # each contact set's false alarms: these free swings
DECOMPOSED = ("contact", "trot_contact")  # Table II and its decomposition
# ImpactEstimator.from_pretrained's threshold="auto": state-dependent in continuous mode,
# fixed in the swing lifecycle.
DEFAULT = "calibrated (body ANN; state-dependent threshold, fixed in swing mode) [default]"


def simulate(counts: dict[str, int], log=print, control_hz: float = CONTROL_RATE_HZ
             ) -> tuple[dict[str, Batch], float]:
    """Run ``counts[kind]`` seeded episodes of each scenario kind at ``control_hz``."""
    start = time.perf_counter()
    batches = {
        kind: Batch.stack([run_scenario(SEED0[kind] + i, kind, control_hz=control_hz)
                           for i in range(n)])
        for kind, n in counts.items() if n > 0
    }
    elapsed = time.perf_counter() - start
    log(f"simulated {counts} episodes (x4 legs) in {elapsed:.0f} s")
    return batches, elapsed


def evaluate(counts: dict[str, int], calibration_data: Path | None, log=print,
             control_hz: float = CONTROL_RATE_HZ) -> dict:
    """Metrics of every detector on each contact set (contact, gentle, soft; trot_contact,
    trot_soft) against its free set (``FREE_SET``), Table II's decomposition, the targets,
    all at ``control_hz``."""
    wall0 = time.perf_counter()
    batches, sim_seconds = simulate(counts, log, control_hz)
    frees = {k: batches.pop(k) for k in set(FREE_SET.values()) if k in batches}
    batches = {k: b for k, b in batches.items() if FREE_SET[k] in frees}
    detectors, info = build_detectors(calibration_data, control_hz)
    results = {
        "control_hz": float(control_hz), "tick_ms": 1000.0 / control_hz,
        "episodes": {k: {"count": n, "seeds": [SEED0[k], SEED0[k] + n - 1]}
                     for k, n in counts.items() if n > 0},
        "simulation_seconds": sim_seconds, "sets": {k: {} for k in batches}, **info,
    }
    traces, default_gaps = {}, {}
    for det in detectors:
        t0 = time.perf_counter()
        f_swings = {k: run_detector(det, b, "swing") for k, b in frees.items()}
        for kind, contact in batches.items():
            c_swing = run_detector(det, contact, "swing")
            c_cont = run_detector(det, contact, "continuous")
            free, f_swing = frees[FREE_SET[kind]], f_swings[FREE_SET[kind]]
            row = detection_metrics(contact, c_swing, free, f_swing)
            row.update(force_metrics(contact, c_cont))
            row["table_ii_ncm"] = table_ii(contact, c_swing)
            results["sets"][kind][det.name] = row
            if det.name.startswith("calibrated"):
                traces[kind] = (contact, c_cont, det.name)
            if det.name == DEFAULT and kind in DECOMPOSED:
                default_gaps[kind] = (det, c_cont["tf"] - c_cont["tp"])
            log(f"  [{kind}] {det.name}: recall {row['recall']:.3f}, FA/1000 "
                f"{row['false_alarms_per_1000']:.1f}, delay {row['delay_ms_median']:.0f}/"
                f"{row['delay_ms_p95']:.0f} ms, force at detection "
                f"{row['force_at_detection_n_median']:.0f} N, spearman {row['spearman']:.3f}")
        log(f"    ({time.perf_counter() - t0:.0f} s)")
    t0 = time.perf_counter()
    results["table_ii_decomposition"] = decompose_sets(batches, default_gaps, control_hz)
    results["decomposition_seconds"] = time.perf_counter() - t0
    log(f"  Table II decomposition ({results['decomposition_seconds']:.0f} s)")
    results["targets"] = check_targets(results["sets"])
    results["wall_seconds"] = time.perf_counter() - wall0
    results["_traces"] = traces
    return results


def decompose_sets(batches: dict[str, Batch], default_gaps: dict,
                   control_hz: float = CONTROL_RATE_HZ) -> dict:
    """``gap_decomposition`` of the hung-robot model's gap (``extended`` + its calibration,
    the paper's method) on each set of ``DECOMPOSED``, on the exact joint state: only there
    is the inverse dynamics exact (its residue ~0), so only there do the parts add up. The
    swings are the same seeds run again with ideal sensors, with the driver's noise and
    with ``QUIET_DRIVER``."""
    out = {}
    idm = InverseDynamicsModel()
    hung = Detector("extended", load_pretrained("extended"),
                    load_calibration(calibration_path("extended", control_hz)))
    try:
        for kind in default_gaps:
            seeds = [(ep.seed, ep.kind) for ep in batches[kind].episodes]
            noisy = Batch.stack([run_scenario(s, k, sensors=None, control_hz=control_hz)
                                 for s, k in seeds])
            quiet = Batch.stack([run_scenario(s, k, noise=QUIET_DRIVER, sensors=None,
                                              control_hz=control_hz) for s, k in seeds])
            c_cont = run_detector(hung, noisy, "continuous")
            out[kind] = gap_decomposition(noisy, quiet, hung.model, hung.params, idm,
                                          c_cont["tf"] - c_cont["tp"])
    finally:
        idm.close()
    return out


# The offline targets for the default estimator: (set, metric, bound, "<=" | ">=").
TARGETS = [
    ("trot_contact", "recall", 0.99, ">="),
    ("trot_soft", "recall", 0.99, ">="),
    ("trot_contact", "false_alarms_per_1000", 1.0, "<="),
    ("trot_soft", "delay_ms_median", 5.0, "<="),
    ("trot_soft", "delay_ms_p95", 15.0, "<="),
    ("trot_soft", "force_at_detection_n_median", 15.0, "<="),
    ("trot_soft", "spearman_per_contact_median", 0.8, ">="),
    ("soft", "delay_ms_median", 5.0, "<="),
    ("soft", "delay_ms_p95", 15.0, "<="),
    ("soft", "force_at_detection_n_median", 15.0, "<="),
    ("soft", "spearman_per_contact_median", 0.8, ">="),
]


def check_targets(sets: dict) -> list[dict]:
    """Each ``TARGETS`` entry with the default estimator's figure and met (NaN: missed)."""
    rows = []
    for kind, metric, bound, op in TARGETS:
        if kind not in sets or DEFAULT not in sets[kind]:
            continue
        value = sets[kind][DEFAULT][metric]
        met = bool(value >= bound if op == ">=" else value <= bound)  # NaN compares False
        rows.append({"set": kind, "metric": metric, "target": f"{op} {bound:g}",
                     "value": value, "met": met})
    return rows


SET_TITLES = {
    "contact": "Paper experiment: B 460 mm below the hip, under the ground, obstacles in the path",
    "gentle": "Gentle touchdown: B 2-15 mm below the surface, no obstacles",
    "soft": "Compliant ground: the paper experiment on 3-20 kN/m terrain (forces ramp up)",
    "trot_contact": "Trot speed (swings 0.15-0.30 s): the paper experiment",
    "trot_soft": "Trot speed (swings 0.15-0.30 s): compliant ground",
}


def write_report(results: dict, out: Path) -> None:
    traced = results.pop("_traces")
    out.mkdir(parents=True, exist_ok=True)
    with atomic_path(out / "metrics.json", suffix=".json") as tmp:
        tmp.write_text(json.dumps(results, indent=1) + "\n")
    eps = results["episodes"]
    rate = results.get("control_hz", 1000.0)
    flag = "" if rate == CONTROL_RATE_HZ else f" --control-hz {rate:g}"
    lines = [
        "# Impact estimator against PyBullet's contact forces",
        "",
        f"`quadimpact-report{flag}"
        + (" --calibration-data <no-load data at that rate>"
           if "model_based_calibration" in results else "")
        + f"`: every scenario, estimator and calibration at {rate:g} Hz (a tick of "
        f"{1000.0 / rate:g} ms); wall time {results.get('wall_seconds', 0):.0f} s.",
        "Episodes (4 legs each, seeds inclusive): "
        + ", ".join(f"{k} {v['count']} (seeds {v['seeds'][0]}..{v['seeds'][1]})"
                    for k, v in eps.items()) + ".",
        "Detection runs in the paper's swing lifecycle (reset at A, stop at the first "
        "detection), false alarms on the contact-free swings; force fidelity and per-sample "
        "contact F1 in continuous mode. Contact onset: first tick with true normal force "
        f">= {ONSET_FORCE:g} N; an alarm before it is an early alarm, not a hit.",
        "The trot-speed sets (swings 0.15-0.30 s instead of 0.3-0.7 s, every other range the "
        "same) count false alarms on the trot-speed free swings. Spearman per contact: the "
        "median over contact events (one episode's leg; its ticks with true |F| >= "
        f"{ONSET_FORCE:g} N) of Spearman's rho between estimated and true |F| within the event; "
        f"events shorter than {PER_CONTACT_MIN_MS:g} ms "
        f"({ms_to_ticks(PER_CONTACT_MIN_MS, rate)} ticks) or with a constant estimate are "
        "skipped (the default estimator's count is given under each table).",
    ]
    for kind, rows in results["sets"].items():
        lines += [
            "", f"## {SET_TITLES.get(kind, kind)}", "",
            "| estimator | recall | early alarms | FA / 1000 free swings | delay median (ms) | "
            "delay p95 (ms) | true force at detection, median (N) | Pearson | Spearman | "
            "Spearman per contact (median) | RMSE (N) | contact F1 |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|",
        ]
        for name, r in rows.items():
            lines.append(
                f"| {name} | {r['recall']:.3f} | {r['early_alarms']} | "
                f"{r['false_alarms_per_1000']:.1f} | {r['delay_ms_median']:.0f} | "
                f"{r['delay_ms_p95']:.0f} | {r['force_at_detection_n_median']:.1f} | "
                f"{r['pearson']:.3f} | {r['spearman']:.3f} | "
                f"{r['spearman_per_contact_median']:.3f} | {r['rmse_n']:.1f} | "
                f"{r['contact_state_f1']:.3f} |"
            )
        if DEFAULT in rows and "spearman_per_contact_events" in rows[DEFAULT]:
            used, n_events = rows[DEFAULT]["spearman_per_contact_events"]
            lines += ["", f"Default estimator: Spearman per contact over {used} of {n_events} "
                      "contact events."]
    if "contact" in results["sets"]:
        lines += ["", "## Table II (simulation): min / max |T_f - T_p| before the collision, "
                  "N*cm", "", "| estimator | hip min | hip max | knee min | knee max |",
                  "|---|---|---|---|---|"]
        for name, r in results["sets"]["contact"].items():
            t = r["table_ii_ncm"]
            lines.append(f"| {name} | {t['hip_min']:.4f} | {t['hip_max']:.4f} | "
                         f"{t['knee_min']:.4f} | {t['knee_max']:.4f} |")
        lines += ["", "Paper, Table II: simulation 0 / 2.2558 (both joints); experiment "
                  "0.0023 / 5.0253 (hip), 0.0020 / 3.7677 (knee)."]
    if "trot_contact" in results["sets"]:
        lines += ["", "Trot speed, the same table (swing lifecycle: after an early alarm the "
                  "gap is held, so the max is that of the ticks up to the alarm):", "",
                  "| estimator | hip min | hip max | knee min | knee max |",
                  "|---|---|---|---|---|"]
        for name, r in results["sets"]["trot_contact"].items():
            t = r["table_ii_ncm"]
            lines.append(f"| {name} | {t['hip_min']:.4f} | {t['hip_max']:.4f} | "
                         f"{t['knee_min']:.4f} | {t['knee_max']:.4f} |")
    lines += decomposition_lines(results.get("table_ii_decomposition", {}))
    lines += target_lines(results.get("targets", []))
    for kind, figure in (("contact", "fig7_tracking.png"), ("soft", "fig8_soft_ground.png")):
        if kind in traced:
            plot_tracking(*traced[kind], out / figure)
            lines += ["", f"{SET_TITLES[kind]}, one swing:", "", f"![{kind}]({figure})"]
    with atomic_path(out / "report.md", suffix=".md") as tmp:
        tmp.write_text("\n".join(lines) + "\n")


PART_TITLES = {"noise": "driver noise", "lag": "acceleration lag",
               "network": "network", "residue": "exact-model residue"}


def decomposition_lines(decomp: dict) -> list[str]:
    """Markdown for ``gap_decomposition`` results, one block per set."""
    if not decomp:
        return []
    lines = [
        "", "## Table II decomposition: where the hung-robot model's pre-collision gap "
        "comes from", "",
        "On the exact joint state (ideal sensors: only there is the inverse dynamics exact), "
        "the residual r = T_m - ANN(q, dq, a_b) of the extended model (the paper's method, "
        "learned on the hung robot) is split exactly into four parts, each run "
        "through its calibrated filter on its own; the filter is linear in "
        "r, so the filtered parts sum to T_f - T_p. a_b[k] = (dq[k] - dq[k-1]) / dt is the "
        "model's acceleration input, a_f[k] = (dq[k+1] - dq[k]) / dt the acceleration the "
        "current of tick k drives, ID PyBullet's exact fixed-base inverse dynamics plus the "
        "motor's friction law, T_q the measured torque of the same swings re-run with the "
        "driver noise off (DriverNoise kind 'none', no floor):",
        "",
        "* driver noise = T_m - T_q;",
        "* acceleration lag = ID(q, dq, a_f) - ID(q, dq, a_b): what the late input costs an "
        "exact model;",
        "* network = ID(q, dq, a_b) - ANN(q, dq, a_b): the network's error on its own input;",
        "* exact-model residue = T_q - ID(q, dq, a_f) (zero up to rounding on the hung robot).",
        "",
        "Ticks: inside the window, before the contact onset, not an episode's last tick. "
        "'at the max' is each part's signed filtered value at the tick and joint of the "
        "largest |T_f - T_p| (sign taken so that the total is positive; the parts sum to it); "
        "'alone' the largest |filtered part| anywhere; RMS over all those ticks. The total is "
        "the continuous-mode gap, equal to Table II's swing-mode max when no early alarm "
        "freezes the filter. 'raw' is the same without the filter (the raw-residual detector). "
        "N*cm.",
    ]
    for kind, d in decomp.items():
        chk = d["check"]
        lines += ["", f"**{SET_TITLES.get(kind, kind)}** ({d['ticks']} leg-ticks; "
                  f"noise-off re-run: max |dq difference| {chk['max_abs_dq_difference']:.1e} "
                  f"rad/s; parts sum to the total within {chk['max_abs_sum_minus_total_ncm']:.1e}"
                  + (f", total matches the estimator's gap within "
                     f"{chk['max_abs_total_minus_estimator_ncm']:.1e}"
                     if "max_abs_total_minus_estimator_ncm" in chk else "") + " N*cm)", "",
                  "| signal | joint | total max | " + " | ".join(
                      f"{PART_TITLES[p]} at the max" for p in GAP_PARTS) + " | " + " | ".join(
                      f"{PART_TITLES[p]} alone" for p in GAP_PARTS) + " | total RMS | " +
                  " | ".join(f"{PART_TITLES[p]} RMS" for p in GAP_PARTS) + " |",
                  "|---|---|" + "---|" * (2 + 3 * len(GAP_PARTS))]
        for label in ("filtered", "raw"):
            for joint, r in d[label].items():
                lines.append(
                    f"| {'T_f - T_p' if label == 'filtered' else 'T_m - T_p (raw)'} | {joint} | "
                    f"{r['total_max']:.2f} | "
                    + " | ".join(f"{r['at_max'][p]:.2f}" for p in GAP_PARTS) + " | "
                    + " | ".join(f"{r['alone_max'][p]:.2f}" for p in GAP_PARTS) + " | "
                    + f"{r['total_rms']:.2f} | "
                    + " | ".join(f"{r['rms'][p]:.2f}" for p in GAP_PARTS) + " |")
    return lines


def target_lines(targets: list[dict]) -> list[str]:
    """Markdown for ``check_targets``."""
    if not targets:
        return []
    lines = ["", "## The issue's offline targets (default estimator, default sensors, unseen "
             "seeds)", "", "| set | metric | target | measured | status |", "|---|---|---|---|---|"]
    for t in targets:
        lines.append(f"| {t['set']} | {t['metric']} | {t['target']} | {t['value']:.3g} | "
                     f"{'met' if t['met'] else '**missed**'} |")
    return lines


def plot_tracking(contact: Batch, tr: dict, name: str, path: Path) -> None:
    """Measured, predicted and filtered torque over one contact swing with the true normal
    force on a second axis (the paper's Fig. 7/8)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    onset = _first((contact.normal_force >= ONSET_FORCE) & contact.inside)
    e, leg = np.argwhere(onset * contact.dt_ms > PLOT_MIN_ONSET_MS)[0]
    window = contact.episodes[e].window_ticks[leg]
    t = np.arange(window) * contact.dt_ms
    torque_per_amp = load_pretrained("extended").torque_per_amp
    fig, axes = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for j, joint in enumerate(("hip", "knee")):
        ax = axes[j]
        ax.plot(t, contact.measured_current[e, :window, leg, j] * torque_per_amp, lw=0.6,
                color="0.6", label="measured T_m")
        ax.plot(t, tr["tp"][e, :window, leg, j], label="predicted T_p (ANN)")
        ax.plot(t, tr["tf"][e, :window, leg, j], label="filtered T_f (UKF)")
        ax.set_ylabel(f"{joint} torque (N m)")
        ax2 = ax.twinx()
        ax2.plot(t, contact.normal_force[e, :window, leg], color="k", ls="--", lw=0.8,
                 label="true normal force")
        ax2.set_ylabel("normal force (N)")
        ax.axvline(onset[e, leg] * contact.dt_ms, color="r", lw=0.8)
        if j == 0:
            ax.legend(loc="upper left", fontsize=8)
            ax2.legend(loc="upper right", fontsize=8)
    axes[-1].set_xlabel("time since swing start (ms)")
    # an estimator's name can be longer than the figure is wide
    fig.suptitle(textwrap.fill(f"{name}: episode seed {contact.episodes[e].seed}, leg {leg}",
                               width=90), fontsize=10)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--contact-episodes", type=int, default=60)
    parser.add_argument("--gentle-episodes", type=int, default=40)
    parser.add_argument("--soft-episodes", type=int, default=60)
    parser.add_argument("--free-episodes", type=int, default=260)
    parser.add_argument("--trot-contact-episodes", type=int, default=60,
                        help="trot-speed swings (0.15-0.30 s) into ground and obstacles")
    parser.add_argument("--trot-soft-episodes", type=int, default=60,
                        help="trot-speed swings onto compliant ground")
    parser.add_argument("--trot-free-episodes", type=int, default=260,
                        help="trot-speed contact-free swings (false alarms of both trot sets)")
    parser.add_argument("--calibration-data", type=Path, default=None,
                        help="no-load dataset to calibrate the model-based baseline, "
                             "collected at --control-hz (omit to skip that baseline)")
    parser.add_argument("--control-hz", type=float, default=CONTROL_RATE_HZ,
                        help="control (= physics) rate of the scenarios and every estimator, "
                             f"Hz (default {CONTROL_RATE_HZ:g}); the calibrations at that rate")
    parser.add_argument("--out", type=Path, default=Path("results/estimator"))
    args = parser.parse_args(argv)
    counts = {"contact": args.contact_episodes, "gentle": args.gentle_episodes,
              "soft": args.soft_episodes, "free": args.free_episodes,
              "trot_contact": args.trot_contact_episodes, "trot_soft": args.trot_soft_episodes,
              "trot_free": args.trot_free_episodes}
    if not 100.0 <= args.control_hz <= 2000.0:
        parser.error("--control-hz must be in [100, 2000] Hz")
    results = evaluate(counts, args.calibration_data, control_hz=args.control_hz)
    write_report(results, args.out)
    print(f"wrote {args.out / 'report.md'}")


if __name__ == "__main__":
    main()
