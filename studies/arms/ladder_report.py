"""The ladder design's report: levels reached, success against level, the preregistered
test, the secondary comparisons, the targets and the learning curves.

``write_ladder_report`` takes ``studies.arms.run.ladder_run_task``'s run results and
``studies.arms.ladder_score``'s baseline results (plain dicts; a score is keyed by
``studies.arms.design.ladder_label``) and writes ``results.json``, ``results.md`` and
``ladder.png``. A run's metric is its level reached
(``studies.stats.run_levels``); an arm's mean over seeds has the crossed bootstrap interval
of ``studies.stats.level_interval``, success per level the crossed one of
``studies.stats.arm_interval`` (through ``studies.arms.report``'s table), and every test is
``studies.stats.compare_levels``' exact test on the runs' levels. Deterministic: every
bootstrap draws from ``report_rng`` of its figure's labels.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from estimator.fileio import save_figure, write_results
from quadenv.ladder import ladder_table
from studies.arms.archive import run_segments
from studies.arms.design import (
    LADDER_AMENDMENTS,
    LADDER_PRIMARY_HYPOTHESIS,
    LADDER_SECONDARY,
    LADDER_TARGETS,
    STRONGEST_BLIND,
    ladder_label,
)
from studies.arms.ladder_score import BLIND_BASELINES, LADDER_BASELINES
from studies.arms.report import (
    CURVE_WINDOW,
    _cell,
    _p,
    _p_boot,
    _test_seconds,
    _trained,
    curve_points,
    curve_rise,
    rows_of,
    summary_table,
    timings,
)
from studies.common import CHECKOUT_RESULTS
from studies.stats import (
    compare_levels,
    level_interval,
    level_reached,
    report_rng,
    run_levels,
)

BASELINE_ROWS = (*LADDER_BASELINES, STRONGEST_BLIND)
PLOTTED_BASELINES = ("nominal gait", STRONGEST_BLIND)
ARM_ORDER = ("blind", "currents", "estimated", "true")


def add_strongest_blind(rows: dict, labels: list[str]) -> dict[str, str] | None:
    """Add the ``STRONGEST_BLIND`` row to ``rows`` (``rows_of``' table) at each label: the
    blind baseline (``BLIND_BASELINES``) with the highest success on that label's courses,
    the first in ``BLIND_BASELINES`` on a tie. Returns label -> the baseline taken; None,
    and no row, unless every blind baseline was scored at every label (a best of fewer
    would not be the strongest)."""
    if not labels or not all(name in rows.get(label, {}) for label in labels
                             for name in BLIND_BASELINES):
        return None
    taken = {}
    for label in labels:
        success = {name: float(np.mean(rows[label][name]["success"][0]))
                   for name in BLIND_BASELINES}
        best = max(BLIND_BASELINES, key=lambda n: (success[n], -BLIND_BASELINES.index(n)))
        rows[label][STRONGEST_BLIND] = {**rows[label][best], "runs": [STRONGEST_BLIND]}
        taken[label] = best
    return taken


def level_outcomes(rows: dict, labels: list[str]) -> dict[str, dict]:
    """row name -> {"runs": its runs, "success": one (levels, courses) array per run}, for
    the rows scored at every label with the same runs (``rows_of``' table)."""
    out = {}
    for name in rows[labels[0]] if labels and labels[0] in rows else {}:
        if not all(name in rows.get(label, {}) and rows[label][name]["runs"]
                   == rows[labels[0]][name]["runs"] for label in labels):
            continue
        runs = rows[labels[0]][name]["runs"]
        out[name] = {"runs": runs, "success": [
            np.stack([rows[label][name]["success"][k] for label in labels])
            for k in range(len(runs))]}
    return out


def levels_table(outcomes: dict, levels: list[int], threshold: float) -> dict[str, dict]:
    """row -> its runs' levels reached and their mean with its interval (a baseline: its
    level reached with ``level_reached``'s interval over courses)."""
    out = {}
    for name, data in outcomes.items():
        if name in BASELINE_ROWS:
            success = {k: data["success"][0][i] for i, k in enumerate(levels)}
            point, low, high = level_reached(success, threshold)
            out[name] = {"runs": data["runs"], "levels": [point], "seeds": None,
                         "level_reached": {"mean": float(point), "low": float(low),
                                           "high": float(high)}}
            continue
        interval = level_interval(data["success"], levels, report_rng("ladder", name),
                                  threshold=threshold)
        per_run = [int(k) for k in run_levels(data["success"], levels, threshold)]
        out[name] = {"runs": data["runs"], "levels": per_run, "seeds": len(per_run),
                     "level_reached": interval.as_dict()}
    return out


def level_tests(outcomes: dict, levels: list[int], threshold: float) -> dict[str, dict]:
    """"a - b" -> ``compare_levels`` of the primary hypothesis and ``LADDER_SECONDARY``,
    for each pair whose rows exist: paired for rows of the same runs, against a baseline's
    one row for a baseline."""
    h = LADDER_PRIMARY_HYPOTHESIS
    out = {}
    for a, b, alternative in ((h["a"], h["b"], h["alternative"]), *LADDER_SECONDARY):
        if a not in outcomes or b not in outcomes:
            continue
        result = compare_levels(
            outcomes[a]["success"], outcomes[b]["success"], levels,
            report_rng("ladder", a, b), alternative,
            paired=outcomes[a]["runs"] == outcomes[b]["runs"], baseline=b in BASELINE_ROWS,
            threshold=threshold)
        out[f"{a} - {b}"] = result.as_dict()
    return out


def primary_result(tests: dict, finished: int, planned: int) -> dict:
    """The preregistered test's figures and verdict (None where its rows are missing)."""
    h = LADDER_PRIMARY_HYPOTHESIS
    test = tests.get(f"{h['a']} - {h['b']}")
    if test is None:
        return {"computed": False, "verdict": f"not computed: no {h['a']} or {h['b']} runs"}
    supported = test["p"] < h["alpha"]
    verdict = ("supported" if supported else "not supported") + f" at alpha {h['alpha']}"
    if finished < planned:
        verdict += f", on {finished} of the {planned} planned runs (the study is unfinished)"
    return {"computed": True, **test, "supported": bool(supported), "verdict": verdict}


def ladder_targets(levels: dict, tests: dict) -> dict[str, dict]:
    """The issue's targets (``LADDER_TARGETS``), each with its figures and whether it is met;
    left out where its rows are missing."""
    t = LADDER_TARGETS
    out = {}
    vs_blind = tests.get(f"estimated - {t['over']}")
    if vs_blind is not None:
        out[f"estimated at least {t['min_level_gain']} levels above {t['over']}"] = {
            "gain": vs_blind["difference"], "p": vs_blind["p"],
            "met": bool(vs_blind["difference"] >= t["min_level_gain"]
                        and vs_blind["p"] < t["alpha"]),
            "rule": f"mean level gain >= {t['min_level_gain']} and its one-sided "
                    f"{vs_blind['test']} p < {t['alpha']}"}
    if "estimated" in levels and "true" in levels:
        gap = (levels["estimated"]["level_reached"]["mean"]
               - levels["true"]["level_reached"]["mean"])
        out[f"estimated within {t['max_level_gap_to_true']} level of true"] = {
            "gap": gap, "met": bool(abs(gap) <= t["max_level_gap_to_true"]),
            "rule": f"|mean level, estimated - true| <= {t['max_level_gap_to_true']}"}
    return out


def shown_path(path: str | Path | None) -> str | None:
    """``path`` as a report names it: relative to the checkout when inside it."""
    if path is None:
        return None
    try:
        return Path(path).resolve().relative_to(CHECKOUT_RESULTS.parent).as_posix()
    except ValueError:
        return str(path)


def _row_order(names) -> list[str]:
    """Baselines first, then the arms in ``ARM_ORDER``, each arm's ablations after it."""
    def key(name: str):
        if name in BASELINE_ROWS:
            return (0, BASELINE_ROWS.index(name), name)
        arm = name.split(",")[0]
        return (1, ARM_ORDER.index(arm) if arm in ARM_ORDER else 9, name != arm, name)
    return sorted(names, key=key)


def _level_cell(m: dict) -> str:
    return f"{m['mean']:.1f} [{m['low']:.1f}, {m['high']:.1f}]"


def markdown(payload: dict) -> str:
    h, done, planned = payload["primary"], payload["finished_runs"], payload["planned_runs"]
    levels, kind = payload["levels"], payload["kind"]
    per_arm = ", ".join(f"{arm} {payload['finished_by_arm'].get(arm, 0)} of {n}"
                        for arm, n in payload["planned_by_arm"].items())
    lines = ["# Does the estimate help on the ladder? The arms study on the terrain ladder", "",
             f"`{payload['command']}`", "",
             f"{(payload['algo'] or '').upper()} on QuadImpactEvents-v0's {kind} ladder with "
             "the leveling reflex (the env's adaptive level curriculum), "
             f"{payload['timesteps'] or 0:,} env steps per run{_trained(payload)}. "
             f"**{done} of {planned} planned runs finished** ({per_arm})"
             + ("." if done == planned else "; the study is unfinished, and every figure "
                "below is of the finished runs only.")
             + f" Each run's final policy on the same {payload['test_episodes']} unseen test "
             "courses per level (levels "
             + (f"{levels[0]}..{levels[-1]}" if levels == list(range(levels[0], levels[-1] + 1))
                else ", ".join(map(str, levels))) + "), beside the baselines on the "
             "same courses. A run's level reached: the highest level with success >= "
             f"{h['threshold']} on them. Intervals: 95 % bootstrap over seeds and courses, "
             "crossed (`studies.stats`).", ""]
    base = (payload["design"] or {}).get("env_kwargs", {}).get("base_action")
    if base is not None:
        lines += [f"Every policy is a residual on the swing constant {base} (the env's "
                  "base_action), as in the arms study.", ""]
    lines += [f"**Primary test, declared before the runs**: {h['statement']}.", ""]
    for a in payload.get("amendments", []):
        lines += [f"Amended on {a['date']}, with {a['runs_scored']} runs scored (the primary "
                  f"test unchanged): {a['change']}. Why: {a['why']}.", ""]
    p = payload["primary_result"]
    if p["computed"]:
        lines += [f"Result: {h['a']} - {h['b']} = {p['difference']:+.2f} levels "
                  f"[{p['interval']['low']:+.2f}, {p['interval']['high']:+.2f}], {p['test']} "
                  f"p = {_p(p['p'])} (Welch's p, a check: {_p(p['welch_p'])}; seeds' levels "
                  f"{p['levels_a']} against {p['levels_b']}) -> **{p['verdict']}**.", ""]
    else:
        lines += [f"Result: {p['verdict']}.", ""]
    lines += ["## Terrain level reached", "",
              "| policy | seeds | level reached per seed | mean [95 %] |", "|---|---|---|---|"]
    for name, row in payload["levels_reached"].items():
        lines.append(f"| {name} | {row['seeds'] or '-'} | "
                     f"{', '.join(map(str, row['levels']))} | "
                     f"{_level_cell(row['level_reached'])} |")
    lines += ["", "A baseline is one controller: its interval is over the courses alone "
              "(`studies.stats.level_reached`). -1: no level reached.", ""]
    lines += ["## Success against level", "",
              "| policy | " + " | ".join(map(str, levels)) + " |",
              "|---|" + "---|" * len(levels)]
    table = payload["table"]
    for name in _row_order({n for by_row in table.values() for n in by_row}):
        cells = [table.get(ladder_label(kind, k), {}).get(name) for k in levels]
        lines.append(f"| {name} | " + " | ".join(
            "-" if c is None else f"{c['success']['mean']:.2f}" for c in cells) + " |")
    lines += ["", "| policy | level | seeds | success | falls | distance (m) |",
              "|---|---|---|---|---|---|"]
    for name in _row_order({n for by_row in table.values() for n in by_row}):
        for k in levels:
            c = table.get(ladder_label(kind, k), {}).get(name)
            if c is not None:
                lines.append(f"| {name} | {k} | {c['seeds']} | {_cell(c['success'])} | "
                             f"{_cell(c['falls'])} | {_cell(c['distance'])} |")
    if payload["tests"]:
        lines += ["", "## Comparisons in level reached", "",
                  "The primary test and the secondary comparisons declared with it "
                  "(`LADDER_SECONDARY`): exact tests on the runs' levels reached, a "
                  "permutation test for independent arms, a sign-flip test for an ablation "
                  "(paired with its runs) or against a baseline; Welch's p for independent "
                  "arms as a check.", "",
                  "| comparison | test | difference [95 %] | p | p bootstrap | Welch p |",
                  "|---|---|---|---|---|---|"]
        for name, t in payload["tests"].items():
            side = " (one-sided)" if t["alternative"] != "two-sided" else ""
            lines.append(f"| {name}{side} | {t['test']} | {_cell(t['interval'], '{:+.2f}')} "
                         f"| {_p(t['p'])} | {_p_boot(t['bootstrap_p'])} | {_p(t['welch_p'])} |")
    lines += ["", "## Targets", ""]
    for name, target in payload["targets"].items():
        figures = ", ".join(f"{k} {_p(v)}" for k, v in target.items() if k not in ("met", "rule"))
        lines.append(f"- {name} ({target['rule']}): {figures} -> "
                     f"{'met' if target['met'] else 'missed'}")
    if not payload["targets"]:
        lines.append("- none computed (their rows are missing)")
    if payload.get("training_runs"):
        lines += ["", "## Runs not finished yet", "",
                  "Their validation so far (courses cycling through levels "
                  f"{(payload['design'] or {}).get('eval_levels')}); none of it enters a "
                  "figure above until the run is trained and scored.", "",
                  "| run | env steps | validation success, last 5 points | best so far |",
                  "|---|---|---|---|"]
        for t in payload["training_runs"]:  # (each has a validation point)
            last = ", ".join(f"{p['success_rate']:.2f}" for p in t["curve"][-5:])
            best = max(p["success_rate"] for p in t["curve"])
            lines.append(f"| {t['name']} | {t['steps']:,} of {t['planned']:,} | {last} | "
                         f"{best:.2f} |")
    if payload.get("curves"):
        eval_levels = (payload["design"] or {}).get("eval_levels")
        lines += ["", "## Have the learning curves flattened?", "",
                  f"Validation success (courses cycling through levels {eval_levels}) over "
                  f"each run's last {CURVE_WINDOW:.0%} of its steps against the "
                  f"{CURVE_WINDOW:.0%} before, as in the arms study.", "",
                  "| arm | seeds | rise [95 %] | p (rise > 0) | verdict |", "|---|---|---|---|---|"]
        for arm, c in payload["curves"].items():
            lines.append(f"| {arm} | {c['seeds']} | {_cell(c['interval'], '{:+.2f}')} | "
                         f"{_p_boot(c['bootstrap_p'])} | {c['verdict']} |")
    searched = sorted(b["level"] for b in payload["baselines"]
                      if b["name"] == "best blind + reflex" and b.get("searched_pick"))
    lines += ["", "The best blind + reflex row acts `quadimpact-ladder-blind`'s pick with the "
              f"reflex at levels {searched or 'none'} (`{payload['blind_picks']}`) and the "
              "shipped mixed constant at the others (`studies.ladder`'s blind+reflex "
              "controller), the blind pick row the same without the reflex, and the shipped "
              "constant rows the mixed constant at every level; the nominal gait is the "
              "nominal trot without the reflex."]
    if payload.get("strongest_blind"):
        taken = ", ".join(f"{label.rsplit('-', 1)[1]}: {name}"
                          for label, name in payload["strongest_blind"].items())
        lines += ["", f"The {STRONGEST_BLIND} row is, at each level, the best of the four "
                  "blind rows on that level's test courses. It is chosen on the courses it is "
                  "scored on, which favours the blind side, and its interval leaves the "
                  f"choice out. Taken: {taken}."]
    t = payload["timings"]
    lines += ["", f"Time: training {t['train_seconds'] / 3600:.2f} h and test scoring "
              f"{t['test_seconds'] / 3600:.2f} h, summed over runs; this invocation "
              f"{payload['wall_seconds'] / 60:.1f} min."]
    if t.get("train_steps_per_s"):
        lines.append(f"A run trains at {t['train_steps_per_s']:.0f} env steps/s (the median "
                     "rollout).")
    lines += ["", "## The ladder", "", ladder_table(), ""]
    return "\n".join(lines)


def plot(payload: dict, results: list[dict], path: Path) -> None:
    """Success against level per policy (mean, 95 % interval) beside the baselines, and
    the validation success against env steps per arm (mean +- std over seeds), with each
    run not finished yet as a thin dashed line of its arm's colour."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (left, right) = plt.subplots(1, 2, figsize=(10, 3.6), dpi=80)
    kind, levels, table = payload["kind"], payload["levels"], payload["table"]
    colors = {"blind": "tab:gray", "currents": "tab:purple", "estimated": "tab:blue",
              "true": "tab:orange"}
    for name in _row_order({n for by_row in table.values() for n in by_row}):
        cells = [table.get(ladder_label(kind, k), {}).get(name) for k in levels]
        if any(c is None for c in cells):
            continue
        s = np.array([[c["success"][q] for q in ("mean", "low", "high")] for c in cells])
        baseline = name in BASELINE_ROWS
        if baseline and name not in PLOTTED_BASELINES:
            continue
        ablation = name.split(", ", 1)[1] if ", " in name else None
        style = ({"color": "black", "ls": "--" if name == "nominal gait" else ":"} if baseline
                 else {"color": colors.get(name.split(",")[0]),
                       "ls": {None: "-", "shuffled channel": "--"}.get(ablation, "-.")})
        left.plot(levels, s[:, 0], marker="o", ms=3, lw=1.2, label=name, **style)
        if not baseline and ablation is None:
            left.fill_between(levels, s[:, 1], s[:, 2], color=style["color"], alpha=0.15)
    left.axhline(LADDER_PRIMARY_HYPOTHESIS["threshold"], color="grey", lw=0.6, ls=":")
    left.set(xlabel="terrain level", ylabel="success, test courses", ylim=(-0.02, 1.02),
             title=f"{kind} ladder: success against level")
    left.legend(fontsize=6)
    for arm, color in colors.items():
        curves = [curve_points(r["curve"], r["config"]["eval_freq"]) for r in results
                  if r["config"]["channel"] == arm]
        if not curves:
            continue
        steps = sorted(set.intersection(*(set(c) for c in curves)))
        values = np.array([[c[t]["success_rate"] for t in steps] for c in curves])
        right.plot(steps, values.mean(0), color=color, label=f"{arm} ({len(curves)} seeds)")
        right.fill_between(steps, values.mean(0) - values.std(0),
                           values.mean(0) + values.std(0), color=color, alpha=0.15)
    for t in payload.get("training_runs", []):
        points = curve_points(t["curve"], t["eval_freq"])
        steps = sorted(points)
        right.plot(steps, [points[k]["success_rate"] for k in steps], lw=0.8, ls="--",
                   color=colors.get(t["channel"]), label=f"{t['name']} (not finished)")
    right.set(xlabel="env steps", ylabel="success, validation courses", ylim=(-0.02, 1.02),
              title=f"learning curves (levels {(payload['design'] or {}).get('eval_levels')})")
    right.xaxis.set_major_formatter(lambda steps, _: f"{steps / 1e6:g} M")
    right.legend(fontsize=7)
    for ax in (left, right):
        ax.grid(alpha=0.3)
    fig.tight_layout()
    save_figure(fig, path)
    plt.close(fig)


def write_ladder_report(results: list[dict], baselines: list[dict], out: Path, planned: list,
                        test_episodes: int, kind: str, levels: list[int], wall_seconds: float,
                        argv: list[str] | None = None, blind_picks: str | None = None,
                        training_runs: list[dict] | None = None) -> dict:
    """The report of ``results`` (``studies.arms.run.ladder_run_task``'s) and
    ``baselines`` (``studies.arms.ladder_score.ladder_baseline_task``'s) in ``out``;
    returns what ``results.json`` holds. ``training_runs``: the planned runs not finished
    yet that have a validation point (``studies.arms.run.training_curves``), shown apart
    from every figure of the finished ones."""
    for r in results:
        run = Path(r["run_dir"]) if "run_dir" in r else None
        r["test_seconds"] = _test_seconds(run) if run else None
        r["train_segments"] = run_segments(run) if run else []
    levels = sorted(levels)
    labels = [ladder_label(kind, k) for k in levels]
    threshold = LADDER_PRIMARY_HYPOTHESIS["threshold"]
    rows = rows_of(results, baselines, labels)
    strongest = add_strongest_blind(rows, labels)
    outcomes = level_outcomes(rows, labels)
    reached = levels_table(outcomes, levels, threshold)
    tests = level_tests(outcomes, levels, threshold)
    planned_by_arm: dict[str, int] = {}
    for c in planned:
        planned_by_arm[c.channel] = planned_by_arm.get(c.channel, 0) + 1
    finished_by_arm: dict[str, int] = {}
    for r in results:
        arm = r["config"]["channel"]
        finished_by_arm[arm] = finished_by_arm.get(arm, 0) + 1
    payload = {
        "command": " ".join(argv) if argv else f"python -m studies.arms --ladder {kind}",
        "primary": LADDER_PRIMARY_HYPOTHESIS,
        "secondary": [list(s) for s in LADDER_SECONDARY], "target_rules": LADDER_TARGETS,
        "planned_runs": len(planned), "finished_runs": len(results),
        "planned_by_arm": planned_by_arm, "finished_by_arm": finished_by_arm,
        "design": dataclasses.asdict(planned[0]) if planned else None,
        "timesteps": planned[0].timesteps if planned else None,
        "trained_steps": sorted(r["train"]["timesteps"] for r in results),
        "algo": planned[0].algo if planned else None,
        "kind": kind, "levels": levels, "test_episodes": test_episodes,
        "blind_picks": shown_path(blind_picks), "amendments": list(LADDER_AMENDMENTS),
        "strongest_blind": strongest,
        "table": summary_table(rows), "levels_reached": {
            name: reached[name] for name in _row_order(reached)},
        "tests": tests, "primary_result": primary_result(tests, len(results), len(planned)),
        "targets": ladder_targets(reached, tests), "timings": timings(results),
        "curves": curve_rise(results, planned[0].timesteps) if planned and results else {},
        "training_runs": list(training_runs or []),
        "wall_seconds": wall_seconds,
        # Every course's outcome, so the statistics can be recomputed from this file alone.
        "runs": [{k: r[k] for k in ("name", "config", "train", "curve", "test_seconds",
                                    "train_segments", "test")} for r in results],
        "baselines": [{k: b.get(k) for k in ("name", "terrain", "kind", "level", "candidate",
                                             "searched_pick", "episodes", "rows")}
                      for b in baselines],
    }
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    text = markdown(payload)
    write_results(out, payload, text)
    if results or baselines or training_runs:
        plot(payload, results, out / "ladder.png")
    print(text)
    return payload
