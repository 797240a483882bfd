"""The study's report: its table with intervals and tests, the targets, the learning curves.

``write_report`` takes ``studies.arms.run``'s run results and baseline results (plain dicts) and
writes ``results.json``, ``results.md`` and ``learning_curves.png``. Every interval is the
bootstrap of ``studies.stats`` (seeds and courses crossed: every run walks the same
courses; a baseline is one "seed"), every t-test on the seed means (Welch's, paired for an
ablation of the same runs). The report is
deterministic: its bootstrap draws from a fixed seed.
"""

from __future__ import annotations

import dataclasses
import json
from collections import Counter
from pathlib import Path

import numpy as np

from agents.config import PPO_DEFAULTS
from estimator.fileio import save_figure, write_results
from studies.arms.archive import read_timings, run_segments
from studies.arms.design import PRIMARY_HYPOTHESIS
from studies.common import TERRAINS, median_rate
from studies.stats import BOOTSTRAP_RESAMPLES, arm_interval, compare, report_rng

METRICS = (("success", "success"), ("falls", "fall"), ("distance", "distance"))
# Issue 14's targets.
MIN_GAIN, MAX_GAP_TO_TRUE, MAX_STEP_FALLS, MIN_SHUFFLE_LOSS = 0.15, 0.10, 0.15, 0.5


def scored_rows(results: list[dict], arm: str, variant: str, terrain: str
                ) -> list[tuple[str, list[dict]]]:
    """(run name, its test rows) of each run of ``arm`` scored under ``variant`` on
    ``terrain``, in ``results``' order: the one place a table row gathers its runs."""
    return [(r["name"], r["test"][variant][terrain]) for r in results
            if r["config"]["channel"] == arm and terrain in r["test"].get(variant, {})]


def arm_rows(results: list[dict]) -> list[tuple[str, str, str]]:
    """The table's rows of the runs, in its order: (row name, arm, test variant)."""
    arms = sorted({r["config"]["channel"] for r in results},
                  key=("blind", "currents", "estimated", "true").index)
    out = []
    for arm in arms:
        variants = sorted({v for r in results if r["config"]["channel"] == arm
                           for v in r["test"]}, key=lambda v: (v != "policy", v))
        out += [(arm if v == "policy" else f"{arm}, {v}", arm, v) for v in variants]
    return out


def rows_of(results: list[dict], baselines: list[dict], terrains: list[str]
            ) -> dict[str, dict[str, list]]:
    """terrain -> row name -> metric key -> per-seed arrays, for every row of the table,
    and "runs" -> the run names of its seeds (a baseline: its name). ValueError if the
    rows of a terrain did not walk the same courses in the same order (the bootstrap
    resamples them crossed)."""
    table: dict[str, dict] = {}
    for terrain in terrains:
        rows: dict[str, dict] = {}
        courses: dict[str, list] = {}
        for b in baselines:
            if b["terrain"] == terrain:
                rows[b["name"]] = {key: [np.array([row[key] for row in b["rows"]])]
                                   for _, key in METRICS} | {"runs": [b["name"]]}
                courses[b["name"]] = [row["seed"] for row in b["rows"]]
        for name, arm, variant in arm_rows(results):
            scored = scored_rows(results, arm, variant, terrain)
            if not scored:
                continue
            rows[name] = {key: [np.array([row[key] for row in rows_]) for _, rows_ in scored]
                          for _, key in METRICS} | {"runs": [run for run, _ in scored]}
            courses.update({f"{run} ({variant})": [row["seed"] for row in rows_]
                            for run, rows_ in scored})
        if len({tuple(c) for c in courses.values()}) > 1:
            first = next(iter(courses))
            odd = [n for n, c in courses.items() if c != courses[first]]
            raise ValueError(f"{terrain}: {odd} did not walk the courses {first} walked; "
                             "score every row on the same test courses (seeds, order)")
        table[terrain] = rows
    return table


FALL_TERRAINS = ("steps", "mixed")


def fall_reasons(results: list[dict], baselines: list[dict] = (),
                 terrains: tuple[str, ...] = FALL_TERRAINS) -> dict[str, dict[str, dict]]:
    """terrain -> row name -> why its test courses ended in a fall, pooled over seeds:
    ``{"courses": n, "falls": share, REASON: share, ...}`` (shares of all n courses; the
    reasons of ``quadenv.task.fall_reason``). Baselines first, as in the table; one whose
    rows predate ``fall_reason`` is left out."""
    out: dict[str, dict] = {}
    for terrain in terrains:
        named = [(b["name"], b["rows"]) for b in baselines if b["terrain"] == terrain
                 and all("fall_reason" in row for row in b["rows"])]
        named += [(name, [row for _, rows in scored_rows(results, arm, variant, terrain)
                          for row in rows])
                  for name, arm, variant in arm_rows(results)]
        for name, rows in named:
            if not rows:
                continue
            counts = Counter(row["fall_reason"] for row in rows if row["fall"])
            out.setdefault(terrain, {})[name] = {
                "courses": len(rows), "falls": sum(counts.values()) / len(rows),
                **{reason: n / len(rows) for reason, n in sorted(counts.items())}}
    return out


def summary_table(rows: dict) -> dict:
    """terrain -> row -> metric -> interval dict (+ seeds)."""
    return {terrain: {name: {**{metric: arm_interval(data[key], report_rng(
                                    terrain, name, metric)).as_dict()
                                for metric, key in METRICS},
                             "seeds": len(data["success"])}
                      for name, data in by_row.items()}
            for terrain, by_row in rows.items()}


# (a, b, alternative for success): the comparisons reported on every terrain where both
# rows exist. Rows of the same runs (an arm and its ablations) are compared paired.
COMPARISONS = (
    ("estimated", "blind", "greater"), ("true", "blind", "greater"),
    ("currents", "blind", "greater"), ("estimated", "true", "two-sided"),
    ("estimated", "best blind constant", "greater"), ("true", "best blind constant", "greater"),
    ("blind", "best blind constant", "greater"),
    ("estimated", "estimated, shuffled channel", "greater"),
    ("estimated", "estimated, shuffled features", "greater"),
    ("estimated", "estimated, true channel swapped in", "two-sided"),
)
# Better is more success but fewer falls: a one-sided test of falls looks the other way.
FALLS_ALTERNATIVE = {"greater": "less", "less": "greater", "two-sided": "two-sided"}


def comparisons(rows: dict) -> dict:
    """terrain -> "a - b" -> metric -> ``Comparison.as_dict()`` (success with the
    comparison's alternative, falls with ``FALLS_ALTERNATIVE`` of it)."""
    out: dict[str, dict] = {}
    for terrain, by_row in rows.items():
        for a, b, alternative in COMPARISONS:
            if a not in by_row or b not in by_row:
                continue
            paired = by_row[a]["runs"] == by_row[b]["runs"]
            out.setdefault(terrain, {})[f"{a} - {b}"] = {
                metric: compare(by_row[a][key], by_row[b][key],
                                report_rng(terrain, a, b, metric),
                                alternative if metric == "success"
                                else FALLS_ALTERNATIVE[alternative], paired=paired).as_dict()
                for metric, key in METRICS[:2]}
    return out


def targets(table: dict, tests: dict, hypothesis: dict) -> dict:
    """Issue 14's targets, each with its measured figures and whether it is met (left out
    when the rows it needs are missing). ``hypothesis``: the primary test as declared
    (``studies.arms.design.PRIMARY_HYPOTHESIS``: its rows a and b, terrain, metric and alpha)."""
    mixed, steps = table.get("mixed", {}), table.get("steps", {})
    primary = tests.get(hypothesis["terrain"], {}).get(
        f"{hypothesis['a']} - {hypothesis['b']}", {}).get(hypothesis["metric"])
    alpha = hypothesis["alpha"]
    out: dict[str, dict] = {}
    if primary is not None and "true" in mixed:
        gap = mixed["estimated"]["success"]["mean"] - mixed["true"]["success"]["mean"]
        p = primary["t_p"]
        out["estimated beats blind on mixed"] = {
            "gain": primary["difference"], "welch_p": p, "gap_to_true": gap,
            "met": bool(primary["difference"] >= MIN_GAIN and p is not None
                        and p < alpha and abs(gap) <= MAX_GAP_TO_TRUE),
            "rule": f"gain >= {MIN_GAIN}, one-sided Welch p < {alpha}, within "
                    f"{MAX_GAP_TO_TRUE} of true"}
    if "estimated" in steps:
        falls = steps["estimated"]["falls"]["mean"]
        out["estimated falls on steps"] = {"falls": falls, "met": bool(falls <= MAX_STEP_FALLS),
                                           "rule": f"<= {MAX_STEP_FALLS}"}
    if primary is not None and "estimated, shuffled channel" in mixed:
        gain = primary["difference"]
        lost = mixed["estimated"]["success"]["mean"] - \
            mixed["estimated, shuffled channel"]["success"]["mean"]
        out["shuffling loses half the gain"] = {
            "gain": gain, "lost": lost, "met": bool(gain > 0 and lost >= MIN_SHUFFLE_LOSS * gain),
            "rule": f"(estimated - shuffled) >= {MIN_SHUFFLE_LOSS} x (estimated - blind) > 0"}
    return out


# The learning curves' last CURVE_WINDOW of the run against the CURVE_WINDOW before it.
CURVE_WINDOW = 0.2


def curve_points(curve: list[dict], eval_freq: int) -> dict[int, dict]:
    """A run's validation evaluations by the step each belongs to: the multiple of
    ``eval_freq`` nearest to where it landed (an evaluation lands a step or a rollout's
    part after its boundary, the final one a few hundred steps after the last); of two at
    one step the later, the final policy's, is kept."""
    return {int(round(p["timesteps"] / eval_freq)) * eval_freq: p
            for p in sorted(curve, key=lambda p: p["timesteps"])}


def curve_rise(results: list[dict], timesteps: int, window: float = CURVE_WINDOW
               ) -> dict[str, dict]:
    """Per arm: has its validation curve flattened? Its success over the run's last
    ``window`` share of ``timesteps`` against the same share before (``curve_points``),
    each seed's points as its outcomes (``studies.stats.compare``: nested, paired by
    run, one-sided: later higher). "still rising" when the interval of the rise lies above
    zero, "falling" when below, else "flat". Arms without a validation point in both
    windows are left out."""
    late_from, early_from = timesteps * (1 - window), timesteps * (1 - 2 * window)
    out = {}
    for arm in ("blind", "currents", "estimated", "true"):
        curves = [curve_points(r["curve"], r["config"]["eval_freq"]) for r in results
                  if r["config"]["channel"] == arm]
        late = [[p["success_rate"] for t, p in c.items() if late_from < t <= timesteps]
                for c in curves]
        early = [[p["success_rate"] for t, p in c.items() if early_from < t <= late_from]
                 for c in curves]
        if not curves or not all(late) or not all(early):
            continue
        rise = compare(late, early, report_rng("curve", arm), alternative="greater",
                       design="nested", paired=True).as_dict()
        out[arm] = {"rise": rise["difference"], "interval": rise["interval"],
                    "bootstrap_p": rise["bootstrap_p"], "seeds": len(curves),
                    "points": [[len(x) for x in late], [len(x) for x in early]],
                    "verdict": ("still rising" if rise["interval"]["low"] > 0 else
                                "falling" if rise["interval"]["high"] < 0 else "flat")}
    return out


def timings(results: list[dict]) -> dict:
    """Seconds per run: training (every process that trained it, ``training_segments``) and
    test scoring (the cached evaluations' own times); and the median training rate of a
    run's processes, which pauses do not move."""
    per_run = {}
    for r in results:
        segments = r.get("train_segments") or []
        per_run[r["name"]] = {"train_seconds": float(sum(s["seconds"] for s in segments)),
                              "segments": len(segments),
                              "test_seconds": r.get("test_seconds")}
    return {"runs": per_run,
            "train_seconds": float(sum(v["train_seconds"] for v in per_run.values())),
            "test_seconds": float(sum(v["test_seconds"] or 0 for v in per_run.values())),
            "train_steps_per_s": median_rate(s for r in results
                                             for s in r.get("train_segments") or [])}


def _cell(m: dict, fmt: str = "{:.2f}") -> str:
    return f"{fmt.format(m['mean'])} [{fmt.format(m['low'])}, {fmt.format(m['high'])}]"


def _p(value: float | None) -> str:
    return "-" if value is None else f"{value:.3g}"


def _p_boot(value: float | None) -> str:
    """A bootstrap p: none of the resamples at or below zero says p < 1/resamples, not 0."""
    return f"< {1 / BOOTSTRAP_RESAMPLES:g}" if value == 0 else _p(value)


def _trained(payload: dict) -> str:
    """" (trained: A-B)" with the runs' actual steps when any run went past its budget by
    a rollout or more (or fell short), else ""."""
    steps, plan, design = payload.get("trained_steps") or [], payload["timesteps"], \
        payload["design"] or {}
    rollout = (design.get("hyperparams") or {}).get("n_steps", PPO_DEFAULTS["n_steps"]) * \
        design.get("n_envs", 1)
    if not steps or all(plan <= s < plan + rollout for s in steps):
        return ""
    return f" (trained: {steps[0]:,}-{steps[-1]:,})"


def markdown(payload: dict) -> str:
    planned, done = payload["planned_runs"], len(payload["runs"])
    lines = ["# Does the estimate help? The arms study", "",
             f"`{payload['command']}`", "",
             f"{(payload['algo'] or '').upper()} on QuadImpactEvents-v0 (mixed course, "
             "adaptive curriculum), "
             f"{payload['timesteps']} env steps per run{_trained(payload)}; {done} of "
             f"{planned} runs finished. "
             f"Each run's final policy on the same {payload['test_episodes']} test courses per "
             "terrain. Intervals: 95 % bootstrap over seeds and courses, crossed (every run walked "
             "the same courses: a replicate draws the seeds, and one set of courses that all "
             "its seeds walk, so course luck cancels in a difference; `studies.stats`). "
             "Comparisons: one-sided rows test a > b in success and a < b in falls (fewer is "
             "better), and the bootstrap p takes the same side (two-sided rows: both); the "
             "t-test is on the seed means, Welch's for independent runs, paired for an "
             "ablation of the same runs; a p needs two seeds a side (-).", "",
             f"Primary test, declared before the runs: {payload['primary']['statement']}.", ""]
    base = (payload["design"] or {}).get("env_kwargs", {}).get("base_action")
    if base is not None:
        lines[-1:-1] = ["", f"Every policy is a residual on the swing constant {base} (clearance, "
                        "step length, touchdown offset on every leg; the env's base_action), "
                        "the best blind constant of the mixed course."]
    for terrain, by_row in payload["table"].items():
        lines += [f"## {terrain}", "", "| policy | seeds | success | falls | distance (m) |",
                  "|---|---|---|---|---|"]
        for name, row in by_row.items():
            lines.append(f"| {name} | {row['seeds']} | {_cell(row['success'])} | "
                         f"{_cell(row['falls'])} | {_cell(row['distance'])} |")
        tests = payload["tests"].get(terrain, {})
        if tests:
            lines += ["", "| comparison | t-test | success diff [95 %] | p t | p bootstrap "
                      "| falls diff [95 %] | p t |", "|---|---|---|---|---|---|---|"]
            for name, by_metric in tests.items():
                s, f = by_metric["success"], by_metric["falls"]
                side = " (one-sided)" if s["alternative"] != "two-sided" else ""
                lines.append(f"| {name}{side} | {s['t_test']} | "
                             f"{_cell(s['interval'], '{:+.2f}')} | {_p(s['t_p'])} | "
                             f"{_p_boot(s['bootstrap_p'])} | "
                             f"{_cell(f['interval'], '{:+.2f}')} | {_p(f['t_p'])} |")
        lines.append("")
    if payload.get("curves"):
        lines += ["## Have the learning curves flattened?", "",
                  f"Validation success over each run's last {CURVE_WINDOW:.0%} of its steps "
                  f"against the {CURVE_WINDOW:.0%} before "
                  f"({(payload['design'] or {}).get('eval_episodes')} courses per point, each at "
                  "its evaluation's boundary; bootstrap over runs, one draw for both windows, "
                  "then each drawn run's points): an arm still rising would want more steps; "
                  "a falling one lost what it had learnt.", "",
                  "| arm | seeds | rise [95 %] | p (rise > 0) | verdict |", "|---|---|---|---|---|"]
        for arm, c in payload["curves"].items():
            lines.append(f"| {arm} | {c['seeds']} | {_cell(c['interval'], '{:+.2f}')} | "
                         f"{_p_boot(c['bootstrap_p'])} | {c['verdict']} |")
        lines.append("")
    if payload.get("fall_reasons"):
        reasons = sorted({k for by_row in payload["fall_reasons"].values()
                          for row in by_row.values() for k in row} - {"courses", "falls"})
        lines += ["## Why they fall", "",
                  "Share of the test courses (pooled over seeds) ending in each kind of fall "
                  "(`quadenv.task.fall_reason`: tilt = roll or pitch past its limit, body_low "
                  "= the body below its minimum height).", "",
                  "| terrain | policy | courses | falls | " + " | ".join(reasons) + " |",
                  "|---|---|---|---|" + "---|" * len(reasons)]
        for terrain, by_row in payload["fall_reasons"].items():
            for name, row in by_row.items():
                lines.append(f"| {terrain} | {name} | {row['courses']} | {row['falls']:.2f} | "
                             + " | ".join(f"{row.get(k, 0.0):.2f}" for k in reasons) + " |")
        lines.append("")
    lines += ["## Targets", ""]
    for name, target in payload["targets"].items():
        figures = ", ".join(f"{k} {_p(v)}" for k, v in target.items()
                            if k not in ("met", "rule"))
        lines.append(f"- {name} ({target['rule']}): {figures} -> "
                     f"{'met' if target['met'] else 'missed'}")
    strip = payload["frame_strip"]
    if strip:
        seen = ("not detected by the gait" if strip["detected_step"] is None else
                f"detected by the gait at step {strip['detected_step']}")
        lines += ["", f"`frames.png`: {strip['run']}'s final policy (the estimated run of best "
                  "mean test success, an illustration: it selects nothing) on "
                  f"{strip['terrain']} test "
                  f"course {strip['seed']}, leg {strip['leg']} hitting a bar at step "
                  f"{strip['hit_step']}, {seen}. On its first {strip['courses']} "
                  f"{strip['terrain']} test courses its swing legs hit bars {strip['hits']} "
                  f"times (PyBullet); the gait, on the estimated channel, detected "
                  f"{strip['hits_detected']} of them within a step before to two after."]
    t = payload["timings"]
    segments = sum(v["segments"] for v in t["runs"].values())
    lines += ["", f"Time: training {t['train_seconds'] / 3600:.2f} h ({segments} training "
              f"processes over {done} runs, each from its first to its last logged rollout, "
              f"pauses included) and test scoring {t['test_seconds'] / 3600:.2f} h, summed "
              "over runs (runs trained side by side overlap); this invocation "
              f"{payload['wall_seconds'] / 60:.1f} min."]
    if t.get("train_steps_per_s"):
        hours = payload["timesteps"] / t["train_steps_per_s"] / 3600
        lines.append(f"A run trains at {t['train_steps_per_s']:.0f} env steps/s (the median "
                     f"rollout, pauses excluded): {hours:.1f} h for its {payload['timesteps']} "
                     "steps.")
    lines.append("")
    return "\n".join(lines)


def plot_curves(results: list[dict], baselines: list[dict], path: Path) -> None:
    """Validation success and distance against env steps, mean +- std over seeds per arm,
    with the baselines' mixed-course test figures as lines."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    colors = {"blind": "tab:gray", "currents": "tab:purple", "estimated": "tab:blue",
              "true": "tab:orange"}
    for arm, color in colors.items():
        curves = [curve_points(r["curve"], r["config"]["eval_freq"]) for r in results
                  if r["config"]["channel"] == arm]
        if not curves:
            continue
        steps = sorted(set.intersection(*(set(c) for c in curves)))  # every seed's points
        for ax, metric in zip(axes, ("success_rate", "distance_m"), strict=True):
            values = np.array([[c[t][metric] for t in steps] for c in curves])
            mean, std = values.mean(0), values.std(0)
            ax.plot(steps, mean, color=color, label=f"{arm} ({len(curves)} seeds)")
            ax.fill_between(steps, mean - std, mean + std, color=color, alpha=0.15)
    for b, style in zip([b for b in baselines if b["terrain"] == "mixed"], ("--", ":"),
                        strict=False):
        for ax, key in zip(axes, ("success", "distance"), strict=True):
            ax.axhline(np.mean([row[key] for row in b["rows"]]), color="black", ls=style,
                       lw=1, label=f"{b['name']} (test)")
    for ax, label in zip(axes, ("success rate", "distance (m)"), strict=True):
        ax.set_xlabel("env steps")
        ax.set_ylabel(f"{label}, validation courses")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    algos = sorted({r["config"]["algo"] for r in results})
    fig.suptitle(f"{', '.join(algos)} on QuadImpactEvents-v0 (mixed): the arms", fontsize=10)
    fig.tight_layout()
    save_figure(fig, path, dpi=100)
    plt.close(fig)


def write_report(results: list[dict], baselines: list[dict], out: Path, planned: list,
                 test_episodes: int, wall_seconds: float, argv: list[str] | None = None,
                 strip: dict | None = None) -> dict:
    """The report of ``results`` (``studies.arms.run.run_task``'s) and ``baselines``
    (``baseline_task``'s) in ``out``; returns what ``results.json`` holds. ``strip``:
    what ``frames.png`` shows (``studies.arms.run.estimated_strip``)."""
    for r in results:
        run = Path(r["run_dir"]) if "run_dir" in r else None
        r["test_seconds"] = _test_seconds(run) if run else None
        r["train_segments"] = run_segments(run) if run else []
    terrains = [t for t in TERRAINS
                if any(t in v for r in results for v in r["test"].values())
                or any(b["terrain"] == t for b in baselines)]
    rows = rows_of(results, baselines, terrains)
    table = summary_table(rows)
    tests = comparisons(rows)
    payload = {
        "command": " ".join(argv) if argv else "python -m studies.arms",
        "primary": PRIMARY_HYPOTHESIS, "planned_runs": len(planned),
        # The first run's config: the design every run shares but its arm and seed.
        "design": dataclasses.asdict(planned[0]) if planned else None,
        "timesteps": planned[0].timesteps if planned else None,
        # What the runs trained (a run ends at the rollout past its budget, or later when
        # it was extended): the report says so when they differ from the plan.
        "trained_steps": sorted(r["train"]["timesteps"] for r in results),
        "algo": planned[0].algo if planned else None,
        "test_episodes": test_episodes, "table": table, "tests": tests,
        "targets": targets(table, tests, PRIMARY_HYPOTHESIS), "timings": timings(results),
        "curves": curve_rise(results, planned[0].timesteps) if planned else {},
        "fall_reasons": fall_reasons(results, baselines),
        "wall_seconds": wall_seconds, "frame_strip": strip,
        # Every course's outcome, so the statistics can be recomputed from this file alone.
        "runs": [{k: r[k] for k in ("name", "config", "train", "curve", "test_seconds",
                                    "train_segments", "test")} for r in results],
        "baselines": [{k: b[k] for k in ("name", "terrain", "candidate", "episodes", "rows")}
                      for b in baselines],
    }
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    text = markdown(payload)
    write_results(out, payload, text)
    if results:
        plot_curves(results, baselines, out / "learning_curves.png")
    print(text)
    return payload


def _test_seconds(run: Path) -> float:
    """Seconds spent scoring ``run``: its score files' own, and those of scorings done in
    folders no longer here (``studies.arms.archive.read_timings``)."""
    own = sum(json.loads(p.read_text()).get("seconds", 0.0) for p in (run / "test").glob("*.json"))
    return float(own + read_timings(run)["test_seconds"])
