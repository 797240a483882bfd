"""Does the contact information have value, without RL? A scripted controller on the event
env (``QuadImpactEvents-v0``), run with the blind, estimated and true channels on the same
courses.

    quadimpact-scripted [--episodes 100] [--terrains flat steps obstacles mixed]
                        [--channels blind estimated true] [--workers 2] [--leveling]
                        [--estimators momentum-observer ann-ukf ...] [--out results/scripted]

The controller is ``quadenv.scripted.ScriptedController`` (its rules are described
there): the nominal trot with the event gait's default reflexes, a heading hold from the
gyro in every arm, and with a contact channel high swings after a collision
(``--terrain-following``: also touchdown offsets that follow the detected heights; off by
default, it cost success on 16 trial courses, docs/studies/scripted.md).
``--estimators`` runs the estimated channel once per named estimator
(``estimator.registry``), as the arms ``estimated`` (the default estimator; ``results.json``
names it) and ``estimated[NAME]``, on the same courses. Courses: seeds
``SCRIPTED_SEED_BASE + i``, used nowhere else. Per terrain and channel: success, falls,
distance and the peak true contact force on any link, with 95 % bootstrap intervals over
courses, and paired bootstrap intervals of the differences between channels (the same
courses). Writes ``results.json`` and ``results.md`` to ``--out``.
"""

from __future__ import annotations

import argparse
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import gymnasium as gym
import numpy as np

from estimator.fileio import write_results
from estimator.registry import DEFAULT_ESTIMATOR, estimator_names
from quadenv.scripted import ScriptedController
from studies.common import SCRIPTED_SEED_BASE, SPAWN, TERRAIN_ENVS, TERRAINS
from studies.stats import bootstrap_interval

METRICS = ("success", "fall", "distance", "peak_force")
_ENVS: dict = {}


def arm_name(channel: str, estimator: str = DEFAULT_ESTIMATOR) -> str:
    """The arm of ``channel`` fed by ``estimator``: ``estimated`` for the default
    estimator, ``estimated[NAME]`` for another (``estimator.registry``)."""
    if channel != "estimated" or estimator == DEFAULT_ESTIMATOR:
        return channel
    return f"estimated[{estimator}]"


def arm_channel(arm: str) -> tuple[str, str]:
    """(the env's channel, the estimator's registered name) of an arm (``arm_name``)."""
    if arm.startswith("estimated[") and arm.endswith("]"):
        return "estimated", arm[len("estimated["):-1]
    return arm, DEFAULT_ESTIMATOR


def run_course(terrain: str, channel: str, seed: int, terrain_following: bool = False,
               leveling: bool = False) -> dict:
    """One episode of the scripted controller on the arm ``channel`` (``arm_name``: the
    estimated channel may name its estimator; ``leveling``: the env's IMU leveling reflex
    on, ``quadenv.leveling``); its outcome as a plain dict."""
    env_id = TERRAIN_ENVS[terrain]
    key = (env_id, channel, leveling)
    if key not in _ENVS:
        env_channel, estimator = arm_channel(channel)
        _ENVS[key] = gym.make(f"quadenv:{env_id}", channel=env_channel, leveling=leveling,
                              estimator=estimator)
    env = _ENVS[key]
    obs, info = env.reset(seed=seed)
    controller = ScriptedController(env.unwrapped.layout, arm_channel(channel)[0],
                                    env.unwrapped.dt,
                                    terrain_following=terrain_following)
    start, peak, steps = info["x_position"], 0.0, 0
    counts = dict.fromkeys(("early_touchdowns", "late_touchdowns", "collisions"), 0)
    while True:
        obs, _, terminated, truncated, info = env.step(controller(obs))
        steps += 1
        peak = max(peak, float(info["true_leg_normal_force"].max()))
        for name in counts:
            counts[name] += int(info[name].sum())
        if terminated or truncated:
            break
    return {"terrain": terrain, "channel": channel, "seed": seed,
            "success": float(info["is_success"]), "fall": float(bool(info["fall"])),
            "distance": float(info["x_position"] - start), "peak_force": peak,
            "steps": steps, **counts}


def summarise(rows: list[dict], channels: tuple[str, ...]) -> dict:
    """Per terrain: each channel's metrics with intervals, and the paired differences."""
    out = {}
    for terrain in sorted({r["terrain"] for r in rows}, key=TERRAINS.index):
        by_channel = {c: sorted((r for r in rows if r["terrain"] == terrain
                                 and r["channel"] == c), key=lambda r: r["seed"])
                      for c in channels}
        entry = {"courses": len(by_channel[channels[0]]), "channels": {}, "differences": {}}
        for channel, runs in by_channel.items():
            entry["channels"][channel] = {
                m: bootstrap_interval(np.array([r[m] for r in runs])) for m in METRICS}
            for name in ("early_touchdowns", "late_touchdowns", "collisions"):
                entry["channels"][channel][name] = float(np.mean([r[name] for r in runs]))
        others = [c for c in channels if c.startswith("estimated[")]
        pairs = [("estimated", "blind"), ("true", "blind"), ("estimated", "true")]
        pairs += [(c, b) for c in others for b in ("blind", "estimated", "true")]
        for a, b in pairs:
            if a in by_channel and b in by_channel:
                seeds_a = [r["seed"] for r in by_channel[a]]
                if seeds_a != [r["seed"] for r in by_channel[b]]:
                    raise RuntimeError(f"{terrain}: {a} and {b} ran different courses")
                entry["differences"][f"{a} - {b}"] = {
                    m: bootstrap_interval(np.array([r[m] for r in by_channel[a]]),
                                          paired_with=np.array([r[m] for r in by_channel[b]]))
                    for m in ("success", "fall", "distance")}
        out[terrain] = entry
    return out


def targets(summary: dict) -> list[dict]:
    """The issue's targets for the estimated channel, each with its measured figure."""
    rows = []
    for terrain in ("steps", "mixed"):
        if terrain not in summary or "estimated - blind" not in summary[terrain]["differences"]:
            continue
        ch = summary[terrain]["channels"]
        gain = summary[terrain]["differences"]["estimated - blind"]["success"]
        apart = ch["estimated"]["success"][1] > ch["blind"]["success"][2]
        rows.append({"terrain": terrain, "target": "success >= blind + 0.20, intervals apart",
                     "measured": f"{gain[0]:+.2f} (paired 95 % [{gain[1]:+.2f}, "
                                 f"{gain[2]:+.2f}]), intervals "
                                 f"{'apart' if apart else 'overlap'}",
                     "met": bool(gain[0] >= 0.20 and apart)})
        if "true" in ch:
            gap = ch["true"]["success"][0] - ch["estimated"]["success"][0]
            rows.append({"terrain": terrain, "target": "success within 0.10 of true",
                         "measured": f"true - estimated = {gap:+.2f}",
                         "met": bool(gap <= 0.10)})
    if "steps" in summary and "estimated" in summary["steps"]["channels"]:
        falls = summary["steps"]["channels"]["estimated"]["fall"][0]
        rows.append({"terrain": "steps", "target": "falls <= 0.10",
                     "measured": f"{falls:.2f}", "met": bool(falls <= 0.10)})
    return rows


def markdown(results: dict) -> str:
    def cell(v, fmt):
        return f"{fmt.format(v[0])} [{fmt.format(v[1])}, {fmt.format(v[2])}]"

    lines = ["# Scripted controller: blind vs estimated vs true contact channel", "",
             f"Command: `{results['command']}`. {results['episodes']} courses per terrain "
             f"(seeds {SCRIPTED_SEED_BASE}..{SCRIPTED_SEED_BASE + results['episodes'] - 1}), "
             f"the same courses for every channel; wall time {results['wall_seconds']:.0f} s "
             f"on {results['workers']} "
             f"worker{'s' * (results['workers'] != 1)}. "
             "Mean [95 % bootstrap interval over courses]; "
             "peak force: the largest true normal force on any link of a leg in the episode. "
             f"Arm `estimated`: the default estimator, "
             f"`{results.get('default_estimator', 'ann-ukf')}`; `estimated[NAME]`: another.",
             "", "| terrain | channel | success | falls | distance (m) | peak force (N) | "
             "collisions / episode | early / late touchdowns |",
             "|---|---|---|---|---|---|---|---|"]
    for terrain, entry in results["summary"].items():
        for channel, m in entry["channels"].items():
            lines.append(
                f"| {terrain} | {channel} | {cell(m['success'], '{:.2f}')} | "
                f"{cell(m['fall'], '{:.2f}')} | {cell(m['distance'], '{:.2f}')} | "
                f"{cell(m['peak_force'], '{:.0f}')} | {m['collisions']:.1f} | "
                f"{m['early_touchdowns']:.1f} / {m['late_touchdowns']:.1f} |")
    lines += ["", "Paired differences over the same courses (mean [95 % bootstrap]):", "",
              "| terrain | difference | success | falls | distance (m) |", "|---|---|---|---|---|"]
    for terrain, entry in results["summary"].items():
        for name, d in entry["differences"].items():
            lines.append(f"| {terrain} | {name} | {cell(d['success'], '{:+.2f}')} | "
                         f"{cell(d['fall'], '{:+.2f}')} | {cell(d['distance'], '{:+.2f}')} |")
    lines += ["", "Targets (estimated channel):", "", "| terrain | target | measured | met |",
              "|---|---|---|---|"]
    lines += [f"| {t['terrain']} | {t['target']} | {t['measured']} | "
              f"{'yes' if t['met'] else '**no**'} |" for t in results["targets"]]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--episodes", type=int, default=100, help="courses per terrain")
    parser.add_argument("--terrains", nargs="+", default=list(TERRAINS), choices=TERRAINS)
    parser.add_argument("--channels", nargs="+", default=["blind", "estimated", "true"],
                        choices=("blind", "currents", "estimated", "true"))
    parser.add_argument("--estimators", nargs="+", default=[DEFAULT_ESTIMATOR],
                        help="the estimated channel once per registered estimator "
                             f"(estimator.registry; default {DEFAULT_ESTIMATOR}): arms "
                             "'estimated' (the default one) and 'estimated[NAME]'")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--terrain-following", action="store_true",
                        help="also follow the detected touchdown heights (off: measured to "
                             "cost success, docs/studies/scripted.md)")
    parser.add_argument("--leveling", action="store_true",
                        help="walk with the env's IMU leveling reflex on (quadenv.leveling)")
    parser.add_argument("--out", type=Path, default=Path("results/scripted"))
    args = parser.parse_args(argv)
    if args.episodes < 2:
        parser.error("--episodes must be >= 2 (an interval needs two courses)")
    unknown = set(args.estimators) - set(estimator_names())
    if unknown:
        parser.error(f"unknown estimators {sorted(unknown)}; registered: "
                     f"{', '.join(estimator_names())}")
    arms = [arm_name(c, e) for c in args.channels
            for e in (args.estimators if c == "estimated" else [DEFAULT_ESTIMATOR])]
    tasks = [(t, c, SCRIPTED_SEED_BASE + i, args.terrain_following, args.leveling)
             for t in args.terrains
             for c in arms for i in range(args.episodes)]
    start = time.perf_counter()
    print(f"{len(tasks)} episodes on {args.workers} workers")
    rows = []
    with ProcessPoolExecutor(args.workers, mp_context=SPAWN) as pool:
        for k, row in enumerate(pool.map(run_course, *zip(*tasks, strict=True), chunksize=4)):
            rows.append(row)
            if (k + 1) % 100 == 0:
                print(f"  {k + 1}/{len(tasks)} ({time.perf_counter() - start:.0f} s)",
                      flush=True)
    channels = tuple(arms)
    summary = summarise(rows, channels)
    command = "quadimpact-scripted " + " ".join(
        [f"--episodes {args.episodes}", "--terrains", *args.terrains, "--channels",
         *args.channels]
        + (["--estimators", *args.estimators] if args.estimators != [DEFAULT_ESTIMATOR] else [])
        + (["--terrain-following"] if args.terrain_following else [])
        + (["--leveling"] if args.leveling else []))
    results = {"command": command, "episodes": args.episodes, "workers": args.workers,
               "wall_seconds": time.perf_counter() - start, "summary": summary,
               "leveling": args.leveling, "default_estimator": DEFAULT_ESTIMATOR,
               "targets": targets(summary), "runs": rows}
    text = markdown(results)
    write_results(args.out, results, text, indent=1)
    print(text)


if __name__ == "__main__":
    main()
